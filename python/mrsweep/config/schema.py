"""Schema access: the core's key table (``_core.schema()``, written once in
``rust/schema.rs``) as the spec objects the loader parses with.

Nothing here is written by hand but the limits that keep a malformed file
from allocating the machine away and the axis forms: every key, type, rule,
default, unit and the model/law/kind it belongs to comes from the core.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from mrsweep import _core
from mrsweep.design import DISTRIBUTIONS

#: Bounds that keep a malformed file from allocating the machine away.
MAX_AXIS_LEN = 10_000_000
MAX_SCENARIOS = 2**53
MAX_HARMONICS = 10_000
MAX_STEPS = 1e12
#: Random draws are validated this many replicates at a time.
DRAW_BLOCK = 1 << 20
AXIS_FORMS = ("linspace", "geomspace", *DISTRIBUTIONS)

SCHEMA: dict[str, Any] = _core.schema()


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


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


@dataclass(frozen=True)
class Num:
    """A float key; may be an axis."""

    rule: Rule = Rule()
    default: Any = REQUIRED
    allow_inf: bool = False  # the viscous damper's range may be ±inf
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


@dataclass(frozen=True)
class Names:
    """A non-empty list of distinct names from ``choices`` (``metrics.columns``);
    handed to the core as one option, the names joined by commas."""

    choices: tuple[str, ...]
    default: Any = None


Spec = Num | Int | Str | Names


@dataclass(frozen=True)
class Key:
    """One row of the core's table."""

    section: str
    name: str
    type: str
    spec: Spec | None
    unit: str
    only: tuple[str, ...]
    core: bool
    role: str | None
    doc: str
    default_note: str | None
    rule_text: str

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}"


def _spec(k: Mapping[str, Any]) -> Spec | None:
    default = REQUIRED if k["required"] else k["default"]
    r = k["rule"]
    if k["type"] == "number":
        rule = Rule(r["lo"], r["hi"], r["lo_open"], r["hi_open"], r["text"])
        return Num(rule, default, allow_inf=r["inf_ok"], random_ok=r["random_ok"])
    if k["type"] == "integer":
        return Int(r["lo"], default, r["hi"])
    if k["type"] == "choice":
        return Str(tuple(k["choices"]), default)
    if k["type"] in ("text", "path"):
        return Str(None, default)
    if k["type"] == "names":
        return Names(tuple(k["choices"]), default)
    return None  # integers, tables: parsed by their section's code


def _key(section: str, k: Mapping[str, Any]) -> Key:
    return Key(
        section=section,
        name=k["name"],
        type=k["type"],
        spec=_spec(k),
        unit=k["unit"],
        only=tuple(k["only"]),
        core=k["core"],
        role=k["role"],
        doc=k["doc"],
        default_note=k["default_note"],
        rule_text=k["rule"]["text"],
    )


KEYS: dict[str, list[Key]] = {
    s["name"]: [_key(s["name"], k) for k in s["keys"]] for s in SCHEMA["sections"]
}
SECTIONS: tuple[str, ...] = tuple(KEYS)
CASE_SECTIONS: tuple[str, ...] = tuple(s["name"] for s in SCHEMA["sections"] if s["in_case"])
#: Sections a config may leave out ([force], [metrics]): left out, they stay
#: out of the resolved config.
OPTIONAL_SECTIONS: tuple[str, ...] = tuple(
    s["name"] for s in SCHEMA["sections"] if s.get("optional", False)
)
SECTION_DOCS: dict[str, str] = {s["name"]: s["doc"] for s in SCHEMA["sections"]}
#: The key that picks a section's model/law/kind (``damper.model`` ...).
SELECTORS: dict[str, str] = {
    s["name"]: s["selector"] for s in SCHEMA["sections"] if s["selector"] is not None
}
#: Parameter sets of the Bouc–Wen model (``damper.preset``).
PRESETS: dict[str, dict[str, float]] = SCHEMA["presets"]
MEASURE_UNITS: dict[str, str] = SCHEMA["measure_units"]


def _top(section: str) -> list[Key]:
    return [k for k in KEYS[section] if "." not in k.name]


def sub_table(section: str, table: str) -> dict[str, Spec]:
    """Specs of a sub-table (``run.initial_state``) or of one element of an
    array of tables (``disturbance.harmonics``), by field name."""
    prefix = f"{table}."
    return {
        k.name[len(prefix) :]: k.spec  # type: ignore[misc]
        for k in KEYS[section]
        if k.name.startswith(prefix) and k.spec is not None
    }


def specs(section: str, selected: str | None = None) -> dict[str, Any]:
    """Specs of a section's top-level keys that apply when its selector has
    the value ``selected`` (all keys of a section without a selector).
    Sub-tables and arrays of tables map to None: their caller parses them.
    A fresh dict of the section's table, worked out once (the schema is fixed;
    a config load asks for every section)."""
    return dict(_specs(section, selected))


@cache
def _specs(section: str, selected: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in _top(section):
        if k.only and selected not in k.only:
            continue
        has_fields = any(x.name.startswith(k.name + ".") for x in KEYS[section])
        out[k.name] = None if has_fields or k.spec is None else k.spec
    # Sub-tables without a row of their own (run.initial_state, run.record).
    names = {k.name for k in KEYS[section]}
    for k in KEYS[section]:
        head = k.name.split(".", 1)[0]
        if "." in k.name and head not in names:
            out[head] = None
    return out


def selector_spec(section: str) -> Str:
    spec = key(section, SELECTORS[section]).spec
    assert isinstance(spec, Str)
    return spec


def key(section: str, name: str) -> Key:
    for k in KEYS[section]:
        if k.name == name:
            return k
    raise KeyError(f"{section}.{name}")


def universe(section: str) -> set[str]:
    """Every top-level key name of a section, whatever its model/law/kind (a
    base section may serve cases of several)."""
    return {k.name.split(".", 1)[0] for k in KEYS[section]}


def lookup(dotted: str) -> Key | None:
    """The row of a dotted parameter key (``disturbance.harmonics.3.phase``
    finds ``harmonics.phase``)."""
    section, _, rest = dotted.partition(".")
    rows = KEYS.get(section, [])
    for k in rows:
        if k.name == rest:
            return k
    parts = rest.split(".")
    if len(parts) == 3 and parts[1].isdigit():
        name = f"{parts[0]}.{parts[2]}"
        for k in rows:
            if k.name == name:
                return k
    return None


# ---------------------------------------------------------------- units

#: Base units in the order a composed unit lists them.
_UNIT_ORDER = ("kg", "N", "A", "V", "s", "m", "rad", "Hz")


def _dims(unit: str, subs: Mapping[str, dict[str, int]]) -> dict[str, int]:
    """ "N*s/(m*V)" -> {"N": 1, "s": 1, "m": -1, "V": -1}; names in ``subs``
    (command, measure) are replaced by their own exponents."""
    num, _, den = unit.partition("/")
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        for factor in part.strip("()").split("*"):
            factor = factor.strip()
            if not factor or factor == "1":
                continue
            base, _, exp = factor.partition("^")
            e = sign * (int(exp) if exp else 1)
            for u, x in subs.get(base, {base: 1}).items():
                out[u] = out.get(u, 0) + e * x
    return {u: e for u, e in out.items() if e != 0}


def _render(exp: Mapping[str, int]) -> str:
    """{"N": 1, "s": 2, "m": -2} -> "N*s^2/m^2"."""

    def part(u: str, e: int) -> str:
        return u if e == 1 else f"{u}^{e}"

    order = [*_UNIT_ORDER, *sorted(set(exp) - set(_UNIT_ORDER))]
    num = [part(u, exp[u]) for u in order if exp.get(u, 0) > 0]
    den = [part(u, -exp[u]) for u in order if exp.get(u, 0) < 0]
    text = "*".join(num) or "1"
    if den:
        text += "/" + (den[0] if len(den) == 1 else "(" + "*".join(den) + ")")
    return text


@cache
def _command_unit(model: str) -> str:
    try:
        return str(_core.damper_properties({"damper.model": model}, {})["command_unit"])
    except ValueError:
        return ""


def command_unit(options: Mapping[str, str]) -> str:
    """The damper's command unit under these options (the core's)."""
    return _command_unit(options.get("damper.model", key("damper", "model").spec.default))  # type: ignore[union-attr]


def measure_unit(options: Mapping[str, str]) -> str:
    """Unit of the signal the controller measures ("" for a law that measures none)."""
    law = options.get("controller.law", "passive")
    if law == "pid":
        return MEASURE_UNITS.get(options.get("controller.measure", "z2"), "")
    # The semi-active and switching laws: v1, v2.
    if law in key("controller", "variant").only or law in ("max-energy", "add", "pdd"):
        return MEASURE_UNITS["semi-active"]
    return ""


def key_unit_in(dotted: str, options: Mapping[str, str]) -> str:
    """Unit of a dotted key under one case's options ("" when unknown)."""
    k = lookup(dotted)
    if k is None:
        return ""
    words = {"command", "measure"}
    if not any(w in k.unit for w in words):
        return k.unit
    cmd, meas = command_unit(options), measure_unit(options)
    if ("command" in k.unit and not cmd) or ("measure" in k.unit and not meas):
        return ""
    subs = {"command": _dims(cmd, {}), "measure": _dims(meas, {})}
    return _render(_dims(k.unit, subs))
