"""One scenario with its trace: ``mrsweep.simulate``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mrsweep import _core
from mrsweep.config import Config, load_config
from mrsweep.errors import ConfigError
from mrsweep.output import METRIC_NAMES
from mrsweep.signals import interruptible

if TYPE_CHECKING:  # pandas costs ~0.3 s to import; `mrsweep run` never needs it
    import pandas as pd

__all__ = ["METRIC_NAMES", "SimulationResult", "simulate", "write_trace"]

TRACE_UNITS: dict[str, str] = {
    "t": "s",
    "z0": "m",
    "v0": "m/s",
    "z1": "m",
    "v1": "m/s",
    "z2": "m",
    "v2": "m/s",
    "a2": "m/s^2",
    "cmd": "command",
    "beta2": "N*s/m",
    "damper_force": "N",
    "f2": "N",
}


#: ``every`` beyond any step count (the core's steps are at most 1e12).
MAX_EVERY = 2**62


@dataclass
class SimulationResult:
    """Result of one scenario, named like scipy's ``solve_ivp`` results."""

    scenario: int
    case: str
    metrics: dict[str, Any]
    trace: pd.DataFrame
    params: dict[str, float] = field(repr=False)
    options: dict[str, str] = field(repr=False)

    @property
    def status(self) -> str:
        return str(self.metrics["status"])

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def message(self) -> str:
        if self.success:
            return "The run reached t_end."
        return (
            f"The state diverged at t = {self.metrics['diverged_at']:.6g} s; the run stopped there."
        )


def simulate(
    config: Config | dict | str | Path, scenario: int = 0, every: int = 1
) -> SimulationResult:
    """Run scenario ``scenario`` of ``config`` and return its metrics and trace.

    ``every`` decimates the trace (every k-th integration step, t = 0 included);
    ``every=0`` skips the trace.
    """
    sc, metrics, trace = _simulate_raw(config, scenario, every)
    import pandas as pd

    frame = pd.DataFrame(trace)
    frame.attrs["units"] = dict(TRACE_UNITS)
    return SimulationResult(
        scenario=int(scenario),
        case=sc.case.name,
        metrics=dict(metrics),
        trace=frame,
        params=dict(sc.params),
        options=dict(sc.options),
    )


def _simulate_raw(
    config: Config | dict | str | Path, scenario: int, every: int
) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """(scenario, metrics, trace columns) of :func:`simulate`, without pandas
    (the sweep's trace files need none: importing it is ~0.3-0.5 s)."""
    import numpy as np

    cfg = load_config(config)
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 0:
        raise ConfigError("every", f"must be an integer >= 0, got {every!r}")
    if isinstance(scenario, bool) or not isinstance(scenario, int | np.integer):
        raise ConfigError("scenario", f"must be an integer scenario id, got {scenario!r}")
    scenario, every = int(scenario), int(every)
    # Any ``every`` past the step count keeps t = 0 alone; the core counts in 64 bits.
    every = min(every, MAX_EVERY)
    if not 0 <= scenario < cfg.n_scenarios:
        raise ConfigError("scenario", f"must be in [0, {cfg.n_scenarios}), got {scenario}")
    sc = cfg.scenario(scenario)
    # In a helper thread: a long scenario stays interruptible (Ctrl-C).
    from mrsweep.optimal import with_gains

    params, _ = with_gains(sc.options, sc.params)
    metrics, trace = interruptible(
        _core.simulate, sc.options, params, int(sc.seed), every, sc.arrays or None
    )
    if trace is None:
        trace = {c: np.zeros(0) for c in TRACE_UNITS}
    return sc, metrics, trace


def write_trace(frame: pd.DataFrame, path: Path) -> None:
    """Write a trace as Parquet or CSV, chosen by the file's suffix."""
    path = Path(path)
    if path.suffix == ".csv":
        frame.to_csv(path, index=False)
    elif path.suffix in (".parquet", ".pq"):
        frame.to_parquet(path, index=False)
    else:
        raise ConfigError("-o", f"trace file must end in .parquet or .csv, got {path.name!r}")
