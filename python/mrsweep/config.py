"""Sweep config: loading, validation and expansion into cases (SPEC §6).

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
    ``(in case 'name')``. ``""`` is the whole file (unreadable, TOML syntax).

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
(e.g. ``max(dt) < min(t_end)``). The RK4 check uses every corner of the plant's
axes (min and max of m1, m2, c1, c2, beta1) with the largest dt.

``Config.resolved`` is the whole config with defaults filled (keys whose default
is "unset", such as ``run.chunk_size``, are left out), one fully merged table per
case under ``case``; it is itself a valid input (``load_config(cfg.resolved)``
gives the same hash). ±inf (damper.beta_min/beta_max) stays a float there;
manifest.json, which is strict JSON, stores it as the string "inf" or "-inf",
and those keys accept the strings "inf", "+inf", "-inf", "Infinity",
"+Infinity", "-Infinity" (no other key does), so
``load_config(json.load(manifest)["config"])`` gives the same hash too.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import tomllib
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrsweep.design import (
    DISTRIBUTIONS,
    NEW_DISTRIBUTIONS,
    Design,
    parse_design,
    parse_distribution,
    random_axis_keys,
)
from mrsweep.errors import ConfigError, MrsweepWarning
from mrsweep.grid import (
    Axis,
    Case,
    Chunk,
    Scenario,
    draw,
    find_case,
    make_chunk,
    make_scenario,
    plan_chunks,
)

#: RK4's stability bound on |λ·dt| used for the undamped check: the negative real
#: axis limit 2.785 (the imaginary-axis limit is 2√2 ≈ 2.83), the conservative one.
RK4_LIMIT = 2.785
#: Bounds that keep a malformed file from allocating the machine away.
MAX_AXIS_LEN = 10_000_000
MAX_REPLICATIONS = 1_000_000_000
MAX_SCENARIOS = 2**53
MAX_HARMONICS = 10_000
MAX_STEPS = 1e12
#: Random draws are validated this many replicates at a time.
_DRAW_BLOCK = 1 << 20

SECTIONS = ("run", "plant", "damper", "controller", "disturbance")
CASE_SECTIONS = ("plant", "damper", "controller", "disturbance")
AXIS_FORMS = ("linspace", "geomspace", *DISTRIBUTIONS)


# ---------------------------------------------------------------- schema


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
_COMPUTED: Any = object()  # default filled by code (run.name, controller.command, ...)


@dataclass(frozen=True)
class Rule:
    """An interval rule lo (<|<=) x (<|<=) hi."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    text: str = "finite"

    def ok(self, v: np.ndarray) -> np.ndarray:
        lo = v > self.lo if self.lo_open else v >= self.lo
        hi = v < self.hi if self.hi_open else v <= self.hi
        return lo & hi


FINITE = Rule()
POSITIVE = Rule(lo=0.0, lo_open=True, text="> 0")
NON_NEGATIVE = Rule(lo=0.0, text=">= 0")
AT_LEAST_ONE = Rule(lo=1.0, text=">= 1")
UNIT_INTERVAL = Rule(lo=0.0, hi=1.0, text="in [0, 1]")


@dataclass(frozen=True)
class Num:
    """A float key; may be an axis."""

    rule: Rule = FINITE
    default: Any = REQUIRED
    allow_inf: bool = False  # only the viscous damper's range may be ±inf
    random_ok: bool = False  # a phase may be the string "random"


@dataclass(frozen=True)
class Int:
    lo: int
    default: Any = REQUIRED
    hi: int | None = None


@dataclass(frozen=True)
class Str:
    choices: tuple[str, ...] | None = None
    default: Any = REQUIRED


Spec = Num | Int | Str

INITIAL_STATE: dict[str, Spec] = {k: Num(FINITE, 0.0) for k in ("z1", "v1", "z2", "v2")}

RUN: dict[str, Any] = {
    "name": Str(None, _COMPUTED),
    "seed": Int(0, 0, hi=2**64 - 1),
    "t_end": Num(POSITIVE),
    "dt": Num(POSITIVE),
    "replications": Int(1, 1, hi=MAX_REPLICATIONS),
    "t_start_metrics": Num(NON_NEGATIVE, 0.0),
    "initial_state": INITIAL_STATE,
    "output": Str(None, _COMPUTED),
    "chunk_size": Int(1, None),
    "record": None,  # handled by _run_record
}

PLANT: dict[str, Spec] = {
    "m1": Num(POSITIVE),
    "m2": Num(POSITIVE),
    "c1": Num(POSITIVE),
    "c2": Num(POSITIVE),
    "beta1": Num(NON_NEGATIVE, 0.0),
    "gravity": Num(NON_NEGATIVE, 9.81),
    "contact": Str(("unilateral", "bilateral"), "unilateral"),
    "equations": Str(("newton", "as-printed"), "newton"),
}

DAMPER_COMMON: dict[str, Spec] = {
    "model": Str(("viscous", "bingham", "bouc-wen"), "viscous"),
    "tau": Num(NON_NEGATIVE, 0.0),
}
_BOUC_WEN_PARAMS = (
    "c0a",
    "c0b",
    "k0",
    "c1a",
    "c1b",
    "k1",
    "x0",
    "alpha_a",
    "alpha_b",
    "gamma",
    "beta",
    "a",
)
DAMPER_BY_MODEL: dict[str, dict[str, Spec]] = {
    "viscous": {
        "beta_min": Num(FINITE, 0.0, allow_inf=True),
        "beta_max": Num(FINITE, math.inf, allow_inf=True),
    },
    "bingham": {
        "beta2": Num(NON_NEGATIVE, 0.0),
        "c0": Num(NON_NEGATIVE, 0.0),
        "fy0": Num(NON_NEGATIVE, 0.0),
        "fy_gain": Num(NON_NEGATIVE, 0.0),
        "i_max": Num(POSITIVE, 2.0),
        "v_eps": Num(POSITIVE, 1e-3),
        "v_ref": Num(POSITIVE, None),  # stroke-rate scale of the core's sub-step rule (m/s)
    },
    "bouc-wen": {
        "beta2": Num(NON_NEGATIVE, 0.0),
        "preset": Str(("spencer1997",), "spencer1997"),
        **{k: Num(FINITE, None) for k in _BOUC_WEN_PARAMS},
        "n": Num(AT_LEAST_ONE, None),
        "eta": Num(POSITIVE, None),
        "v_max": Num(POSITIVE, None),
        "v_ref": Num(POSITIVE, None),
    },
}
#: v_max of each Bouc-Wen preset (V), mirroring rust/damper.rs BOUC_WEN_PRESETS, so a
#: passive command can be checked against the preset's range.
PRESET_V_MAX = {"spencer1997": 2.25}

CONTROLLER_COMMON: dict[str, Spec] = {
    "law": Str(("passive", "pid", "skyhook", "groundhook", "hybrid"), "passive"),
    "rate_hz": Num(POSITIVE, None),
    "delay": Num(NON_NEGATIVE, 0.0),
    "sensor_noise_rms": Num(NON_NEGATIVE, 0.0),
}
_VARIANT = Str(("continuous", "on-off"), "continuous")
CONTROLLER_BY_LAW: dict[str, dict[str, Spec]] = {
    "passive": {"command": Num(FINITE, _COMPUTED)},
    "pid": {
        "kp": Num(FINITE, 0.0),
        "ki": Num(FINITE, 0.0),
        "kd": Num(FINITE, 0.0),
        "n": Num(POSITIVE, 100.0),
        "bias": Num(FINITE, 0.0),
        "anti_windup": Str(("clamping", "back-calculation", "none"), "clamping"),
        "kb": Num(NON_NEGATIVE, 1.0),
        "measure": Str(("z2", "z2-z0", "v2", "a2"), "z2"),
    },
    # c_sky / c_ground unset: the core's default applies (a finite viscous
    # beta_max; otherwise the key is required where the law needs it), see
    # rust/controller.rs semi_active_from_params.
    "skyhook": {"variant": _VARIANT, "c_sky": Num(NON_NEGATIVE, None)},
    "groundhook": {"variant": _VARIANT, "c_ground": Num(NON_NEGATIVE, None)},
    "hybrid": {
        "variant": _VARIANT,
        "c_sky": Num(NON_NEGATIVE, None),
        "c_ground": Num(NON_NEGATIVE, None),
        "alpha": Num(UNIT_INTERVAL, 0.5),
    },
}

_PHASE = Num(FINITE, 0.0, random_ok=True)
HARMONIC: dict[str, Spec] = {
    "amplitude": Num(NON_NEGATIVE),
    "freq_hz": Num(POSITIVE),
    "phase": _PHASE,
}
DISTURBANCE_COMMON: dict[str, Spec] = {
    "kind": Str(
        (
            "harmonic",
            "multi-harmonic",
            "band-limited-noise",
            "uniform-random",
            "shock",
            "bump",
            "chirp",
            "recorded",
        )
    ),
}
DISTURBANCE_BY_KIND: dict[str, dict[str, Any]] = {
    "harmonic": dict(HARMONIC),
    "multi-harmonic": {"harmonics": None},  # handled by _harmonics
    "band-limited-noise": {
        "rms": Num(NON_NEGATIVE),
        "f_lo": Num(NON_NEGATIVE),
        "f_hi": Num(POSITIVE),
        "n_components": Int(1, 256, hi=1_000_000),
    },
    "uniform-random": {"amplitude": Num(NON_NEGATIVE), "sample_hz": Num(POSITIVE)},
    "shock": {"amplitude": Num(FINITE), "duration": Num(POSITIVE), "start": Num(NON_NEGATIVE, 0.0)},
    "bump": {
        "height": Num(FINITE),
        "length": Num(POSITIVE),
        "speed": Num(POSITIVE),
        "start": Num(NON_NEGATIVE, 0.0),
    },
    "chirp": {
        "amplitude": Num(FINITE),
        "f_start": Num(POSITIVE),
        "f_end": Num(POSITIVE),
        "phase": Num(FINITE, 0.0),
    },
    "recorded": {"path": None},  # handled by _recorded
}


def _universe(common: Mapping[str, Any], variants: Mapping[str, Mapping[str, Any]]) -> set[str]:
    keys = set(common)
    for v in variants.values():
        keys |= set(v)
    return keys


UNIVERSE: dict[str, set[str]] = {
    "plant": set(PLANT),
    "damper": _universe(DAMPER_COMMON, DAMPER_BY_MODEL),
    "controller": _universe(CONTROLLER_COMMON, CONTROLLER_BY_LAW),
    "disturbance": _universe(DISTURBANCE_COMMON, DISTURBANCE_BY_KIND),
}


# ---------------------------------------------------------------- values


def _show(v: object) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _is_number(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _is_int(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)


def _looks_like_axis(v: object) -> bool:
    return isinstance(v, list | tuple | np.ndarray) or (
        isinstance(v, dict) and any(k in AXIS_FORMS for k in v)
    )


@dataclass
class _Num:
    """A parsed float key: scalar or axis, with its extent over all scenarios."""

    key: str
    base: float
    lo: float
    hi: float
    resolved: Any
    axis: Axis | None = None


class _Ctx:
    """State shared while loading one file."""

    def __init__(self, source: Path | None) -> None:
        self.source = source
        self.base_dir = source.parent if source is not None else Path.cwd()
        self.run_seed = 0
        self.replications = 1
        self.design: Design | None = None
        self.warnings: list[str] = []
        self.files: dict[Path, tuple[dict[str, np.ndarray], str]] = {}

    def warn(self, msg: str) -> None:
        if msg not in self.warnings:
            self.warnings.append(msg)


#: Strings read as ±inf where ±inf is allowed (damper.beta_min / beta_max only):
#: what manifest.json (strict JSON, see mrsweep.output) and JavaScript write.
INF_STRINGS: dict[str, float] = {
    "inf": math.inf,
    "+inf": math.inf,
    "-inf": -math.inf,
    "Infinity": math.inf,
    "+Infinity": math.inf,
    "-Infinity": -math.inf,
}


def _float(raw: object, key: str, what: str = "") -> float:
    if not _is_number(raw):
        raise ConfigError(key, f"{what}must be a number, got {_show(raw)}")
    try:
        return float(raw)  # type: ignore[arg-type]
    except (OverflowError, ValueError, TypeError):
        raise ConfigError(key, f"{what}must be a finite number, got {_show(raw)}") from None


def _check_values(spec: Num, v: np.ndarray, key: str, label: Callable[[int], str]) -> None:
    """Every value obeys the key's rule; the first offender is reported."""
    nan, inf = np.isnan(v), np.isinf(v)
    with np.errstate(invalid="ignore"):
        broken = ~spec.rule.ok(v) & ~nan & ~inf
    bad = nan | broken | (inf if not spec.allow_inf else np.zeros_like(inf))
    if bad.any():
        i = int(np.argmax(bad))
        x = float(v[i])
        if math.isnan(x):
            rule = "must be a number, got nan"
        elif math.isinf(x):
            rule = f"must be finite, got {x!r}"
        else:
            rule = f"must be {spec.rule.text}, got {x!r}"
        raise ConfigError(key, label(i) + rule)


def _axis_len(raw: object, key: str, form: str) -> int:
    if not _is_int(raw):
        raise ConfigError(key, f"{form}: n must be an integer, got {_show(raw)}")
    n = int(raw)  # type: ignore[call-overload]
    if not 1 <= n <= MAX_AXIS_LEN:
        raise ConfigError(key, f"{form}: n must be in [1, {MAX_AXIS_LEN}], got {n}")
    return n


def _finite_pair(raw: object, key: str, form: str, size: int, names: str) -> list[float]:
    if not isinstance(raw, list) or len(raw) != size:
        raise ConfigError(key, f"{form} must be a list [{names}], got {_show(raw)}")
    out = []
    for x in raw[:2]:
        f = _float(x, key, f"{form}: ")
        if not math.isfinite(f):
            raise ConfigError(key, f"{form}: bounds must be finite, got {_show(x)}")
        out.append(f)
    return out


def _parse_num(spec: Num, raw: object, key: str, ctx: _Ctx, path: str) -> _Num | str:
    """A scalar, an axis, or (phase only) the string "random".

    ``key`` names the value in errors; ``path`` is its dotted parameter key (the
    axis key, and the key random draws are keyed by).
    """
    if spec.random_ok and isinstance(raw, str) and raw == "random":
        return "random"
    if isinstance(raw, tuple | np.ndarray):
        raw = list(np.asarray(raw).ravel().tolist()) if isinstance(raw, np.ndarray) else list(raw)
    if spec.allow_inf:
        # manifest.json (strict JSON) writes ±inf as "inf"/"-inf": read them back.
        if isinstance(raw, str):
            raw = INF_STRINGS.get(raw, raw)
        elif isinstance(raw, list):
            raw = [INF_STRINGS.get(x, x) if isinstance(x, str) else x for x in raw]
    with np.errstate(all="ignore"):  # overflowing bounds show up as inf/nan and are refused
        return _parse_num_inner(spec, raw, key, ctx, path)


def _parse_num_inner(spec: Num, raw: object, key: str, ctx: _Ctx, path: str) -> _Num | str:
    if _is_number(raw):
        v = _float(raw, key)
        _check_values(spec, np.array([v]), key, lambda i: "")
        return _Num(path, v, v, v, v)
    if isinstance(raw, list):
        if not raw:
            raise ConfigError(key, "an axis list must not be empty")
        if len(raw) > MAX_AXIS_LEN:
            raise ConfigError(key, f"an axis may hold at most {MAX_AXIS_LEN} values")
        vals = np.array([_float(x, key, f"axis element {i}: ") for i, x in enumerate(raw)])
        _check_values(spec, vals, key, lambda i: f"axis element {i}: ")
        return _grid(path, "list", vals, [float(x) for x in vals])
    if isinstance(raw, dict):
        forms = [k for k in raw if k in AXIS_FORMS]
        if len(raw) != 1 or len(forms) != 1:
            raise ConfigError(
                key,
                f"an axis table must have exactly one of {', '.join(AXIS_FORMS)}, got {_show(raw)}",
            )
        form = forms[0]
        arg = raw[form]
        if form in ("linspace", "geomspace"):
            a, b = _finite_pair(arg, key, form, 3, "start, stop, n")
            assert isinstance(arg, list)
            n = _axis_len(arg[2], key, form)
            if form == "geomspace":
                if a == 0 or b == 0 or (a > 0) != (b > 0):
                    raise ConfigError(
                        key,
                        f"geomspace: start and stop must be non-zero and of one sign, got {a}, {b}",
                    )
                vals = np.geomspace(a, b, n)
            else:
                vals = np.linspace(a, b, n)
            _check_values(spec, vals, key, lambda i: f"{form} value {i}: ")
            return _grid(path, form, vals, {form: [a, b, n]})
        if form in NEW_DISTRIBUTIONS:
            return _random(spec, key, path, form, parse_distribution(form, arg, key), ctx)
        if form == "uniform":
            a, b = _finite_pair(arg, key, form, 2, "low, high")
            if a > b:
                raise ConfigError(key, f"uniform: low must be <= high, got [{a}, {b}]")
        else:
            a, b = _finite_pair(arg, key, form, 2, "mean, sd")
            if b < 0:
                raise ConfigError(key, f"normal: sd must be >= 0, got {b}")
        return _random(spec, key, path, form, (a, b), ctx)
    if spec.random_ok:
        raise ConfigError(key, f'must be a number or "random", got {_show(raw)}')
    if spec.allow_inf:
        raise ConfigError(key, f'must be a number (or "inf", "-inf"), got {_show(raw)}')
    raise ConfigError(key, f"must be a number, got {_show(raw)}")


def _grid(key: str, kind: str, vals: np.ndarray, declared: object) -> _Num:
    vals = np.ascontiguousarray(vals, dtype=np.float64)
    vals.flags.writeable = False
    ax = Axis(key=key, kind=kind, values=vals, declared=declared)  # type: ignore[arg-type]
    return _Num(key, float(vals[0]), float(vals.min()), float(vals.max()), declared, ax)


def _random(spec: Num, key: str, path: str, kind: str, dist: tuple[float, ...], ctx: _Ctx) -> _Num:
    """A per-replicate draw, checked for every replicate at load time (under
    [design]: a design column, checked at every design row)."""
    declared = {kind: list(dist)}
    if ctx.design is not None:
        v = ctx.design.values(path, kind, dist)
        _check_values(spec, v, key, lambda i: f"{kind} value at design row {i}: ")
        ax = Axis(key=path, kind=kind, dist=dist, declared=declared, design=v)  # type: ignore[arg-type]
        return _Num(path, float(v[0]), float(v.min()), float(v.max()), declared, ax)
    lo, hi, base = math.inf, -math.inf, math.nan
    for start in range(0, ctx.replications, _DRAW_BLOCK):
        r = np.arange(start, min(start + _DRAW_BLOCK, ctx.replications), dtype=np.uint64)
        v = draw(ctx.run_seed, path, kind, dist, r)
        _check_values(spec, v, key, lambda i, s=start: f"{kind} draw of replicate {s + i}: ")
        if start == 0:
            base = float(v[0])
        lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    ax = Axis(key=path, kind=kind, dist=dist, declared={kind: list(dist)})  # type: ignore[arg-type]
    return _Num(path, base, lo, hi, {kind: list(dist)}, ax)


def _parse_int(spec: Int, raw: object, key: str) -> int:
    if _looks_like_axis(raw):
        raise ConfigError(key, "cannot be swept (an integer key)")
    if not _is_int(raw):
        raise ConfigError(key, f"must be an integer, got {_show(raw)}")
    v = int(raw)  # type: ignore[call-overload]
    if v < spec.lo:
        raise ConfigError(key, f"must be an integer >= {spec.lo}, got {v}")
    if spec.hi is not None and v > spec.hi:
        raise ConfigError(key, f"must be an integer <= {spec.hi}, got {v}")
    return v


def _parse_str(spec: Str, raw: object, key: str) -> str:
    if _looks_like_axis(raw):
        raise ConfigError(key, "cannot be swept (a string key)")
    if not isinstance(raw, str):
        raise ConfigError(key, f"must be a string, got {_show(raw)}")
    if spec.choices is not None and raw not in spec.choices:
        choices = ", ".join(repr(c) for c in spec.choices)
        raise ConfigError(key, f"must be one of {choices}, got {_show(raw)}")
    return raw


# ---------------------------------------------------------------- sections


class _Values:
    """Parsed keys of one case (or of [run]): floats, options, arrays."""

    def __init__(self) -> None:
        self.nums: dict[str, _Num] = {}
        self.options: dict[str, str] = {}
        self.ints: dict[str, int] = {}
        self.arrays: dict[str, np.ndarray] = {}
        self.order: list[str] = []  # declaration order of the float keys

    def ext(self, key: str) -> tuple[float, float] | None:
        n = self.nums.get(key)
        return None if n is None else (n.lo, n.hi)


def _section(
    vals: _Values,
    ctx: _Ctx,
    sec: str,
    raw: Mapping[str, Any],
    specs: Mapping[str, Any],
    name_of: Callable[[str], str],
    *,
    prefix: str | None = None,
    skip: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Parse the active keys of one (sub)section; return its resolved table.

    ``name_of(k)`` names key ``k`` of this table in errors; ``prefix`` is its
    dotted path in params/options (default ``sec``). Declared keys keep their
    order; defaults follow in schema order.
    """
    path = sec if prefix is None else prefix
    out: dict[str, Any] = {}
    keys = [k for k in raw if k in specs and k not in skip]
    keys += [k for k in specs if k not in raw and k not in skip]
    for k in keys:
        spec = specs[k]
        if spec is None or isinstance(spec, dict):
            continue  # special or nested: the caller handles it
        dotted = f"{path}.{k}"
        if k not in raw:
            if spec.default is REQUIRED:
                raise ConfigError(name_of(k), "missing required key")
            if spec.default is None or spec.default is _COMPUTED:
                continue
            value: Any = spec.default
        else:
            value = raw[k]
        if isinstance(spec, Str):
            s = _parse_str(spec, value, name_of(k))
            vals.options[dotted] = s
            out[k] = s
        elif isinstance(spec, Int):
            i = _parse_int(spec, value, name_of(k))
            vals.ints[dotted] = i
            out[k] = i
        else:
            num = _parse_num(spec, value, name_of(k), ctx, dotted)
            if isinstance(num, str):
                vals.options[dotted] = num
                out[k] = num
            else:
                vals.nums[dotted] = num
                if k in raw:
                    vals.order.append(dotted)
                out[k] = num.resolved
    return out


def _table(raw: object, key: str, what: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ConfigError(key, f"must be a table ({what}), got {_show(raw)}")
    return raw


def _unknown(
    raw: Mapping[Any, Any], allowed: set[str] | Mapping[str, Any], name_of: Callable[[str], str]
) -> None:
    for k in raw:
        if not isinstance(k, str) or k not in allowed:
            raise ConfigError(name_of(str(k)), "unknown key")


# ---------------------------------------------------------------- [run]


@dataclass
class _Run:
    resolved: dict[str, Any]
    vals: _Values
    name: str
    seed: int
    replications: int
    output: str
    chunk_size: int | None
    record_scenarios: list[int]
    record_every: int


def _run_section(raw_run: object, ctx: _Ctx) -> _Run:
    raw = _table(raw_run, "run", "[run]")
    _unknown(raw, RUN, lambda k: f"run.{k}")
    vals = _Values()
    # seed and replications first: random draws of the run's own axes need them.
    ints = {k: RUN[k] for k in ("seed", "replications")}
    _section(vals, ctx, "run", raw, ints, lambda k: f"run.{k}")
    ctx.run_seed = vals.ints["run.seed"]
    ctx.replications = vals.ints["run.replications"]

    stem = ctx.source.stem if ctx.source is not None else "run"
    name = _parse_str(RUN["name"], raw.get("name", stem), "run.name")
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ConfigError(
            "run.name", f"must be a non-empty name without path separators, got {_show(name)}"
        )
    output = _parse_str(RUN["output"], raw.get("output", f"results/{name}"), "run.output")
    if not output or "\0" in output:
        raise ConfigError("run.output", f"must be a non-empty path, got {_show(output)}")

    flat = {k: v for k, v in RUN.items() if isinstance(v, Num | Int) and k not in ints}
    resolved = _section(vals, ctx, "run", raw, flat, lambda k: f"run.{k}")
    init_raw = _table(raw.get("initial_state", {}), "run.initial_state", "z1, v1, z2, v2")
    _unknown(init_raw, INITIAL_STATE, lambda k: f"run.initial_state.{k}")
    init = _section(
        vals,
        ctx,
        "run",
        init_raw,
        INITIAL_STATE,
        lambda k: f"run.initial_state.{k}",
        prefix="run.initial_state",
    )
    record_scenarios, every = _run_record(raw.get("record", {}))

    # Resolved in declared order, then the defaults.
    parts: dict[str, Any] = {
        "name": name,
        "seed": ctx.run_seed,
        "replications": ctx.replications,
        "output": output,
        "initial_state": init,
        "record": {"scenarios": record_scenarios, "every": every},
        **resolved,
    }
    order = [k for k in raw if k in parts] + [k for k in RUN if k in parts and k not in raw]
    out = {k: parts[k] for k in order}
    # Axis order within [run]: as written, initial_state's keys in its place.
    vals.order = []
    for k in raw:
        if k == "initial_state":
            vals.order += [f"run.initial_state.{s}" for s in init_raw if s in INITIAL_STATE]
        elif f"run.{k}" in vals.nums:
            vals.order.append(f"run.{k}")

    t_end, dt, tsm = vals.ext("run.t_end"), vals.ext("run.dt"), vals.ext("run.t_start_metrics")
    assert t_end is not None and dt is not None and tsm is not None
    if dt[1] >= t_end[0]:
        raise ConfigError(
            "run.dt", f"must be < run.t_end, got dt = {dt[1]!r} and t_end = {t_end[0]!r}"
        )
    if t_end[1] / dt[0] > MAX_STEPS:
        raise ConfigError(
            "run.dt",
            f"t_end / dt = {t_end[1] / dt[0]:.3g} steps per scenario; at most {MAX_STEPS:.0e} are supported",
        )
    if tsm[1] >= t_end[0]:
        raise ConfigError(
            "run.t_start_metrics",
            f"must be < run.t_end, got t_start_metrics = {tsm[1]!r} and t_end = {t_end[0]!r}",
        )
    return _Run(
        resolved=out,
        vals=vals,
        name=name,
        seed=ctx.run_seed,
        replications=ctx.replications,
        output=output,
        chunk_size=vals.ints.get("run.chunk_size"),
        record_scenarios=record_scenarios,
        record_every=every,
    )


def _run_record(raw_rec: object) -> tuple[list[int], int]:
    rec = _table(raw_rec, "run.record", "scenarios = [ids], every = k")
    _unknown(rec, {"scenarios", "every"}, lambda k: f"run.record.{k}")
    every = _parse_int(Int(1, 1), rec.get("every", 1), "run.record.every")
    ids = rec.get("scenarios", [])
    if not isinstance(ids, list):
        raise ConfigError(
            "run.record.scenarios", f"must be a list of scenario ids, got {_show(ids)}"
        )
    out = []
    for i, x in enumerate(ids):
        if not _is_int(x) or int(x) < 0:
            raise ConfigError(
                "run.record.scenarios",
                f"element {i}: must be a scenario id (integer >= 0), got {_show(x)}",
            )
        out.append(int(x))
    return sorted(set(out)), every


# ---------------------------------------------------------------- cases


@dataclass
class _CaseSrc:
    name: str
    index: int
    explicit: bool
    sections: dict[str, dict[str, Any]]  # merged, in declaration order
    from_case: set[tuple[str, str]]


def _case_sources(top: dict[str, Any]) -> list[_CaseSrc]:
    base: dict[str, dict[str, Any]] = {}
    for sec, tab in top.items():
        if sec in CASE_SECTIONS:
            base[sec] = _table(tab, sec, f"[{sec}]")
    raw_cases = top.get("case")
    if raw_cases is None:
        return [_CaseSrc("base", 0, False, dict(base), set())]
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ConfigError(
            "case", f"must be a non-empty array of tables [[case]], got {_show(raw_cases)}"
        )
    seen: dict[str, int] = {}
    out = []
    for i, c in enumerate(raw_cases):
        c = _table(c, f"case[{i}]", "[[case]]")
        if "name" not in c:
            raise ConfigError(
                f"case[{i}].name", "missing required key (every [[case]] needs a name)"
            )
        name = c["name"]
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"case[{i}].name", f"must be a non-empty string, got {_show(name)}")
        if name in seen:
            raise ConfigError(
                f"case[{i}].name", f"duplicate case name {name!r} (also case[{seen[name]}])"
            )
        seen[name] = i
        for k in c:
            if k == "run":
                raise ConfigError(
                    f"case.{name}.run", "[run] is global: set run keys in [run], not in a case"
                )
            if k != "name" and k not in CASE_SECTIONS:
                raise ConfigError(f"case.{name}.{k}", "unknown key")
        merged: dict[str, dict[str, Any]] = {s: dict(t) for s, t in base.items()}
        from_case: set[tuple[str, str]] = set()
        for sec in c:
            if sec == "name":
                continue
            tab = _table(c[sec], f"case.{name}.{sec}", f"[{sec}]")
            merged.setdefault(sec, {}).update(tab)
            from_case |= {(sec, str(k)) for k in tab}
        out.append(_CaseSrc(name, i, True, merged, from_case))
    return out


class _CaseBuilder:
    def __init__(self, src: _CaseSrc, run: _Run, ctx: _Ctx) -> None:
        self.src = src
        self.run = run
        self.ctx = ctx
        self.vals = _Values()

    def name_of(self, sec: str, k: str) -> str:
        src = self.src
        if (sec, k) in src.from_case or (src.explicit and k not in src.sections.get(sec, {})):
            return f"case.{src.name}.{sec}.{k}"
        return f"{sec}.{k}"

    def namer(self, sec: str) -> Callable[[str], str]:
        return lambda k: self.name_of(sec, k)

    def raw(self, sec: str) -> dict[str, Any]:
        return self.src.sections.get(sec, {})

    def build(self) -> tuple[Case, dict[str, Any]]:
        try:
            return self._build()
        except ConfigError as e:
            if self.src.explicit and not e.key.startswith("case"):
                raise ConfigError(e.key, f"{e.rule} (in case {self.src.name!r})") from None
            raise

    def _build(self) -> tuple[Case, dict[str, Any]]:
        for sec in CASE_SECTIONS:
            _unknown(self.raw(sec), UNIVERSE[sec], self.namer(sec))
        res: dict[str, dict[str, Any]] = {}
        res["plant"] = _section(
            self.vals, self.ctx, "plant", self.raw("plant"), PLANT, self.namer("plant")
        )
        res["damper"] = self._damper()
        res["controller"] = self._controller()
        res["disturbance"] = self._disturbance()
        self._checks()

        v = self.vals
        params = {k: n.base for k, n in self.run.vals.nums.items()}
        params.update({k: n.base for k, n in v.nums.items()})
        params.update({k: float(i) for k, i in v.ints.items()})
        order = self.run.vals.order + self._declaration_order()
        nums = {**self.run.vals.nums, **v.nums}
        axes = [nums[k].axis for k in order if k in nums and nums[k].axis is not None]
        case = Case(
            name=self.src.name,
            index=self.src.index,
            options=dict(v.options),
            params=params,
            arrays=dict(v.arrays),
            axes=axes,  # type: ignore[arg-type]
            first_id=0,
            replications=self.ctx.replications,
            run_seed=self.ctx.run_seed,
            n_design=self.ctx.design.n_rows if self.ctx.design is not None else 1,
        )
        # The resolved case: sections in declaration order, then the defaulted ones.
        sec_order = list(self.src.sections) + [
            s for s in CASE_SECTIONS if s not in self.src.sections
        ]
        resolved = {"name": self.src.name, **{s: res[s] for s in sec_order if s in res}}
        return case, resolved

    def _declaration_order(self) -> list[str]:
        order: list[str] = []
        for sec, tab in self.src.sections.items():
            for k, val in tab.items():
                if sec == "disturbance" and k == "harmonics" and isinstance(val, list):
                    for i, h in enumerate(val):
                        if isinstance(h, dict):
                            order += [f"disturbance.harmonics.{i}.{hk}" for hk in h]
                else:
                    order.append(f"{sec}.{k}")
        return order

    # -- damper --------------------------------------------------------------

    def _damper(self) -> dict[str, Any]:
        raw, name_of = self.raw("damper"), self.namer("damper")
        model = _parse_str(DAMPER_COMMON["model"], raw.get("model", "viscous"), name_of("model"))
        specs = {**DAMPER_COMMON, **DAMPER_BY_MODEL[model]}
        out = _section(self.vals, self.ctx, "damper", raw, specs, name_of)
        if model == "viscous":
            lo, hi = self.vals.ext("damper.beta_min"), self.vals.ext("damper.beta_max")
            assert lo is not None and hi is not None
            if lo[1] > hi[0]:
                raise ConfigError(
                    name_of("beta_min"), f"must be <= damper.beta_max, got {lo[1]!r} > {hi[0]!r}"
                )
            b2 = raw.get("beta2", 0)
            if not (_is_number(b2) and b2 == 0):
                self.ctx.warn(
                    f"damper.beta2 is ignored by the viscous model (its beta2 is the controller's "
                    f"command; for a passive damper set controller.command){self._in_case()}"
                )
        return out

    def command_range(self) -> tuple[float, float, str]:
        """The damper's command range over all scenarios: [max of lows, min of highs]."""
        model = self.vals.options["damper.model"]
        if model == "viscous":
            lo, hi = self.vals.ext("damper.beta_min"), self.vals.ext("damper.beta_max")
            assert lo is not None and hi is not None
            return lo[1], hi[0], "N*s/m"
        if model == "bingham":
            i_max = self.vals.ext("damper.i_max")
            assert i_max is not None
            return 0.0, i_max[0], "A"
        v_max = self.vals.ext("damper.v_max")
        preset = PRESET_V_MAX.get(self.vals.options["damper.preset"], math.inf)
        return 0.0, (preset if v_max is None else v_max[0]), "V"

    # -- controller ----------------------------------------------------------

    def _controller(self) -> dict[str, Any]:
        raw, name_of = self.raw("controller"), self.namer("controller")
        law = _parse_str(CONTROLLER_COMMON["law"], raw.get("law", "passive"), name_of("law"))
        specs = {**CONTROLLER_COMMON, **CONTROLLER_BY_LAW[law]}
        out = _section(self.vals, self.ctx, "controller", raw, specs, name_of)
        v = self.vals
        model = v.options["damper.model"]
        if law == "passive":
            if "command" not in raw:
                out["command"] = self._default_command(name_of("command"))
            lo, hi, unit = self.command_range()
            cmd = v.ext("controller.command")
            assert cmd is not None
            if cmd[0] < lo or cmd[1] > hi:
                got = f"{cmd[0]!r}" if cmd[0] == cmd[1] else f"values in [{cmd[0]!r}, {cmd[1]!r}]"
                raise ConfigError(
                    name_of("command"),
                    f"must lie within the damper's command range [{lo!r}, {hi!r}] {unit}, got {got}",
                )
            if model == "viscous" and cmd[0] < 0:
                self.ctx.warn(
                    f"controller.command = {cmd[0]!r} N*s/m is a negative damping coefficient: "
                    f"idealised actuator, not an MR damper{self._in_case()}"
                )
        elif model == "viscous":
            lo, hi, _ = self.command_range()
            if lo < 0 or math.isinf(hi):
                self.ctx.warn(
                    f"damper command range [{lo!r}, {hi!r}] N*s/m allows negative or unbounded "
                    f"coefficients: idealised actuator, not an MR damper{self._in_case()}"
                )
        rate = v.ext("controller.rate_hz")
        dt = self.run.vals.ext("run.dt")
        assert dt is not None
        if rate is not None and rate[1] * dt[1] > 1.0 + 1e-9:
            raise ConfigError(
                name_of("rate_hz"),
                f"the controller period 1/rate_hz = {1.0 / rate[1]:.6g} s must be >= run.dt = {dt[1]:.6g} s",
            )
        return out

    def _default_command(self, key: str) -> float:
        v = self.vals
        if v.options["damper.model"] != "viscous":
            c = 0.0
        else:
            bmin = v.nums["damper.beta_min"]
            if bmin.axis is not None:
                raise ConfigError(
                    key, "required when damper.beta_min is swept (its default is beta_min)"
                )
            c = bmin.base if math.isfinite(bmin.base) else 0.0
        v.nums["controller.command"] = _Num("controller.command", c, c, c, c)
        return c

    # -- disturbance ---------------------------------------------------------

    def _disturbance(self) -> dict[str, Any]:
        raw, name_of = self.raw("disturbance"), self.namer("disturbance")
        if "kind" not in raw:
            raise ConfigError(name_of("kind"), "missing required key")
        kind = _parse_str(DISTURBANCE_COMMON["kind"], raw["kind"], name_of("kind"))
        specs = {**DISTURBANCE_COMMON, **DISTURBANCE_BY_KIND[kind]}
        out = _section(self.vals, self.ctx, "disturbance", raw, specs, name_of)
        if kind == "multi-harmonic":
            out["harmonics"] = self._harmonics(raw, name_of)
        elif kind == "recorded":
            out["path"] = self._recorded(raw, name_of)
        elif kind == "band-limited-noise":
            lo, hi = self.vals.ext("disturbance.f_lo"), self.vals.ext("disturbance.f_hi")
            assert lo is not None and hi is not None
            if hi[0] <= lo[1]:
                raise ConfigError(
                    name_of("f_hi"),
                    f"must be > disturbance.f_lo, got f_hi = {hi[0]!r}, f_lo = {lo[1]!r}",
                )
        self._resolution_warning(kind)
        # Keep the file's key order for the resolved table (harmonics/path inserted above).
        return {
            k: out[k] for k in [*[k for k in raw if k in out], *[k for k in out if k not in raw]]
        }

    def _harmonics(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str]
    ) -> list[dict[str, Any]]:
        key = name_of("harmonics")
        if "harmonics" not in raw:
            raise ConfigError(key, "missing required key")
        hs = raw["harmonics"]
        if not isinstance(hs, list) or not hs or not all(isinstance(h, dict) for h in hs):
            raise ConfigError(
                key,
                f"must be a non-empty array of tables {{amplitude, freq_hz, phase}}, got {_show(hs)}",
            )
        if len(hs) > MAX_HARMONICS:
            raise ConfigError(key, f"at most {MAX_HARMONICS} harmonics")
        out = []
        for i, h in enumerate(hs):

            def sub(k: str, i: int = i) -> str:
                return f"{key}.{i}.{k}"

            _unknown(h, HARMONIC, sub)
            out.append(
                _section(
                    self.vals,
                    self.ctx,
                    "disturbance",
                    h,
                    HARMONIC,
                    sub,
                    prefix=f"disturbance.harmonics.{i}",
                )
            )
        return out

    def _recorded(self, raw: Mapping[str, Any], name_of: Callable[[str], str]) -> str:
        key = name_of("path")
        if "path" not in raw:
            raise ConfigError(key, "missing required key")
        p = _parse_str(Str(None), raw["path"], key)
        if not p or "\0" in p:
            raise ConfigError(key, f"must be a file path, got {_show(p)}")
        path = Path(p).expanduser()
        if not path.is_absolute():
            path = self.ctx.base_dir / path
        path = Path(os.path.abspath(path))
        if path not in self.ctx.files:
            self.ctx.files[path] = _load_recorded(path, key)
        arrays, _ = self.ctx.files[path]
        self.vals.arrays.update({f"disturbance.{c}": a for c, a in arrays.items()})
        t = arrays["t"]
        t_end = self.run.vals.ext("run.t_end")
        assert t_end is not None
        if t[0] > 0 or t[-1] < t_end[1]:
            self.ctx.warn(
                f"disturbance.path: the record covers t in [{t[0]:g}, {t[-1]:g}] s but the run "
                f"needs [0, {t_end[1]:g}] s{self._in_case()}"
            )
        return str(path)

    def _resolution_warning(self, kind: str) -> None:
        v = self.vals
        keys = {
            "harmonic": ["disturbance.freq_hz"],
            "multi-harmonic": [k for k in v.nums if k.endswith(".freq_hz")],
            "band-limited-noise": ["disturbance.f_hi"],
            "uniform-random": ["disturbance.sample_hz"],
            "chirp": ["disturbance.f_start", "disturbance.f_end"],
        }.get(kind, [])
        f = max((v.nums[k].hi for k in keys if k in v.nums), default=0.0)
        dt = self.run.vals.ext("run.dt")
        assert dt is not None
        if f * dt[1] > 0.1:
            self.ctx.warn(
                f"disturbance frequency {f:g} Hz gets only {1.0 / (f * dt[1]):.3g} steps per "
                f"period at dt = {dt[1]:g} s (fewer than 10): the disturbance is poorly resolved"
                f"{self._in_case()}"
            )

    # -- whole-case checks ---------------------------------------------------

    def _in_case(self) -> str:
        return f" (in case {self.src.name!r})" if self.src.explicit else ""

    def _checks(self) -> None:
        v = self.vals
        if v.options["plant.equations"] == "as-printed":
            self.ctx.warn(
                'plant.equations = "as-printed" uses the study\'s printed system '
                "m1*z1'' = -f2 - f1, which violates Newton's third law (energy is not "
                f"conserved); use it only to reproduce the printed model{self._in_case()}"
            )
        self._rk4()

    def _rk4(self) -> None:
        """Refuse a dt that RK4 cannot integrate stably (see module docstring)."""
        v = self.vals
        dt_ext = self.run.vals.ext("run.dt")
        assert dt_ext is not None
        dt = dt_ext[1]
        ext = {k: v.ext(f"plant.{k}") for k in ("m1", "m2", "c1", "c2", "beta1")}
        grids = np.meshgrid(*[np.unique(e) for e in ext.values() if e is not None], indexing="ij")
        m1, m2, c1, c2, b1 = (g.ravel() for g in grids)
        n = m1.size
        with np.errstate(all="ignore"):  # overflow shows as inf and is refused by _eigvals
            self._rk4_check(m1, m2, c1, c2, b1, n, dt)

    def _rk4_check(self, m1, m2, c1, c2, b1, n: int, dt: float) -> None:
        # Undamped bilateral model: omega^2 = eig(M^-1 K).
        mk = np.empty((n, 2, 2))
        mk[:, 0, 0] = (c1 + c2) / m1
        mk[:, 0, 1] = -c2 / m1
        mk[:, 1, 0] = -c2 / m2
        mk[:, 1, 1] = c2 / m2
        w2 = _eigvals(mk).real.max(axis=1)
        i = int(np.argmax(w2))
        w = math.sqrt(max(float(w2[i]), 0.0))
        if dt * w > RK4_LIMIT:
            raise ConfigError(
                "run.dt",
                f"dt = {dt:.6g} s is beyond RK4's stability limit for the plant's highest natural "
                f"frequency omega_max = {w:.6g} rad/s ({w / (2 * math.pi):.6g} Hz; m1 = {m1[i]:g}, "
                f"m2 = {m2[i]:g}, c1 = {c1[i]:g}, c2 = {c2[i]:g}): the rule is "
                f"dt * omega_max <= {RK4_LIMIT}, i.e. dt <= {RK4_LIMIT / w:.6g} s",
            )

        # Damped bilateral 4x4 state matrix at the damper's command extremes.
        b2s = self._beta2_extremes()
        if not b2s:
            return
        m1, m2, c1, c2, b1 = (np.repeat(x, len(b2s)) for x in (m1, m2, c1, c2, b1))
        b2 = np.tile(np.array(b2s), n)
        a = np.zeros((m1.size, 4, 4))
        a[:, 0, 2] = a[:, 1, 3] = 1.0
        a[:, 2, 0] = -(c1 + c2) / m1
        a[:, 2, 1] = c2 / m1
        a[:, 2, 2] = -(b1 + b2) / m1
        a[:, 2, 3] = b2 / m1
        a[:, 3, 0] = c2 / m2
        a[:, 3, 1] = -c2 / m2
        a[:, 3, 2] = b2 / m2
        a[:, 3, 3] = -b2 / m2
        lam = _eigvals(a)
        amp = _rk4_gain(lam * dt)
        bad = ~(amp <= 1.0 + 1e-9)  # NaN (overflow) counts as unstable
        if bad.any():
            j, k = np.unravel_index(
                int(np.argmax(np.where(bad, np.nan_to_num(amp, nan=np.inf), 0))), amp.shape
            )
            safe = _rk4_safe_dt(lam, dt)
            raise ConfigError(
                "run.dt",
                f"RK4 is unstable at dt = {dt:.6g} s for the damped plant (beta2 = {b2[j]:g} N*s/m, "
                f"beta1 = {b1[j]:g}, m1 = {m1[j]:g}, m2 = {m2[j]:g}): eigenvalue "
                f"{complex(lam[j, k]):.6g} gives |R(lambda*dt)| = {amp[j, k]:.6g} > 1; the rule is "
                f"|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 with z = lambda*dt, met for dt <= about "
                f"{safe:.3g} s",
            )

    def _beta2_extremes(self) -> list[float]:
        """beta2 values at which the linear check runs: the finite, non-negative ends
        of the viscous command range (and a passive command); the parallel passive
        part for the other models, whose stiff internals the core sub-steps."""
        v = self.vals
        model = v.options["damper.model"]
        if model != "viscous":
            extra = v.ext("damper.c0") if model == "bingham" else None
            b = v.nums["damper.beta2"].hi + (extra[1] if extra else 0.0)
            return [b] if b > 0 else []
        cmd = v.ext("controller.command")
        if v.options["controller.law"] == "passive" and cmd is not None:
            vals = set(cmd)  # a passive damper only ever sees its command
        else:
            vals = {v.nums["damper.beta_min"].lo, v.nums["damper.beta_max"].hi}
        return sorted(x for x in vals if math.isfinite(x) and x >= 0)


def _eigvals(mats: np.ndarray) -> np.ndarray:
    """Eigenvalues of a stack of plant matrices; extreme values that overflow are
    a config error, not a LinAlgError."""
    if not np.isfinite(mats).all():
        raise ConfigError(
            "plant",
            "m1, m2, c1, c2, beta1 (or the damper's beta2) are so extreme that the plant's "
            "natural frequencies overflow: not a physical plant",
        )
    try:
        return np.linalg.eigvals(mats)
    except np.linalg.LinAlgError as e:
        raise ConfigError("plant", f"cannot compute the plant's natural frequencies: {e}") from None


def _rk4_gain(z: np.ndarray) -> np.ndarray:
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def _rk4_safe_dt(lam: np.ndarray, dt: float) -> float:
    """Largest step (by bisection, below dt) with every |R(lambda*h)| <= 1."""
    lo, hi = 0.0, dt
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (_rk4_gain(lam * mid) <= 1.0 + 1e-9).all():
            lo = mid
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------- recorded files


def _load_recorded(path: Path, key: str) -> tuple[dict[str, np.ndarray], str]:
    """Columns t, z0 (and v0) of a CSV/Parquet record, and the file's sha256."""
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq"):
        raise ConfigError(key, f"must be a .csv or .parquet file, got {path.name!r}")
    if path.exists() and not path.is_file():  # a FIFO or device would block the read
        raise ConfigError(key, f"{str(path)!r} is not a regular file")
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ConfigError(key, f"cannot read {str(path)!r}: {reason}") from None
    import io

    import pandas as pd  # lazily: only recorded disturbances need it

    try:
        buf = io.BytesIO(data)
        frame = pd.read_csv(buf) if suffix == ".csv" else pd.read_parquet(buf)
    except Exception as e:  # noqa: BLE001 -- any parser failure is a malformed file, i.e. a config error
        raise ConfigError(key, f"cannot parse {path.name!r}: {type(e).__name__}: {e}") from None
    cols = [str(c).strip() for c in frame.columns]
    frame.columns = cols
    for c in ("t", "z0"):
        if c not in cols:
            raise ConfigError(
                key, f"{path.name!r} has no column {c!r} (columns: {', '.join(cols)})"
            )
    if len(frame) < 2:
        raise ConfigError(key, f"{path.name!r} needs at least 2 rows, has {len(frame)}")
    arrays: dict[str, np.ndarray] = {}
    for c in ("t", "z0", "v0"):
        if c not in cols:
            continue
        try:
            a = np.ascontiguousarray(pd.to_numeric(frame[c], errors="raise"), dtype=np.float64)
        except (ValueError, TypeError):
            raise ConfigError(key, f"{path.name!r}: column {c!r} must be numeric") from None
        bad = ~np.isfinite(a)
        if bad.any():
            raise ConfigError(
                key,
                f"{path.name!r}: column {c!r} has a NaN or non-finite value at row {int(np.argmax(bad))}",
            )
        a.flags.writeable = False
        arrays[c] = a
    dt = np.diff(arrays["t"])
    if (dt <= 0).any():
        row = int(np.argmax(dt <= 0)) + 1
        raise ConfigError(key, f"{path.name!r}: t must be strictly increasing (row {row})")
    return arrays, hashlib.sha256(data).hexdigest()


# ---------------------------------------------------------------- Config


@dataclass(frozen=True, eq=False)
class Config:
    """A validated, expanded sweep. Build it with :func:`load_config`."""

    name: str
    seed: int
    replications: int
    resolved: dict[str, Any] = field(repr=False)
    hash: str
    cases: list[Case] = field(repr=False)
    warnings: list[str] = field(repr=False)
    n_scenarios: int
    source: Path | None
    output: Path
    record_scenarios: list[int] = field(repr=False)
    record_every: int = field(repr=False)
    chunk_size: int | None = field(repr=False)
    swept_keys: list[str] = field(repr=False)
    design: Design | None = field(default=None, repr=False)

    def case(self, name: str) -> Case:
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)

    def chunks(self, chunk_size: int | None = None) -> list[tuple[int, int]]:
        """Half-open id ranges of at most ``chunk_size`` (default ``run.chunk_size``)
        that never span two cases."""
        size = chunk_size if chunk_size is not None else self.chunk_size
        if size is None:
            raise ValueError("chunk_size is not set in [run]; pass one")
        return plan_chunks(self.cases, size)

    def chunk(self, start: int, stop: int) -> Chunk:
        """Scenarios ``start <= id < stop`` (one case) as columns."""
        return make_chunk(self.cases, start, stop)

    def scenario(self, k: int) -> Scenario:
        return make_scenario(self.cases, k)

    def case_of(self, k: int) -> Case:
        return find_case(self.cases, k)

    def describe(self) -> str:
        """Human summary (``mrsweep validate``)."""
        run = self.resolved["run"]
        src = f"  ({self.source})" if self.source is not None else ""
        lines = [
            f"config {self.name!r}{src}  hash {self.hash[:12]}",
            (
                f"run: seed {self.seed}, replications {self.replications}, "
                f"t_end {_brief(run['t_end'])} s, dt {_brief(run['dt'])} s, output {self.output}"
            ),
        ]
        for c in self.cases:
            opts = ", ".join(
                f"{k.split('.')[-1]}={c.options[k]}"
                for k in ("damper.model", "controller.law", "disturbance.kind")
                if k in c.options
            )
            lines.append(
                f"case {c.name!r} ({opts})  ids {c.first_id}..{c.stop_id - 1}: "
                f"{c.n_points} point{'s' * (c.n_points != 1)} x {self.replications} "
                f"replication{'s' * (self.replications != 1)} = {c.n_scenarios} scenarios"
            )
            width = max((len(a.key) for a in c.axes), default=0)
            for a in c.axes:
                lines.append(f"    {a.key:<{width}}  {a.describe()}")
            if not c.axes:
                lines.append("    (no axes)")
        if self.design is not None:
            lines.append(self.design.describe())
        lines.append(
            f"total: {self.n_scenarios} scenarios in {len(self.cases)} case{'s' * (len(self.cases) != 1)}"
        )
        if self.warnings:
            lines.append("warnings:")
            lines += [f"  - {w}" for w in self.warnings]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"Config(name={self.name!r}, cases={[c.name for c in self.cases]}, "
            f"n_scenarios={self.n_scenarios}, hash={self.hash[:12]!r})"
        )


def _brief(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else json.dumps(v)


def canonical_json(obj: object) -> str:
    """The JSON the hash is taken over: sorted keys, no spaces."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=True)


def load_config(path_or_dict: str | os.PathLike[str] | Mapping[str, Any] | Config) -> Config:
    """Validate a sweep config (TOML path, dict or Config) and expand it.

    Raises :class:`ConfigError` (key, rule) on any problem; warnings (idealised
    actuator, as-printed equations, ...) go to ``Config.warnings`` and are
    issued as :class:`MrsweepWarning`.
    """
    if isinstance(path_or_dict, Config):
        return path_or_dict
    source: Path | None = None
    if isinstance(path_or_dict, str | os.PathLike):
        source = Path(os.path.abspath(os.fspath(path_or_dict)))
        top: Any = _read_toml(source)
    elif isinstance(path_or_dict, Mapping):
        top = dict(path_or_dict)
    else:
        raise ConfigError(
            "", f"expected a TOML path, a dict or a Config, got {_show(path_or_dict)}"
        )
    ctx = _Ctx(source)
    cfg = _build(top, ctx)
    _core_check(cfg)
    for w in cfg.warnings:
        warnings.warn(w, MrsweepWarning, stacklevel=2)
    return cfg


def _core_check(cfg: Config) -> None:
    """Let the Rust core build each case at its base point and at every grid
    (or design) axis's extremes: rules only the core knows (a Bouc–Wen dt needing too
    many sub-steps, the derivative filter's n·h < 2, ...) become config
    errors before anything is written."""
    from mrsweep import _core

    for case in cfg.cases:
        corners = [dict(case.params)]
        for axis in case.axes:
            vals = axis.values if axis.values is not None else axis.design  # grid or design
            if vals is None or len(vals) == 0:
                continue
            for v in (float(np.min(vals)), float(np.max(vals))):
                corners.append({**case.params, axis.key: v})
        for params in corners:
            try:
                _core.check(case.options, params, case.arrays or None)
            except ValueError as exc:
                key, _, rule = str(exc).partition(": ")
                where = f" (in case {case.name!r})" if len(cfg.cases) > 1 else ""
                raise ConfigError(key, (rule or str(exc)) + where) from None


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, ValueError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ConfigError("", f"cannot read config file {str(path)!r}: {reason}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"TOML syntax error in {path.name}: {e}") from None


def _build(top: dict[str, Any], ctx: _Ctx) -> Config:
    _unknown(top, {*SECTIONS, "case", "design"}, lambda k: k)
    if "run" not in top:
        raise ConfigError("run", "missing required section [run] (t_end and dt are required)")
    ctx.design = parse_design(top.get("design"), random_axis_keys(top), _seed_of(top))
    run = _run_section(top["run"], ctx)

    cases: list[Case] = []
    resolved_cases: list[dict[str, Any]] = []
    first = 0
    for src in _case_sources(top):
        case, res = _CaseBuilder(src, run, ctx).build()
        case.first_id = first
        first += case.n_scenarios
        cases.append(case)
        resolved_cases.append(res)
    n = first
    if n > MAX_SCENARIOS:
        raise ConfigError("", f"the sweep has {n} scenarios; at most 2**53 are supported")
    for k in run.record_scenarios:
        if k >= n:
            raise ConfigError("run.record.scenarios", f"scenario id {k} is out of range [0, {n})")

    swept: list[str] = []
    for c in cases:
        swept += [a.key for a in c.axes if a.key not in swept]

    resolved = {"run": run.resolved, "case": resolved_cases}
    if ctx.design is not None:
        resolved["design"] = ctx.design.resolved
    h = hashlib.sha256()
    # Axis order fixes the ids, so it is hashed explicitly: sort_keys would lose it.
    h.update(
        canonical_json({"resolved": resolved, "axis_order": [c.axis_keys for c in cases]}).encode()
    )
    for p in sorted(ctx.files):
        h.update(bytes.fromhex(ctx.files[p][1]))

    return Config(
        name=run.name,
        seed=run.seed,
        replications=run.replications,
        resolved=resolved,
        hash=h.hexdigest(),
        cases=cases,
        warnings=list(ctx.warnings),
        n_scenarios=n,
        source=ctx.source,
        output=Path(run.output),
        record_scenarios=run.record_scenarios,
        record_every=run.record_every,
        chunk_size=run.chunk_size,
        swept_keys=swept,
        design=ctx.design,
    )


def _seed_of(top: dict[str, Any]) -> int:
    """run.seed, validated, before [run] is parsed (the design needs it first)."""
    raw = top["run"].get("seed", 0) if isinstance(top["run"], dict) else 0
    return _parse_int(RUN["seed"], raw, "run.seed")
