"""Loading: the TOML file (or a dict), its [run] section, its cases, the
resolved config and its hash, and the core's check of every case.

``load_config(path_or_dict)`` parses a TOML file (or takes a dict), checks every
rule and returns a :class:`Config`; any problem raises
:class:`~mrsweep.errors.ConfigError` naming the dotted key and the rule.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrsweep import _core
from mrsweep.config.cases import CaseBuilder, case_sources
from mrsweep.config.schema import (
    KEYS,
    MAX_SCENARIOS,
    MAX_STEPS,
    SECTIONS,
    Int,
    Num,
    specs,
    sub_table,
)
from mrsweep.config.values import (
    LoadContext,
    Values,
    is_int,
    parse_int,
    parse_section,
    parse_str,
    refuse_unknown,
    show,
    table,
)
from mrsweep.design import Design, parse_design, random_axis_keys
from mrsweep.errors import ConfigError, MrsweepWarning
from mrsweep.grid import Case, Chunk, Scenario, find_case, make_chunk, make_scenario, plan_chunks

RUN: dict[str, Any] = specs("run")
INITIAL_STATE = sub_table("run", "initial_state")
RECORD = sub_table("run", "record")
RECORD_FIELDS = {k.name.split(".", 1)[1] for k in KEYS["run"] if k.name.startswith("record.")}


@dataclass
class RunSection:
    resolved: dict[str, Any]
    vals: Values
    name: str
    seed: int
    replications: int
    output: str
    chunk_size: int | None
    record_scenarios: list[int]
    record_every: int


def run_section(raw_run: object, ctx: LoadContext) -> RunSection:
    raw = table(raw_run, "run", "[run]")
    refuse_unknown(raw, RUN, lambda k: f"run.{k}")
    vals = Values()
    # seed and replications first: random draws of the run's own axes need them.
    ints = {k: RUN[k] for k in ("seed", "replications")}
    parse_section(vals, ctx, "run", raw, ints, lambda k: f"run.{k}")
    ctx.run_seed = vals.ints["run.seed"]
    ctx.replications = vals.ints["run.replications"]

    stem = ctx.source.stem if ctx.source is not None else "run"
    name = parse_str(RUN["name"], raw.get("name", stem), "run.name")
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ConfigError(
            "run.name", f"must be a non-empty name without path separators, got {show(name)}"
        )
    output = parse_str(RUN["output"], raw.get("output", f"results/{name}"), "run.output")
    if not output or "\0" in output:
        raise ConfigError("run.output", f"must be a non-empty path, got {show(output)}")

    flat = {k: v for k, v in RUN.items() if isinstance(v, Num | Int) and k not in ints}
    resolved = parse_section(vals, ctx, "run", raw, flat, lambda k: f"run.{k}")
    init_raw = table(raw.get("initial_state", {}), "run.initial_state", "z1, v1, z2, v2")
    refuse_unknown(init_raw, INITIAL_STATE, lambda k: f"run.initial_state.{k}")
    init = parse_section(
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
    return RunSection(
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
    rec = table(raw_rec, "run.record", "scenarios = [ids], every = k")
    refuse_unknown(rec, RECORD_FIELDS, lambda k: f"run.record.{k}")
    every_spec = RECORD["every"]
    assert isinstance(every_spec, Int)
    every = parse_int(every_spec, rec.get("every", every_spec.default), "run.record.every")
    ids = rec.get("scenarios", [])
    if not isinstance(ids, list):
        raise ConfigError(
            "run.record.scenarios", f"must be a list of scenario ids, got {show(ids)}"
        )
    out = []
    for i, x in enumerate(ids):
        if not is_int(x) or int(x) < 0:
            raise ConfigError(
                "run.record.scenarios",
                f"element {i}: must be a scenario id (integer >= 0), got {show(x)}",
            )
        out.append(int(x))
    return sorted(set(out)), every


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
    #: The metric columns the run computes and writes (``metrics.columns``,
    #: in the core's METRIC_NAMES order; default: every metric).
    metric_columns: tuple[str, ...] = field(default=tuple(_core.METRIC_NAMES), repr=False)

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
                f"{'force' if k == 'force.kind' else k.split('.')[-1]}={c.options[k]}"
                for k in ("damper.model", "controller.law", "disturbance.kind", "force.kind")
                if k in c.options and not (k == "force.kind" and c.options[k] == "none")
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
        if len(self.metric_columns) < len(_core.METRIC_NAMES):
            lines.append(
                f"metrics.columns: {', '.join(self.metric_columns)} "
                f"({len(self.metric_columns)} of {len(_core.METRIC_NAMES)} metric columns)"
            )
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
        raise ConfigError("", f"expected a TOML path, a dict or a Config, got {show(path_or_dict)}")
    ctx = LoadContext(source)
    cfg, extents = _build(top, ctx)
    _core_check(cfg, extents)
    for w in cfg.warnings:
        warnings.warn(w, MrsweepWarning, stacklevel=2)
    return cfg


#: Up to this many axes a case is checked at every corner of their extents
#: jointly (2**n points); beyond, at each axis's extremes one at a time.
MAX_JOINT_AXES = 10


def _corners(case: Case, extents: Mapping[str, tuple[float, float]]) -> list[dict[str, float]]:
    """The base point and the corners of the axes' extents (grid and random)."""
    base = dict(case.params)
    keys = [k for k, (lo, hi) in extents.items() if lo != hi or lo != base.get(k)]
    out = [base]
    if len(keys) <= MAX_JOINT_AXES:
        for bits in itertools.product((0, 1), repeat=len(keys)):
            out.append({**base, **{k: extents[k][b] for k, b in zip(keys, bits)}})
    else:
        for k in keys:
            out += [{**base, k: extents[k][0]}, {**base, k: extents[k][1]}]
    return out


def _core_check(cfg: Config, extents: list[dict[str, tuple[float, float]]]) -> None:
    """Let the Rust core build each case at its base point and at the corners
    of its axes: every rule the core knows (RK4's stability limit of the
    plant and of the damped mount, a Bouc–Wen dt needing too many sub-steps,
    the derivative filter's n·h < 2, ...) becomes a config error before
    anything is written."""
    from mrsweep.optimal import with_gains  # numpy: imported where used

    for case, ext in zip(cfg.cases, extents):
        for params in _corners(case, ext):
            try:
                _core.check(case.options, with_gains(case.options, params)[0], case.arrays or None)
            except ConfigError as exc:
                if len(cfg.cases) > 1:
                    where = f" (in case {case.name!r})"
                    raise type(exc)(exc.key, exc.rule + where, case.name) from None
                raise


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


def _build(
    top: dict[str, Any], ctx: LoadContext
) -> tuple[Config, list[dict[str, tuple[float, float]]]]:
    refuse_unknown(top, {*SECTIONS, "case", "design"}, lambda k: k)
    if "run" not in top:
        raise ConfigError("run", "missing required section [run] (t_end and dt are required)")
    ctx.design = parse_design(top.get("design"), random_axis_keys(top), _seed_of(top))
    run = run_section(top["run"], ctx)

    cases: list[Case] = []
    resolved_cases: list[dict[str, Any]] = []
    extents: list[dict[str, tuple[float, float]]] = []
    first = 0
    for src in case_sources(top):
        builder = CaseBuilder(src, run, ctx)
        case, res = builder.build()
        nums = {**run.vals.nums, **builder.vals.nums}
        extents.append({a.key: (nums[a.key].lo, nums[a.key].hi) for a in case.axes})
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
    columns = _metric_columns(cases)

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

    cfg = Config(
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
        metric_columns=columns,
    )
    return cfg, extents


def _metric_columns(cases: list[Case]) -> tuple[str, ...]:
    """``metrics.columns`` of the run, in METRIC_NAMES order: one list for
    every case, since the run writes one table."""
    every = ",".join(_core.METRIC_NAMES)
    given = {c.name: c.options.get("metrics.columns", every) for c in cases}
    first = cases[0].name
    for name, cols in given.items():
        if set(cols.split(",")) != set(given[first].split(",")):
            raise ConfigError(
                f"case.{name}.metrics.columns" if name != first else "metrics.columns",
                "must be the same in every case (the run writes one table): "
                f"case {first!r} has [{given[first]}], case {name!r} [{cols}]",
                name,
            )
    chosen = set(given[first].split(","))
    return tuple(m for m in _core.METRIC_NAMES if m in chosen)


def _seed_of(top: dict[str, Any]) -> int:
    """run.seed, validated, before [run] is parsed (the design needs it first)."""
    raw = top["run"].get("seed", 0) if isinstance(top["run"], dict) else 0
    return parse_int(RUN["seed"], raw, "run.seed")
