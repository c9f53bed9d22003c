"""``mrsweep tune``: controller gains searched over the Monte Carlo disturbances.

Simulink's PID tuner linearises the plant; an MR damper with saturation, a
lag and a unilateral contact has no useful linearisation, so this tuner works
on the nonlinear model's actual response, with common random numbers: every
gain set is judged on the *same* R disturbance realisations (the config's
run.seed, replicates 0..R−1), so differences between gain sets are not noise
between draws, and the search is deterministic.

Objective
    The mean of one metric (default ``z2_abs_integral``, the study's "total
    displacement") over the R replicates — and over the grid points of any
    other axis the case sweeps (a robust design over, e.g., a swept plant
    parameter). A gain set for which any scenario diverges is rejected
    (objective +inf): stability over the whole set is a constraint.

Which keys
    The tuned case is ``case`` (default: the config's only case, else its first
    PID case, else its first case). Keys (``keys=`` / ``--keys`` to choose
    others, e.g. ``kp,ki,kd,bias``): kp, ki, kd for a PID; c_sky
    (skyhook), c_ground (groundhook), c_sky, c_ground, alpha (hybrid), command
    (passive: the best constant), k_pdd (pdd), f_cross (sh-add), g_n
    (modulated-friction); plus any other ``controller.*`` key the case sweeps.
    w_force (clipped-optimal; its other weights and lyapunov's Q through
    ``keys=``): the gains are re-solved for each value (mrsweep.optimal).

Stage 1, coarse — through the sweep engine (``mrsweep.runner.sweep``)
    A grid over the tuned keys: a key the case sweeps keeps its own axis
    values (resampled to the stage's share of the budget if the grid would be
    too large); an unswept key gets a default range of 4 decades around its
    base value (``sign·geomspace(|b|/100, |b|·100)``), or, for a base value of
    0, ``[0] + geomspace(S/100, S·100)`` around a physical scale S: for a PID on
    a viscous damper the coefficient scale U = 2·√(C2·m2) (the critical damping
    of the object on element 2; for a finite range, its span) over the error
    scale E (the disturbance amplitude, rms or height, else 1 mm), i.e.
    kp ~ U/E, ki ~ ω1·U/E, kd ~ U/(ω1·E) with ω1 the plant's first natural
    frequency; c_sky, c_ground ~ U. alpha takes a linspace over [0, 1]. About
    half the budget goes here: n points per key, n = ⌊(budget/2)^(1/d)⌋ ≥ 2
    (one more if the grid then still takes at most 3/4 of the budget).

Stage 2, local — scipy's Nelder–Mead from the best grid point
    In log-gain coordinates: the PID gains and bias (which may be negative or
    zero — a PID on a coefficient has no natural sign) in x = asinh(g/s)/ln 10,
    which is log10|g| + const for |g| ≫ s and linear through 0, so a gain can
    switch off or change sign (s = the smallest non-zero |value| of the key's
    coarse grid); positive keys (c_sky, c_ground, command, n, …) in log10 (one
    that is 0 at the start stays 0); alpha in [0, 1] directly; command
    clipped to the damper's range. Each evaluation runs the same R replicates through
    ``_core.run_batch`` (split over ``jobs`` threads, the GIL released).
    The rest of the budget is Nelder–Mead's ``maxfev``.

Budget
    ``budget`` counts the evaluations after the untuned one: the coarse grid
    plus Nelder–Mead, never more (fewer only when Nelder–Mead converges
    first). A budget below 2^d (a grid of two values per key) is refused.
    Ctrl-C (or SIGTERM) stops the search and keeps the best gain set
    evaluated so far (``TuneResult.interrupted``); ``mrsweep tune`` writes it
    and exits 130 (143).

Output
    :class:`TuneResult` (best gains, objective, the untuned objective, the
    history of every evaluation); ``mrsweep tune`` writes the best gains as
    TOML (``[controller]`` kp = …) with the objective and the config hash as
    comments, to ``-o`` (default ``<run name>-tuned.toml``), checked before the
    search starts; an existing file is refused unless ``--overwrite``.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
import sys
import tempfile
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress as _suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mrsweep import _core
from mrsweep.config import Config, load_config, schema
from mrsweep.errors import ConfigError, MrsweepWarning
from mrsweep.optimal import with_gains
from mrsweep.output import DEFAULT_OBJECTIVE, METRIC_UNITS

DEFAULT_BUDGET = 200
#: Decades either side of a base value (or a physical scale) in the coarse grid.
DECADES = 2.0

LAW_KEYS: dict[str, tuple[str, ...]] = {
    "pid": ("kp", "ki", "kd"),
    "skyhook": ("c_sky",),
    "groundhook": ("c_ground",),
    "hybrid": ("c_sky", "c_ground", "alpha"),
    "passive": ("command",),
    "pdd": ("k_pdd",),
    "sh-add": ("f_cross",),
    "modulated-friction": ("g_n",),
    "clipped-optimal": ("w_force",),
}


@dataclass
class TuneResult:
    """Outcome of :func:`tune`.

    ``gains``: best value per tuned key (short names, ``kp``); ``objective``:
    its mean objective over the tuning replicates; ``history``: one row per
    evaluation (``stage`` "base", "coarse" or "nelder-mead", ``evaluation``,
    one column per key, ``objective``, ``diverged``).
    """

    gains: dict[str, float]
    objective: float
    history: pd.DataFrame
    objective_name: str = DEFAULT_OBJECTIVE
    case: str = ""
    base_gains: dict[str, float] = field(default_factory=dict)
    base_objective: float = math.nan
    #: Scenarios of the tuning set in which the untuned gains diverged.
    base_diverged: int = 0
    #: Scenarios per evaluation (replicates x other grid points of the case).
    n_scenarios: int = 0
    replications: int = 0
    seed: int = 0
    config_hash: str = ""
    config_name: str = ""
    evaluations: int = 0
    #: The signal that stopped the search (Ctrl-C: 2, SIGTERM: 15), else 0;
    #: the gains are then the best of the evaluations done so far.
    interrupted_by: int = 0

    @property
    def interrupted(self) -> bool:
        return self.interrupted_by != 0

    @property
    def improvement(self) -> float:
        """Untuned objective over tuned objective (> 1: the tuning helped)."""
        return self.base_objective / self.objective if self.objective > 0 else math.inf

    def to_toml(self) -> str:
        unit = METRIC_UNITS.get(self.objective_name, "")
        lines = [
            f"# mrsweep tune: best gains for case {self.case!r} of config {self.config_name!r}",
            f"# config hash {self.config_hash}",
            f"# objective: mean {self.objective_name} over {self.replications} replicates "
            f"(run.seed = {self.seed}) = {self.objective:.6g} {unit}".rstrip(),
            "# untuned (the config's base gains): "
            + (
                f"diverged in {self.base_diverged} of the {self.n_scenarios} scenarios"
                if self.base_diverged
                else f"{self.base_objective:.6g} {unit}".rstrip()
                + (f"  ({self.improvement:.4g}x better)" if math.isfinite(self.improvement) else "")
            ),
            f"# evaluations: {self.evaluations}"
            + (" (interrupted: the best so far)" if self.interrupted else ""),
            "[controller]",
        ]
        for k, v in self.gains.items():
            lines.append(f"{k} = {_toml_float(v)}")
        return "\n".join(lines) + "\n"


def _toml_float(v: float) -> str:
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    r = repr(float(v))
    return r if any(c in r for c in ".en") else r + ".0"


# ---------------------------------------------------------------- helpers


def _pick_case(cfg: Config, case: str | None) -> Any:
    if case is not None:
        try:
            return cfg.case(case)
        except KeyError:
            names = ", ".join(c.name for c in cfg.cases)
            raise ConfigError("--case", f"no case named {case!r} (cases: {names})") from None
    if len(cfg.cases) == 1:
        return cfg.cases[0]
    for c in cfg.cases:
        if c.options.get("controller.law") == "pid":
            return c
    return cfg.cases[0]


def _case_table(cfg: Config, name: str) -> dict[str, Any]:
    for c in cfg.resolved["case"]:
        if c["name"] == name:
            return copy.deepcopy(c)
    raise KeyError(name)  # pragma: no cover - the case came from this config


def _tuned_keys(case: Any) -> list[str]:
    law = case.options.get("controller.law", "passive")
    keys = [f"controller.{k}" for k in LAW_KEYS.get(law, ())]
    for ax in case.axes:
        if ax.key.startswith("controller.") and not ax.is_random and ax.key not in keys:
            keys.append(ax.key)
    return keys


def tunable(law: str) -> tuple[str, ...]:
    """Numeric controller keys of a law that ``keys=`` may name: the law's
    own number keys in the core's schema."""
    return tuple(k.name for k in schema.KEYS["controller"] if k.type == "number" and law in k.only)


def _explicit_keys(case: Any, keys: list[str]) -> list[str]:
    law = case.options.get("controller.law", "passive")
    allowed = tunable(law)
    out = []
    for k in keys:
        short = k.split(".", 1)[1] if k.startswith("controller.") else k
        if short not in allowed:
            raise ConfigError(
                "--keys",
                f"{short!r} is not a tunable key of law {law!r} (one of {', '.join(allowed)})",
            )
        if f"controller.{short}" not in out:
            out.append(f"controller.{short}")
    return out


def _error_scale(case: Any) -> float:
    for k in ("amplitude", "rms", "height"):
        v = case.params.get(f"disturbance.{k}")
        if v is not None and math.isfinite(v) and v != 0:
            return abs(v)
    v = case.params.get("disturbance.harmonics.0.amplitude")
    if v:
        return abs(v)
    return 1e-3


def _plant_scales(case: Any) -> tuple[float, float]:
    """(coefficient scale U, first natural frequency ω1 rad/s)."""
    p = case.params
    m2, c2 = p.get("plant.m2", math.nan), p.get("plant.c2", math.nan)
    plant = {k: v for k, v in p.items() if k.startswith("plant.")}
    w1 = max(_core.plant_properties({}, plant)["natural_frequencies"][0], 1e-6)
    lo, hi = _command_range(case)
    if case.options.get("damper.model", "viscous") == "viscous":
        u = hi - lo if math.isfinite(hi - lo) and hi > lo else 2.0 * math.sqrt(c2 * m2)
    else:
        u = hi - lo if math.isfinite(hi - lo) and hi > lo else 1.0
    return u, w1


def _command_range(case: Any) -> tuple[float, float]:
    """The damper's command range at the case's base point (the core's)."""
    props = _core.damper_properties(case.options, case.params)
    return float(props["command_min"]), float(props["command_max"])


def _c2(case: Any) -> float:
    return float(case.params.get("plant.c2", math.nan))


def _default_scale(key: str, case: Any) -> float:
    short = key.split(".", 1)[1]
    u, w1 = _plant_scales(case)
    e = _error_scale(case)
    measure = case.options.get("controller.measure", "z2")
    if measure == "v2":
        e *= w1
    elif measure == "a2":
        e *= w1 * w1
    return {
        "kp": u / e,
        "ki": u / e * w1,
        "kd": u / e / w1,
        "c_sky": u,
        "c_ground": u,
        # Stiffnesses and a frequency: element 2's spring and its mode.
        "k_pdd": _c2(case),
        "g_n": _c2(case),
        "f_cross": math.sqrt(_c2(case) / case.params.get("plant.m2", math.nan)) / (2 * math.pi),
        "bias": u,
    }.get(short, 1.0)


def _coarse_values(key: str, case: Any, n: int) -> np.ndarray:
    short = key.split(".", 1)[1]
    axis = next((a for a in case.axes if a.key == key and not a.is_random), None)
    if axis is not None:
        vals = np.asarray(axis.values, dtype=float)
        if len(vals) <= n:
            return vals
        lo, hi = float(vals.min()), float(vals.max())
        if lo > 0:
            return np.geomspace(lo, hi, n)
        if hi < 0:
            return -np.geomspace(-lo, -hi, n)
        return np.linspace(lo, hi, n)
    if short == "alpha":
        return np.linspace(0.0, 1.0, max(n, 2))
    if short == "command":
        lo, hi = _command_range(case)
        if math.isfinite(lo) and math.isfinite(hi) and lo > 0:
            return np.geomspace(lo, hi, max(n, 2))
        base = case.params.get(key, 1.0) or 1.0
        return np.geomspace(abs(base) / 10**DECADES, abs(base) * 10**DECADES, max(n, 2))
    base = float(case.params.get(key, 0.0))
    if base != 0.0:
        return math.copysign(1.0, base) * np.geomspace(
            abs(base) / 10**DECADES, abs(base) * 10**DECADES, max(n, 2)
        )
    s = _default_scale(key, case)
    if short in POSITIVE_KEYS:
        return np.geomspace(s / 10**DECADES, s * 10**DECADES, max(n, 2))
    return np.concatenate([[0.0], np.geomspace(s / 10**DECADES, s * 10**DECADES, max(n - 1, 1))])


#: Keys that must be > 0 (no 0 in their coarse grid).
POSITIVE_KEYS = ("f_cross",)


#: Keys that may be negative or zero: searched in asinh coordinates.
SIGNED_KEYS = ("kp", "ki", "kd", "bias")


def _transform(key: str) -> str:
    short = key.split(".", 1)[1]
    if short == "alpha":
        return "unit"
    if short in SIGNED_KEYS:
        return "asinh"
    return "log"


def _asinh_scale(grid: np.ndarray, key: str, case: Any) -> float:
    """Where asinh coordinates turn from linear to logarithmic: the smallest
    non-zero |value| of the key's coarse grid (else its default scale / 100)."""
    nz = np.abs(grid[np.isfinite(grid) & (grid != 0)])
    if len(nz):
        return float(nz.min())
    return _default_scale(key, case) / 10**DECADES


class _BudgetSpent(Exception):
    """Nelder–Mead asked for more evaluations than the budget holds."""


class _Evaluator:
    """The same R replicates (and any other grid points of the case) through
    ``_core.run_batch`` for one gain set: a deterministic objective."""

    def __init__(self, cfg: Config, keys: list[str], objective: str, jobs: int) -> None:
        case = cfg.cases[0]
        self.case = case
        self.keys = keys
        self.objective = objective
        ch = cfg.chunk(case.first_id, case.stop_id)
        self.columns = {k: v for k, v in ch.columns.items() if k not in keys}
        self.seeds = ch.seed
        self.n = len(ch)
        self.jobs = max(1, min(jobs, self.n))
        bounds = np.linspace(0, self.n, self.jobs + 1).astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds) if b > a]
        self.pool = ThreadPoolExecutor(self.jobs) if self.jobs > 1 else None

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()

    def _run(self, sl: slice, gains: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        cols = {k: np.ascontiguousarray(v[sl]) for k, v in self.columns.items()}
        m = sl.stop - sl.start
        for k, v in gains.items():
            cols[k] = np.full(m, float(v))
        params, cols = with_gains(self.case.options, self.case.params, cols)
        out = _core.run_batch(
            self.case.options,
            params,
            cols,
            np.ascontiguousarray(self.seeds[sl]),
            self.case.arrays or None,
        )
        return np.asarray(out[self.objective]), np.asarray(out["status"])

    def __call__(self, gains: dict[str, float]) -> tuple[float, int]:
        try:
            if self.pool is None:
                parts = [self._run(s, gains) for s in self.slices]
            else:
                parts = list(self.pool.map(lambda s: self._run(s, gains), self.slices))
        except ValueError as exc:  # a gain the core refuses (e.g. n·h >= 2): reject it
            if "controller." in str(exc):
                return math.inf, self.n
            raise
        vals = np.concatenate([p[0] for p in parts])
        status = np.concatenate([p[1] for p in parts])
        diverged = int(np.count_nonzero(status != 0))
        if diverged or not np.all(np.isfinite(vals)):
            return math.inf, diverged
        return float(np.mean(vals)), 0


def _say(progress: bool, msg: str) -> None:
    if progress:
        print(f"mrsweep tune: {msg}", file=sys.stderr, flush=True)


def _fmt(gains: dict[str, float]) -> str:
    return ", ".join(f"{k.split('.', 1)[1]} = {v:.4g}" for k, v in gains.items())


# ---------------------------------------------------------------- tune


def tune(
    config: Config | dict | str | os.PathLike[str],
    objective: str = DEFAULT_OBJECTIVE,
    budget: int = DEFAULT_BUDGET,
    replications: int | None = None,
    seed: int | None = None,
    progress: bool = True,
    case: str | None = None,
    jobs: int | None = None,
    keys: list[str] | None = None,
) -> TuneResult:
    """Search the controller gains of one case of ``config`` (see the module
    docstring): coarse grid through the sweep engine, then Nelder–Mead in
    log-gain space, ``budget`` evaluations in all, each the mean ``objective``
    over the same ``replications`` disturbances (default ``run.replications``)
    drawn from ``seed`` (default ``run.seed``)."""
    from scipy.optimize import minimize

    from mrsweep.runner import read_results, sweep

    if objective not in _core.METRIC_NAMES:
        raise ConfigError(
            "--objective", f"must be one of {', '.join(_core.METRIC_NAMES)}, got {objective!r}"
        )
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 2:
        raise ConfigError("--budget", f"must be an integer >= 2, got {budget!r}")
    cfg0 = load_config(config)
    # The objective must be a column the config computes (metrics.columns).
    from mrsweep.output import pick_objective

    pick_objective(objective, cfg0.metric_columns)
    case0 = _pick_case(cfg0, case)
    keys = _tuned_keys(case0) if keys is None else _explicit_keys(case0, keys)
    if not keys:
        raise ConfigError("controller.law", f"case {case0.name!r}: nothing to tune")
    if budget < 2 ** len(keys):
        raise ConfigError(
            "--budget",
            f"must be at least {2 ** len(keys)} to tune {len(keys)} keys (a coarse grid of "
            f"2 values per key), got {budget}",
        )
    reps = int(replications) if replications is not None else cfg0.replications
    if reps < 1:
        raise ConfigError("--replications", f"must be >= 1, got {reps}")
    run_seed = int(seed) if seed is not None else cfg0.seed
    jobs = int(jobs) if jobs else (os.cpu_count() or 1)

    # The tuned case alone, tuned keys at their base values, the tuning replicates.
    table = _case_table(cfg0, case0.name)
    base_gains = {k: float(case0.params.get(k, 0.0)) for k in keys}
    for k in keys:
        table["controller"][k.split(".", 1)[1]] = base_gains[k]
    run = copy.deepcopy(cfg0.resolved["run"])
    run.update(seed=run_seed, replications=reps, record={"scenarios": [], "every": 1})
    run.pop("chunk_size", None)
    derived = {"run": run, "case": [table]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        cfg = load_config(derived)
    evaluate = _Evaluator(cfg, keys, objective, jobs)
    per_eval = evaluate.n
    history: list[dict[str, Any]] = []

    def record(stage: str, gains: dict[str, float], value: float, diverged: int) -> None:
        row = {"stage": stage, "evaluation": len(history)}
        row.update({k.split(".", 1)[1]: v for k, v in gains.items()})
        row.update(objective=value, diverged=diverged)
        history.append(row)

    t0 = time.perf_counter()
    _say(
        progress,
        f"case {case0.name!r}, keys {', '.join(k.split('.', 1)[1] for k in keys)}; "
        f"objective mean {objective} over {per_eval} scenarios ({reps} replicates, run.seed = {run_seed}); "
        f"budget {budget}",
    )
    interrupted = 0
    base_value, base_div = math.inf, 0
    best_gains, best_value = dict(base_gains), math.inf
    try:
        base_value, base_div = evaluate(base_gains)
        best_value = base_value
        record("base", base_gains, base_value, base_div)
        _say(
            progress,
            f"untuned ({_fmt(base_gains)}): {base_value:.6g}"
            + (f" ({base_div} diverged)" if base_div else ""),
        )

        # --- stage 1: coarse grid through the sweep engine -------------------
        d = len(keys)
        coarse_budget = max(2, budget // 2)
        n = max(2, math.floor(coarse_budget ** (1.0 / d) + 1e-9))
        if (n + 1) ** d <= 0.75 * budget:
            n += 1
        grids = {k: _coarse_values(k, case0, n) for k in keys}
        n_points = int(np.prod([len(v) for v in grids.values()]))
        coarse = copy.deepcopy(derived)
        for k, vals in grids.items():
            coarse["case"][0]["controller"][k.split(".", 1)[1]] = [float(v) for v in vals]
        _say(
            progress,
            f"coarse grid: {n_points} gain sets x {per_eval} scenarios through the sweep engine",
        )
        with tempfile.TemporaryDirectory(prefix="mrsweep-tune-") as tmp, warnings.catch_warnings():
            warnings.simplefilter("ignore", MrsweepWarning)
            out = sweep(coarse, output=Path(tmp) / "coarse", jobs=jobs, progress=progress)
            df = read_results(out)
        ok = df["status"] == "ok"
        df = df.assign(_v=np.where(ok & np.isfinite(df[objective]), df[objective], np.inf))
        grouped = (
            df.groupby(keys, sort=False)
            .agg(value=("_v", "mean"), diverged=("status", lambda s: int((s != "ok").sum())))
            .reset_index()
        )
        for _, row in grouped.iterrows():
            g = {k: float(row[k]) for k in keys}
            record("coarse", g, float(row["value"]), int(row["diverged"]))
        coarse_rows = [h for h in history if h["stage"] == "coarse"]
        start = min(coarse_rows, key=lambda h: (h["objective"], h["evaluation"]))
        best_gains = {k: float(start[k.split(".", 1)[1]]) for k in keys}
        best_value = float(start["objective"])
        if base_value < best_value:
            best_gains, best_value = dict(base_gains), base_value
        _say(
            progress,
            f"coarse best: {best_value:.6g} at {_fmt(best_gains)} "
            f"({time.perf_counter() - t0:.1f} s)",
        )

        # --- stage 2: Nelder-Mead in log-gain space ---------------------------
        remaining = budget - len(coarse_rows)
        kinds = {k: _transform(k) for k in keys}
        free = [k for k in keys if kinds[k] != "log" or best_gains[k] != 0.0]
        if remaining > 0 and free and math.isfinite(best_value):
            lo, hi = _command_range(case0)
            scale = {k: _asinh_scale(grids[k], k, case0) for k in free if kinds[k] == "asinh"}
            signs = {k: math.copysign(1.0, best_gains[k]) for k in free}

            def to_gains(x: np.ndarray) -> dict[str, float]:
                g = dict(best_gains)
                for xi, k in zip(x, free):
                    xi = float(np.clip(xi, -300.0, 300.0))
                    if kinds[k] == "unit":
                        v = float(np.clip(xi, 0.0, 1.0))
                    elif kinds[k] == "asinh":
                        v = scale[k] * math.sinh(xi * math.log(10.0))
                    else:
                        v = signs[k] * 10.0**xi
                        if k.endswith(".command"):
                            v = float(np.clip(v, lo, hi))
                    g[k] = v
                return g

            def coord(k: str) -> float:
                v = best_gains[k]
                if kinds[k] == "unit":
                    return v
                if kinds[k] == "asinh":
                    return math.asinh(v / scale[k]) / math.log(10.0)
                return math.log10(abs(v))

            x0 = np.array([coord(k) for k in free])
            steps = np.array([0.2 if kinds[k] == "unit" else 0.5 for k in free])
            simplex = np.vstack(
                [x0] + [x0 + np.eye(len(free))[i] * steps[i] for i in range(len(free))]
            )
            state = {"best": best_value, "gains": best_gains, "count": 0}

            def f(x: np.ndarray) -> float:
                if state["count"] >= remaining:
                    raise _BudgetSpent
                g = to_gains(x)
                value, div = evaluate(g)
                state["count"] += 1
                record("nelder-mead", g, value, div)
                if value < state["best"]:
                    state["best"], state["gains"] = value, g
                if progress and (state["count"] % 10 == 0 or state["count"] == remaining):
                    _say(
                        progress,
                        f"nelder-mead {state['count']}/{remaining}: best {state['best']:.6g} "
                        f"at {_fmt(state['gains'])} ({time.perf_counter() - t0:.1f} s)",
                    )
                return value if math.isfinite(value) else 1e300

            with _suppress(_BudgetSpent):
                minimize(
                    f,
                    x0,
                    method="Nelder-Mead",
                    options={
                        "maxfev": remaining,
                        "initial_simplex": simplex,
                        "xatol": 1e-3,
                        "fatol": 0.0,
                    },
                )
            best_gains, best_value = state["gains"], state["best"]
    except KeyboardInterrupt as exc:
        # Keep the best point evaluated so far (Ctrl-C, SIGTERM).
        done = [h for h in history if math.isfinite(h["objective"])]
        if not done:
            raise
        top = min(done, key=lambda h: (h["objective"], h["evaluation"]))
        best_gains = {k: float(top[k.split(".", 1)[1]]) for k in keys}
        best_value = float(top["objective"])
        interrupted = int(getattr(exc, "signum", 2))
        _say(progress, f"interrupted after {len(history) - 1} evaluations")
    finally:
        evaluate.close()

    _say(
        progress,
        f"best: {best_value:.6g} at {_fmt(best_gains)} "
        f"(untuned {base_value:.6g}; {len(history) - 1} evaluations, {time.perf_counter() - t0:.1f} s)",
    )
    return TuneResult(
        gains={k.split(".", 1)[1]: v for k, v in best_gains.items()},
        objective=best_value,
        history=pd.DataFrame(history),
        objective_name=objective,
        case=case0.name,
        base_gains={k.split(".", 1)[1]: v for k, v in base_gains.items()},
        base_objective=base_value,
        base_diverged=base_div,
        n_scenarios=per_eval,
        replications=reps,
        seed=run_seed,
        config_hash=cfg0.hash,
        config_name=cfg0.name,
        evaluations=len(history) - 1,
        interrupted_by=interrupted,
    )


# ---------------------------------------------------------------- CLI


def add_arguments(parser: Any) -> None:
    """Extra options of ``mrsweep tune`` (the CLI calls this hook)."""
    parser.add_argument("--case", metavar="NAME", help="case to tune (default: the first PID case)")
    parser.add_argument(
        "--replications",
        type=int,
        metavar="R",
        help="disturbance replicates per evaluation (default run.replications)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        metavar="S",
        help="run.seed of the tuning replicates (default: the config's run.seed)",
    )
    parser.add_argument(
        "--keys",
        metavar="K1,K2",
        help="controller keys to tune (default: the law's "
        "gains, e.g. kp,ki,kd, plus any controller key the case sweeps)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace the output file if it exists"
    )


def output_path(args: Any) -> Path:
    """``-o``, else ``<run name>-tuned.toml`` in the current directory."""
    out = getattr(args, "output", None)
    if out:
        return Path(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        name = load_config(args.config).name
    return Path(f"{name}-tuned.toml")


def main(args: Any) -> int:
    from mrsweep.output import check_file_target

    objective = getattr(args, "objective", None) or DEFAULT_OBJECTIVE
    budget = getattr(args, "budget", None)
    path = output_path(args)
    # Before the search: a result that cannot be written is not worth computing.
    check_file_target(path, "-o", overwrite=getattr(args, "overwrite", False))
    result = tune(
        args.config,
        objective=objective,
        budget=DEFAULT_BUDGET if budget is None else budget,
        replications=getattr(args, "replications", None),
        seed=getattr(args, "seed", None),
        progress=not getattr(args, "no_progress", False),
        case=getattr(args, "case", None),
        jobs=getattr(args, "jobs", None),
        keys=[k.strip() for k in args.keys.split(",") if k.strip()]
        if getattr(args, "keys", None)
        else None,
    )
    if not math.isfinite(result.objective):
        print(
            f"mrsweep: error: no gain set evaluated was stable on all {result.n_scenarios} "
            f"scenarios; nothing written",
            file=sys.stderr,
        )
        return 1
    path.write_text(result.to_toml(), encoding="utf-8")
    print(result.to_toml(), end="")
    print(f"best gains: {path}")
    if result.interrupted:
        print(
            f"mrsweep: interrupted; the best of {result.evaluations} evaluations is in {path}",
            file=sys.stderr,
        )
        return 128 + result.interrupted_by
    return 0
