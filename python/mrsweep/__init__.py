"""mrsweep: Monte Carlo sweeps of a two-mass vibration mount with an MR damper.

The physics runs in Rust (``mrsweep._core``); this package validates configs,
expands sweeps, drives them across cores and writes Parquet.
"""

from mrsweep._core import __version__
from mrsweep.config import Config, load_config
from mrsweep.design import expand
from mrsweep.errors import ConfigError, MrsweepWarning, OutputError
from mrsweep.runner import read_results, sweep
from mrsweep.sensitivity import sensitivity
from mrsweep.simulation import METRIC_NAMES, SimulationResult, simulate

__all__ = [
    "METRIC_NAMES",
    "Config",
    "ConfigError",
    "MrsweepWarning",
    "OutputError",
    "SimulationResult",
    "__version__",
    "expand",
    "load_config",
    "read_results",
    "sensitivity",
    "simulate",
    "sweep",
]
