"""``mrsweep report DIR [-o OUTDIR]``: figures and a summary of a finished run.

Reads ``DIR/manifest.json`` (the resolved config) and the scenario table
(:func:`mrsweep.runner.read_results`) and writes into OUTDIR (default
``DIR/report``):

- ``summary.md`` and ``summary.json``: per case the scenario count, ok /
  diverged, median and 5–95 % band of ``z2_abs_integral`` (the study's "total
  displacement") and ``z2_peak``, and the ratio passive / controlled.
- ``timeseries-<case>.png``: one replicate (replicate 0) of each case
  re-simulated from the manifest's config — disturbance z0, mount z1, object z2
  and the damper command (the analogue of the study's Figs. 4 and 6);
  ``timeseries-<group>.png`` overlays the object's z2 of every case of a group.
- ``distribution-<group>.png``: per case the distribution of the objective over
  the replicates (box plot, log axis); ``ratio-<group>.png``: per case the
  distribution of the per-replicate ratio passive / controlled, with the
  study's claims (27.7x, 18x) marked.
- ``heatmap-<case>.png``: the median objective over the replicates on the
  first two grid axes of any case that sweeps at least two keys.
- ``force-<group>.png`` and ``zone-<group>.png``, for cases with a
  ``[force]`` on the machine: per case the force into the foundation
  (f1_rms, f1_peak, with the force transmissibility), and the machine's
  ISO 10816 velocity against the zone boundaries of its group and support,
  the zone letter on each bar; summary.md gets their table.
- ``transmissibility-<group>.png``: z2_rms / z0_rms of a harmonic base motion
  against frequency, passive against controlled (one replicate each, through
  ``mrsweep.frf.frequency_response`` when that module is installed, else a
  small harmonic sweep of the report's own), with the analytic curve of the
  linear (bilateral, viscous) model overlaid for the passive cases.

Groups and the ratio
    Cases with the same plant and disturbance sections see the same
    disturbance at the same replicate (the seed depends only on run.seed and
    the replicate: common random numbers). Within such a group the
    *reference* is the passive case named ``passive`` (or ending in
    ``-passive``; else the group's first passive case), and the ratio of a case
    is computed replicate by replicate: reference objective / case objective
    (> 1: the case does better), over the replicates where both finished ok.
    The *best passive* is the group's passive case with the lowest median
    objective; the ratio against it is reported too (it is the fair
    comparison: any controller should beat the best constant damper). A case
    with several grid points is summarised at its best point (lowest median
    objective) — its other points are in ``summary.json`` and the heatmap.

Confidence (``summary.json`` ``confidence`` per case, and the figures)
    Per case, at its reported point, for each reported metric: the mean with
    its Monte Carlo standard error, order-statistic intervals on the 5 % and
    95 % quantiles, and the replications needed for a relative standard error
    of ``precision`` (default 1 %, ``--precision``); per ratio, paired
    bootstrap intervals on the median per-replicate ratio and on the ratio of
    means (see :mod:`mrsweep.stats`). Intervals are 95 %. Under ``[design]``
    a report point is a grid point: its samples are the design rows times the
    replicates, paired across cases by (design row, replicate); of a Saltelli
    design only its A and B rows (independent draws; the others repeat them).

Statistics are over the scenarios that finished "ok"; the diverged count is
given alongside (a diverged scenario has no metrics).  Quantiles are numpy's
default (linear interpolation), as pandas' ``quantile``.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mrsweep import _core, stats
from mrsweep.errors import ConfigError, MrsweepWarning
from mrsweep.frf import analytic_transmissibility, frequency_response
from mrsweep.output import (
    DEFAULT_OBJECTIVE,
    METRIC_UNITS,
    check_dir_target,
    command_unit,
    key_unit,
    metric_units,
    pick_objective,
)

OBJECTIVE = DEFAULT_OBJECTIVE
STUDY_RATIOS = {"27.7x (2.94 / 0.1062)": 2.94 / 0.1062, "18x (the study's conclusion)": 18.0}
QUANTILES = (0.05, 0.5, 0.95)
#: Relative standard error the "replications needed" figure aims at.
PRECISION = 0.01
#: Frequencies of the harmonic sweep (Hz) and its length in periods.
FRF_POINTS = 30
FRF_RANGE = (1.0, 60.0)
#: Steady state of the frf module's sweep: metric window of this many periods of
#: the lowest frequency, whole horizon capped (s) — lightly damped cases then keep
#: a little transient near resonance, but a report stays a matter of seconds.
FRF_WINDOW_PERIODS = 10
FRF_MAX_HORIZON = 30.0


@dataclass
class CaseInfo:
    name: str
    law: str
    model: str
    beta_min: float
    beta_max: float
    tau: float
    delay: float
    kind: str
    group: str
    axes: list[str]
    grid_axes: list[str]
    first_id: int
    n_scenarios: int
    params: dict[str, float] = field(repr=False)
    options: dict[str, str] = field(repr=False)

    @property
    def passive(self) -> bool:
        return self.law == "passive"

    @property
    def idealised(self) -> bool:
        return self.model == "viscous" and (self.beta_min < 0 or not math.isfinite(self.beta_max))

    def damper_text(self) -> str:
        if self.model == "viscous":
            rng = f"[{_num(self.beta_min)}, {_num(self.beta_max)}] N*s/m"
        else:
            rng = self.model
        extra = []
        if self.tau > 0:
            extra.append(f"tau {self.tau * 1e3:g} ms")
        if self.delay > 0:
            extra.append(f"delay {self.delay * 1e3:g} ms")
        text = rng + (", " + ", ".join(extra) if extra else "")
        return text + (" (idealised: active actuator)" if self.idealised else "")


def _boxplot_horizontal() -> dict[str, Any]:
    """matplotlib >= 3.10 spells it ``orientation`` (``vert`` is deprecated)."""
    import matplotlib

    major, minor = (int(x) for x in matplotlib.__version__.split(".")[:2])
    return {"orientation": "horizontal"} if (major, minor) >= (3, 10) else {"vert": False}


def _num(v: float) -> str:
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:g}"


def _fmt(v: float) -> str:
    """Numbers in summary.md: 4 significant digits."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.4g}"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


# ---------------------------------------------------------------- loading


def _load(run_dir: Path, allow_partial: bool = False) -> tuple[dict[str, Any], Any, pd.DataFrame]:
    from mrsweep.config import load_config
    from mrsweep.output import read_manifest
    from mrsweep.runner import read_results

    manifest = read_manifest(run_dir)
    if "config" not in manifest:
        raise ConfigError("DIR", f"{str(run_dir)!r}: manifest.json holds no config")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        cfg = load_config(_restore_floats(manifest["config"]))
        df = read_results(run_dir, allow_partial=allow_partial)
    if cfg.design is not None:  # a point is a grid point; its samples: design rows x replicates
        n = cfg.design.n_rows
        row = df["point_id"] % n
        if cfg.design.method == "saltelli":  # the A and B rows only: independent draws
            d2 = len(cfg.design.keys) + 2
            keep = (row % d2 == 0) | (row % d2 == d2 - 1)
            counts = {"scenarios": len(df), "diverged": int((df["status"] != "ok").sum())}
            df, row = df[keep].reset_index(drop=True), row[keep].reset_index(drop=True)
            df.attrs.update(counts)  # the whole run's, for the summary
        df["replicate"] = row * cfg.replications + df["replicate"]
        df["point_id"] = df["point_id"] // n
    if manifest.get("config_hash") not in (None, cfg.hash):
        warnings.warn(
            f"{str(run_dir)!r}: the manifest's config hash differs from its config's "
            "(written by another mrsweep version?); the report re-simulates with this version",
            MrsweepWarning,
            stacklevel=3,
        )
    return manifest, cfg, df


_NONFINITE = {"inf": math.inf, "-inf": -math.inf, "+inf": math.inf, "nan": math.nan}


def _restore_floats(obj: Any) -> Any:
    """manifest.json is strict JSON: it writes ±inf and NaN as the strings
    "inf", "-inf", "nan". Turn them back into floats (no option of a config
    takes such a string) so the resolved config loads again."""
    if isinstance(obj, dict):
        return {k: _restore_floats(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_restore_floats(v) for v in obj]
    if isinstance(obj, str) and obj.lower() in _NONFINITE:
        return _NONFINITE[obj.lower()]
    return obj


def _case_infos(cfg: Any) -> list[CaseInfo]:
    tables = {c["name"]: c for c in cfg.resolved["case"]}
    groups: dict[str, str] = {}
    kinds: dict[str, int] = {}
    infos = []
    for c in cfg.cases:
        t = tables[c.name]
        key = json.dumps(
            {"plant": t["plant"], "disturbance": t["disturbance"]}, sort_keys=True, default=str
        )
        kind = c.options.get("disturbance.kind", "?")
        if key not in groups:
            n = kinds.get(kind, 0)
            kinds[kind] = n + 1
            groups[key] = kind if n == 0 else f"{kind}-{n + 1}"
        p = c.params
        infos.append(
            CaseInfo(
                name=c.name,
                law=c.options.get("controller.law", "passive"),
                model=c.options.get("damper.model", "viscous"),
                beta_min=p.get("damper.beta_min", math.nan),
                beta_max=p.get("damper.beta_max", math.nan),
                tau=p.get("damper.tau", 0.0),
                delay=p.get("controller.delay", 0.0),
                kind=kind,
                group=groups[key],
                axes=[a.key for a in c.axes],
                grid_axes=[a.key for a in c.axes if not a.is_random],
                first_id=c.first_id,
                n_scenarios=c.n_scenarios,
                params=dict(p),
                options=dict(c.options),
            )
        )
    return infos


def _design_samples(cfg: Any) -> int:
    """Design rows a report point pools (a Saltelli design: its A and B rows)."""
    d = cfg.design
    if d is None:
        return 1
    return 2 * d.n if d.method == "saltelli" else d.n_rows


def _reference(infos: list[CaseInfo]) -> CaseInfo | None:
    passive = [c for c in infos if c.passive and len(c.grid_axes) == 0]
    for c in passive:
        if c.name == "passive" or c.name.endswith("-passive"):
            return c
    return passive[0] if passive else None


# ---------------------------------------------------------------- statistics


def _quantiles(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"median": math.nan, "p05": math.nan, "p95": math.nan, "mean": math.nan, "n": 0}
    q = np.quantile(x, QUANTILES)
    return {
        "median": float(q[1]),
        "p05": float(q[0]),
        "p95": float(q[2]),
        "mean": float(x.mean()),
        "n": len(x),
    }


def _point_frames(df: pd.DataFrame, info: CaseInfo) -> list[tuple[int, pd.DataFrame]]:
    sub = df[df["case"] == info.name]
    return [(int(pid), g) for pid, g in sub.groupby("point_id", sort=True)]


def _by_replicate(frame: pd.DataFrame, metric: str) -> pd.Series:
    ok = frame[frame["status"] == "ok"]
    return ok.set_index("replicate")[metric]


def _pairs(ref: pd.DataFrame, frame: pd.DataFrame, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """Reference and case values replicate by replicate, where both finished ok."""
    a = _by_replicate(ref, metric)
    b = _by_replicate(frame, metric)
    common = a.index.intersection(b.index)
    return a.loc[common].to_numpy(dtype=float), b.loc[common].to_numpy(dtype=float)


def _ratio(ref: pd.DataFrame, frame: pd.DataFrame, metric: str) -> np.ndarray:
    """Per replicate: reference / case, where both finished ok."""
    a, b = _pairs(ref, frame, metric)
    r = a / b
    return r[np.isfinite(r)]


#: The laws side by side: comfort (z2, a2), the stroke, the force into the object.
SIDE_BY_SIDE = ("z2_abs_integral", "a2_rms", "stroke2_peak", "f2_peak")


def _relative(ref: pd.DataFrame | None, frame: pd.DataFrame) -> dict[str, Any] | None:
    """Per metric of SIDE_BY_SIDE: case / ref per replicate (< 1: the case does
    better), median and 5–95 % (a 90 % interval of the replicates)."""
    if ref is None:
        return None
    out = {}
    for m in SIDE_BY_SIDE:
        if m not in frame:
            continue  # not in metrics.columns
        a, b = _pairs(ref, frame, m)
        r = b / a
        out[m] = _quantiles(r[np.isfinite(r)])
    return out


def _point_stats(frame: pd.DataFrame, objective: str, info: CaseInfo) -> dict[str, Any]:
    ok = frame["status"] == "ok"
    out: dict[str, Any] = {
        "point_id": int(frame["point_id"].iloc[0]),
        "swept": {k: float(frame[k].iloc[0]) for k in info.grid_axes if k in frame},
        "count": len(frame),
        "ok": int(ok.sum()),
        "diverged": int((frame["status"] == "diverged").sum()),
    }
    for m in _shown(frame, objective):
        out[m] = _quantiles(frame.loc[ok, m].to_numpy())
    return out


def _shown(frame: pd.DataFrame, objective: str) -> list[str]:
    """The metrics the main table shows that the run wrote (metrics.columns)."""
    return [m for m in dict.fromkeys([OBJECTIVE, "z2_peak", objective]) if m in frame]


def _missing(df: pd.DataFrame, cfg: Any) -> list[str]:
    """The report's metrics the run did not write (not in its metrics.columns);
    the force table's only when some case has a [force]."""
    force = FORCE_METRICS if any(_has_force(c.options) for c in cfg.cases) else ()
    wanted = dict.fromkeys([OBJECTIVE, "z2_peak", *SIDE_BY_SIDE, *force])
    return [m for m in wanted if m not in df]


def summarise(
    cfg: Any, df: pd.DataFrame, objective: str = OBJECTIVE, precision: float = PRECISION
) -> dict[str, Any]:
    """Everything ``summary.json`` holds (see the module docstring)."""
    per_rep = _design_samples(cfg)
    infos = _case_infos(cfg)
    groups: dict[str, list[CaseInfo]] = {}
    for c in infos:
        groups.setdefault(c.group, []).append(c)
    cases = []
    for gname, members in groups.items():
        ref = _reference(members)
        ref_frame = None
        if ref is not None:
            ref_frame = _point_frames(df, ref)[0][1] if ref.name in set(df["case"]) else None
        # The group's best passive case (single-point, lowest median objective).
        best_passive, best_median, best_frame = None, math.inf, None
        for c in members:
            if c.passive and not c.grid_axes and c.name in set(df["case"]):
                fr = _point_frames(df, c)[0][1]
                med = _quantiles(fr.loc[fr["status"] == "ok", objective].to_numpy())["median"]
                if med < best_median:
                    best_passive, best_median, best_frame = c, med, fr
        for c in members:
            frames = _point_frames(df, c)
            if not frames:
                continue
            points = [_point_stats(fr, objective, c) for _, fr in frames]
            meds = [p[objective]["median"] for p in points]
            best_i = int(np.nanargmin(meds)) if np.isfinite(meds).any() else 0
            best = points[best_i]
            frame = frames[best_i][1]
            entry: dict[str, Any] = {
                "name": c.name,
                "group": gname,
                "law": c.law,
                "damper": c.damper_text(),
                "idealised": c.idealised,
                "disturbance": c.kind,
                "points": len(points),
                "reported_point": best["point_id"],
                "swept": best["swept"],
                "count": int(sum(p["count"] for p in points)),
                "ok": int(sum(p["ok"] for p in points)),
                "diverged": int(sum(p["diverged"] for p in points)),
                "point_count": best["count"],
                "point_ok": best["ok"],
                "point_diverged": best["diverged"],
                **{m: best[m] for m in _shown(frame, objective)},
                "reference": ref.name if ref is not None else None,
                "best_passive": best_passive.name if best_passive is not None else None,
            }
            entry["ratio_vs_reference"] = (
                _quantiles(_ratio(ref_frame, frame, objective)) if ref_frame is not None else None
            )
            entry["ratio_vs_best_passive"] = (
                _quantiles(_ratio(best_frame, frame, objective)) if best_frame is not None else None
            )
            entry["relative_vs_reference"] = _relative(ref_frame, frame)
            entry["relative_vs_best_passive"] = _relative(best_frame, frame)
            ok = frame["status"] == "ok"
            entry["confidence"] = {
                m: stats.confidence(
                    frame.loc[ok, m].to_numpy(), precision, samples_per_replication=per_rep
                )
                for m in _shown(frame, objective)
            }
            for label, other, of in (
                ("reference", ref_frame, ref),
                ("best_passive", best_frame, best_passive),
            ):
                if other is not None and of is not None and of.name != c.name:
                    entry[f"ratio_vs_{label}_ci"] = stats.paired_ratio(
                        *_pairs(other, frame, objective)
                    )
            if len(points) > 1:
                entry["grid"] = points
            cases.append(entry)
    missing = _missing(df, cfg)
    return {
        "name": cfg.name,
        "config_hash": cfg.hash,
        "objective": objective,
        "metrics": [m for m in _core.METRIC_NAMES if m in df],
        # The report's metrics the run did not compute: their cells show "–",
        # their panels are skipped (a note in summary.md says so).
        "missing_metrics": missing,
        "replications": cfg.replications,
        "design_rows": per_rep if cfg.design is not None else None,  # used per point
        "precision": precision,
        "confidence_level": stats.CONFIDENCE,
        "scenarios": df.attrs.get("scenarios", len(df)),
        "diverged": df.attrs.get("diverged", int((df["status"] != "ok").sum())),
        "study": {
            "passive": 2.94,
            "controlled": 0.1062,
            "ratio": 2.94 / 0.1062,
            "claimed_ratio": 18.0,
        },
        "groups": {
            g: {
                "reference": (_reference(m).name if _reference(m) else None),
                "cases": [c.name for c in m],
            }
            for g, m in groups.items()
        },
        "cases": cases,
    }


# ---------------------------------------------------------------- summary.md


def _band(q: dict[str, float] | None, scale: float = 1.0) -> str:
    if not q or not q.get("n"):
        return "–"
    return f"{_fmt(q['median'] * scale)} [{_fmt(q['p05'] * scale)}, {_fmt(q['p95'] * scale)}]"


#: summary.md shows displacements in mm (as the README does); summary.json keeps SI.
MM = 1e3
#: The study's headline numbers belong to its own config (examples/paper.toml) only.
STUDY_NAME = "paper"


def write_markdown(summary: dict[str, Any], path: Path, figures: dict[str, list[str]]) -> None:
    obj = summary["objective"]
    lines = []
    if summary.get("partial"):
        lines += [f"**{summary['partial']}**", ""]
    lines += [
        f"# mrsweep report: {summary['name']}",
        "",
        (
            f"Config hash `{summary['config_hash'][:12]}`, {summary['scenarios']} scenarios "
            f"({summary['replications']} replicates per case and grid point), "
            f"{summary['diverged']} diverged."
        ),
        "",
        (
            "Cells: median [5 %, 95 %] over the replicates that finished ok. "
            "Ratio = passive / controlled, computed replicate by replicate on the same disturbance "
            "(common random numbers); > 1 means the case does better than the passive mount. "
            f"Objective for the ratios and for choosing a swept case's reported point: `{obj}`."
        ),
        "",
    ]
    if summary["name"] == STUDY_NAME:
        lines += [
            (
                "The study: total displacement 2.94 -> 0.1062, i.e. "
                f"{2.94 / 0.1062:.1f}x (its conclusion says 18x)."
            ),
            "",
        ]
    for g, meta in summary["groups"].items():
        rows = [c for c in summary["cases"] if c["group"] == g]
        ref = meta["reference"]
        bp = rows[0]["best_passive"] if rows else None
        lines += [
            f"## Disturbance: {g}",
            "",
            f"Reference (passive): `{ref}`; best passive: `{bp}`.",
            "",
            (
                "| case | law | damper | n | ok | diverged | z2_abs_integral (mm·s) | z2_peak (mm) "
                f"| ratio vs `{ref}` | ratio vs best passive |"
            ),
            "|---|---|---|---:|---:|---:|---|---|---|---|",
        ]
        for c in rows:
            name = c["name"]
            if c["points"] > 1:
                sw = ", ".join(f"{k.split('.')[-1]} = {v:.4g}" for k, v in c["swept"].items())
                name += f" (best of {c['points']} points: {sw})"
            lines.append(
                f"| {name} | {c['law']} | {c['damper']} | {c['point_count']} | {c['point_ok']} | "
                f"{c['point_diverged']} | {_band(c.get(OBJECTIVE), MM)} | "
                f"{_band(c.get('z2_peak'), MM)} | "
                f"{_band(c['ratio_vs_reference'])} | {_band(c['ratio_vs_best_passive'])} |"
            )
        lines.append("")
        lines += _side_by_side_table(rows, ref, bp)
        lines += _confidence_table(rows, obj, summary.get("precision", PRECISION), ref)
        if obj != OBJECTIVE:
            lines += [f"`{obj}`: " + "; ".join(f"{c['name']} {_band(c[obj])}" for c in rows), ""]
    notes = []
    if summary.get("missing_metrics"):
        notes.append(
            "Not computed by this run (`metrics.columns`): "
            + ", ".join(f"`{m}`" for m in summary["missing_metrics"])
            + "; their cells show –, and the panels that need them are skipped."
        )
    if any(c["idealised"] for c in summary["cases"]):
        notes.append(
            "Cases marked *idealised* let the damper coefficient go negative or unbounded: that is an "
            "active actuator (it can inject energy), not an MR damper."
        )
    if summary["diverged"]:
        notes.append(
            "Diverged scenarios (|z| > 1e3 m or a non-finite state) have no metrics: the statistics "
            "above are over the scenarios that finished, and a controller that diverges on some "
            "disturbances is unusable whatever its median."
        )
    lines += _machine_force_table(summary.get("machine_force", []))
    notes += [f"Skipped, {p}." for p in summary.get("skipped_panels", [])]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    if figures:
        lines += ["## Figures", ""]
        for title, files in figures.items():
            lines.append(f"**{title}**")
            lines.append("")
            lines += [f"![{f}]({f})" for f in files]
            lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


def _side_by_side_table(rows: list[dict[str, Any]], ref: str | None, bp: str | None) -> list[str]:
    """The laws side by side: each metric of SIDE_BY_SIDE relative to the
    reference and to the best passive case, per replicate."""
    if not rows or rows[0].get("relative_vs_reference") is None:
        return []
    shown = [m for m in SIDE_BY_SIDE if m in rows[0]["relative_vs_reference"]]
    if not shown:
        return []
    head = " | ".join(f"{m} vs `{ref}` | vs `{bp}`" for m in shown)
    lines = [
        "Side by side: case / passive per replicate, median [5 %, 95 %] (< 1: better).",
        "",
        f"| case | {head} |",
        "|---|" + "---|---|" * len(shown),
    ]
    for c in rows:
        rr, rb = c.get("relative_vs_reference") or {}, c.get("relative_vs_best_passive") or {}
        cells = " | ".join(f"{_band(rr.get(m))} | {_band(rb.get(m))}" for m in shown)
        lines.append(f"| `{c['name']}` | {cells} |")
    return [*lines, ""]


def _interval(q: dict[str, Any], scale: float = 1.0) -> str:
    lo = "–" if q.get("lo") is None else _fmt(q["lo"] * scale)
    hi = "–" if q.get("hi") is None else _fmt(q["hi"] * scale)
    return f"{_fmt(q['value'] * scale)} [{lo}, {hi}]"


#: Metrics summary.md shows in mm (as its main table does): their unit there.
MM_UNITS = {"z2_abs_integral": "mm·s", "z2_peak": "mm", "z2_rms": "mm"}


def _confidence_table(
    rows: list[dict[str, Any]], obj: str, precision: float, ref: Any
) -> list[str]:
    """How sure: mean ± SE, quantile intervals, replications for the precision, ratio CI."""
    scale = MM if obj in MM_UNITS else 1.0
    unit = f" ({MM_UNITS[obj]})" if obj in MM_UNITS else ""
    out = [
        (
            f"How sure (`{obj}`, 95 % intervals): mean ± Monte Carlo standard error; "
            "5 % and 95 % quantiles with order-statistic intervals (– : too few samples for "
            f"that bound); replications for a {precision * 100:g} % relative standard error"
            + (f"; paired bootstrap interval on the ratio of means `{ref}` / case." if ref else ".")
        ),
        "",
        (
            f"| case | mean ± SE{unit} | 5 %{unit} | 95 %{unit} | replications for "
            f"{precision * 100:g} % | ratio of means |"
        ),
        "|---|---|---|---|---:|---|",
    ]
    for c in rows:
        q = c.get("confidence", {}).get(obj)
        if not q:
            continue
        rel = f" ({q['rel_se'] * 100:.2g} %)" if math.isfinite(q["rel_se"]) else ""
        need = q["replications_needed"]
        r = c.get("ratio_vs_reference_ci")
        ratio = "–"
        if r and math.isfinite(r["ratio_of_means"]["value"]):
            ratio = _interval(r["ratio_of_means"])
        out.append(
            f"| `{c['name']}` | {_fmt(q['mean'] * scale)} ± {_fmt(q['se'] * scale)}{rel} | "
            f"{_interval(q['p05'], scale)} | {_interval(q['p95'], scale)} | "
            f"{'–' if need is None else need} | {ratio} |"
        )
    return out + [""]


# ---------------------------------------------------------------- figures


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _scenario_id(df: pd.DataFrame, case: str, point_id: int, replicate: int = 0) -> int | None:
    sel = df[(df["case"] == case) & (df["point_id"] == point_id)]
    if sel.empty:
        return None
    r = sel[sel["replicate"] == replicate]
    row = r.iloc[0] if not r.empty else sel.iloc[0]
    return int(row["scenario_id"])


def _timeseries(
    cfg: Any, df: pd.DataFrame, summary: dict[str, Any], out: Path
) -> dict[str, list[str]]:
    from mrsweep.simulation import simulate

    plt = _plt()
    files: dict[str, list[str]] = {}
    traces: dict[str, tuple[str, pd.DataFrame]] = {}
    for c in summary["cases"]:
        k = _scenario_id(df, c["name"], c["reported_point"])
        if k is None:
            continue
        dt = cfg.resolved["run"]["dt"]
        every = max(1, round(1e-3 / dt))
        res = simulate(cfg, k, every=every)
        tr = res.trace
        traces[c["name"]] = (c["group"], tr)
        fig, (a1, a2) = plt.subplots(
            2,
            1,
            sharex=True,
            figsize=(9, 5.5),
            constrained_layout=True,
            gridspec_kw={"height_ratios": [2, 1]},
        )
        t = tr["t"].to_numpy()
        a1.plot(t, tr["z0"] * 1e3, lw=0.8, color="0.55", label="disturbance z0")
        a1.plot(t, tr["z1"] * 1e3, lw=0.8, color="C0", label="mount z1")
        a1.plot(t, tr["z2"] * 1e3, lw=1.3, color="C3", label="object z2")
        a1.set_ylabel("displacement (mm)")
        a1.legend(loc="upper right", fontsize=8, ncol=3)
        a1.grid(True, alpha=0.3)
        status = "" if res.success else f" — DIVERGED at t = {res.metrics['diverged_at']:.3g} s"
        a1.set_title(
            f"{c['name']} ({c['law']}, {c['damper']}), scenario {k}, replicate "
            f"{int(df.loc[df['scenario_id'] == k, 'replicate'].iloc[0])}{status}",
            fontsize=9,
        )
        a2.plot(t, tr["cmd"], lw=0.8, color="C2")
        a2.set_ylabel(f"damper command ({command_unit(cfg.case(c['name']).options)})")
        a2.set_xlabel("t (s)")
        a2.grid(True, alpha=0.3)
        name = f"timeseries-{_slug(c['name'])}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("Time histories (one replicate per case)", []).append(name)
    # Overlay per group: the object's z2 of every case, same replicate.
    for g in summary["groups"]:
        members = [(n, tr) for n, (gg, tr) in traces.items() if gg == g]
        if not members:
            continue
        # Each case its own y-range: a shared one would clip the worst (passive-off).
        fig, axes = plt.subplots(
            len(members),
            1,
            sharex=True,
            sharey=False,
            figsize=(9, 1.25 * len(members) + 1),
            constrained_layout=True,
            squeeze=False,
        )
        for ax, (n, tr) in zip(axes[:, 0], members):
            t = tr["t"].to_numpy()
            ax.plot(t, tr["z0"] * 1e3, lw=0.6, color="0.6")
            ax.plot(t, tr["z2"] * 1e3, lw=1.0, color="C3")
            ax.text(0.01, 0.85, n, transform=ax.transAxes, fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("t (s)")
        fig.supylabel("z0 (grey), z2 (red), mm", fontsize=9)
        fig.suptitle(f"{g}: object displacement, same disturbance for every case", fontsize=10)
        name = f"timeseries-{_slug(g)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("Object displacement per case, same disturbance", []).append(name)
    return files


def _distributions(
    df: pd.DataFrame, summary: dict[str, Any], objective: str, out: Path
) -> dict[str, list[str]]:
    plt = _plt()
    files: dict[str, list[str]] = {}
    for g in summary["groups"]:
        rows = [c for c in summary["cases"] if c["group"] == g]
        data, labels = [], []
        for c in rows:
            fr = df[
                (df["case"] == c["name"])
                & (df["point_id"] == c["reported_point"])
                & (df["status"] == "ok")
            ]
            v = fr[objective].to_numpy(dtype=float)
            v = v[np.isfinite(v) & (v > 0)]
            if len(v):
                data.append(v)
                labels.append(c["name"] + ("*" if c["idealised"] else ""))
        if not data:
            continue
        fig, ax = plt.subplots(figsize=(8, 0.45 * len(data) + 1.5), constrained_layout=True)
        ax.boxplot(
            data,
            **_boxplot_horizontal(),
            whis=(5, 95),
            showfliers=True,
            flierprops={"markersize": 2},
        )
        _draw_confidence(
            ax,
            [c for c in rows if c["name"] + ("*" if c["idealised"] else "") in labels],
            objective,
        )
        ax.set_yticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_xscale("log")
        ax.invert_yaxis()
        ax.set_xlabel(
            f"{objective} ({METRIC_UNITS.get(objective) or '1'}); box 25–75 %, whiskers 5–95 %"
        )
        ax.set_title(f"{g}: {objective} over the replicates (* idealised actuator)", fontsize=10)
        ax.grid(True, axis="x", alpha=0.3, which="both")
        name = f"distribution-{_slug(g)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault(f"Distribution of {objective}", []).append(name)

        ref = summary["groups"][g]["reference"]
        rdata, rlabels = [], []
        ref_fr = df[(df["case"] == ref)] if ref else None
        for c in rows:
            if ref is None or c["name"] == ref:
                continue
            fr = df[(df["case"] == c["name"]) & (df["point_id"] == c["reported_point"])]
            r = _ratio(ref_fr, fr, objective)
            if len(r):
                rdata.append(r)
                rlabels.append(c["name"] + ("*" if c["idealised"] else ""))
        if rdata:
            fig, ax = plt.subplots(figsize=(8, 0.45 * len(rdata) + 1.8), constrained_layout=True)
            ax.boxplot(rdata, **_boxplot_horizontal(), whis=(5, 95), showfliers=False)
            for i, c in enumerate(
                c for c in rows if c["name"] + ("*" if c["idealised"] else "") in rlabels
            ):
                ci = (c.get("ratio_vs_reference_ci") or {}).get("median_ratio")
                if ci and math.isfinite(ci["lo"]):
                    ax.plot(
                        [ci["lo"], ci["hi"]],
                        [i + 1.3] * 2,
                        color="C2",
                        lw=3,
                        solid_capstyle="butt",
                        label="95 % CI of the median ratio" if i == 0 else None,
                    )
            ax.set_yticks(range(1, len(rlabels) + 1), rlabels, fontsize=8)
            ax.set_xscale("log")
            ax.invert_yaxis()
            ax.axvline(1.0, color="0.4", lw=1)
            for (lab, v), col in zip(STUDY_RATIOS.items(), ("C3", "C1")):
                ax.axvline(v, color=col, ls="--", lw=1, label=f"study: {lab}")
            ax.legend(loc="lower right", fontsize=8)
            ax.set_xlabel(
                f"{ref} / case, per replicate, of {objective} (1; > 1: better than passive); "
                "box 25–75 %, whiskers 5–95 %"
            )
            ax.set_title(
                f"{g}: improvement over the passive mount (* idealised actuator)", fontsize=10
            )
            ax.grid(True, axis="x", alpha=0.3, which="both")
            name = f"ratio-{_slug(g)}.png"
            fig.savefig(out / name, dpi=90)
            plt.close(fig)
            files.setdefault("Ratio passive / controlled (median, 5–95 % whiskers)", []).append(
                name
            )
    return files


def _side_by_side(summary: dict[str, Any], out: Path) -> dict[str, list[str]]:
    """Per group: the metrics of SIDE_BY_SIDE relative to the passive
    reference, every case a row, one panel per metric (median, 5–95 %)."""
    plt = _plt()
    files: dict[str, list[str]] = {}
    for g, meta in summary["groups"].items():
        rows = [
            c
            for c in summary["cases"]
            if c["group"] == g and c.get("relative_vs_reference") and c["name"] != meta["reference"]
        ]
        if not rows:
            continue
        # The panels of the metrics the run wrote (metrics.columns).
        shown = [m for m in SIDE_BY_SIDE if m in rows[0]["relative_vs_reference"]]
        if not shown:
            continue
        fig, axes = plt.subplots(
            1,
            len(shown),
            figsize=(3 * len(shown) + 2, 0.35 * len(rows) + 1.6),
            sharey=True,
            constrained_layout=True,
            squeeze=False,
        )
        axes = axes[0]
        y = np.arange(len(rows))
        for ax, m in zip(axes, shown):
            q = [c["relative_vs_reference"][m] for c in rows]
            med = np.array([v["median"] for v in q])
            lo, hi = np.array([v["p05"] for v in q]), np.array([v["p95"] for v in q])
            ax.errorbar(med, y, xerr=[med - lo, hi - med], fmt="o", ms=4, capsize=2)
            ax.axvline(1.0, color="0.4", lw=1)
            ax.set_xscale("log")
            ax.set_title(m, fontsize=9)
            ax.grid(True, axis="x", alpha=0.3, which="both")
        axes[0].set_yticks(y, [c["name"] for c in rows], fontsize=8)
        axes[0].invert_yaxis()
        fig.suptitle(
            f"{g}: case / {meta['reference']} per replicate (median, 5–95 %; < 1: better)",
            fontsize=10,
        )
        name = f"laws-{_slug(g)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("The cases side by side, relative to passive", []).append(name)
    return files


def _draw_confidence(ax: Any, rows: list[dict[str, Any]], objective: str) -> None:
    """Over a box plot (row i at y = i + 1): the mean ± 1.96 SE, and the 95 %
    order-statistic intervals of the 5 % and 95 % quantiles."""
    for i, c in enumerate(rows):
        q = c.get("confidence", {}).get(objective)
        if not q or not math.isfinite(q["mean"]):
            continue
        y = i + 1.3
        half = 1.96 * q["se"] if math.isfinite(q["se"]) else 0.0
        ax.errorbar(q["mean"], y, xerr=half, fmt="D", color="C3", ms=4, capsize=3,
                    label="mean ± 1.96 SE" if i == 0 else None)  # fmt: skip
        for key in ("p05", "p95"):
            lo, hi = q[key]["lo"], q[key]["hi"]
            if lo is not None and hi is not None:
                ax.plot([lo, hi], [y, y], color="C2", lw=3, solid_capstyle="butt",
                        label="95 % CI of the 5 %, 95 % quantiles" if i == 0 and key == "p05" else None)  # fmt: skip
    if rows:
        ax.legend(loc="lower right", fontsize=7)


def _heatmaps(cfg: Any, df: pd.DataFrame, objective: str, out: Path) -> dict[str, list[str]]:
    plt = _plt()
    from matplotlib.colors import LogNorm

    files: dict[str, list[str]] = {}
    for c in cfg.cases:
        grid = [a for a in c.axes if not a.is_random]
        if len(grid) < 2:
            continue
        kx, ky = grid[0].key, grid[1].key
        sub = df[df["case"] == c.name]
        if sub.empty:
            continue
        vals = sub[objective].where(sub["status"] == "ok")
        med = sub.assign(_v=vals).groupby([ky, kx])["_v"].median().unstack(kx)
        div = (sub["status"] != "ok").groupby([sub[ky], sub[kx]]).sum().unstack(kx)
        z = med.to_numpy(dtype=float)
        fig, ax = plt.subplots(figsize=(6.5, 5), constrained_layout=True)
        finite = z[np.isfinite(z) & (z > 0)]
        norm = (
            LogNorm(finite.min(), finite.max())
            if len(finite) and finite.min() < finite.max()
            else None
        )
        im = ax.imshow(z, origin="lower", aspect="auto", norm=norm, cmap="viridis")
        # At most ~12 labelled ticks an axis, slanted, so they do not overlap.
        sx = max(1, len(med.columns) // 12)
        sy = max(1, len(med.index) // 12)
        ax.set_xticks(
            range(0, len(med.columns), sx),
            [f"{v:.3g}" for v in med.columns[::sx]],
            rotation=45,
            ha="right",
            fontsize=7,
        )
        ax.set_yticks(
            range(0, len(med.index), sy), [f"{v:.3g}" for v in med.index[::sy]], fontsize=7
        )
        ax.set_xlabel(f"{kx} ({key_unit(kx, cfg.cases) or '1'})")
        ax.set_ylabel(f"{ky} ({key_unit(ky, cfg.cases) or '1'})")
        for i in range(z.shape[0]):
            for j in range(z.shape[1]):
                d = int(div.iloc[i, j]) if div is not None else 0
                txt = f"{z[i, j]:.3g}" if np.isfinite(z[i, j]) else "—"
                if d:
                    txt += f"\n{d} div."
                ax.text(j, i, txt, ha="center", va="center", fontsize=6, color="w")
        if np.isfinite(z).any():
            i, j = np.unravel_index(np.nanargmin(z), z.shape)
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="r", lw=2))
        unit = metric_units(cfg.cases).get(objective) or "1"
        fig.colorbar(im, ax=ax, label=f"median {objective} ({unit})")
        others = [a.key for a in grid[2:]]
        ax.set_title(
            f"{c.name}: median {objective} over replicates"
            + (f" (and over {', '.join(others)})" if others else ""),
            fontsize=9,
        )
        name = f"heatmap-{_slug(c.name)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("Objective over two swept gains", []).append(name)
    return files


def _group_frf(
    cfg: Any,
    names: list[str],
    freqs_range: tuple[float, float],
    points: int,
    infos: dict[str, CaseInfo],
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], str]:
    """Transmissibility per case: ``mrsweep.frf.frequency_response`` (one
    replicate, a settling horizon capped at FRF_MAX_HORIZON s). Returns the
    curves and a note on the amplitude used."""
    res = _restore_floats(json.loads(json.dumps(cfg.resolved, default=_json_default)))
    res["run"]["replications"] = 1
    res["run"].pop("record", None)
    res["run"].pop("chunk_size", None)
    res["case"] = [c for c in res["case"] if c["name"] in names]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MrsweepWarning)
            frame = frequency_response(
                res,
                freqs_range[0],
                freqs_range[1],
                points,
                window_periods=FRF_WINDOW_PERIODS,
                max_horizon=FRF_MAX_HORIZON,
            )
        curves = {}
        for n in names:
            sub = frame[frame["case"] == n].sort_values("freq_hz")
            tr = np.where(sub["status"] == "ok", sub["transmissibility"], np.nan)
            curves[n] = (sub["freq_hz"].to_numpy(dtype=float), np.asarray(tr, dtype=float))
        return curves, "mrsweep.frf (steady state; amplitude: the disturbance's, else 1 mm)"
    except Exception as exc:  # noqa: BLE001 - a report goes on without the curves
        warnings.warn(
            f"mrsweep.frf failed ({exc}); no transmissibility curves",
            MrsweepWarning,
            stacklevel=2,
        )
    freqs = np.geomspace(*freqs_range, points)
    return {n: (freqs, np.full(points, np.nan)) for n in names}, "mrsweep.frf failed"


def _transmissibility(
    cfg: Any,
    summary: dict[str, Any],
    out: Path,
    points: int = FRF_POINTS,
    f_range: tuple[float, float] = FRF_RANGE,
) -> dict[str, list[str]]:
    plt = _plt()
    infos = {c.name: c for c in _case_infos(cfg)}
    fine = np.geomspace(*f_range, 400)
    files: dict[str, list[str]] = {}
    for g in summary["groups"]:
        rows = [c for c in summary["cases"] if c["group"] == g and c["points"] == 1]
        # A force on the machine is not a base motion: its figures are the
        # force and zone figures instead.
        rows = [c for c in rows if not _has_force(infos[c["name"]].options)]
        if not rows:
            continue
        curves, how = _group_frf(cfg, [c["name"] for c in rows], f_range, points, infos)
        fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
        for i, c in enumerate(rows):
            info = infos[c["name"]]
            f, tr = curves[c["name"]]
            style = "-" if not info.passive else "--"
            (line,) = ax.plot(
                f,
                tr,
                style,
                marker="o",
                ms=2.5,
                lw=1.2,
                label=c["name"] + (" (idealised)" if info.idealised else ""),
                color=f"C{i % 10}",
            )
            if info.passive and info.model == "viscous":
                p = info.params
                lin = analytic_transmissibility(
                    fine,
                    p["plant.m1"],
                    p["plant.m2"],
                    p["plant.c1"],
                    p["plant.c2"],
                    p.get("plant.beta1", 0.0),
                    p.get("controller.command", 0.0),
                )
                ax.plot(
                    fine,
                    lin,
                    ":",
                    color=line.get_color(),
                    lw=1,
                    label=f"{c['name']}: linear analytic",
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axhline(1.0, color="0.5", lw=0.8)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("transmissibility z2_rms / z0_rms (1)")
        ax.set_title(
            f"{g} cases under harmonic base motion — {how}\n"
            "(markers: nonlinear model with its controller; dotted: linear analytic, passive)",
            fontsize=8,
        )
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        name = f"transmissibility-{_slug(g)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("Transmissibility against frequency", []).append(name)
    return files


# ------------------------------------------------------- forces on the machine

#: The metrics of the force and zone figures and table.
FORCE_METRICS = (
    "f1_rms",
    "f1_peak",
    "force_transmissibility",
    "v2_rms_iso10816",
    "iso10816_zone",
)
ZONE_LETTERS = "ABCD"


def _has_force(options: dict[str, str]) -> bool:
    return options.get("force.kind", "none") != "none"


def _zone_bounds(case: Any) -> list[float]:
    """The case's ISO 10816-3 zone boundaries A/B, B/C, C/D (mm/s)."""
    from mrsweep import _core

    group = int(case.params.get("metrics.iso10816_group", 2))
    support = case.options.get("metrics.iso10816_support", "flexible")
    return list(_core.ISO10816_ZONES[group - 1][_core.ISO10816_SUPPORTS.index(support)])


def _zone_letter(z: float) -> str:
    return ZONE_LETTERS[int(z) - 1] if math.isfinite(z) and 1 <= z <= 4 else "-"


def _machine_force_rows(
    cfg: Any, df: pd.DataFrame, summary: dict[str, Any]
) -> list[dict[str, Any]]:
    """Per case with a [force], at its reported point: the medians over the
    replicates of the force and zone metrics, the zone's letter and its
    boundaries."""
    by_name = {c.name: c for c in cfg.cases}
    rows = []
    for c in summary["cases"]:
        case = by_name[c["name"]]
        if not _has_force(case.options):
            continue
        fr = df[
            (df["case"] == c["name"])
            & (df["point_id"] == c["reported_point"])
            & (df["status"] == "ok")
        ]
        med = {m: float(fr[m].median()) if len(fr) and m in fr else math.nan for m in FORCE_METRICS}
        rows.append(
            {
                "name": c["name"],
                "group": c["group"],
                **med,
                # The zone of the median velocity (the median of zones may fall between two).
                "zone": _zone_letter(
                    1.0 + sum(med["v2_rms_iso10816"] * 1e3 >= b for b in _zone_bounds(case))
                ),
                "zone_bounds_mm_s": _zone_bounds(case),
            }
        )
    return rows


def _machine_force(
    cfg: Any, df: pd.DataFrame, summary: dict[str, Any], out: Path
) -> dict[str, list[str]]:
    rows = summary.get("machine_force") or _machine_force_rows(cfg, df, summary)
    if not rows:
        return {}
    plt = _plt()
    files: dict[str, list[str]] = {}
    written = set(df.columns)
    skipped: list[str] = summary.setdefault("skipped_panels", [])
    for g in dict.fromkeys(r["group"] for r in rows):
        rs = [r for r in rows if r["group"] == g]
        y = np.arange(len(rs))
        names = [r["name"] for r in rs]
        has = {m for m in FORCE_METRICS if m in written}
        # The force into the foundation (skipped without f1 in metrics.columns).
        if not {"f1_rms", "f1_peak"} <= has:
            skipped.append(f"{g}: the transmitted-force panel (f1_rms, f1_peak not computed)")
        else:
            files.update(_force_panel(plt, g, rs, names, y, out, files))
        # The machine's ISO 10816 velocity against its zones.
        if "v2_rms_iso10816" not in has:
            skipped.append(f"{g}: the ISO 10816 zone panel (v2_rms_iso10816 not computed)")
            continue
        fig, ax = plt.subplots(figsize=(8, 0.55 * len(rs) + 1.8), constrained_layout=True)
        v = [r["v2_rms_iso10816"] * 1e3 for r in rs]
        bounds = rs[0]["zone_bounds_mm_s"]
        top = max([*[x for x in v if math.isfinite(x)], bounds[-1]]) * 1.25
        edges = [0.0, *bounds, top]
        shades = ["#c7e9c0", "#fff7bc", "#fdd0a2", "#fcbba1"]
        for i in range(4):
            ax.axvspan(edges[i], edges[i + 1], color=shades[i], zorder=0)
            ax.text((edges[i] + edges[i + 1]) / 2, -0.75, ZONE_LETTERS[i], ha="center", fontsize=9)
        ax.barh(y, v, 0.5, color="C0", zorder=2)
        for i, r in enumerate(rs):
            ax.annotate(f"  {r['zone']}", (v[i], i), va="center", fontsize=9, zorder=3)
        ax.set_xlim(0, top)
        ax.set_ylim(len(rs) - 0.5, -1.1)
        ax.set_yticks(y, names, fontsize=8)
        ax.set_xlabel("machine velocity v2_rms_iso10816 (mm/s, r.m.s.); median over the replicates")
        ax.set_title(
            f"{g}: ISO 10816-3:2009 zone (boundaries {', '.join(f'{b:g}' for b in bounds)} mm/s)",
            fontsize=10,
        )
        name = f"zone-{_slug(g)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.setdefault("ISO 10816 zone of the machine", []).append(name)
    return files


def _force_panel(
    plt: Any,
    g: str,
    rs: list[dict[str, Any]],
    names: list[str],
    y: np.ndarray,
    out: Path,
    files: dict[str, list[str]],
) -> dict[str, list[str]]:
    """The force into the foundation, one bar pair per case of group ``g``."""
    fig, ax = plt.subplots(figsize=(8, 0.55 * len(rs) + 1.8), constrained_layout=True)
    ax.barh(y - 0.2, [r["f1_rms"] for r in rs], 0.4, label="f1_rms", color="C0")
    ax.barh(y + 0.2, [r["f1_peak"] for r in rs], 0.4, label="f1_peak", color="C1")
    for i, r in enumerate(rs):
        t = r["force_transmissibility"]
        if math.isfinite(t):
            ax.annotate(
                f"  T = {t:.3g} ({20 * math.log10(t):+.1f} dB)" if t > 0 else "  T = 0",
                (max(r["f1_rms"], r["f1_peak"]), i),
                va="center",
                fontsize=7,
            )
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("force into the foundation through element 1 (N); median over the replicates")
    ax.set_title(f"{g}: transmitted force (T: steady-state force transmissibility)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(True, axis="x", alpha=0.3)
    ax.margins(x=0.25)
    name = f"force-{_slug(g)}.png"
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    files.setdefault("Force into the foundation", []).append(name)
    return files


def _machine_force_table(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    lines = [
        "## Forces on the machine",
        "",
        (
            "Medians over the replicates at each case's reported point. f1: element 1's force "
            "into the foundation; T: its steady-state amplitude over the applied force's; zone: "
            "ISO 10816-3:2009 of the machine's 10-1000 Hz r.m.s. velocity."
        ),
        "",
        "| case | f1_rms (N) | f1_peak (N) | force transmissibility | v2_rms_iso10816 (mm/s) | zone |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['f1_rms']:.4g} | {r['f1_peak']:.4g} | "
            f"{r['force_transmissibility']:.4g} | {r['v2_rms_iso10816'] * 1e3:.3g} | {r['zone']} |"
        )
    return [*lines, ""]


# ---------------------------------------------------------------- entry points


def make_report(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    objective: str | None = None,
    figures: bool = True,
    frf: bool = True,
    frf_points: int = FRF_POINTS,
    frf_range: tuple[float, float] = FRF_RANGE,
    precision: float = PRECISION,
    allow_partial: bool = False,
) -> Path:
    """Write the report of the run in ``run_dir`` to ``out_dir`` (default
    ``run_dir/report``) and return ``out_dir``. ``frf_points`` frequencies in
    ``frf_range`` (Hz, log-spaced) make the transmissibility sweep. A run that
    is not complete is refused unless ``allow_partial``; then summary.md starts
    with "partial: N of M scenarios"."""
    from mrsweep import _core

    if objective is not None and objective not in _core.METRIC_NAMES:
        raise ConfigError(
            "--objective", f"must be one of {', '.join(_core.METRIC_NAMES)}, got {objective!r}"
        )
    if not (isinstance(precision, float | int) and 0 < precision < 1):
        raise ConfigError("--precision", f"must be in (0, 1), got {precision!r}")
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    check_dir_target(out, "-o")
    manifest, cfg, df = _load(run_dir, allow_partial)
    # The objective must be a column the run wrote (metrics.columns); by
    # default z2_abs_integral, or the run's first metric without it.
    objective = pick_objective(objective, [m for m in _core.METRIC_NAMES if m in df])
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(cfg, df, objective, precision)
    summary["machine_force"] = _machine_force_rows(cfg, df, summary)
    summary["run_status"] = manifest.get("status")
    n_done = df.attrs.get("scenarios", len(df))  # a Saltelli report pools only some rows
    if n_done < cfg.n_scenarios:
        summary["partial"] = (
            f"partial: {n_done} of {cfg.n_scenarios} scenarios (the run is "
            f"{manifest.get('status')!r}; every statistic is over the finished scenarios only)"
        )
    figs: dict[str, list[str]] = {}
    if figures:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MrsweepWarning)
            figs.update(_timeseries(cfg, df, summary, out))
            figs.update(_distributions(df, summary, objective, out))
            figs.update(_side_by_side(summary, out))
            figs.update(_heatmaps(cfg, df, objective, out))
            figs.update(_machine_force(cfg, df, summary, out))
            if frf:
                figs.update(_transmissibility(cfg, summary, out, frf_points, frf_range))
    summary["figures"] = [f for fs in figs.values() for f in fs]
    (out / "summary.json").write_text(
        json.dumps(summary, indent=2, default=_json_default), encoding="utf-8"
    )
    write_markdown(summary, out / "summary.md", figs)
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    raise TypeError(type(o))


def add_arguments(parser: Any) -> None:
    """Extra options of ``mrsweep report`` (the CLI calls this hook)."""
    parser.add_argument(
        "--no-frf", action="store_true", help="skip the harmonic sweep (transmissibility)"
    )
    parser.add_argument(
        "--precision", type=float, default=PRECISION, metavar="REL",
        help="relative standard error the 'replications needed' aims at (default 0.01)",
    )  # fmt: skip
    parser.add_argument(
        "--allow-partial",
        action="store_true",
        help="report an unfinished run (summary.md then starts with 'partial: N of M scenarios')",
    )


def main(args: Any) -> int:
    out = make_report(
        args.dir,
        getattr(args, "output", None),
        objective=getattr(args, "objective", None),
        frf=not getattr(args, "no_frf", False),
        precision=getattr(args, "precision", PRECISION),
        allow_partial=getattr(args, "allow_partial", False),
    )
    partial = json.loads((out / "summary.json").read_text(encoding="utf-8")).get("partial")
    if partial:
        print(partial)
    print(f"report: {out / 'summary.md'}")
    return 0
