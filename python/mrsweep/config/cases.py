"""Cases: ``[[case]]`` tables merged over the base sections, and one case
built from its merged sections: every key parsed against the core's schema
for the case's model, law and kind, the cross-key rules that span axes
checked at their worst combination, and the case's params for the core."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mrsweep import _core
from mrsweep.config.recorded import RECORDED_COLUMNS, load_recorded
from mrsweep.config.schema import (
    CASE_SECTIONS,
    KEYS,
    MAX_HARMONICS,
    OPTIONAL_SECTIONS,
    REQUIRED,
    SELECTORS,
    Str,
    key,
    lookup,
    selector_spec,
    specs,
    sub_table,
    universe,
)
from mrsweep.config.values import (
    LoadContext,
    Parsed,
    Values,
    is_number,
    parse_section,
    parse_str,
    refuse_unknown,
    show,
    table,
)
from mrsweep.errors import ConfigError, MissingKeyError
from mrsweep.grid import Case

if TYPE_CHECKING:
    from mrsweep.config.load import RunSection


@dataclass
class CaseSource:
    name: str
    index: int
    explicit: bool
    sections: dict[str, dict[str, Any]]  # merged, in declaration order
    from_case: set[tuple[str, str]]


def case_sources(top: dict[str, Any]) -> list[CaseSource]:
    base: dict[str, dict[str, Any]] = {}
    for sec, tab in top.items():
        if sec in CASE_SECTIONS:
            base[sec] = table(tab, sec, f"[{sec}]")
    raw_cases = top.get("case")
    if raw_cases is None:
        return [CaseSource("base", 0, False, dict(base), set())]
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ConfigError(
            "case", f"must be a non-empty array of tables [[case]], got {show(raw_cases)}"
        )
    seen: dict[str, int] = {}
    out = []
    for i, c in enumerate(raw_cases):
        c = table(c, f"case[{i}]", "[[case]]")
        if "name" not in c:
            raise ConfigError(
                f"case[{i}].name", "missing required key (every [[case]] needs a name)"
            )
        name = c["name"]
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"case[{i}].name", f"must be a non-empty string, got {show(name)}")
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
            tab = table(c[sec], f"case.{name}.{sec}", f"[{sec}]")
            merged.setdefault(sec, {}).update(tab)
            from_case |= {(sec, str(k)) for k in tab}
        out.append(CaseSource(name, i, True, merged, from_case))
    return out


class CaseBuilder:
    def __init__(self, src: CaseSource, run: RunSection, ctx: LoadContext) -> None:
        self.src = src
        self.run = run
        self.ctx = ctx
        self.vals = Values()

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
                raise type(e)(
                    e.key, f"{e.rule} (in case {self.src.name!r})", self.src.name
                ) from None
            if self.src.explicit and e.case is None:
                raise type(e)(e.key, e.rule, self.src.name) from None
            raise

    def _build(self) -> tuple[Case, dict[str, Any]]:
        for sec in CASE_SECTIONS:
            refuse_unknown(self.raw(sec), universe(sec), self.namer(sec))
        res: dict[str, dict[str, Any]] = {}
        for sec in CASE_SECTIONS:
            res[sec] = self._section(sec)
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
        # The resolved case: sections in declaration order, then the defaulted
        # ones; an optional section left out stays out (a config without
        # [force] or [metrics] resolves and hashes as before they existed).
        sec_order = list(self.src.sections) + [
            s for s in CASE_SECTIONS if s not in self.src.sections and s not in OPTIONAL_SECTIONS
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

    # -- sections ------------------------------------------------------------

    def _section(self, sec: str) -> dict[str, Any]:
        """Parse one section: its selector first (model, law, kind), then the
        keys that apply to the selected value; sub-tables, arrays of tables
        and paths by their type."""
        raw, name_of = self.raw(sec), self.namer(sec)
        selector = SELECTORS.get(sec)
        selected = None
        if selector is not None:
            spec = selector_spec(sec)
            if selector not in raw and spec.default is REQUIRED:
                raise MissingKeyError(name_of(selector), "missing required key")
            selected = parse_str(spec, raw.get(selector, spec.default), name_of(selector))
        sec_specs = specs(sec, selected)
        # Paths name files the loader reads (and hashes), not options.
        sec_specs = {k: None if key(sec, k).type == "path" else v for k, v in sec_specs.items()}
        out = parse_section(self.vals, self.ctx, sec, raw, sec_specs, name_of)
        for k, spec in sec_specs.items():
            if spec is not None:
                continue
            row = key(sec, k)
            if row.type == "tables":
                out[k] = self._tables(sec, k, raw, name_of)
            elif row.type == "path":
                out[k] = self._recorded(raw, name_of, k, sec)
        check = getattr(self, f"_check_{sec}", None)
        if check is not None:
            check(raw, name_of, out)
        # Keep the file's key order for the resolved table (tables/paths inserted above).
        return {
            k: out[k] for k in [*[k for k in raw if k in out], *[k for k in out if k not in raw]]
        }

    def _tables(
        self, sec: str, name: str, raw: Mapping[str, Any], name_of: Callable[[str], str]
    ) -> list[dict[str, Any]]:
        """An array of tables (``disturbance.harmonics``), each table's keys as
        ``<sec>.<name>.<i>.<field>``."""
        key_name = name_of(name)
        if name not in raw:
            raise MissingKeyError(key_name, "missing required key")
        fields = sub_table(sec, name)
        hs = raw[name]
        if not isinstance(hs, list) or not hs or not all(isinstance(h, dict) for h in hs):
            listed = ", ".join(fields)
            raise ConfigError(
                key_name,
                f"must be a non-empty array of tables {{{listed}}}, got {show(hs)}",
            )
        if len(hs) > MAX_HARMONICS:
            raise ConfigError(key_name, f"at most {MAX_HARMONICS} tables")
        out = []
        for i, h in enumerate(hs):

            def sub(k: str, i: int = i) -> str:
                return f"{key_name}.{i}.{k}"

            refuse_unknown(h, fields, sub)
            out.append(
                parse_section(self.vals, self.ctx, sec, h, fields, sub, prefix=f"{sec}.{name}.{i}")
            )
        return out

    def _recorded(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str], name: str, sec: str
    ) -> str:
        key_name = name_of(name)
        if name not in raw:
            raise MissingKeyError(key_name, "missing required key")
        p = parse_str(Str(None), raw[name], key_name)
        if not p or "\0" in p:
            raise ConfigError(key_name, f"must be a file path, got {show(p)}")
        path = Path(p).expanduser()
        if not path.is_absolute():
            path = self.ctx.base_dir / path
        path = Path(os.path.abspath(path))
        columns = RECORDED_COLUMNS[sec]
        if (path, columns) not in self.ctx.files:
            self.ctx.files[(path, columns)] = load_recorded(path, key_name, columns)
        arrays, _ = self.ctx.files[(path, columns)]
        self.vals.arrays.update({f"{sec}.{c}": a for c, a in arrays.items()})
        t = arrays["t"]
        t_end = self.run.vals.ext("run.t_end")
        assert t_end is not None
        if t[0] > 0 or t[-1] < t_end[1]:
            self.ctx.warn(
                f"{key_name}: the record covers t in [{t[0]:g}, {t[-1]:g}] s but the run "
                f"needs [0, {t_end[1]:g}] s{self._in_case()}"
            )
        return str(path)

    # -- damper --------------------------------------------------------------

    def _role_key(self, role: str) -> str | None:
        model = self.vals.options["damper.model"]
        for k in KEYS["damper"]:
            if k.role == role and (not k.only or model in k.only):
                return k.dotted
        return None

    def command_range(self) -> tuple[float, float, str]:
        """The damper's command range over all scenarios, [max of lows, min of
        highs]: the core's range at the base point, widened by the extents of
        the keys that bound it (their schema role)."""
        v = self.vals
        damper = {k: n.base for k, n in v.nums.items() if k.startswith("damper.")}
        opts = {k: o for k, o in v.options.items() if k.startswith("damper.")}
        try:
            props = _core.damper_properties(opts, damper)
        except ConfigError:
            props = {"command_min": -math.inf, "command_max": math.inf, "command_unit": ""}
        lo, hi = float(props["command_min"]), float(props["command_max"])
        lo_key, hi_key = self._role_key("command_min"), self._role_key("command_max")
        if lo_key is not None and (ext := v.ext(lo_key)) is not None:
            lo = ext[1]
        if hi_key is not None and (ext := v.ext(hi_key)) is not None:
            hi = ext[0]
        return lo, hi, str(props["command_unit"])

    def _check_damper(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str], out: dict[str, Any]
    ) -> None:
        lo_key, hi_key = self._role_key("command_min"), self._role_key("command_max")
        lo = self.vals.ext(lo_key) if lo_key else None
        hi = self.vals.ext(hi_key) if hi_key else None
        if lo is not None and hi is not None and lo[1] > hi[0]:
            assert lo_key is not None and hi_key is not None
            raise ConfigError(
                name_of(lo_key.split(".", 1)[1]),
                f"must be <= {hi_key}, got {lo[1]!r} > {hi[0]!r}",
            )
        if self.vals.options["damper.model"] == "viscous":
            b2 = raw.get("beta2", 0)
            if not (is_number(b2) and b2 == 0):
                self.ctx.warn(
                    f"damper.beta2 is ignored by the viscous model (its beta2 is the controller's "
                    f"command; for a passive damper set controller.command){self._in_case()}"
                )

    # -- controller ----------------------------------------------------------

    def _check_controller(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str], out: dict[str, Any]
    ) -> None:
        v = self.vals
        law = v.options["controller.law"]
        lo, hi, unit = self.command_range()
        if "command" in specs("controller", law):
            if "command" not in raw:
                out["command"] = self._default_command(name_of("command"), lo)
            cmd = v.ext("controller.command")
            assert cmd is not None
            if cmd[0] < lo or cmd[1] > hi:
                got = f"{cmd[0]!r}" if cmd[0] == cmd[1] else f"values in [{cmd[0]!r}, {cmd[1]!r}]"
                raise ConfigError(
                    name_of("command"),
                    f"must lie within the damper's command range [{lo!r}, {hi!r}] {unit}, got {got}",
                )
            if cmd[0] < 0:
                self.ctx.warn(
                    f"controller.command = {cmd[0]!r} {unit} is negative: "
                    f"idealised actuator, not an MR damper{self._in_case()}"
                )
        elif lo < 0 or math.isinf(hi):
            self.ctx.warn(
                f"damper command range [{lo!r}, {hi!r}] {unit} allows negative or unbounded "
                f"commands: idealised actuator, not an MR damper{self._in_case()}"
            )
        rate = v.ext("controller.rate_hz")
        dt = self.run.vals.ext("run.dt")
        assert dt is not None
        if rate is not None and rate[1] * dt[1] > 1.0 + 1e-9:
            raise ConfigError(
                name_of("rate_hz"),
                f"the controller period 1/rate_hz = {1.0 / rate[1]:.6g} s must be >= run.dt = {dt[1]:.6g} s",
            )

    def _default_command(self, key_name: str, lowest: float) -> float:
        """A passive command left unset holds the damper's lowest command (0 if that is -inf)."""
        v = self.vals
        lo_key = self._role_key("command_min")
        if lo_key is not None and (n := v.nums.get(lo_key)) is not None and n.axis is not None:
            raise ConfigError(
                key_name, f"required when {lo_key} is swept (its default is {lo_key})"
            )
        c = lowest if math.isfinite(lowest) else 0.0
        v.nums["controller.command"] = Parsed("controller.command", c, c, c, c)
        return c

    # -- disturbance ---------------------------------------------------------

    def _check_disturbance(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str], out: dict[str, Any]
    ) -> None:
        v = self.vals
        if v.options["disturbance.kind"] == "band-limited-noise":
            lo, hi = v.ext("disturbance.f_lo"), v.ext("disturbance.f_hi")
            assert lo is not None and hi is not None
            if hi[0] <= lo[1]:
                raise ConfigError(
                    name_of("f_hi"),
                    f"must be > disturbance.f_lo, got f_hi = {hi[0]!r}, f_lo = {lo[1]!r}",
                )
        self._resolution_warning()

    def _resolution_warning(self, sec: str = "disturbance") -> None:
        """Any frequency of the section (a key in Hz) with fewer than 10 steps per period."""
        v = self.vals
        freqs = [
            n.hi
            for k, n in v.nums.items()
            if k.startswith(f"{sec}.") and (row := lookup(k)) is not None and row.unit == "Hz"
        ]
        f = max(freqs, default=0.0)
        dt = self.run.vals.ext("run.dt")
        assert dt is not None
        if f * dt[1] > 0.1:
            self.ctx.warn(
                f"{sec} frequency {f:g} Hz gets only {1.0 / (f * dt[1]):.3g} steps per "
                f"period at dt = {dt[1]:g} s (fewer than 10): the {sec} is poorly resolved"
                f"{self._in_case()}"
            )

    # -- force ---------------------------------------------------------------

    def _check_force(
        self, raw: Mapping[str, Any], name_of: Callable[[str], str], out: dict[str, Any]
    ) -> None:
        if self.vals.options["force.kind"] != "none":
            self._resolution_warning("force")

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
