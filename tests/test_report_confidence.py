"""``mrsweep report``'s confidence: summary.json's numbers recomputed from the Parquet
table by hand (mean, standard error, order statistics at binomial ranks summed with
math.comb, the planning formula), the paired ratio interval, and a [design] run."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from mrsweep.cli import main as cli_main
from mrsweep.report import make_report
from mrsweep.runner import read_results, sweep

pytestmark = pytest.mark.filterwarnings("ignore::mrsweep.errors.MrsweepWarning")

CONFIG = {
    "run": {"name": "conf", "seed": 8, "t_end": 0.5, "dt": 2e-4, "replications": 80},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "disturbance": {"kind": "uniform-random", "amplitude": 1e-3, "sample_hz": 10.0},
    "case": [
        {"name": "passive", "controller": {"law": "passive", "command": 2000.0}},
        {"name": "skyhook", "controller": {"law": "skyhook", "c_sky": 2e4}},
    ],
}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("conf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = sweep(CONFIG, output=root / "run", jobs=1, progress=False)
        rep = make_report(out, root / "rep", frf=False, precision=0.02)
    return read_results(out), json.loads((rep / "summary.json").read_text()), rep


def _ranks(n: int, p: float) -> tuple[int, int]:
    # Independent of mrsweep.stats: the binomial CDF by exact sums.
    cdf = np.cumsum([math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(n + 1)])
    lo = int(np.searchsorted(cdf, 0.025))  # smallest k with F(k) >= 0.025
    hi = int(np.searchsorted(cdf, 0.975)) + 1
    return lo, hi


def test_case_confidence_is_the_tables(report):
    df, summary, _ = report
    assert summary["precision"] == 0.02 and summary["confidence_level"] == 0.95
    for c in summary["cases"]:
        x = df.loc[(df["case"] == c["name"]) & (df["status"] == "ok"), "z2_abs_integral"]
        x = np.sort(x.to_numpy())
        q = c["confidence"]["z2_abs_integral"]
        n = len(x)
        assert q["n"] == n == 80
        assert q["mean"] == pytest.approx(x.mean(), rel=1e-12)
        assert q["se"] == pytest.approx(x.std(ddof=1) / math.sqrt(n), rel=1e-12)
        need = math.ceil((x.std(ddof=1) / (0.02 * x.mean())) ** 2)
        assert q["replications_needed"] == max(2, need)
        for key, p in (("p05", 0.05), ("p95", 0.95)):
            lo, hi = _ranks(n, p)
            assert q[key]["lo"] == (x[lo - 1] if lo >= 1 else None)
            assert q[key]["hi"] == (x[hi - 1] if hi <= n else None)
            assert q[key]["value"] == pytest.approx(np.quantile(x, p), rel=1e-12)


def test_paired_ratio_interval(report):
    df, summary, _ = report
    sky = next(c for c in summary["cases"] if c["name"] == "skyhook")
    r = sky["ratio_vs_reference_ci"]
    a = df[df["case"] == "passive"].set_index("replicate")["z2_abs_integral"]
    b = df[df["case"] == "skyhook"].set_index("replicate")["z2_abs_integral"]
    assert r["n"] == 80
    assert r["ratio_of_means"]["value"] == pytest.approx(a.mean() / b.mean(), rel=1e-12)
    assert r["median_ratio"]["value"] == pytest.approx(np.median(a / b), rel=1e-12)
    for k in ("ratio_of_means", "median_ratio"):
        assert r[k]["lo"] < r[k]["value"] < r[k]["hi"]
    # The reference's own ratio with itself is not reported.
    assert "ratio_vs_reference_ci" not in next(
        c for c in summary["cases"] if c["name"] == "passive"
    )


def test_markdown_and_figures_carry_it(report):
    _, summary, rep = report
    md = (rep / "summary.md").read_text()
    assert "How sure" in md and "replications for 2 %" in md
    assert "distribution-uniform-random.png" in summary["figures"]
    assert "ratio-uniform-random.png" in summary["figures"]


def test_design_run_reports_per_grid_point(tmp_path):
    cfg = json.loads(json.dumps(CONFIG))
    cfg["run"]["replications"] = 3
    cfg["plant"]["m2"] = {"lognormal": [500.0, 0.1]}
    cfg["design"] = {"method": "sobol", "n": 8}
    out = sweep(cfg, output=tmp_path / "run", jobs=1, progress=False)
    rep = make_report(out, tmp_path / "rep", frf=False, figures=False)
    s = json.loads((rep / "summary.json").read_text())
    assert s["design_rows"] == 8
    for c in s["cases"]:
        q = c["confidence"]["z2_abs_integral"]
        assert c["points"] == 1 and q["n"] == 24  # 8 design rows x 3 replicates
        assert q["replications_needed"] == math.ceil(q["samples_needed"] / 8)
    sky = next(c for c in s["cases"] if c["name"] == "skyhook")
    assert sky["ratio_vs_reference_ci"]["n"] == 24


def test_bad_precision_is_a_usage_error(tmp_path, capsys):
    out = sweep(
        {**CONFIG, "run": {**CONFIG["run"], "replications": 2}},
        output=tmp_path / "run",
        progress=False,
    )
    assert cli_main(["report", str(out), "--precision", "0", "--no-frf"]) == 2
    assert "--precision" in capsys.readouterr().err


def test_saltelli_run_pools_only_the_a_and_b_rows(tmp_path):
    cfg = json.loads(json.dumps(CONFIG))
    cfg["run"]["replications"] = 2
    cfg["plant"]["m2"] = {"uniform": [450.0, 550.0]}
    cfg["design"] = {"method": "saltelli", "n": 4}  # d = 1: rows A, AB, B per base sample
    out = sweep(cfg, output=tmp_path / "run", jobs=1, progress=False)
    rep = make_report(out, tmp_path / "rep", frf=False, figures=False)
    s = json.loads((rep / "summary.json").read_text())
    assert s["scenarios"] == 2 * 4 * 3 * 2 and s["design_rows"] == 8
    df = read_results(out)
    for c in s["cases"]:
        q = c["confidence"]["z2_abs_integral"]
        sub = df[(df["case"] == c["name"]) & (df["point_id"] % 3 != 1)]  # not the AB rows
        assert q["n"] == 16
        assert q["mean"] == pytest.approx(sub["z2_abs_integral"].mean(), rel=1e-12)
