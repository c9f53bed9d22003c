"""Adaptive stopping: ``mrsweep run CONFIG --until METRIC:REL [--max-replications N]``.

The run starts with ``run.replications`` (R0) and adds replications in batches
until, for every case and grid point, the mean of METRIC over the scenarios that
finished ok has a relative standard error ``se / |mean| <= REL`` (see
:mod:`mrsweep.stats`), or the cap ``--max-replications`` (default
``DEFAULT_MAX_REPLICATIONS``) is reached. The result is bit-identical to a plain
run of the same config with ``run.replications`` set to the final count: same
table, same config hash in manifest.json.

Why it works, and the one change it needs
    A scenario's inputs and seed depend only on (case, point, replicate) — the
    disturbance seed on (run.seed, replicate), random draws on (run.seed,
    replicate, key), a design row on run.seed — never on the replication count.
    But the documented ids put the replicate fastest
    (``id = first_id + point_id * R + replicate``), so growing R moves every id
    after the first point, and the config hash changes with R. Rather than
    change that contract, each batch re-files the finished parts under their
    new ids: a pure relabel of ``scenario_id`` (every other column is
    unchanged), written as the parts of the larger run's plan, after which the
    ordinary resume machinery (``sweep(..., resume=True)``) computes only the
    missing replicates. For the relabel to map whole parts onto whole parts,
    the chunk size divides R0 and every batch is a multiple of R0 (so choose
    ``run.replications`` with many divisors, e.g. a power of two).

Batches
    After a batch at R replications with a worst group needing ``R_need``
    (the planning formula with the batch's own standard deviation), the next
    count is ``R_need`` rounded up to a multiple of R0, at least ``R + R0``, at
    most ``4 R`` (a noisy early estimate cannot overshoot far) and at most the cap.

Interruptions
    A batch interrupted while running resumes with the same command plus
    ``--resume`` (the manifest holds the batch's replication count). The relabel
    itself removes manifest.json before it moves the parts and writes the new one
    last, so a crash inside it never leaves parts that a resume would take for
    another layout's; such a directory is refused and must be ``--overwrite``-n.
"""

from __future__ import annotations

import copy
import math
import os
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mrsweep.config import Config, load_config
from mrsweep.errors import ConfigError, MrsweepWarning

DEFAULT_MAX_REPLICATIONS = 1000
GROWTH_MAX = 4
_STAGE = ".grow"


def parse_until(text: str) -> tuple[str, float]:
    """``"METRIC:REL"`` -> (metric, rel); REL may end in % ("z2_rms:1%")."""
    from mrsweep.output import METRIC_NAMES

    metric, sep, rel_text = str(text).rpartition(":")
    if not sep or not metric:
        raise ConfigError(
            "--until", f"must be METRIC:REL (e.g. z2_abs_integral:0.01), got {text!r}"
        )
    if metric not in METRIC_NAMES:
        raise ConfigError(
            "--until", f"unknown metric {metric!r} (one of {', '.join(METRIC_NAMES)})"
        )
    try:
        rel = float(rel_text[:-1]) / 100 if rel_text.endswith("%") else float(rel_text)
    except ValueError:
        raise ConfigError("--until", f"REL must be a number, got {rel_text!r}") from None
    if not 0 < rel < 1:
        raise ConfigError("--until", f"REL must be in (0, 1), got {rel!r}")
    return metric, rel


def with_replications(cfg: Config, replications: int) -> Config:
    """The same config with ``run.replications`` replaced (same hash as a file saying so)."""
    top = copy.deepcopy(cfg.resolved)
    top["run"]["replications"] = int(replications)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        return load_config(top)


def chunk_size_for(cfg: Config, jobs: int, chunk_size: int | None, cap: int) -> int:
    """The largest divisor of R0 no larger than the usual chunk size of a run at the
    cap (or ``chunk_size``, which must divide R0)."""
    from mrsweep.runner import default_chunk_size

    r0 = cfg.replications
    if chunk_size is not None:
        if r0 % chunk_size:
            raise ConfigError(
                "chunk_size",
                f"with --until the chunk size must divide run.replications = {r0}, got {chunk_size}",
            )
        return chunk_size
    if cfg.chunk_size is not None:
        limit = cfg.chunk_size
    else:
        limit = default_chunk_size(with_replications(cfg, cap), jobs)
    return max(d for d in range(1, r0 + 1) if r0 % d == 0 and d <= max(limit, 1))


def precision_of(root: Path, cfg: Config, metric: str, rel: float) -> dict[str, Any]:
    """Worst relative standard error over (case, grid point) groups, and the
    replications the worst group needs for ``rel``."""
    from mrsweep import stats
    from mrsweep.output import read_results

    df = read_results(root, columns=["case", "point_id", "status", metric])
    n_design = cfg.design.n_rows if cfg.design is not None else 1
    worst: dict[str, Any] = {"rel_se": -1.0, "case": None, "grid_point": None, "needed": 0}
    groups = df.groupby([df["case"].astype(str), df["point_id"] // n_design], sort=True)
    for (case, g), frame in groups:
        # The scenarios that finished ok (a group with none has no mean: rel SE inf).
        y = frame.loc[frame["status"] == "ok", metric].to_numpy(dtype=np.float64)
        s = stats.mean_se(y)
        r = s["rel_se"] if math.isfinite(s["rel_se"]) else math.inf
        need = stats.replications_needed(y, rel)
        need_r = math.inf if need is None else math.ceil(need / n_design)
        if r > worst["rel_se"]:
            worst.update(rel_se=r, case=case, grid_point=int(g))
        worst["needed"] = max(worst["needed"], need_r)
    return worst


def run_until(
    config: Any,
    metric: str,
    rel: float,
    max_replications: int | None = None,
    *,
    output: str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    backend: str = "threads",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    chunk_size: int | None = None,
    scheduler: str | None = None,
    log: Any = None,
) -> Path:
    """Run ``config`` adding replications until ``metric``'s means reach relative
    standard error ``rel`` (see the module doc). Returns the output directory."""
    from mrsweep.output import read_manifest
    from mrsweep.runner import _check_args, sweep

    cfg0 = load_config(config)
    if metric not in _metric_names():
        raise ConfigError("--until", f"unknown metric {metric!r}")
    from mrsweep.output import pick_objective

    pick_objective(metric, cfg0.metric_columns, "--until")
    if not 0 < rel < 1:
        raise ConfigError("--until", f"REL must be in (0, 1), got {rel!r}")
    r0 = cfg0.replications
    cap = DEFAULT_MAX_REPLICATIONS if max_replications is None else max_replications
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < r0:
        raise ConfigError(
            "--max-replications", f"must be an integer >= run.replications = {r0}, got {cap!r}"
        )
    cap -= cap % r0  # every batch is a multiple of R0
    jobs = _check_args(backend, jobs, chunk_size, scheduler)
    root = Path(output) if output is not None else Path(cfg0.output)

    r = r0
    if resume:
        if (root / _STAGE).exists() and not (root / "manifest.json").exists():
            raise ConfigError(
                "run.output",
                f"{str(root)!r} was interrupted while growing its replications; "
                "start again with --overwrite",
            )
        m = read_manifest(root)
        r = int(m.get("config", {}).get("run", {}).get("replications", -1))
        if r < r0 or r % r0 or with_replications(cfg0, r).hash != m.get("config_hash"):
            raise ConfigError(
                "run.output",
                f"{str(root)!r} holds a run of a different config (or not of this --until run); "
                "use --overwrite to replace it or -o for another directory",
            )
        size = int(m["chunk_size"])
    else:
        size = chunk_size_for(cfg0, jobs, chunk_size, cap)
    batches: list[dict[str, Any]] = []
    kw = {"jobs": jobs, "backend": backend, "progress": progress, "scheduler": scheduler}
    cfg = with_replications(cfg0, r)
    sweep(cfg, output=root, resume=resume, overwrite=overwrite, chunk_size=size, **kw)
    while True:
        worst = precision_of(root, cfg, metric, rel)
        batches.append({"replications": r, "worst_rel_se": _finite(worst["rel_se"])})
        if log is not None:
            log(
                f"--until: {r} replications, worst relative SE of {metric} "
                f"{worst['rel_se']:.3g} (case {worst['case']!r}, grid point {worst['grid_point']})"
            )
        done = worst["rel_se"] <= rel
        if done or r >= cap:
            break
        need = worst["needed"] if math.isfinite(worst["needed"]) else GROWTH_MAX * r
        nxt = min(max(r + r0, min(GROWTH_MAX * r, math.ceil(need / r0) * r0)), cap)
        new = with_replications(cfg0, nxt)
        _relabel(root, cfg, new, size, backend=backend, jobs=jobs, scheduler=scheduler)
        cfg, r = new, nxt
        sweep(cfg, output=root, resume=True, chunk_size=size, **kw)
    if not done:
        warnings.warn(
            f"--until {metric}:{rel:g} not reached at the cap of {r} replications: the worst "
            f"relative standard error is {worst['rel_se']:.3g} (case {worst['case']!r}, grid "
            f"point {worst['grid_point']}; about {worst['needed']} replications needed)",
            MrsweepWarning,
            stacklevel=2,
        )
    _note(root, metric, rel, cap, r, done, batches)
    return root


def _metric_names() -> tuple[str, ...]:
    from mrsweep.output import METRIC_NAMES

    return tuple(METRIC_NAMES)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _relabel(
    root: Path, old: Config, new: Config, size: int, *, backend: str, jobs: int, scheduler: Any
) -> None:
    """Re-file the parts of ``old`` as parts of ``new`` (see the module doc), under
    the directory's lock (released before the next batch's sweep takes it)."""
    from mrsweep.lock import output_lock

    with output_lock(root):
        _relabel_locked(root, old, new, size, backend=backend, jobs=jobs, scheduler=scheduler)


def _relabel_locked(
    root: Path, old: Config, new: Config, size: int, *, backend: str, jobs: int, scheduler: Any
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from mrsweep.output import (
        SCENARIOS,
        TRACES,
        Manifest,
        part_path,
        scenario_schema,
        write_parquet_atomic,
    )

    old_plan, new_plan = old.chunks(size), new.chunks(size)
    index = {start: i for i, (start, _) in enumerate(new_plan)}
    schema = scenario_schema(new)
    stage = root / _STAGE
    shutil.rmtree(stage, ignore_errors=True)
    (stage / SCENARIOS).mkdir(parents=True)
    r_old, r_new = old.replications, new.replications
    digests: dict[str, str] = {}
    for i, (a, b) in enumerate(old_plan):
        table = pq.read_table(part_path(root, i, len(old_plan)))
        c_old = old.case_of(a)
        point, rep = divmod(a - c_old.first_id, r_old)
        start = new.case(c_old.name).first_id + point * r_new + rep
        ids = pa.array(np.arange(start, start + (b - a), dtype=np.int64))
        moved = pa.Table.from_arrays([ids, *table.columns[1:]], schema=schema)
        name = part_path(root, index[start], len(new_plan)).name
        digests[name] = write_parquet_atomic(moved, stage / SCENARIOS / name)
    # Old manifest out first: from here until the new one is written, the directory
    # is no run at all (a plain --resume refuses it) rather than a wrong one.
    (root / "manifest.json").unlink()
    shutil.rmtree(root / SCENARIOS)
    shutil.rmtree(root / TRACES, ignore_errors=True)  # ids moved: traces are re-recorded
    os.replace(stage / SCENARIOS, root / SCENARIOS)
    stage.rmdir()
    m = Manifest.new(
        root,
        new,
        chunk_size=size,
        n_chunks=len(new_plan),
        backend=backend,
        jobs=jobs,
        scheduler=scheduler,
        warnings_=list(new.warnings),
    )
    m.data.update(
        status="interrupted",
        chunks={"total": len(new_plan), "done": len(old_plan)},
        parts=digests,
    )
    m.write()


def _note(root: Path, metric: str, rel: float, cap: int, r: int, done: bool, batches: list) -> None:
    from mrsweep.output import Manifest, read_manifest

    m = Manifest(root, read_manifest(root))
    m.data["until"] = {
        "metric": metric,
        "rel": rel,
        "max_replications": cap,
        "replications": r,
        "reached": done,
        "batches": batches,
    }
    m.write()
