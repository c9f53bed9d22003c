"""The sweep driver: ``mrsweep.sweep`` and ``mrsweep.read_results`` (README.md, "Output").

The scenarios are split into chunks (``Config.chunks``, never spanning two
cases); each chunk is one call of ``_core.run_batch``, which runs it with the
GIL released and returns one numpy column per metric. joblib runs the chunks on
a thread pool (default: the GIL is released, so threads scale), on loky worker
processes, or on a Dask cluster through joblib's Dask backend (one worker on
threads: a helper thread of its own, one chunk ahead, see ``_OneWorker``).
Results come back as they finish (``return_as="generator_unordered"``); the
parent process turns each into an Arrow table and writes
``scenarios/part-NNNNN.parquet`` (temporary name, then :func:`os.replace`), so
memory stays flat however many scenarios run and a crash never leaves a
half-written part.

Each scenario depends only on its own parameters and seed (see
:mod:`mrsweep.grid`), so the table is bit-identical whatever ``jobs``,
``backend`` or ``chunk_size``.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import sys
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrsweep import _core
from mrsweep.capacity import case_steps, check_capacity, check_trace
from mrsweep.config import Config, load_config
from mrsweep.errors import ConfigError, MrsweepWarning
from mrsweep.grid import ChunkPlan, find_case
from mrsweep.lock import output_lock
from mrsweep.output import (
    SCENARIOS,
    TRACES,
    Manifest,
    TableBuilder,
    check_dir_target,
    check_output,
    check_parts,
    clear_output,
    file_digest,
    now_iso,
    part_path,
    read_manifest,
    read_results,
    remove_stray,
    trace_ok,
    trace_path,
    write_parquet_atomic,
)
from mrsweep.progress import progress_bar
from mrsweep.signals import critical

__all__ = ["BACKENDS", "ChunkError", "default_chunk_size", "read_results", "sweep"]

BACKENDS: tuple[str, ...] = ("threads", "loky", "dask")
#: A chunk is worth one call into Rust at about this many RK4 steps (≈ 0.25 s of
#: one core at lane speed, a few seconds for Bouc–Wen), so that writing its part
#: (a few ms) stays a few per cent of computing it.
TARGET_CHUNK_STEPS = 50_000_000
#: ... but every worker should get at least this many chunks (load balance).
MIN_CHUNKS_PER_WORKER = 4
#: ... and a run of one worker at least this many: nothing to balance, but two
#: chunks are the fewest that let a part write overlap a computation
#: (_OneWorker), and every part costs its fixed few ms to write.
MIN_CHUNKS_ONE_WORKER = 2
#: ... and no chunk holds more scenarios than this (memory per chunk in flight).
MAX_CHUNK_SIZE = 4_992
#: Chunks of 16 scenarios or more are a multiple of this: the widest lane block
#: (rust/lanes.rs), so no block of a chunk runs part-empty (100 scenarios would
#: run 7 blocks of 16 lanes for 6.25 blocks of work).
LANE_BLOCK = 16
#: Grids larger than this warn with their size before running.
LARGE_GRID = 5_000_000
#: The manifest is rewritten at most this often while chunks finish (seconds).
MANIFEST_INTERVAL = 1.0

log = logging.getLogger("mrsweep")


class ChunkError(RuntimeError):
    """A chunk failed while running; the chunks finished before it are kept."""

    def __init__(self, index: int, start: int, stop: int, message: str) -> None:
        super().__init__(f"chunk {index} (scenarios {start}..{stop - 1}) failed: {message}")
        self.index = index
        self.start = start
        self.stop = stop
        self.message = message

    def __reduce__(self) -> tuple[type[ChunkError], tuple[int, int, int, str]]:
        return (type(self), (self.index, self.start, self.stop, self.message))


# ---------------------------------------------------------------- the task


def _batch(options: Any, params: Any, columns: Any, seeds: Any, arrays: Any) -> dict[str, Any]:
    """One call into Rust (a seam tests use to inject a failing chunk)."""
    from mrsweep.optimal import with_gains  # numpy: imported where used

    params, columns = with_gains(options, params, columns)
    return _core.run_batch(options, params, columns, seeds, arrays)


#: How often a worker process checks that the sweep's process is alive (s).
PARENT_POLL = 0.25
_watching: list[int] = []  # the parent pid this worker process watches (set once)


def _die_with_parent() -> None:
    """Linux: the kernel SIGKILLs this process when its parent dies (prctl
    PR_SET_PDEATHSIG), even if this process is stuck where no Python thread runs."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG


def _watch_parent(parent: int) -> None:
    """In a worker process (loky, a local Dask worker): exit as soon as the sweep's
    process is gone, however it went (SIGKILL included: the kernel then re-parents
    this process), so no worker outlives the command. Ctrl-C in the terminal goes
    to the whole process group; the sweep handles it, so the worker ignores it."""
    if os.getpid() == parent or _watching:
        return
    import signal
    import threading

    while True:  # first of all: a Ctrl-C may reach the group while this worker starts
        try:
            with contextlib.suppress(ValueError):  # not this process's main thread (Dask)
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            break
        except KeyboardInterrupt:  # it landed here; once ignored, a pending one is dropped
            continue
    if os.getppid() != parent:  # gone while this worker was still starting up
        os._exit(1)
    _watching.append(parent)

    _die_with_parent()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="mrsweep-parent-watch", daemon=True).start()


def _run_chunk(
    index: int,
    start: int,
    stop: int,
    options: dict[str, str],
    params: dict[str, float],
    columns: dict[str, Any],
    seeds: Any,
    arrays: dict[str, Any] | None,
    parent: int = 0,
) -> tuple[int, dict[str, Any]]:
    """Runs in a worker (thread, process or Dask worker): numbers in, columns out."""
    import numpy as np

    if parent:
        _watch_parent(parent)

    # Arrays that crossed a process boundary (Dask frames, loky memmaps) may come
    # back non-contiguous or misaligned; the core wants plain C arrays.
    def plain(a: Any, dtype: Any) -> Any:
        return np.require(a, dtype=dtype, requirements=("C", "A"))

    columns = {k: plain(v, np.float64) for k, v in columns.items()}
    seeds = plain(seeds, np.uint64)
    if arrays:
        arrays = {k: plain(v, np.float64) for k, v in arrays.items()}
    try:
        out = _batch(options, params, columns, seeds, arrays)
    except Exception as exc:  # noqa: BLE001 - any failure is reported with the chunk's ids
        raise ChunkError(index, start, stop, f"{type(exc).__name__}: {exc}") from None
    return index, out


# ---------------------------------------------------------------- sizing


def _steps_per_scenario(cfg: Config) -> float:
    """Mean RK4 steps per scenario (from each case's base t_end / dt)."""
    total = sum(c.n_scenarios * case_steps(c) for c in cfg.cases)
    return total / max(cfg.n_scenarios, 1)


def default_chunk_size(cfg: Config, jobs: int) -> int:
    """Scenarios per chunk: about ``TARGET_CHUNK_STEPS`` RK4 steps, at least
    ``MIN_CHUNKS_PER_WORKER`` chunks per worker (``MIN_CHUNKS_ONE_WORKER`` for
    one), at most ``MAX_CHUNK_SIZE``;
    then, for a grid, whole replicate groups (see :func:`_replicate_groups`)."""
    by_work = TARGET_CHUNK_STEPS / _steps_per_scenario(cfg)
    per_worker = MIN_CHUNKS_PER_WORKER if jobs > 1 else MIN_CHUNKS_ONE_WORKER
    by_balance = cfg.n_scenarios / (per_worker * max(jobs, 1))
    size = max(1, int(min(by_work, by_balance, MAX_CHUNK_SIZE)))
    if size < LANE_BLOCK:
        return size
    # Whole lane blocks, then the same number of chunks made as even as whole
    # blocks allow (never larger: both steps round down or keep the count).
    size -= size % LANE_BLOCK
    n_chunks = -(-cfg.n_scenarios // size)
    blocks = -(-cfg.n_scenarios // (n_chunks * LANE_BLOCK))
    size = min(size, blocks * LANE_BLOCK)
    return _replicate_groups(cfg, jobs, size)


def _replicate_groups(cfg: Config, jobs: int, size: int) -> int:
    """``size``, or a multiple of ``LANE_BLOCK`` x replications near it.

    Under common random numbers every grid point of a case sees the same
    replicates. A chunk of LANE_BLOCK whole grid points (of R replicates each)
    holds LANE_BLOCK scenarios of each replicate, which the core sorts into one
    lane block: its lanes read one base-motion table (rust/kernel.rs, ONE_TABLE),
    about 1.5x the speed of a block whose lanes read a table each (16 tables
    stream from memory where one stays in cache). Chunks start at their case's
    first id, so such a size keeps every chunk of the grid on whole points.
    Taken for the case with the most work when it has at least LANE_BLOCK
    points, the group fits ``MAX_CHUNK_SIZE``, and every worker still gets at
    least two chunks' worth of the run's work; the results never depend on it.
    """
    heavy = max(cfg.cases, key=lambda c: c.n_scenarios * case_steps(c), default=None)
    if heavy is None or heavy.replications < 2 or heavy.n_points < LANE_BLOCK:
        return size
    group = LANE_BLOCK * heavy.replications
    if group > MAX_CHUNK_SIZE or 2 * max(jobs, 1) * group > cfg.n_scenarios:
        return size
    return group * max(1, min(size // group, MAX_CHUNK_SIZE // group))


# ---------------------------------------------------------------- backends


_DASK_LOGS = ("distributed", "tornado", "asyncio")


@contextlib.contextmanager
def _parallel(backend: str, jobs: int, scheduler: str | None, n_tasks: int) -> Iterator[Any]:
    """A joblib.Parallel factory for the backend (setting up and closing Dask)."""
    import joblib

    def make(n_jobs: int, name: str | None) -> Any:
        kw: dict[str, Any] = {"return_as": "generator_unordered", "batch_size": 1}
        if name is not None:
            kw["backend"] = name
        return lambda: joblib.Parallel(n_jobs=n_jobs, pre_dispatch="2*n_jobs", **kw)

    if backend == "threads":
        # One worker: joblib would run the chunks in this thread, one after the
        # other with their part writes (Parquet, digest, manifest with its
        # fsync); a helper thread runs them instead, one chunk ahead, so the
        # writes overlap the next chunk (see _OneWorker).
        yield (lambda: _OneWorker) if jobs == 1 else make(jobs, "threading")
        return
    if backend == "loky":
        # Every loky worker watches this process from its start (not only from
        # its first chunk): none outlives the command, even a SIGKILLed one.
        with joblib.parallel_config(
            backend="loky", initializer=_watch_parent, initargs=(os.getpid(),)
        ):
            # The workers are spawned with Ctrl-C blocked (see
            # _terminal_signals_blocked): one still importing joblib when a
            # Ctrl-C reaches the group would otherwise print a traceback. The
            # sweep's Parallel reuses this executor and its workers.
            _start_resource_trackers()
            with _terminal_signals_blocked():
                joblib.Parallel(n_jobs=jobs)(joblib.delayed(os.getpid)() for _ in range(1))
            yield make(jobs, None)
        return
    from dask.distributed import Client, LocalCluster  # checked importable by sweep()

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        _start_resource_trackers()
        with _terminal_signals_blocked():
            cluster = LocalCluster(
                n_workers=max(1, min(jobs, n_tasks)),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        # Dask workers run their event loop in their main thread and install
        # asyncio's own SIGINT handler there; replace it (see below).
        with contextlib.suppress(Exception):
            client.run(_ignore_terminal_signals)

    def noisy() -> list[logging.Logger]:
        """Dask's loggers and the event loop's (Dask sets some children's levels)."""
        names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in _DASK_LOGS]
        return [logging.getLogger(n) for n in {*names, *_DASK_LOGS}]

    try:
        with joblib.parallel_config(backend="dask"):
            yield make(-1, None)
    except BaseException:
        # Stopping mid-run: the tasks and connections dropped on the way down
        # are expected, and their callbacks log from the event loop until the
        # process exits; the caller reports the interruption or failure itself.
        for lg in noisy():
            lg.setLevel(logging.CRITICAL + 1)
        raise
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()
        # A close cut short by the interruption leaves the client "closing", and
        # its __del__ would try again on a closed loop (a traceback at exit).
        with contextlib.suppress(Exception):
            client.status = "closed"


#: Chunks handed to the helper thread of _OneWorker ahead of the one being
#: written (joblib's pre_dispatch = "2*n_jobs" at jobs = 1).
ONE_WORKER_AHEAD = 2


class _OneWorker:
    """``jobs = 1`` on the threads backend: the tasks (joblib ``delayed``
    triples) run one at a time, in order, on one helper thread (a daemon, as
    joblib's threads are), at most ``ONE_WORKER_AHEAD`` dispatched and not yet
    taken; iterating yields their results in that order. The first are
    dispatched on construction, so they compute while the caller writes the
    manifest's "running" state, and each further one is dispatched before a
    result is handed out, so it computes while that result's part is written:
    the part writes (Parquet, digest, the manifest's fsync) no longer add to
    the run's wall clock (benches/README.md, "sweep(jobs=1) and its kernel").
    A task's exception is raised to the caller; ``close`` (an interruption, a
    failure) drops the tasks not yet started, and the one running finishes in
    the background, unwritten, as with joblib's threads. The core call
    releases the GIL, so the helper computes while the caller waits or writes;
    the results are those of any other worker count."""

    def __init__(self, tasks: Iterable[Any]) -> None:
        import queue
        import threading

        self._tasks = iter(tasks)
        self._todo: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._done: queue.SimpleQueue[tuple[bool, Any]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._ahead = 0
        threading.Thread(target=self._work, name="mrsweep-chunks", daemon=True).start()
        try:
            for task in itertools.islice(self._tasks, ONE_WORKER_AHEAD):
                self._put(task)
        except BaseException:
            self.close()
            raise

    def _work(self) -> None:
        while (task := self._todo.get()) is not None and not self._stop.is_set():
            fn, args, kwargs = task
            try:
                out = (True, fn(*args, **kwargs))
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                out = (False, exc)
            self._done.put(out)
            del out, task

    def _put(self, task: Any) -> None:
        self._todo.put(task)
        self._ahead += 1

    def __iter__(self) -> _OneWorker:
        return self

    def __next__(self) -> Any:
        if not self._ahead:
            self.close()
            raise StopIteration
        ok, value = self._done.get()  # a stop signal interrupts the wait
        self._ahead -= 1
        if not ok:
            self.close()
            raise value
        task = next(self._tasks, None)
        if task is not None:  # dispatched before this result is written
            self._put(task)
        return value

    def close(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            self._todo.put(None)


def _ignore_terminal_signals() -> None:
    """In a local worker process: Ctrl-C and a hang-up, which the terminal sends
    to the whole process group, are the sweep's to handle (the worker stops
    with the sweep, which it watches)."""
    import signal

    for name in ("SIGINT", "SIGHUP"):
        if hasattr(signal, name):
            with contextlib.suppress(ValueError, OSError):
                signal.signal(getattr(signal, name), signal.SIG_IGN)


def _start_resource_trackers() -> None:
    """Start multiprocessing's and loky's resource trackers now: each unblocks
    SIGINT in the calling thread once it has spawned its process, which would
    undo _terminal_signals_blocked if it started inside it."""
    import multiprocessing.resource_tracker as mp_tracker

    from joblib.externals.loky.backend import resource_tracker as loky_tracker

    with contextlib.suppress(Exception):
        mp_tracker.ensure_running()
    with contextlib.suppress(Exception):
        loky_tracker.ensure_running()


@contextlib.contextmanager
def _terminal_signals_blocked() -> Iterator[None]:
    """Ctrl-C (and a terminal hang-up) go to the whole process group. Blocked
    while the local Dask cluster starts, they stay blocked in its event-loop
    thread and in every worker it spawns (a signal mask is inherited), so only
    this process handles them — the workers stop with it (they watch it) instead
    of printing their own KeyboardInterrupt tracebacks. A signal that arrives
    meanwhile is delivered here as soon as the mask is restored."""
    import signal
    import threading

    names = ("SIGINT", "SIGHUP")
    sigs = {getattr(signal, n) for n in names if hasattr(signal, n)}
    if (
        not hasattr(signal, "pthread_sigmask")
        or threading.current_thread() is not threading.main_thread()
    ):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def available_cores() -> int:
    """Cores this process may run on (the default ``jobs``)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def large_grid_warning(cfg: Config) -> str | None:
    """The warning a sweep of more than ``LARGE_GRID`` scenarios gets, or None."""
    if cfg.n_scenarios <= LARGE_GRID:
        return None
    return (
        f"the sweep has {cfg.n_scenarios:,} scenarios (more than {LARGE_GRID:,}); "
        "it will take a while and its table a lot of disk"
    )


def _check_args(backend: str, jobs: Any, chunk_size: Any, scheduler: Any) -> int:
    if backend not in BACKENDS:
        raise ConfigError("backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if jobs is None:
        jobs = available_cores()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError("jobs", f"must be an integer >= 1, got {jobs!r}")
    if chunk_size is not None and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1
    ):
        raise ConfigError("chunk_size", f"must be an integer >= 1, got {chunk_size!r}")
    if scheduler is not None and backend != "dask":
        raise ConfigError("scheduler", "needs backend 'dask'")
    if backend == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ConfigError(
                "backend", "'dask' needs dask.distributed: pip install 'dask[distributed]'"
            ) from None
    return jobs


# ---------------------------------------------------------------- sweep


def sweep(
    config: Config | dict | str | os.PathLike[str],
    output: str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    backend: str = "threads",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    chunk_size: int | None = None,
    scheduler: str | None = None,
) -> Path:
    """Run every scenario of ``config`` and write the output directory.

    ``output`` defaults to the config's ``run.output``; ``jobs`` to all cores;
    ``backend`` is "threads", "loky" or "dask" (``scheduler``: a Dask scheduler
    address; none starts a local cluster of ``jobs`` workers). ``chunk_size``
    defaults to ``run.chunk_size`` or a size chosen from the work per scenario.
    ``resume`` continues an interrupted run of the same config (keeping its
    chunk size); ``overwrite`` replaces an existing output. Returns the output
    directory. Everything is checked before anything is written; problems
    raise :class:`ConfigError`.
    """
    cfg = load_config(config)
    jobs = _check_args(backend, jobs, chunk_size, scheduler)
    root = Path(output) if output is not None else Path(cfg.output)
    mode = check_output(root, resume=resume, overwrite=overwrite)
    check_dir_target(root, "run.output")
    if mode == "resume":
        _resumable(root, cfg)  # refused before the lock file is touched
    else:
        check_capacity(cfg, root, jobs, chunk_size)
    for k in cfg.record_scenarios:
        check_trace(cfg.scenario(k).params, cfg.record_every, "run.record.every")
    if mode == "new":
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError("run.output", f"cannot create {str(root)!r}: {_reason(e)}") from None
    with output_lock(root):
        # Decided again under the lock: another writer may have just finished.
        mode = check_output(root, resume=resume, overwrite=overwrite)
        return _sweep_locked(cfg, root, mode, jobs, backend, progress, chunk_size, scheduler)


def _sweep_locked(
    cfg: Config,
    root: Path,
    mode: str,
    jobs: int,
    backend: str,
    progress: bool,
    chunk_size: int | None,
    scheduler: str | None,
) -> Path:
    run_warnings = list(cfg.warnings)
    big = large_grid_warning(cfg)
    if big is not None:
        warnings.warn(big, MrsweepWarning, stacklevel=3)
        run_warnings.append(big)

    old: dict[str, Any] | None = None
    if mode == "resume":
        old = _resumable(root, cfg)
        size = old.get("chunk_size")
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ConfigError("run.output", f"{str(root)!r}: manifest.json has no valid chunk_size")
        if chunk_size is not None and chunk_size != size:
            msg = f"resuming with the run's chunk size {size}; chunk_size {chunk_size} ignored"
            warnings.warn(msg, MrsweepWarning, stacklevel=3)
        chunk_size = size
    elif chunk_size is None:
        chunk_size = cfg.chunk_size if cfg.chunk_size is not None else default_chunk_size(cfg, jobs)

    plan = ChunkPlan.of(cfg.cases, chunk_size)
    n_chunks = len(plan)
    if old is not None and old.get("chunks", {}).get("total") != n_chunks:
        raise ConfigError(
            "run.output", f"{str(root)!r}: manifest.json's chunk count does not match its config"
        )
    builder = TableBuilder(cfg)

    # --- from here on the directory is written ---------------------------------
    if mode == "overwrite":
        clear_output(root)
    (root / SCENARIOS).mkdir(parents=True, exist_ok=True)

    done: set[int] = set()
    if old is not None:
        digests = dict(old.get("parts") or {})
        found = check_parts(root, {**old, "parts": digests}, deep=True)
        for p, why in found.bad.items():
            warnings.warn(f"recomputing {p.name}: {why}", MrsweepWarning, stacklevel=3)
            p.unlink(missing_ok=True)
        done = set(found.good)
        keep = {p.name for p in found.good.values()}
        for name in list(digests):
            if name not in keep:
                del digests[name]
        for p in found.good.values():  # written after the last manifest update
            if p.name not in digests:
                digests[p.name] = file_digest(p)
        remove_stray(root / SCENARIOS, keep)
        remove_stray(root / TRACES, {p.name for p in (root / TRACES).glob("scenario-*.parquet")})
        manifest = Manifest(root, old)
        manifest.data.update(
            backend=backend, jobs=jobs, scheduler=scheduler, warnings=run_warnings, parts=digests
        )
    else:
        manifest = Manifest.new(
            root,
            cfg,
            chunk_size=chunk_size,
            n_chunks=n_chunks,
            backend=backend,
            jobs=jobs,
            scheduler=scheduler,
            warnings_=run_warnings,
        )
    session = _Session(cfg, root, plan, builder, manifest)
    session.begin(done)
    try:
        pending = (i for i in range(n_chunks) if i not in done)
        if len(done) < n_chunks:
            # Writes the "running" manifest once the first chunks are dispatched.
            _run_pending(session, pending, n_chunks - len(done), backend, jobs, scheduler, progress)
        else:
            session.record("running")
        _write_traces(cfg, root, manifest)
    except KeyboardInterrupt:
        session.finish("interrupted")
        raise
    except BaseException as exc:
        session.finish("failed", error=_error_text(exc))
        raise
    session.finish("complete")
    return root


def _resumable(root: Path, cfg: Config) -> dict[str, Any]:
    """The manifest of the run in ``root``, which must be of ``cfg``."""
    old = read_manifest(root)
    if old.get("config_hash") != cfg.hash:
        raise ConfigError(
            "run.output",
            f"{str(root)!r} holds a run of a different config (hash "
            f"{str(old.get('config_hash'))[:12]}, this config {cfg.hash[:12]}); use "
            "--overwrite to replace it or -o for another directory",
        )
    return old


def _reason(e: BaseException) -> str:
    return e.strerror if isinstance(e, OSError) and e.strerror else (str(e) or type(e).__name__)


def _error_text(exc: BaseException) -> str:
    """The one line the manifest (and the CLI) report a failure with."""
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{_reason(exc)} ({type(exc).__name__})"
    return str(exc) or type(exc).__name__


@dataclass
class _Session:
    """One invocation of a sweep: writes the parts and keeps the manifest current."""

    cfg: Config
    root: Path
    plan: ChunkPlan
    builder: TableBuilder
    manifest: Manifest
    steps: int = 0
    computed: int = 0
    done: int = 0
    chunks: int = 0
    t0: float = field(default_factory=time.perf_counter)
    last_write: float = 0.0
    #: Seconds between manifest writes: MANIFEST_INTERVAL, or 20 times the last
    #: write's duration when the manifest (its part hashes) has grown large.
    interval: float = MANIFEST_INTERVAL

    def begin(self, done: set[int]) -> None:
        """This session's counts and manifest fields (written by the first
        ``record``: "running" once the first chunks are dispatched, or the
        final state if the session ends before that)."""
        self.chunks = len(done)
        self.done = sum(self.plan[i][1] - self.plan[i][0] for i in done)
        m = self.manifest.data
        m["sessions"] = int(m.get("sessions", 0)) + 1
        t = m.setdefault("timings", {})
        t.setdefault("started", now_iso())
        t.update(session_started=now_iso(), finished=None)

    def record(self, status: str | None = None, *, final: bool = False) -> None:
        wall = time.perf_counter() - self.t0
        m = self.manifest.data
        if status is not None:
            m["status"] = status
        m["chunks"] = {"total": len(self.plan), "done": self.chunks}
        m["scenarios_done"] = self.done
        m["timings"].update(
            wall_seconds=round(wall, 6),
            scenario_steps=self.steps,
            scenarios_computed=self.computed,
            scenario_steps_per_second=(self.steps / wall) if wall > 0 else None,
        )
        if final:
            m["timings"]["finished"] = now_iso()
        t_write = time.perf_counter()
        self.manifest.write()
        now = time.perf_counter()
        self.interval = max(MANIFEST_INTERVAL, 20.0 * (now - t_write))
        self.last_write = now

    def write_part(self, index: int, chunk: Any, out: dict[str, Any]) -> int:
        """Writes one finished chunk (atomically); returns its scenario count."""
        table = self.builder.table(chunk, out)
        path = part_path(self.root, index, len(self.plan))
        with critical():  # the part on disk and its count in the manifest go together
            self.manifest.data["parts"][path.name] = write_parquet_atomic(table, path)
            n = len(chunk)
            self.steps += int(out["steps"])
            self.done += n
            self.computed += n
            self.chunks += 1
            if time.perf_counter() - self.last_write >= self.interval:
                self.record()
        return n

    def finish(self, status: str, error: str | None = None) -> None:
        self.manifest.data["error"] = error
        if status == "complete":
            self.record(status, final=True)
            return
        with contextlib.suppress(Exception):  # never mask the exception being raised
            self.record(status, final=True)


def _run_pending(
    session: _Session,
    pending: Iterator[int],
    n_pending: int,
    backend: str,
    jobs: int,
    scheduler: str | None,
    progress: bool,
) -> None:
    from joblib import delayed

    cfg, plan = session.cfg, session.plan
    parent = os.getpid()
    inflight: dict[int, Any] = {}  # chunks dispatched and not yet written (<= 2 per worker)

    steps = {c.index: case_steps(c) for c in cfg.cases}

    def work(i: int) -> float:
        start, stop = plan[i]
        return (stop - start) * steps[find_case(cfg.cases, start).index]

    # Largest first (the longest-processing-time rule): the run does not end
    # on one worker finishing a large chunk alone. The order changes no result.
    order = sorted(pending, key=work, reverse=True)

    def tasks() -> Iterator[Any]:
        for i in order:
            start, stop = plan[i]
            ch = inflight[i] = cfg.chunk(start, stop)
            case = ch.case
            yield delayed(_run_chunk)(
                i,
                start,
                stop,
                case.options,
                case.params,
                ch.columns,
                ch.seed,
                case.arrays or None,
                parent if backend != "threads" and not scheduler else 0,
            )

    with (
        progress_bar(cfg.n_scenarios, session.done, progress) as bar,
        _parallel(backend, jobs, scheduler, n_pending) as parallel,
    ):
        results = parallel()(tasks())
        try:
            # The first chunks compute meanwhile (the manifest's fsync is ms).
            session.record("running")
            for index, out in results:
                bar.update(session.write_part(index, inflight.pop(index), out))
                del out
        finally:
            close = getattr(results, "close", None)
            if close is not None:
                with warnings.catch_warnings():
                    # joblib notes the in-flight chunks it drops on an abort; the
                    # caller reports the interruption or failure itself.
                    warnings.simplefilter("ignore", UserWarning)
                    close()


def _write_traces(cfg: Config, root: Path, manifest: Manifest) -> None:
    """``traces/scenario-KKKKKKK.parquet`` for ``run.record.scenarios`` (long format:
    scenario_id, then the trace columns, one row per recorded time)."""
    if not cfg.record_scenarios:
        return
    import numpy as np
    import pyarrow as pa

    from mrsweep.output import _numeric
    from mrsweep.simulation import TRACE_UNITS, _simulate_raw

    (root / TRACES).mkdir(exist_ok=True)
    for k in cfg.record_scenarios:
        path = trace_path(root, k)
        if path.exists() and trace_ok(path):
            continue
        check_trace(cfg.scenario(k).params, cfg.record_every, "run.record.every")
        _, _, trace = _simulate_raw(cfg, k, cfg.record_every)
        n = len(next(iter(trace.values()))) if trace else 0
        fields = [pa.field("scenario_id", pa.int64(), nullable=False, metadata={b"unit": b""})]
        arrays = [_numeric(np.full(n, k, dtype=np.int64), np.int64, pa.int64())]
        for col, column in trace.items():
            unit = TRACE_UNITS.get(str(col), "")
            fields.append(
                pa.field(str(col), pa.float64(), nullable=False, metadata={b"unit": unit.encode()})
            )
            arrays.append(_numeric(column, np.float64, pa.float64()))
        schema = pa.schema(fields, metadata={b"mrsweep.config_hash": cfg.hash.encode()})
        digest = write_parquet_atomic(pa.Table.from_arrays(arrays, schema=schema), path)
        manifest.data.setdefault("traces", {})[path.name] = digest
