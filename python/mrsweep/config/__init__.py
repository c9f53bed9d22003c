"""Sweep config: loading, validation and expansion into cases (README.md,
"Config").

The core owns the schema (``rust/schema.rs``; ``_core.schema()``): this
package reads it (:mod:`~mrsweep.config.schema`), parses values and axes
(:mod:`~mrsweep.config.values`), merges and builds cases
(:mod:`~mrsweep.config.cases`), and loads a file into a :class:`Config`
(:mod:`~mrsweep.config.load`).

``load_config(path_or_dict)`` parses a TOML file (or takes a dict), checks every
rule and returns a :class:`Config`; any problem raises
:class:`~mrsweep.errors.ConfigError` naming the dotted key and the rule.

Error keys
    Plain dotted paths (``plant.m1``, ``run.dt``, ``disturbance.harmonics.0.phase``).
    A value written inside a ``[[case]]`` is named ``case.<name>.<section>.<key>``
    (e.g. ``case.pid.controller.kp``); a required key missing from both the base
    section and an explicit case is named the same way. Problems with the case
    table itself, before its name is known, use the index: ``case[2].name``. An
    error about a base value that only shows in one case ends with
    ``(in case 'name')`` and has ``.case`` set. ``""`` is the whole file
    (unreadable, TOML syntax).

Cases
    ``[[case]]`` tables carry a unique ``name`` and any of [plant], [damper],
    [controller], [disturbance], merged key by key over the base sections (the
    case wins; an axis table or a ``harmonics`` array is replaced whole). [run]
    is global and may not appear in a case. Without ``[[case]]`` there is one
    implicit case named ``"base"``. Keys of another model/law/kind than the one
    in force are accepted and ignored, so a base section can serve several cases.

Axes (any float key)
    ``[a, b, c]``, ``{ linspace = [a, b, n] }``, ``{ geomspace = [a, b, n] }``
    (grid axes), ``{ uniform = [a, b] }``, ``{ normal = [mean, sd] }`` (one draw
    per replicate, see :mod:`mrsweep.grid` for ids and seeds). Declaration order:
    [run] axes first, then each case's merged sections in file order (base
    sections first, then sections that only the case has); within a section the
    order the keys are written, a case's override keeping the base key's place.

Cross-key rules that involve axes are checked for the worst combination
(e.g. ``max(dt) < min(t_end)``). The core checks each case at its base point
and at the corners of its axes' extents (every corner jointly for up to 10
axes), so RK4's stability limits hold at the stiffest corner.

``Config.resolved`` is the whole config with defaults filled (keys whose default
is "unset", such as ``run.chunk_size``, are left out), one fully merged table per
case under ``case``; it is itself a valid input (``load_config(cfg.resolved)``
gives the same hash). ±inf (damper.beta_min/beta_max) stays a float there;
manifest.json, which is strict JSON, stores it as the string "inf" or "-inf",
and those keys accept the strings "inf", "+inf", "-inf", "Infinity",
"+Infinity", "-Infinity" (no other key does), so
``load_config(json.load(manifest)["config"])`` gives the same hash too.
"""

from mrsweep.config.load import Config, canonical_json, load_config
from mrsweep.config.schema import CASE_SECTIONS, SECTIONS
from mrsweep.config.values import INF_STRINGS
from mrsweep.errors import ConfigError

__all__ = [
    "CASE_SECTIONS",
    "INF_STRINGS",
    "SECTIONS",
    "Config",
    "ConfigError",
    "canonical_json",
    "load_config",
]
