"""Sobol' sensitivity indices: ``mrsweep.sensitivity`` and ``mrsweep sensitivity DIR``.

``sensitivity(df, inputs, output)`` takes any DataFrame whose rows are in the
Saltelli layout of SALib's Sobol' analysis (what ``[design] method =
"saltelli"`` and ``mrsweep.expand`` produce, see :mod:`mrsweep.design`): base
sample ``i`` owns rows ``i*(d+2) .. i*(d+2)+d+1``, namely A, then A with input
``j`` taken from B for each ``j``, then B. The layout is checked on the input
columns themselves, so a shuffled or foreign frame is refused rather than
analysed wrongly.

The estimators are SALib's (``SALib.analyze.sobol``, first order Saltelli
2010, total order Jansen 1999), and so are the confidence intervals: a
bootstrap over the base samples (``num_resamples``), reported as
``estimate ± z * sd`` of the resampled estimates. The bootstrap treats the base
samples as independent draws; on a scrambled Sobol' design the estimates are
far better than that (Ishigami at n = 2^14: errors below 3e-4 against
half-widths of about 0.015), so read the intervals as conservative.

Diverged and non-finite outputs
    A row whose output is not finite (or whose ``status`` column is not "ok")
    has no value; it is never passed on as NaN. Its whole base sample (the d + 2
    rows that share it) is dropped from the indices of the output, and the
    counts say so (``n_base``, ``n_used``, ``n_nonfinite``). Dropping conditions
    the indices on the inputs that do not diverge; when that is a large share,
    read the divergence output instead. The divergence is its own output:
    ``p_nonfinite`` (over the A and B rows, which are independent draws of the
    inputs) with a Clopper–Pearson interval, and, when it varies, the Sobol'
    indices of the divergence indicator: which inputs make a scenario diverge.

``mrsweep sensitivity DIR --metric M`` reads a finished run of a Saltelli
design: for every case and grid point it averages the metric over the
replicates of each design row (the common-random-numbers dimension; a row with
any diverged replicate has no mean and counts as non-finite, its divergence
output being the diverged fraction of its replicates) and prints the indices;
``-o FILE.json`` writes them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mrsweep.errors import ConfigError

if TYPE_CHECKING:  # pandas stays out of `import mrsweep` (the run path does not need it)
    import pandas as pd

CONFIDENCE = 0.95
N_RESAMPLES = 1000
SEED = 0x6D727353  # keyed bootstrap: the same indices every time


@dataclass
class SensitivityResult:
    """Indices of one output: a row per input (S1, S1_lo, S1_hi, ST, ST_lo, ST_hi)."""

    output: str
    inputs: list[str]
    indices: pd.DataFrame
    n_base: int
    n_used: int
    n_rows: int
    n_nonfinite: int
    p_nonfinite: float
    p_nonfinite_ci: tuple[float, float]
    confidence: float
    divergence: pd.DataFrame | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        def table(t: pd.DataFrame | None) -> dict[str, Any] | None:
            if t is None:
                return None
            return {k: {c: _num(v) for c, v in row.items()} for k, row in t.iterrows()}

        return {
            **self.meta,
            "output": self.output,
            "confidence": self.confidence,
            "n_base": self.n_base,
            "n_used": self.n_used,
            "n_rows": self.n_rows,
            "n_nonfinite": self.n_nonfinite,
            "p_nonfinite": self.p_nonfinite,
            "p_nonfinite_ci": list(self.p_nonfinite_ci),
            "indices": table(self.indices),
            "divergence_indices": table(self.divergence),
        }

    def __str__(self) -> str:
        pct = f"{self.confidence * 100:g} %"
        head = (
            f"{self.output}: {self.n_used} of {self.n_base} base samples used "
            f"({self.n_nonfinite} of {self.n_rows} rows non-finite or diverged; "
            f"P(diverged) = {self.p_nonfinite:.3g} [{self.p_nonfinite_ci[0]:.3g}, "
            f"{self.p_nonfinite_ci[1]:.3g}])"
        )
        lines = [head, _format(self.indices, pct)]
        if self.divergence is not None:
            lines += ["divergence indicator:", _format(self.divergence, pct)]
        return "\n".join(lines)


def _num(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _format(t: pd.DataFrame, pct: str) -> str:
    width = max([len(str(k)) for k in t.index] + [5])
    out = [f"  {'input':<{width}}  {'S1':>7}  [{pct} CI]          {'ST':>7}  [{pct} CI]"]
    for k, r in t.iterrows():
        out.append(
            f"  {k!s:<{width}}  {r.S1:7.4f}  [{r.S1_lo:7.4f}, {r.S1_hi:7.4f}]  "
            f"{r.ST:7.4f}  [{r.ST_lo:7.4f}, {r.ST_hi:7.4f}]"
        )
    return "\n".join(out)


def saltelli_blocks(x: np.ndarray) -> tuple[int, list[int]]:
    """Check the Saltelli layout of the input matrix (rows x inputs); return the base
    sample count and, per input, the row offset (1..d) of its AB block, so the
    inputs may be given in any order."""
    rows, d = x.shape
    if d < 1:
        raise ValueError("sensitivity needs at least one input")
    if rows == 0 or rows % (d + 2):
        raise ValueError(
            f"not a Saltelli layout: {rows} rows is not a multiple of d + 2 = {d + 2} ({d} inputs)"
        )
    n = rows // (d + 2)
    blocks = x.reshape(n, d + 2, d)
    a, b = blocks[:, 0], blocks[:, d + 1]
    same = lambda u, v: np.all((u == v) | (np.isnan(u) & np.isnan(v)), axis=0)
    offset: list[int | None] = [None] * d
    for j in range(1, d + 1):
        ab = blocks[:, j]
        as_a, as_b = same(ab, a), same(ab, b)
        # Input k owns block j if AB_j equals B in column k and A in every other one.
        owners = [
            k
            for k in range(d)
            if offset[k] is None and as_b[k] and all(as_a[i] for i in range(d) if i != k)
        ]
        if not owners:
            raise ValueError(
                f"not a Saltelli layout: rows {j}, {j + d + 2}, ... are not A with one input "
                "taken from B (per base sample the rows must be A, AB_1..AB_d, B: SALib's order)"
            )
        offset[owners[0]] = j
    return n, [int(o) for o in offset]  # type: ignore[arg-type]


def sensitivity(
    df: pd.DataFrame,
    inputs: Sequence[str],
    output: str,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = SEED,
) -> SensitivityResult:
    """First-order and total Sobol' indices of ``output`` with bootstrap intervals
    (see the module doc). ``df``: rows in the Saltelli layout, ``inputs`` in any
    order; a ``status`` column, if present, marks rows that are not "ok" as
    diverged; a ``diverged_fraction`` column, if present (rows that average
    replicates), is the divergence output instead of the 0/1 indicator."""
    inputs = list(inputs)
    for k in [*inputs, output]:
        if k not in df.columns:
            raise KeyError(f"no column {k!r} in the frame")
    x = df[inputs].to_numpy(dtype=np.float64)
    n, offset = saltelli_blocks(x)
    d = len(inputs)
    # Rows in SALib's order for these inputs: A, AB of each input in turn, B.
    order = (np.arange(n)[:, None] * (d + 2) + np.array([0, *offset, d + 1])).ravel()
    y = df[output].to_numpy(dtype=np.float64)[order]
    bad = ~np.isfinite(y)
    if "status" in df.columns:
        bad |= (df["status"] != "ok").to_numpy()[order]
    bad_blocks = bad.reshape(n, d + 2)
    keep = ~bad_blocks.any(axis=1)
    n_used = int(keep.sum())

    indices = _indices(
        y.reshape(n, d + 2)[keep].ravel(), inputs, n_used, confidence, n_resamples, seed
    )
    # Divergence over A and B: independent draws of the inputs.
    ab = bad_blocks[:, [0, d + 1]]
    k_bad, n_ab = int(ab.sum()), int(ab.size)
    p, ci = _proportion(k_bad, n_ab, confidence)
    indicator = bad.astype(np.float64)
    if "diverged_fraction" in df.columns:  # a row that averages replicates
        indicator = df["diverged_fraction"].to_numpy(dtype=np.float64)[order]
    divergence = None
    if np.ptp(indicator) > 0:
        divergence = _indices(indicator, inputs, n, confidence, n_resamples, seed)
    return SensitivityResult(
        output=output,
        inputs=inputs,
        indices=indices,
        n_base=n,
        n_used=n_used,
        n_rows=len(y),
        n_nonfinite=int(bad.sum()),
        p_nonfinite=p,
        p_nonfinite_ci=ci,
        confidence=confidence,
        divergence=divergence,
    )


def _proportion(k: int, n: int, confidence: float) -> tuple[float, tuple[float, float]]:
    from scipy.stats import binomtest

    if n == 0:
        return math.nan, (math.nan, math.nan)
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return k / n, (float(ci.low), float(ci.high))


def _indices(
    y: np.ndarray, inputs: list[str], n: int, confidence: float, n_resamples: int, seed: int
) -> pd.DataFrame:
    import pandas as pd

    cols = ["S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi"]
    if n < 2 or np.ptp(y) == 0:  # no base samples left, or no variance to apportion
        return pd.DataFrame(np.nan, index=pd.Index(inputs, name="input"), columns=cols)
    from SALib.analyze import sobol

    problem = {"num_vars": len(inputs), "names": inputs, "bounds": [[0.0, 1.0]] * len(inputs)}
    with np.errstate(all="ignore"):
        s = sobol.analyze(
            problem,
            np.ascontiguousarray(y),
            calc_second_order=False,
            num_resamples=n_resamples,
            conf_level=confidence,
            seed=seed,
        )
    s1, s1c, st, stc = (
        np.asarray(s[k], dtype=np.float64) for k in ("S1", "S1_conf", "ST", "ST_conf")
    )
    return pd.DataFrame(
        {
            "S1": s1,
            "S1_lo": s1 - s1c,
            "S1_hi": s1 + s1c,
            "ST": st,
            "ST_lo": st - stc,
            "ST_hi": st + stc,
        },
        index=pd.Index(inputs, name="input"),
    )


# ---------------------------------------------------------------- a run's indices


def run_sensitivity(
    run_dir: str | Path,
    metric: str,
    case: str | None = None,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
) -> list[SensitivityResult]:
    """Indices of ``metric`` for every case (or ``case``) and grid point of a run."""
    import warnings

    import pandas as pd

    from mrsweep.config import load_config
    from mrsweep.errors import MrsweepWarning
    from mrsweep.output import (
        METRIC_NAMES,
        pick_objective,
        read_manifest,
        read_results,
        written_metrics,
    )
    from mrsweep.report import _restore_floats

    if metric not in METRIC_NAMES:
        raise ConfigError("--metric", f"must be one of {', '.join(METRIC_NAMES)}, got {metric!r}")
    root = Path(run_dir)
    manifest = read_manifest(root)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        cfg = load_config(_restore_floats(manifest["config"]))
    if cfg.design is None or cfg.design.method != "saltelli":
        raise ConfigError(
            "DIR", f'{str(root)!r} is not a run of a Saltelli design ([design] method = "saltelli")'
        )
    names = [c.name for c in cfg.cases]
    if case is not None and case not in names:
        raise ConfigError("--case", f"no case {case!r} in the run (cases: {', '.join(names)})")
    pick_objective(metric, written_metrics(manifest), "--metric")
    keys = list(cfg.design.keys)
    df = read_results(root, columns=["case", "point_id", "replicate", "status", metric])
    n_design = cfg.design.n_rows
    out = []
    for c in cfg.cases:
        if case is not None and c.name != case:
            continue
        sub = df[df["case"] == c.name]
        if len(sub) != c.n_scenarios:
            raise ConfigError(
                "DIR",
                f"case {c.name!r} has {len(sub)} of {c.n_scenarios} scenarios (unfinished run?)",
            )
        used = [a.key for a in c.axes if a.design is not None]
        grid_point = sub["point_id"].to_numpy() // n_design
        for g in range(c.n_points // n_design):
            rows = sub[grid_point == g]
            ok = (rows["status"] == "ok").to_numpy()
            per_row = rows.assign(
                _ok=ok, _y=np.where(ok, rows[metric].to_numpy(dtype=np.float64), np.nan)
            ).groupby(rows["point_id"].to_numpy() % n_design, sort=True)
            # The inputs: the design's unit rows (the layout, whatever the marginals).
            frame = pd.DataFrame(cfg.design.unit, columns=keys)
            # Mean over the replicates: NaN (non-finite) if any replicate diverged.
            frame[metric] = per_row["_y"].mean().where(per_row["_ok"].all())
            frame["diverged_fraction"] = 1.0 - per_row["_ok"].mean()
            res = sensitivity(frame, keys, metric, confidence=confidence, n_resamples=n_resamples)
            res.indices = res.indices.loc[used]
            if res.divergence is not None:
                res.divergence = res.divergence.loc[used]
            swept = {
                a.key: float(a.values[(g // s) % len(a)]) for a, s in zip(c.grid_axes, c.strides)
            }
            res.meta = {
                "case": c.name,
                "grid_point": g,
                "swept": swept,
                "replications": cfg.replications,
            }
            out.append(res)
    return out


def add_arguments(parser: Any) -> None:
    """Options of ``mrsweep sensitivity`` (the CLI calls this hook)."""
    parser.add_argument("--case", metavar="NAME", help="only this case (default: every case)")
    parser.add_argument(
        "--confidence", type=float, default=CONFIDENCE, help="confidence level (default 0.95)"
    )
    parser.add_argument(
        "--plot", metavar="FILE.png", help="bar chart of S1 and ST per case (default: none)"
    )


def plot_indices(results: Sequence[SensitivityResult], path: Path) -> None:
    """One panel per result: S1 and ST per input with their intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(results), figsize=(4.5 * len(results), 0.4 * len(results[0].inputs) + 1.8),
        sharey=True, constrained_layout=True, squeeze=False,
    )  # fmt: skip
    for ax, r in zip(axes[0], results):
        t = r.indices.iloc[::-1]
        y = np.arange(len(t))
        for off, k, label in ((0.2, "S1", "first order S1"), (-0.2, "ST", "total ST")):
            err = np.vstack([t[k] - t[f"{k}_lo"], t[f"{k}_hi"] - t[k]])
            ax.barh(y + off, t[k], height=0.38, xerr=err, capsize=2, label=label)
        ax.set_yticks(y, list(t.index), fontsize=8)
        where = ", ".join(f"{k.split('.')[-1]} = {v:g}" for k, v in r.meta.get("swept", {}).items())
        ax.set_title(f"{r.meta.get('case', '')} {where}".strip(), fontsize=9)
        ax.set_xlabel(f"Sobol' index of {r.output} ({r.confidence * 100:g} % CI)")
        ax.set_xlim(left=min(0.0, ax.get_xlim()[0]))
        ax.grid(True, axis="x", alpha=0.3)
    axes[0][0].legend(loc="lower right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: Any) -> int:
    plot = getattr(args, "plot", None)
    if plot is not None and Path(plot).suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ConfigError("--plot", f"must be a .png (or .pdf, .svg) file, got {Path(plot).name!r}")
    results = run_sensitivity(
        args.dir, args.metric, case=args.case, confidence=getattr(args, "confidence", CONFIDENCE)
    )
    for r in results:
        where = ", ".join(f"{k} = {v:g}" for k, v in r.meta["swept"].items())
        print(f"case {r.meta['case']!r}" + (f" ({where})" if where else "") + f", {r}")
        print()
    if getattr(args, "output", None):
        path = Path(args.output)
        path.write_text(json.dumps([r.to_dict() for r in results], indent=2), encoding="utf-8")
        print(f"indices: {path}")
    if plot is not None and results:
        plot_indices(results, Path(plot))
        print(f"plot: {plot}")
    return 0
