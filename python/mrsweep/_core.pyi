"""Typed stub of the Rust extension `mrsweep._core`.

Every function raises `mrsweep.errors.ConfigError` (a ValueError; its
subclasses MissingKeyError and UnknownKeyError) with `.key` and `.rule`."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str
METRIC_NAMES: list[str]
METRIC_UNITS: list[str]
METRIC_DEFINITIONS: list[str]
ISO10816_ZONES: list[list[list[float]]]
ISO10816_SUPPORTS: list[str]

def check(
    options: dict[str, str],
    params: dict[str, float],
    arrays: dict[str, npt.NDArray[np.float64]] | None = None,
) -> None:
    """Build a scenario without running it; ConfigError if the core refuses it."""

def simulate(
    options: dict[str, str],
    params: dict[str, float],
    seed: int,
    every: int = 1,
    arrays: dict[str, npt.NDArray[np.float64]] | None = None,
) -> tuple[dict[str, float | str | int], dict[str, npt.NDArray[np.float64]] | None]:
    """Run one scenario; `every` = 0 records no trace. Raises ConfigError."""

def run_batch(
    options: dict[str, str],
    params: dict[str, float],
    columns: dict[str, npt.NDArray[np.float64]],
    seeds: npt.NDArray[np.uint64],
    arrays: dict[str, npt.NDArray[np.float64]] | None = None,
) -> dict[str, npt.NDArray[np.float64] | npt.NDArray[np.uint8] | int]:
    """Run a chunk with the GIL released: metric columns, `status` codes
    (0 ok, 1 diverged), `diverged_at`, and the total `steps`."""

def lane_order(
    options: dict[str, str],
    params: dict[str, float],
    columns: dict[str, npt.NDArray[np.float64]],
    seeds: npt.NDArray[np.uint64],
    arrays: dict[str, npt.NDArray[np.float64]] | None = None,
) -> npt.NDArray[np.uint64]:
    """The order `run_batch` runs a chunk's scenarios in (block key, seed,
    index): its lane blocks are runs of this order."""

def schema() -> dict[str, Any]:
    """The config schema of `rust/schema.rs`: `sections` (each with `name`,
    `selector`, `in_case`, `doc` and `keys`: `name`, `type`, `choices`,
    `rule`, `required`, `default`, `default_note`, `unit`, `only`, `core`,
    `role`, `doc`), the Bouc–Wen `presets`, `recorded_columns`,
    `measure_units` and `derived` (the parameters the loader derives, name:
    count, passed as `<name>.<i>`; python/mrsweep/optimal.py)."""

def plant_properties(options: dict[str, str], params: dict[str, float]) -> dict[str, Any]:
    """The plant of these keys: `natural_frequencies` (rad/s, ascending, of
    the undamped bilateral model) and `rk4_dt_limit` (s)."""

def damper_properties(
    options: dict[str, str], params: dict[str, float], command: float | None = None
) -> dict[str, float | str]:
    """The damper of these keys: `command_min`, `command_max`, `command_unit`,
    and `linear_damping` (N·s/m of its linear part at `command`, default the
    lowest command)."""
