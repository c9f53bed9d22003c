"""mrsweep: Monte Carlo sweeps of a two-mass vibration mount with an MR damper.

The physics runs in Rust (``mrsweep._core``); this package validates configs,
expands sweeps, drives them across cores and writes Parquet.

The names below are imported on first use (PEP 562), so ``import mrsweep`` and
the ``mrsweep`` command start in milliseconds: the command installs its signal
handlers before numpy, pyarrow or the core load, and a Ctrl-C at startup is an
interruption like any other, not a traceback.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> the module that defines it.
_EXPORTS = {
    "METRIC_NAMES": "mrsweep.simulation",
    "Config": "mrsweep.config",
    "ConfigError": "mrsweep.errors",
    "MrsweepWarning": "mrsweep.errors",
    "OutputError": "mrsweep.errors",
    "SimulationResult": "mrsweep.simulation",
    "__version__": "mrsweep._core",
    "expand": "mrsweep.design",
    "load_config": "mrsweep.config",
    "read_results": "mrsweep.runner",
    "sensitivity": "mrsweep.sobol",
    "simulate": "mrsweep.simulation",
    "sweep": "mrsweep.runner",
}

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


assert sorted(__all__) == sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mrsweep' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later lookups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


if TYPE_CHECKING:
    from mrsweep._core import __version__
    from mrsweep.config import Config, load_config
    from mrsweep.design import expand
    from mrsweep.errors import ConfigError, MrsweepWarning, OutputError
    from mrsweep.runner import read_results, sweep
    from mrsweep.simulation import METRIC_NAMES, SimulationResult, simulate
    from mrsweep.sobol import sensitivity
