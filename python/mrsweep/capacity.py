"""What a sweep will cost before it runs: table size, run time, trace memory.

``mrsweep validate`` prints the estimates; ``mrsweep run`` (``sweep``) refuses,
as a config error that names the axes, a sweep that

* has more than :data:`MAX_RUN_SCENARIOS` scenarios (the documented ceiling:
  at ~200 bytes a row that is a table of ~200 GB and a manifest listing
  ~200,000 parts — split such a study into several configs), or
* whose table would not fit the free space of the output's file system.

The estimates are upper bounds for the disk (uncompressed float64 columns plus
Parquet's per-part overhead) and a rough guide for the time (the nominal rate
of ``benches/README.md``'s ``mrsweep run`` rows; real rates depend on the CPU,
the damper model and the controller) — or, calibrated (``validate``), each
case's rate measured on one lane block of its scenarios (:func:`case_rate`).
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrsweep.errors import ConfigError
from mrsweep.optimal import with_gains

#: The most scenarios one run may have (see the module docstring).
MAX_RUN_SCENARIOS = 10**9
#: Nominal RK4 steps per second per core of `mrsweep run` (benches/README.md: ~35 M).
NOMINAL_STEPS_PER_SECOND = 30e6
#: Parquet footer, schema, statistics and page headers of one part file, per
#: column (bytes; a 4-row part of 23 columns measures 9.1 kB).
PART_OVERHEAD_PER_COLUMN = 512
#: Bytes of one trace row: 12 float64 columns (README "simulate").
TRACE_ROW_BYTES = 12 * 8
#: Largest trace allocated (bytes); the Rust core enforces the same limit.
MAX_TRACE_BYTES = 2 << 30


#: Calibration: RK4 steps per scenario of the short timing run ``validate``
#: makes of one lane block of every case (long enough that building the block
#: is a few per cent of running it).
CALIBRATION_STEPS = 10_000


@dataclass(frozen=True)
class Estimate:
    scenarios: int
    steps: float
    table_bytes: int
    seconds: float
    jobs: int
    #: RK4 steps per second per core the time assumes; measured when calibrated.
    rate: float = NOMINAL_STEPS_PER_SECOND
    calibrated: bool = False

    def describe(self) -> str:
        how = "measured on a short run of every case" if self.calibrated else "nominal"
        return (
            f"estimated output: at most {human_bytes(self.table_bytes)}; "
            f"estimated run time: about {human_seconds(self.seconds)} on {self.jobs} "
            f"core{'s' * (self.jobs != 1)} ({self.steps:.3g} RK4 steps at "
            f"{self.rate / 1e6:.3g} M steps/s per core, {how})"
        )


def human_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    raise AssertionError  # pragma: no cover


def human_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.2g} s"
    if s < 7200:
        return f"{s / 60:.3g} min"
    if s < 3 * 86400:
        return f"{s / 3600:.3g} h"
    return f"{s / 86400:.3g} days"


def case_steps(case: Any) -> float:
    """RK4 steps of one scenario of ``case`` (its costliest swept t_end and dt)."""
    t_end = case.params.get("run.t_end", 1.0)
    dt = case.params.get("run.dt", 1e-3)
    for ax in case.axes:
        if ax.values is not None and len(ax.values) and ax.key == "run.t_end":
            t_end = float(max(ax.values))
        if ax.values is not None and len(ax.values) and ax.key == "run.dt":
            dt = float(min(ax.values))
    return max(1.0, t_end / dt)


def n_metrics(cfg: Any = None) -> int:
    """Metric columns of a row: ``cfg``'s (``metrics.columns``), else every metric."""
    from mrsweep.output import METRIC_NAMES

    return len(getattr(cfg, "metric_columns", METRIC_NAMES))


def row_bytes(cfg: Any) -> int:
    """Bytes of one row of the scenario table, uncompressed: five ids, the
    swept keys, the metrics and diverged_at as 8 bytes, case and status as 4
    (a 1,200-row part measures 125 bytes a row, this says 184)."""
    return 8 * (4 + len(cfg.swept_keys) + n_metrics(cfg) + 1) + 2 * 4


def case_rate(case: Any, cfg: Any, chunk_size: int | None = None) -> float:
    """RK4 steps per CPU second of one core on ``case``, measured on one lane
    block as the run forms it: the case's first chunk (``chunk_size``
    scenarios) in the order the core runs a chunk in (``_core.lane_order``: by
    block key, so a block's lanes share a schedule and delay, then seed, so
    lanes of one replicate share its base-motion table), its first
    ``LANE_BLOCK`` scenarios, cut to ``CALIBRATION_STEPS`` steps. The better of
    two runs by this thread's CPU time (the core runs in the calling thread),
    so neither the first run's table building nor the machine's other load
    counts. A block of fewer scenarios would run part-empty: 4 scenarios in a
    16-lane block measure a quarter of the rate."""
    from mrsweep import _core
    from mrsweep.runner import LANE_BLOCK

    size = min(chunk_size or case.n_scenarios, case.n_scenarios)
    ch = cfg.chunk(case.first_id, case.first_id + size)
    params, columns = with_gains(case.options, dict(case.params), dict(ch.columns))
    columns = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in columns.items()}
    seeds = np.ascontiguousarray(ch.seed, dtype=np.uint64)
    order = _core.lane_order(case.options, params, columns, seeds, case.arrays or None)
    pick = order[:LANE_BLOCK].astype(np.intp)
    n = len(pick)
    seeds = seeds[pick]
    columns = {k: v[pick] for k, v in columns.items()}
    dt = float(np.min(columns["run.dt"])) if "run.dt" in columns else params["run.dt"]
    t_end = min(case_steps(case), CALIBRATION_STEPS) * dt
    params.update({"run.t_end": t_end, "run.t_start_metrics": 0.0, "run.dt": dt})
    for key in ("run.t_end", "run.t_start_metrics", "run.dt"):
        if key in columns:
            columns[key] = np.full(n, params[key])
    best, steps = float("inf"), 0.0
    for _ in range(2):
        t0 = time.thread_time()
        out = _core.run_batch(case.options, params, columns, seeds, case.arrays or None)
        best = min(best, time.thread_time() - t0)
        steps = float(out["steps"])
    return steps / best if best > 0 and steps else NOMINAL_STEPS_PER_SECOND


def estimate(
    cfg: Any, jobs: int, chunk_size: int | None = None, calibrate: bool = False
) -> Estimate:
    """Table size (always) and run time: at the nominal rate, or with
    ``calibrate`` at each case's rate measured by :func:`case_rate`."""
    from mrsweep.runner import default_chunk_size

    size = chunk_size or cfg.chunk_size or default_chunk_size(cfg, jobs)
    parts = sum(-(-c.n_scenarios // size) for c in cfg.cases)
    steps = sum(c.n_scenarios * case_steps(c) for c in cfg.cases)
    columns = 5 + len(cfg.swept_keys) + n_metrics() + 2
    table = cfg.n_scenarios * row_bytes(cfg) + parts * (1024 + PART_OVERHEAD_PER_COLUMN * columns)
    jobs = max(1, jobs)
    core_seconds = steps / NOMINAL_STEPS_PER_SECOND
    calibrated = False
    if calibrate:
        try:
            core_seconds = sum(
                c.n_scenarios * case_steps(c) / case_rate(c, cfg, size)
                for c in cfg.cases
                if c.n_scenarios
            )
            calibrated = True
        except (ValueError, KeyError):  # a case the short run cannot take: stay nominal
            pass
    rate = steps / core_seconds if core_seconds > 0 else NOMINAL_STEPS_PER_SECOND
    return Estimate(cfg.n_scenarios, steps, int(table), core_seconds / jobs, jobs, rate, calibrated)


def axes_text(cfg: Any) -> str:
    """The sizes that multiply into the scenario count, per case."""
    parts = []
    for c in cfg.cases:
        dims = [f"{a.key} ({len(a)} values)" for a in c.axes if not a.is_random]
        dims.append(f"run.replications ({c.replications})")
        where = f"case {c.name!r}: " if len(cfg.cases) > 1 else ""
        parts.append(where + " x ".join(dims) + f" = {c.n_scenarios:,}")
    return "; ".join(parts)


def largest_dimension(cfg: Any) -> str:
    """The key of the axis (or run.replications) that multiplies the most."""
    best = ("run.replications", cfg.replications)
    for c in cfg.cases:
        for a in c.axes:
            if not a.is_random and len(a) > best[1]:
                best = (a.key, len(a))
    return best[0]


def existing_ancestor(path: Path) -> Path:
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_capacity(cfg: Any, root: Path, jobs: int, chunk_size: int | None = None) -> Estimate:
    """Refuse (ConfigError, nothing written) a sweep past the ceiling or the free disk."""
    est = estimate(cfg, jobs, chunk_size)
    if cfg.n_scenarios > MAX_RUN_SCENARIOS:
        raise ConfigError(
            largest_dimension(cfg),
            f"the sweep has {cfg.n_scenarios:,} scenarios, more than the ceiling of "
            f"{MAX_RUN_SCENARIOS:,} one run may have ({axes_text(cfg)}); use fewer points "
            "or replications, or split the study into several configs",
        )
    try:
        free = shutil.disk_usage(existing_ancestor(root)).free
    except OSError:
        return est
    if est.table_bytes > free:
        raise ConfigError(
            "run.output",
            f"the sweep's table would take up to {human_bytes(est.table_bytes)} "
            f"({cfg.n_scenarios:,} scenarios: {axes_text(cfg)}), more than the "
            f"{human_bytes(free)} free on {str(existing_ancestor(root))!r}; free some space, "
            "choose another -o, or use fewer points or replications",
        )
    return est


def trace_rows(params: dict[str, float], every: int) -> int:
    """Rows of a trace of one scenario kept every ``every`` steps (as the core counts)."""
    n = round(params.get("run.t_end", 1.0) / params.get("run.dt", 1e-3))
    return n // max(1, every) + 1


def check_trace(params: dict[str, float], every: int, key: str) -> None:
    """The core's trace limit, checked before a sweep starts (run.record)."""
    if every < 1:
        return
    rows = trace_rows(params, every)
    if rows * TRACE_ROW_BYTES > MAX_TRACE_BYTES:
        k = every * (rows * TRACE_ROW_BYTES // MAX_TRACE_BYTES + 1)  # as the core says
        raise ConfigError(
            key,
            f"a recorded trace of {rows:,} rows would take "
            f"{human_bytes(rows * TRACE_ROW_BYTES)}, more than the limit of "
            f"{human_bytes(MAX_TRACE_BYTES)}; record one step in {k} (run.record.every = {k})",
        )
