"""``mrsweep report``: files exist and their numbers are the Parquet table's."""

from __future__ import annotations

import json
import math
import re
import warnings

import mrsweep
import numpy as np
import pandas as pd
import pytest
from mrsweep.cli import main as cli_main
from mrsweep.errors import ConfigError
from mrsweep.report import _case_infos, _group_frf, analytic_transmissibility, make_report
from mrsweep.runner import read_results, sweep

DIST = {"kind": "uniform-random", "amplitude": 1e-3, "sample_hz": 10.0}
CONFIG = {
    "run": {"name": "mini", "seed": 3, "t_end": 1.0, "dt": 2e-4, "replications": 10},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "passive", "command": 2000.0},
    "disturbance": DIST,
    "case": [
        {"name": "passive", "controller": {"law": "passive", "command": 2000.0}},
        {"name": "passive-max", "controller": {"law": "passive", "command": 2e4}},
        {
            "name": "pid-ideal-actuator",
            "damper": {"beta_min": -math.inf, "beta_max": math.inf},
            "controller": {"law": "pid", "kp": 1e5, "ki": -1e7, "kd": 2e4},
        },
        {"name": "skyhook", "controller": {"law": "skyhook", "variant": "on-off", "c_sky": 2e4}},
        {
            "name": "pid-gains",
            "controller": {"law": "pid", "kp": [1e5, 1e6, 1e7], "ki": [0.0, -1e7]},
        },
        {
            "name": "bln-passive",
            "controller": {"law": "passive", "command": 2000.0},
            "disturbance": {"kind": "band-limited-noise", "rms": 3e-4, "f_lo": 0.5, "f_hi": 40.0},
        },
        {
            "name": "bln-skyhook",
            "controller": {"law": "skyhook", "variant": "continuous", "c_sky": 2e4},
            "disturbance": {"kind": "band-limited-noise", "rms": 3e-4, "f_lo": 0.5, "f_hi": 40.0},
        },
    ],
}
SINGLE = ["passive", "passive-max", "pid-ideal-actuator", "skyhook", "bln-passive", "bln-skyhook"]
pytestmark = pytest.mark.filterwarnings("ignore::mrsweep.errors.MrsweepWarning")
REFERENCE = {
    c: ("bln-passive" if c.startswith("bln-") else "passive") for c in SINGLE + ["pid-gains"]
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = sweep(CONFIG, output=root / "run", jobs=2, progress=False)
        rep = make_report(out, root / "rep", frf_points=3, frf_range=(2.0, 20.0))
    return out, rep


def q(x):
    x = pd.Series(x).dropna()
    return x.quantile(0.5), x.quantile(0.05), x.quantile(0.95)


def ratio(df, ref, case, point=0):
    a = df[(df.case == ref) & (df.status == "ok")].set_index("replicate")["z2_abs_integral"]
    b = df[(df.case == case) & (df.point_id == point) & (df.status == "ok")].set_index("replicate")[
        "z2_abs_integral"
    ]
    j = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner")
    return j["a"] / j["b"]


def md_rows(text):
    rows = {}
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| case") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0].split(" (")[0]] = cells
    return rows


def band(cell):
    m = re.fullmatch(r"(\S+) \[(\S+), (\S+)\]", cell)
    assert m, cell
    return tuple(float(v) for v in m.groups())


def test_files_exist(run):
    _, rep = run
    names = {p.name for p in rep.iterdir()}
    for c in SINGLE + ["pid-gains"]:
        assert f"timeseries-{c}.png" in names
    for g in ("uniform-random", "band-limited-noise"):
        for kind in ("timeseries", "distribution", "ratio", "transmissibility"):
            assert f"{kind}-{g}.png" in names
    assert "heatmap-pid-gains.png" in names
    assert {"summary.md", "summary.json"} <= names
    for p in rep.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    summary = json.loads((rep / "summary.json").read_text())
    assert set(summary["figures"]) == {p.name for p in rep.glob("*.png")}
    md = (rep / "summary.md").read_text()
    for f in summary["figures"]:
        assert f"]({f})" in md


def test_summary_json_equals_the_parquet_table(run):
    out, rep = run
    df = pd.read_parquet(out / "scenarios")
    s = json.loads((rep / "summary.json").read_text())
    assert s["scenarios"] == len(df) == mrsweep.load_config(CONFIG).n_scenarios
    by = {c["name"]: c for c in s["cases"]}
    assert set(by) == set(SINGLE) | {"pid-gains"}
    for name in SINGLE:
        c, sub = by[name], df[df.case == name]
        ok = sub[sub.status == "ok"]
        assert (c["count"], c["ok"], c["diverged"]) == (
            len(sub),
            len(ok),
            int((sub.status == "diverged").sum()),
        )
        for metric in ("z2_abs_integral", "z2_peak"):
            med, p05, p95 = q(ok[metric])
            assert c[metric]["median"] == pytest.approx(med, rel=1e-12)
            assert c[metric]["p05"] == pytest.approx(p05, rel=1e-12)
            assert c[metric]["p95"] == pytest.approx(p95, rel=1e-12)
        r = ratio(df, REFERENCE[name], name)
        med, p05, p95 = q(r)
        assert c["reference"] == REFERENCE[name]
        assert c["ratio_vs_reference"]["n"] == len(r)
        assert c["ratio_vs_reference"]["median"] == pytest.approx(med, rel=1e-12)
        assert c["ratio_vs_reference"]["p05"] == pytest.approx(p05, rel=1e-12)
        assert c["ratio_vs_reference"]["p95"] == pytest.approx(p95, rel=1e-12)
    assert by["passive"]["ratio_vs_reference"]["median"] == 1.0
    # Best passive of the uniform group: the lower median of the two passive cases.
    meds = {n: df[(df.case == n)]["z2_abs_integral"].median() for n in ("passive", "passive-max")}
    assert by["skyhook"]["best_passive"] == min(meds, key=meds.get)
    rb = ratio(df, by["skyhook"]["best_passive"], "skyhook")
    assert by["skyhook"]["ratio_vs_best_passive"]["median"] == pytest.approx(rb.median(), rel=1e-12)
    assert by["pid-ideal-actuator"]["idealised"] and not by["pid-gains"]["idealised"]


def test_the_cases_side_by_side_are_the_parquet_tables_ratios(run):
    """Every metric of the side-by-side table: case / passive per replicate,
    median and 5-95 %, recomputed from the table; the figure is drawn."""
    out, rep = run
    df = read_results(out)
    s = json.loads((rep / "summary.json").read_text())
    ok = df[df.status == "ok"]
    for c in s["cases"]:
        if c["points"] > 1:
            continue
        for label, other in (("reference", c["reference"]), ("best_passive", c["best_passive"])):
            for m in ("z2_abs_integral", "a2_rms", "stroke2_peak", "f2_peak"):
                a = ok[ok.case == other].set_index("replicate")[m]
                b = ok[ok.case == c["name"]].set_index("replicate")[m]
                j = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner")
                med, lo, hi = q(j["b"] / j["a"])
                got = c[f"relative_vs_{label}"][m]
                assert got["median"] == pytest.approx(med, rel=1e-12), (c["name"], m)
                assert (got["p05"], got["p95"]) == pytest.approx((lo, hi), rel=1e-12)
    assert (rep / "laws-uniform-random.png").stat().st_size > 0
    md = (rep / "summary.md").read_text()
    assert "| case | z2_abs_integral vs `passive` | vs `passive-max` | a2_rms" in md


def test_swept_case_is_reported_at_its_best_point(run):
    out, rep = run
    df = read_results(out)
    s = json.loads((rep / "summary.json").read_text())
    c = next(c for c in s["cases"] if c["name"] == "pid-gains")
    sub = df[(df.case == "pid-gains") & (df.status == "ok")]
    med = sub.groupby("point_id")["z2_abs_integral"].median()
    assert c["points"] == 6 and len(c["grid"]) == 6
    assert c["reported_point"] == int(med.idxmin())
    assert c["z2_abs_integral"]["median"] == pytest.approx(med.min(), rel=1e-12)
    best = sub[sub.point_id == med.idxmin()].iloc[0]
    assert c["swept"] == {
        "controller.kp": best["controller.kp"],
        "controller.ki": best["controller.ki"],
    }
    r = ratio(df, "passive", "pid-gains", c["reported_point"])
    assert c["ratio_vs_reference"]["median"] == pytest.approx(r.median(), rel=1e-12)


def test_summary_md_numbers_equal_the_parquet_table(run):
    out, rep = run
    df = pd.read_parquet(out / "scenarios")
    rows = md_rows((rep / "summary.md").read_text())
    for name in SINGLE:
        cells = rows[name]
        sub = df[df.case == name]
        ok = sub[sub.status == "ok"]
        assert [int(x) for x in cells[3:6]] == [len(sub), len(ok), int((sub.status != "ok").sum())]
        for cell, series in (
            (cells[6], ok["z2_abs_integral"] * 1e3),  # summary.md in mm·s and mm
            (cells[7], ok["z2_peak"] * 1e3),
            (cells[8], ratio(df, REFERENCE[name], name)),
        ):
            np.testing.assert_allclose(band(cell), q(series), rtol=5e-4)
    assert "idealised" in rows["pid-ideal-actuator"][2]
    # The study's headline (2.94 -> 0.1062, 27.7x) belongs to examples/paper.toml only.
    assert "27.7x" not in (rep / "summary.md").read_text()


def test_time_history_replays_the_reported_scenario(run, tmp_path, monkeypatch):
    # The report's time histories are re-simulated: record which scenario each
    # one replays and check it is replicate 0 of the case's reported grid
    # point, and that the replay reproduces that row of the table.
    out, rep = run
    df = read_results(out)
    from mrsweep import simulation

    replayed = []
    real = simulation.simulate

    def spy(cfg, scenario=0, every=1, **kw):
        res = real(cfg, scenario, every=every, **kw)
        replayed.append((scenario, res))
        return res

    monkeypatch.setattr(simulation, "simulate", spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        make_report(out, tmp_path / "rep", frf=False)
    summary = json.loads((rep / "summary.json").read_text())
    want = {}
    for c in summary["cases"]:
        sel = df[
            (df.case == c["name"]) & (df.point_id == c["reported_point"]) & (df.replicate == 0)
        ]
        want[c["name"]] = int(sel["scenario_id"].iloc[0])
    assert sorted(k for k, _ in replayed) == sorted(want.values())
    for k, res in replayed:
        row = df[df.scenario_id == k].iloc[0]
        assert row["replicate"] == 0
        for name in ("z2_abs_integral", "z2_peak", "cmd_mean"):
            assert res.metrics[name] == row[name] or (
                math.isnan(res.metrics[name]) and math.isnan(row[name])
            ), (k, name)


def test_report_frf_matches_the_linear_analytic_curve():
    cfg_dict = {
        **CONFIG,
        "case": [CONFIG["case"][0]],
        "plant": {**CONFIG["plant"], "contact": "bilateral"},
    }
    cfg = mrsweep.load_config(cfg_dict)
    info = _case_infos(cfg)[0]
    curves, _ = _group_frf(cfg, [info.name], (1.5, 12.0), 3, {info.name: info})
    f, got = curves[info.name]
    want = analytic_transmissibility(f, 50.0, 500.0, 2e6, 2e5, 2e3, 2000.0)
    # The report's curves are mrsweep.frf's steady state (its settling horizon
    # capped at FRF_MAX_HORIZON): measured 5.6e-7, 5.5e-7, 5.3e-7 at 1.5, 4.2, 12 Hz.
    assert np.all(np.abs(got / want - 1.0) < 5e-6)


def test_cli_report(run, tmp_path, capsys):
    out, _ = run
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli_main(["report", str(out), "-o", str(tmp_path / "r"), "--no-frf"])
    assert code == 0
    assert (tmp_path / "r" / "summary.md").is_file()
    assert not list((tmp_path / "r").glob("transmissibility-*.png"))


def test_not_a_run_directory(tmp_path):
    with pytest.raises(ConfigError):
        make_report(tmp_path)
    assert cli_main(["report", str(tmp_path)]) == 2
