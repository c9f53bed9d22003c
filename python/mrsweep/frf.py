"""Steady-state frequency response: ``mrsweep frf`` (issue 6).

:func:`frequency_response` turns a config into a harmonic sweep — every case
(passive and controlled) at ``points`` frequencies between ``f_min`` and
``f_max`` — runs it through the sweep engine (:func:`mrsweep.runner.sweep`)
and returns the steady-state transmissibility z2_rms / z0_rms per case and
frequency, next to the linear analytic curve where one exists.

How the steady state is measured
    Every scenario runs ``t_end = T_settle + T_window`` and measures over the
    last ``T_window`` only (``run.t_start_metrics``):

    - ``T_window`` holds a whole number of periods of *every* frequency: it is
      at least ``window_periods`` (20) periods of ``f_min`` (and long enough to
      resolve the geometric spacing), a multiple of ``run.dt``, and each
      frequency is moved to the nearest multiple of ``1/T_window`` (the
      ``freq_hz`` column holds the frequency actually simulated, at most
      ``1/(2·T_window)`` from the geometric one). The metric window is exactly
      ``T_window/dt`` samples, so the discrete RMS of a steady sinusoid is its
      amplitude/√2 with no partial-period error, and z2_rms / z0_rms is
      |Z2/Z0|.
    - ``T_settle`` lets the slowest mode decay to 1e-4 of its initial
      amplitude: ``ln(1e4)/σ`` with σ the smallest decay rate (−Re λ) of the
      bilateral linear mount over the case's scenarios (each case is its own
      sweep with its own horizon), the damper counted at its
      least damping (viscous: the passive command, or beta_min under a
      controller; bingham: c0 + beta2; bouc-wen: beta2 + c0a·c1a/(c0a + c1a),
      its 0 V post-yield viscous part) — the yield force, hysteresis and a
      controller only add dissipation. At least 3 periods of ``f_min``. A plant
      with no damping at all never settles: the horizon is capped at
      ``max_horizon`` (600 s) with a warning; ``settle`` (``--settle``) sets
      the settling time by hand.

Amplitude: the config's disturbance ``amplitude`` when it is a single number
> 0 (per case), otherwise 1 mm; phase 0.

Replications: the harmonic scenarios of a replicate differ from another
replicate's only through random inputs, so a case runs ``run.replications``
replicates only when it has some — a per-replicate random draw (``uniform`` /
``normal`` axis) or sensor noise (``controller.sensor_noise_rms`` > 0);
otherwise it runs one (the replicates would be identical). A random phase of
the config's own disturbance does not count: the frf's harmonic has phase 0.

``analytic``: the linear bilateral two-mass transmissibility

    H(jω) = K1·K2 / [(K2 − ω²m2)(K1 + K2 − ω²m1) − K2²],
    K1 = c1 + jω·beta1,  K2 = c2 + jω·β2

(Newton's equations, the README's "The model") for cases with the viscous damper under the
passive law (β2 = controller.command); NaN for every other case (nonlinear
dampers, controllers, ``equations = "as-printed"``).

Output (when ``output`` is given): ``frf.parquet`` (case, freq_hz,
transmissibility, analytic, status, plus any other swept key and, with
replications, replicate) and ``frf.png`` (log-log, one line per case, the
analytic curve dashed); the sweeps go to ``output/sweep/NN-<case>``, one per
case, each a normal run directory (``mrsweep.read_results`` reads it).
"""

from __future__ import annotations

import argparse
import copy
import math
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mrsweep import _core
from mrsweep.config import Config, load_config
from mrsweep.config.schema import specs
from mrsweep.errors import ConfigError, MrsweepWarning

#: Base amplitude (m) when the config gives none.
DEFAULT_AMPLITUDE = 1e-3
#: The transient must decay to this fraction of its initial amplitude.
SETTLE_TOL = 1e-4
#: The metric window holds at least this many periods of f_min.
WINDOW_PERIODS = 20
#: Horizon cap (s) for plants that barely settle.
MAX_HORIZON = 600.0
#: Fewer integration steps per period of f_max than this gets a warning.
MIN_STEPS_PER_PERIOD = 20
#: Frequencies of a CLI run without --f-min/--f-max/--points: a decade below
#: the lowest and above the highest natural frequency.
DEFAULT_POINTS = 40
FRF_FILE = "frf.parquet"
PLOT_FILE = "frf.png"


def analytic_transmissibility(
    freq_hz: np.ndarray | float,
    m1: float,
    m2: float,
    c1: float,
    c2: float,
    beta1: float,
    beta2: float,
) -> np.ndarray:
    """|Z2/Z0| of the linear bilateral two-mass mount under base motion."""
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    k1 = c1 + 1j * w * beta1
    k2 = c2 + 1j * w * beta2
    den = (k2 - w**2 * m2) * (k1 + k2 - w**2 * m1) - k2**2
    return np.abs(k1 * k2 / den)


def _state_matrix(m1: float, m2: float, c1: float, c2: float, b1: float, b2: float) -> np.ndarray:
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    a[2, 0] = -(c1 + c2) / m1
    a[2, 1] = c2 / m1
    a[2, 2] = -(b1 + b2) / m1
    a[2, 3] = b2 / m1
    a[3, 0] = c2 / m2
    a[3, 1] = -c2 / m2
    a[3, 2] = b2 / m2
    a[3, 3] = -b2 / m2
    return a


def _least_damping(params: Mapping[str, float], options: Mapping[str, str]) -> float:
    """β2 (N·s/m) the damper gives at the least: the settling bound's damping
    (the core's linear part of the damper at its passive command, else at its
    lowest command)."""
    command = (
        params.get("controller.command")
        if "command" in specs("controller", options.get("controller.law", "passive"))
        else None
    )
    props = _core.damper_properties(dict(options), dict(params), command)
    return float(props["linear_damping"])


def _decay_rate(params: Mapping[str, float], options: Mapping[str, str]) -> tuple[float, float]:
    """Slowest decay rate σ (1/s) and lowest natural frequency (Hz) of the
    bilateral linear mount of one scenario."""
    p = params
    a = _state_matrix(
        p["plant.m1"],
        p["plant.m2"],
        p["plant.c1"],
        p["plant.c2"],
        p.get("plant.beta1", 0.0),
        _least_damping(p, options),
    )
    lam = np.linalg.eigvals(a)
    sigma = float(np.min(-lam.real))
    f_lo = float(np.min(np.abs(lam))) / (2.0 * np.pi)
    return max(sigma, 0.0), f_lo


def natural_frequencies(params: Mapping[str, float]) -> tuple[float, float]:
    """Undamped natural frequencies (Hz) of the bilateral mount, ascending (the core's)."""
    plant = {k: v for k, v in params.items() if k.startswith("plant.")}
    lo, hi = _core.plant_properties({}, plant)["natural_frequencies"]
    return float(lo / (2 * np.pi)), float(hi / (2 * np.pi))


def _check_axis_args(f_min: Any, f_max: Any, points: Any) -> tuple[float, float, int]:
    def num(key: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ConfigError(key, f"must be a finite number > 0 (Hz), got {v!r}")
        return float(v)

    lo, hi = num("--f-min", f_min), num("--f-max", f_max)
    if hi < lo:
        raise ConfigError("--f-max", f"must be >= --f-min, got {hi!r} < {lo!r}")
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ConfigError("--points", f"must be an integer >= 1, got {points!r}")
    if points > 100_000:
        raise ConfigError("--points", f"must be at most 100000, got {points}")
    if points > 1 and hi == lo:
        raise ConfigError("--f-max", "must be > --f-min for more than one point")
    return lo, hi, points


def _single(run: Mapping[str, Any], key: str) -> float:
    v = run.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(
            f"run.{key}", f"must be a single number for a frequency response, got {v!r}"
        )
    return float(v)


def _amplitude(dist: Mapping[str, Any]) -> float:
    a = dist.get("amplitude")
    if isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a) and a > 0:
        return float(a)
    return DEFAULT_AMPLITUDE


def _has_random_inputs(case: Any) -> bool:
    """Whether the replicates of a case's scenarios differ: a per-replicate
    random draw (``uniform`` / ``normal`` axis), a random phase, or sensor noise."""
    if case.random_axes:
        return True
    if any(k.endswith("phase") and v == "random" for k, v in case.options.items()):
        return True
    key = "controller.sensor_noise_rms"
    if case.params.get(key, 0.0) > 0.0:
        return True
    return any(
        a.key == key and a.values is not None and bool(np.any(a.values > 0.0)) for a in case.axes
    )


def plan(
    config: Config | Mapping[str, Any] | str | Path,
    f_min: float,
    f_max: float,
    points: int,
    *,
    window_periods: int = WINDOW_PERIODS,
    max_horizon: float = MAX_HORIZON,
    settle: float | None = None,
) -> list[tuple[Config, dict[str, Any]]]:
    """The harmonic sweep of a frequency response, one config per case (each
    case settles on its own horizon), with what was chosen (frequencies,
    window, settling time) — without running anything."""
    f_min, f_max, points = _check_axis_args(f_min, f_max, points)
    if (
        isinstance(window_periods, bool)
        or not isinstance(window_periods, int)
        or window_periods < 1
    ):
        raise ConfigError("window_periods", f"must be an integer >= 1, got {window_periods!r}")
    if settle is not None and (
        isinstance(settle, bool) or not isinstance(settle, int | float) or not settle >= 0
    ):
        raise ConfigError("--settle", f"must be a number >= 0 (s), got {settle!r}")
    if not (isinstance(max_horizon, int | float) and max_horizon > 0):
        raise ConfigError("max_horizon", f"must be a number > 0 (s), got {max_horizon!r}")
    cfg = load_config(config)
    res = copy.deepcopy(cfg.resolved)
    run = res["run"]
    dt = _single(run, "dt")

    geo = np.geomspace(f_min, f_max, points) if points > 1 else np.array([f_min])
    # Window: whole periods of every (rounded) frequency, resolving the grid.
    t_w = window_periods / f_min
    if points > 1:
        t_w = max(t_w, 2.0 / float(np.min(np.diff(geo))))
    while True:
        n_w = max(math.ceil(t_w / dt - 1e-9), 1)
        t_w = n_w * dt
        cycles = np.maximum(np.rint(geo * t_w), 1).astype(np.int64)
        if len(np.unique(cycles)) == len(cycles):
            break
        t_w *= 2.0
    freqs = cycles / t_w
    if f_max * dt * MIN_STEPS_PER_PERIOD > 1.0:
        warnings.warn(
            f"run.dt = {dt:g} s gives {1.0 / (f_max * dt):.3g} steps per period at f_max = "
            f"{f_max:g} Hz (fewer than {MIN_STEPS_PER_PERIOD}): the response at high "
            "frequencies is integrated coarsely",
            MrsweepWarning,
            stacklevel=3,
        )
    run.pop("record", None)

    plans = []
    for case in res["case"]:
        case = copy.deepcopy(case)
        # The base-motion response of the mount: without the machine's own force.
        case.pop("force", None)
        # The two columns the sweep reads: the kernel skips every other metric.
        case["metrics"] = {
            **case.get("metrics", {}),
            "columns": ["transmissibility", "contact_loss_fraction"],
        }
        case["disturbance"] = {
            "kind": "harmonic",
            "amplitude": _amplitude(case.get("disturbance", {})),
            "freq_hz": [float(f) for f in freqs],
            "phase": 0.0,
        }
        one = {"run": dict(run), "case": [case]}
        # Provisional horizon to expand the scenarios (for the settling bound).
        one["run"]["t_end"] = t_w + dt
        one["run"]["t_start_metrics"] = 0.0
        # Replicates of a harmonic scenario differ only through random inputs;
        # without any, they are identical, so one is run.
        one["run"]["replications"] = 1
        probe = load_config(one)
        replications = int(run.get("replications", 1))
        if replications > 1 and _has_random_inputs(probe.cases[0]):
            one["run"]["replications"] = replications
            probe = load_config(one)
        sigma = math.inf
        seen: set[tuple[Any, ...]] = set()
        for k in range(probe.n_scenarios):
            sc = probe.scenario(k)
            key = tuple(
                sorted(
                    (n, v)
                    for n, v in sc.params.items()
                    if n.startswith(("plant.", "damper.", "controller."))
                )
            )
            if key in seen:
                continue
            seen.add(key)
            sigma = min(sigma, _decay_rate(sc.params, sc.options)[0])
        capped = False
        if settle is not None:
            t_settle = float(settle)
        else:
            t_settle = math.log(1.0 / SETTLE_TOL) / sigma if sigma > 0 else math.inf
            t_settle = max(t_settle, 3.0 / f_min)
            capped = t_settle + t_w > max_horizon
            if capped:
                t_settle = max(max_horizon - t_w, 0.0)
                warnings.warn(
                    f"case {case['name']!r}: its slowest mode decays at {sigma:.3g} 1/s (the damper "
                    f"at its least damping); settling to {SETTLE_TOL:g} would take longer than "
                    f"the {max_horizon:g} s horizon cap, so its transmissibility may still hold "
                    "some transient (set the settling time with --settle)",
                    MrsweepWarning,
                    stacklevel=3,
                )
        n_settle = math.ceil(t_settle / dt - 1e-9)
        one["run"]["t_end"] = (n_settle + n_w) * dt
        # Exactly n_w samples: steps n_settle + 1 .. n_settle + n_w.
        one["run"]["t_start_metrics"] = (n_settle + 1) * dt
        info = {
            "case": case["name"],
            "freq_hz": freqs,
            "geom_hz": geo,
            "window_s": t_w,
            "window_steps": n_w,
            "settle_s": n_settle * dt,
            "t_end": one["run"]["t_end"],
            "sigma": sigma,
            "capped": capped,
            "replications": one["run"]["replications"],
        }
        plans.append((load_config(one), info))
    return plans


def frequency_response(
    config: Config | Mapping[str, Any] | str | Path,
    f_min: float,
    f_max: float,
    points: int,
    output: str | Path | None = None,
    jobs: int | None = None,
    *,
    progress: bool = False,
    window_periods: int = WINDOW_PERIODS,
    max_horizon: float = MAX_HORIZON,
    settle: float | None = None,
    backend: str = "threads",
) -> pd.DataFrame:
    """Steady-state transmissibility of every case of ``config`` at ``points``
    frequencies (geometric, ``f_min`` to ``f_max`` Hz), run through the sweep
    engine (one sweep per case, each on its own settling horizon). Returns a
    DataFrame (case, freq_hz, transmissibility, analytic, status, and any
    other swept key); with ``output``, also writes ``frf.parquet``,
    ``frf.png`` and the sweeps (``output/sweep/NN-<case>``) there."""
    from mrsweep.runner import read_results, sweep

    plans = plan(
        config,
        f_min,
        f_max,
        points,
        window_periods=window_periods,
        max_horizon=max_horizon,
        settle=settle,
    )
    frames, curves = [], {}
    with tempfile.TemporaryDirectory(prefix="mrsweep-frf-") as tmp:
        base = Path(output) / "sweep" if output is not None else Path(tmp)
        for i, (cfg, info) in enumerate(plans):
            safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in info["case"])[:60]
            d = base / f"{i:02d}-{safe}"
            out = sweep(
                cfg, output=d, jobs=jobs, backend=backend, overwrite=d.exists(), progress=progress
            )
            frame = _frame(cfg, read_results(out))
            frames.append(frame)
            if output is not None:
                curves.update(_dense_analytic(cfg, frame, info))
    frame = pd.concat(frames, ignore_index=True)
    frame.attrs["frf"] = [
        {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in info.items()}
        for _, info in plans
    ]
    if output is not None:
        root = Path(output)
        root.mkdir(parents=True, exist_ok=True)
        frame.to_parquet(root / FRF_FILE, index=False)
        plot(
            frame, root / PLOT_FILE, title=f"{plans[0][0].name}: transmissibility", analytic=curves
        )
    return frame


def _analytic_of(params: Mapping[str, float], options: Mapping[str, str]) -> float | None:
    """The β2 of a linear passive viscous case, None otherwise."""
    if (
        options.get("damper.model") == "viscous"
        and options.get("controller.law") == "passive"
        and options.get("plant.equations", "newton") == "newton"
    ):
        return float(params["controller.command"])
    return None


def _frame(cfg: Config, table: pd.DataFrame) -> pd.DataFrame:
    other = [k for k in cfg.swept_keys if k != "disturbance.freq_hz" and k in table.columns]
    analytic = np.full(len(table), np.nan)
    amplitude = np.full(len(table), np.nan)
    for i, sid in enumerate(table["scenario_id"].to_numpy()):
        sc = cfg.scenario(int(sid))
        amplitude[i] = sc.params.get("disturbance.amplitude", np.nan)
        b2 = _analytic_of(sc.params, sc.options)
        if b2 is not None:
            p = sc.params
            analytic[i] = analytic_transmissibility(
                p["disturbance.freq_hz"],
                p["plant.m1"],
                p["plant.m2"],
                p["plant.c1"],
                p["plant.c2"],
                p.get("plant.beta1", 0.0),
                b2,
            )
    cols: dict[str, Any] = {
        "case": table["case"].to_numpy(),
        "freq_hz": table["disturbance.freq_hz"].to_numpy(dtype=float),
        "transmissibility": table["transmissibility"].to_numpy(dtype=float),
        "analytic": analytic,
        "status": table["status"].to_numpy(),
        # The drive and whether the mount lifted off: past contact loss the
        # "transmissibility" is not the linear mount's any more.
        "amplitude": amplitude,
        "contact_loss_fraction": table["contact_loss_fraction"].to_numpy(dtype=float),
    }
    for k in other:
        cols[k] = table[k].to_numpy()
    if cfg.replications > 1:
        cols["replicate"] = table["replicate"].to_numpy()
    frame = pd.DataFrame(cols)
    return frame.sort_values(["case", *other, "freq_hz"], kind="stable").reset_index(drop=True)


#: Columns of the frf frame that are not swept keys (everything else is).
NOT_GROUP_KEYS = (
    "case",
    "freq_hz",
    "transmissibility",
    "analytic",
    "status",
    "replicate",
    "amplitude",
    "contact_loss_fraction",
)


def contact_loss_summary(g: pd.DataFrame) -> str | None:
    """ "contact lost from F Hz (up to P % of the time)" for one curve, or None."""
    lost = g[(g["status"] == "ok") & (g["contact_loss_fraction"] > 0)]
    if lost.empty:
        return None
    return (
        f"contact lost from {lost['freq_hz'].min():.4g} Hz (up to "
        f"{100 * lost['contact_loss_fraction'].max():.3g} % of the time): the mount lifts "
        "off there, and z2_rms / z0_rms is no longer the linear transmissibility"
    )


def _groups(frame: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    keys = [c for c in frame.columns if c not in NOT_GROUP_KEYS]
    out = []
    for case in dict.fromkeys(frame["case"]):
        sub = frame[frame["case"] == case]
        if keys:
            for vals, g in sub.groupby(keys, sort=True):
                vals = vals if isinstance(vals, tuple) else (vals,)
                label = (
                    f"{case} ("
                    + ", ".join(f"{k.split('.')[-1]}={v:.4g}" for k, v in zip(keys, vals))
                    + ")"
                )
                out.append((label, g))
        else:
            out.append((str(case), sub))
    return out


def _dense_analytic(
    cfg: Config, frame: pd.DataFrame, info: Mapping[str, Any]
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Analytic curves on a fine axis, per plotted group that has one."""
    f = np.geomspace(float(np.min(info["freq_hz"])), float(np.max(info["freq_hz"])), 400)
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    ids = {}
    for i in range(cfg.n_scenarios):
        sc = cfg.scenario(i)
        ids.setdefault(
            (
                sc.case.name,
                tuple(sorted((k, v) for k, v in sc.swept.items() if k != "disturbance.freq_hz")),
            ),
            sc,
        )
    for label, g in _groups(frame):
        if not np.isfinite(g["analytic"].to_numpy()).any():
            continue
        case = str(g["case"].iloc[0])
        other = [c for c in g.columns if c not in NOT_GROUP_KEYS]
        key = (case, tuple(sorted((k, float(g[k].iloc[0])) for k in other)))
        sc = ids.get(key)
        if sc is None:
            continue
        b2 = _analytic_of(sc.params, sc.options)
        if b2 is None:
            continue
        p = sc.params
        curves[label] = (
            f,
            analytic_transmissibility(
                f,
                p["plant.m1"],
                p["plant.m2"],
                p["plant.c1"],
                p["plant.c2"],
                p.get("plant.beta1", 0.0),
                b2,
            ),
        )
    return curves


def plot(
    frame: pd.DataFrame,
    path: str | Path,
    title: str = "",
    analytic: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> None:
    """Log-log transmissibility, one line per case (replicates averaged); the
    analytic curve dashed in the same colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5), constrained_layout=True)
    lost_marked = False
    for i, (label, g) in enumerate(_groups(frame)):
        color = f"C{i % 10}"
        m = g.groupby("freq_hz", sort=True)["transmissibility"].mean()
        ax.loglog(m.index.to_numpy(), m.to_numpy(), "-o", ms=3, lw=1.4, color=color, label=label)
        if "contact_loss_fraction" in g:
            lost = g.groupby("freq_hz", sort=True)["contact_loss_fraction"].max() > 0
            if lost.any():
                ax.loglog(
                    m.index.to_numpy()[lost.to_numpy()],
                    m.to_numpy()[lost.to_numpy()],
                    "x",
                    ms=7,
                    color="k",
                    label=None if lost_marked else "contact lost (mount lifts off)",
                )
                lost_marked = True
        if analytic and label in analytic:
            f, h = analytic[label]
            ax.loglog(f, h, "--", lw=1.0, color=color, label=f"{label}, analytic")
        elif np.isfinite(g["analytic"].to_numpy()).any():
            a = g.groupby("freq_hz", sort=True)["analytic"].mean()
            ax.loglog(
                a.index.to_numpy(),
                a.to_numpy(),
                "--",
                lw=1.0,
                color=color,
                label=f"{label}, analytic",
            )
    ax.axhline(1.0, color="0.5", lw=0.8, alpha=0.6)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("transmissibility z2_rms / z0_rms (1)")
    amps = sorted(set(frame["amplitude"].dropna())) if "amplitude" in frame else []
    if amps:
        drive = ", ".join(f"{1e3 * a:.4g}" for a in amps)
        title = (title + "\n" if title else "") + f"harmonic base motion, amplitude {drive} mm"
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Refines the ``frf`` sub-command's options (called by mrsweep.cli)."""
    parser.add_argument(
        "--f-min",
        type=float,
        metavar="HZ",
        help="lowest frequency (Hz; default: a decade below the lowest natural frequency)",
    )
    parser.add_argument(
        "--f-max",
        type=float,
        metavar="HZ",
        help="highest frequency (Hz; default: a decade above the highest natural frequency)",
    )
    parser.add_argument(
        "--points", type=int, metavar="N", help=f"number of frequencies (default {DEFAULT_POINTS})"
    )
    parser.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output directory (default: the config's run.output + '-frf')",
    )
    parser.add_argument(
        "-j", "--jobs", type=int, metavar="N", help="parallel workers (default: all cores)"
    )
    parser.add_argument(
        "--settle",
        type=float,
        metavar="S",
        help="settling time before the metric window (s; default: from the slowest mode)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    """``mrsweep frf CONFIG [--f-min F] [--f-max F] [--points N] [-o DIR]``."""
    cfg = load_config(args.config)
    f_min, f_max, points = (
        getattr(args, "f_min", None),
        getattr(args, "f_max", None),
        getattr(args, "points", None),
    )
    if f_min is None or f_max is None:
        lo, hi = natural_frequencies(cfg.scenario(0).params)
        f_min = lo / 10.0 if f_min is None else f_min
        f_max = hi * 10.0 if f_max is None else f_max
    points = DEFAULT_POINTS if points is None else points
    output = getattr(args, "output", None)
    root = Path(output) if output is not None else Path(f"{cfg.output}-frf")
    from mrsweep.output import check_dir_target

    check_dir_target(root, "-o")  # before the sweeps: a bad path costs nothing
    frame = frequency_response(
        cfg,
        f_min,
        f_max,
        points,
        output=root,
        jobs=getattr(args, "jobs", None),
        progress=not getattr(args, "no_progress", False),
        settle=getattr(args, "settle", None),
    )
    print(
        f"frf: {frame['case'].nunique()} case(s) x {points} frequencies in [{f_min:.4g}, {f_max:.4g}] Hz"
    )
    for case, g in frame.groupby("case", sort=False, observed=True):
        amps = ", ".join(f"{1e3 * a:.4g}" for a in sorted(set(g["amplitude"].dropna())))
        print(f"  {case}: harmonic base motion of amplitude {amps} mm (phase 0)")
    for info in frame.attrs.get("frf", []):
        print(
            f"  {info['case']}: settle {info['settle_s']:.4g} s + window {info['window_s']:.4g} s"
        )
    for label, g in _groups(frame):
        ok = g[g["status"] == "ok"]
        if len(ok):
            i = int(np.nanargmax(ok["transmissibility"].to_numpy()))
            print(
                f"  {label}: peak {ok['transmissibility'].iloc[i]:.4g} at {ok['freq_hz'].iloc[i]:.4g} Hz"
            )
        lost = contact_loss_summary(g)
        if lost:
            print(f"  {label}: {lost}")
        bad = int((g["status"] != "ok").sum())
        if bad:
            print(f"  {label}: {bad} frequencies diverged")
    print(f"results: {root / FRF_FILE}, {root / PLOT_FILE}")
    return 0
