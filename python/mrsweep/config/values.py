"""Values and axes: one raw TOML value against its spec (a scalar, a grid
axis, a random axis, an integer, a string), and a section's keys parsed into
the floats, options and arrays the core takes."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrsweep.config.schema import (
    AXIS_FORMS,
    DRAW_BLOCK,
    MAX_AXIS_LEN,
    REQUIRED,
    Int,
    Names,
    Num,
    Str,
)
from mrsweep.design import NEW_DISTRIBUTIONS, Design, parse_distribution
from mrsweep.errors import ConfigError, UnknownKeyError
from mrsweep.grid import Axis, draw


def show(v: object) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def is_number(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def is_int(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)


def looks_like_axis(v: object) -> bool:
    return isinstance(v, list | tuple | np.ndarray) or (
        isinstance(v, dict) and any(k in AXIS_FORMS for k in v)
    )


@dataclass
class Parsed:
    """A parsed float key: scalar or axis, with its extent over all scenarios."""

    key: str
    base: float
    lo: float
    hi: float
    resolved: Any
    axis: Axis | None = None


class LoadContext:
    """State shared while loading one file."""

    def __init__(self, source: Path | None) -> None:
        self.source = source
        self.base_dir = source.parent if source is not None else Path.cwd()
        self.run_seed = 0
        self.replications = 1
        self.design: Design | None = None
        self.warnings: list[str] = []
        # Records read, by (path, columns): their columns and sha256.
        self.files: dict[tuple[Path, Any], tuple[dict[str, np.ndarray], str]] = {}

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
    if not is_number(raw):
        raise ConfigError(key, f"{what}must be a number, got {show(raw)}")
    try:
        return float(raw)  # type: ignore[arg-type]
    except (OverflowError, ValueError, TypeError):
        raise ConfigError(key, f"{what}must be a finite number, got {show(raw)}") from None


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
    if not is_int(raw):
        raise ConfigError(key, f"{form}: n must be an integer, got {show(raw)}")
    n = int(raw)  # type: ignore[call-overload]
    if not 1 <= n <= MAX_AXIS_LEN:
        raise ConfigError(key, f"{form}: n must be in [1, {MAX_AXIS_LEN}], got {n}")
    return n


def _finite_pair(raw: object, key: str, form: str, size: int, names: str) -> list[float]:
    if not isinstance(raw, list) or len(raw) != size:
        raise ConfigError(key, f"{form} must be a list [{names}], got {show(raw)}")
    out = []
    for x in raw[:2]:
        f = _float(x, key, f"{form}: ")
        if not math.isfinite(f):
            raise ConfigError(key, f"{form}: bounds must be finite, got {show(x)}")
        out.append(f)
    return out


def parse_num(spec: Num, raw: object, key: str, ctx: LoadContext, path: str) -> Parsed | str:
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


def _parse_num_inner(spec: Num, raw: object, key: str, ctx: LoadContext, path: str) -> Parsed | str:
    if is_number(raw):
        v = _float(raw, key)
        _check_values(spec, np.array([v]), key, lambda i: "")
        return Parsed(path, v, v, v, v)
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
                f"an axis table must have exactly one of {', '.join(AXIS_FORMS)}, got {show(raw)}",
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
        raise ConfigError(key, f'must be a number or "random", got {show(raw)}')
    if spec.allow_inf:
        raise ConfigError(key, f'must be a number (or "inf", "-inf"), got {show(raw)}')
    raise ConfigError(key, f"must be a number, got {show(raw)}")


def _grid(key: str, kind: str, vals: np.ndarray, declared: object) -> Parsed:
    vals = np.ascontiguousarray(vals, dtype=np.float64)
    vals.flags.writeable = False
    ax = Axis(key=key, kind=kind, values=vals, declared=declared)  # type: ignore[arg-type]
    return Parsed(key, float(vals[0]), float(vals.min()), float(vals.max()), declared, ax)


def _random(
    spec: Num, key: str, path: str, kind: str, dist: tuple[float, ...], ctx: LoadContext
) -> Parsed:
    """A per-replicate draw, checked for every replicate at load time (under
    [design]: a design column, checked at every design row)."""
    declared = {kind: list(dist)}
    if ctx.design is not None:
        v = ctx.design.values(path, kind, dist)
        _check_values(spec, v, key, lambda i: f"{kind} value at design row {i}: ")
        ax = Axis(key=path, kind=kind, dist=dist, declared=declared, design=v)  # type: ignore[arg-type]
        return Parsed(path, float(v[0]), float(v.min()), float(v.max()), declared, ax)
    lo, hi, base = math.inf, -math.inf, math.nan
    for start in range(0, ctx.replications, DRAW_BLOCK):
        r = np.arange(start, min(start + DRAW_BLOCK, ctx.replications), dtype=np.uint64)
        v = draw(ctx.run_seed, path, kind, dist, r)
        _check_values(spec, v, key, lambda i, s=start: f"{kind} draw of replicate {s + i}: ")
        if start == 0:
            base = float(v[0])
        lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    ax = Axis(key=path, kind=kind, dist=dist, declared={kind: list(dist)})  # type: ignore[arg-type]
    return Parsed(path, base, lo, hi, {kind: list(dist)}, ax)


def parse_int(spec: Int, raw: object, key: str) -> int:
    if looks_like_axis(raw):
        raise ConfigError(key, "cannot be swept (an integer key)")
    if not is_int(raw):
        raise ConfigError(key, f"must be an integer, got {show(raw)}")
    v = int(raw)  # type: ignore[call-overload]
    if v < spec.lo:
        raise ConfigError(key, f"must be an integer >= {spec.lo}, got {v}")
    if spec.hi is not None and v > spec.hi:
        raise ConfigError(key, f"must be an integer <= {spec.hi}, got {v}")
    return v


#: The choices of a key that takes a TOML boolean.
BOOLEAN = {"false", "true"}


def parse_str(spec: Str, raw: object, key: str) -> str:
    if looks_like_axis(raw):
        raise ConfigError(key, "cannot be swept (a string key)")
    if isinstance(raw, bool) and spec.choices is not None and set(spec.choices) == BOOLEAN:
        raw = "true" if raw else "false"  # a TOML boolean choice (controller.force_tracking)
    if not isinstance(raw, str):
        raise ConfigError(key, f"must be a string, got {show(raw)}")
    if spec.choices is not None and raw not in spec.choices:
        choices = ", ".join(repr(c) for c in spec.choices)
        raise ConfigError(key, f"must be one of {choices}, got {show(raw)}")
    return raw


def parse_names(spec: Names, raw: object, key: str) -> list[str]:
    """A list of distinct names of ``spec.choices``, at least one (the core's
    rule, ``params::check_names``, with its messages)."""
    if isinstance(raw, tuple):
        raw = list(raw)
    if isinstance(raw, dict):
        raise ConfigError(key, "cannot be swept (a list of names)")
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise ConfigError(key, f"must be a list of names, got {show(raw)}")
    if not raw:
        raise ConfigError(key, "must be a non-empty list of names, got []")
    seen: list[str] = []
    for x in raw:
        if x not in spec.choices:
            near = _nearest(x, list(spec.choices))
            hint = f"; did you mean {near!r}?" if near else ""
            raise ConfigError(
                key, f"unknown name {x!r} (must be one of {', '.join(spec.choices)}){hint}"
            )
        if x in seen:
            raise ConfigError(key, f"must not list {x!r} twice")
        seen.append(x)
    return seen


# ---------------------------------------------------------------- sections


class Values:
    """Parsed keys of one case (or of [run]): floats, options, arrays."""

    def __init__(self) -> None:
        self.nums: dict[str, Parsed] = {}
        self.options: dict[str, str] = {}
        self.ints: dict[str, int] = {}
        self.arrays: dict[str, np.ndarray] = {}
        self.order: list[str] = []  # declaration order of the float keys

    def ext(self, key: str) -> tuple[float, float] | None:
        n = self.nums.get(key)
        return None if n is None else (n.lo, n.hi)


def parse_section(
    vals: Values,
    ctx: LoadContext,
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
            if spec.default is None:
                continue  # unset: the core (or the driver) derives it
            value: Any = spec.default
        else:
            value = raw[k]
        if isinstance(spec, Str):
            s = parse_str(spec, value, name_of(k))
            vals.options[dotted] = s
            out[k] = s
        elif isinstance(spec, Names):
            names = parse_names(spec, value, name_of(k))
            vals.options[dotted] = ",".join(names)
            out[k] = names
        elif isinstance(spec, Int):
            i = parse_int(spec, value, name_of(k))
            vals.ints[dotted] = i
            out[k] = i
        else:
            num = parse_num(spec, value, name_of(k), ctx, dotted)
            if isinstance(num, str):
                vals.options[dotted] = num
                out[k] = num
            else:
                vals.nums[dotted] = num
                if k in raw:
                    vals.order.append(dotted)
                out[k] = num.resolved
    return out


def table(raw: object, key: str, what: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ConfigError(key, f"must be a table ({what}), got {show(raw)}")
    return raw


def refuse_unknown(
    raw: Mapping[Any, Any], allowed: set[str] | Mapping[str, Any], name_of: Callable[[str], str]
) -> None:
    for k in raw:
        if not isinstance(k, str) or k not in allowed:
            near = _nearest(str(k), [str(a) for a in allowed])
            hint = f" (did you mean {name_of(near)}?)" if near else ""
            raise UnknownKeyError(
                name_of(str(k)), "unknown key" + hint, suggestion=name_of(near) if near else None
            )


def _nearest(word: str, names: list[str]) -> str | None:
    """The name within edit distance max(2, len/3) of ``word``, nearest first
    (the same rule as the core's ``schema::suggest``)."""
    best, dist = None, max(2, len(word) // 3) + 1
    for n in sorted(names):
        d = _edit_distance(word, n)
        if d < dist:
            best, dist = n, d
    return best


def _edit_distance(a: str, b: str) -> int:
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a):
        cur = [i + 1] * (len(b) + 1)
        for j, cb in enumerate(b):
            cur[j + 1] = min(prev[j] + (ca != cb), prev[j + 1] + 1, cur[j] + 1)
        prev = cur
    return prev[len(b)]
