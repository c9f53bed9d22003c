"""Sobol' indices: the Ishigami function on a design from ``mrsweep.expand`` (exact
indices known), divergence counted rather than dropped into NaN, layout checks,
and ``mrsweep sensitivity DIR`` on a real (small) run."""

from __future__ import annotations

import json
import math

import mrsweep
import numpy as np
import pytest
from mrsweep import expand, sensitivity, sweep
from mrsweep.cli import main

A, B = 7.0, 0.1
#: Exact indices of Ishigami (a = 7, b = 0.1): V = a²/8 + b π⁴/5 + b² π⁸/18 + 1/2.
_V = A**2 / 8 + B * math.pi**4 / 5 + B**2 * math.pi**8 / 18 + 0.5
_V1 = 0.5 * (1 + B * math.pi**4 / 5) ** 2
_V2 = A**2 / 8
_V13 = B**2 * math.pi**8 * (1 / 18 - 1 / 50)
S_EXACT = np.array([_V1 / _V, _V2 / _V, 0.0])
ST_EXACT = np.array([(_V1 + _V13) / _V, _V2 / _V, _V13 / _V])

KEYS = ["run.initial_state.z1", "run.initial_state.z2", "run.initial_state.v1"]  # x1, x2, x3


def ishigami(x1, x2, x3):
    return np.sin(x1) + A * np.sin(x2) ** 2 + B * x3**4 * np.sin(x1)


def ishigami_design(n: int, method: str = "saltelli"):
    top = {
        "run": {
            "seed": 11,
            "t_end": 0.1,
            "dt": 1e-4,
            "initial_state": {k.split(".")[-1]: {"uniform": [-math.pi, math.pi]} for k in KEYS},
        },
        "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5},
        "disturbance": {"kind": "harmonic", "amplitude": 1e-3, "freq_hz": 5.0},
        "design": {"method": method, "n": n},
    }
    df = expand(top)
    df["y"] = ishigami(*(df[k].to_numpy() for k in KEYS))
    return df


def test_exact_indices_are_the_published_ones():
    np.testing.assert_allclose(S_EXACT, [0.3139, 0.4424, 0.0], atol=1e-4)
    np.testing.assert_allclose(ST_EXACT, [0.5576, 0.4424, 0.2437], atol=1e-4)


def test_ishigami_indices_within_0_01_at_n_2_14():
    df = ishigami_design(2**14)
    assert len(df) == 2**14 * (3 + 2)
    res = sensitivity(df, KEYS, "y", n_resamples=100)
    s1, st = res.indices["S1"].to_numpy(), res.indices["ST"].to_numpy()
    # The bar is 0.01. Measured errors: S1 (1.2e-4, -1.8e-5, -2.5e-4),
    # ST (-3.0e-5, -2.3e-6, -7.3e-7): scrambled Sobol' rows beat iid sampling by far.
    assert np.max(np.abs(s1 - S_EXACT)) < 0.01
    assert np.max(np.abs(st - ST_EXACT)) < 0.01
    assert np.max(np.abs(np.r_[s1 - S_EXACT, st - ST_EXACT])) < 2.5e-3
    # The bootstrap intervals hold the truth and are narrow at this n.
    t = res.indices
    assert ((t["S1_lo"] <= S_EXACT + 0.002) & (S_EXACT - 0.002 <= t["S1_hi"])).all()
    assert ((t["ST_lo"] <= ST_EXACT + 0.002) & (ST_EXACT - 0.002 <= t["ST_hi"])).all()
    assert (t["S1_hi"] - t["S1_lo"]).max() < 0.05
    assert res.n_nonfinite == 0 and res.p_nonfinite == 0.0 and res.divergence is None


def test_divergence_is_counted_and_is_its_own_output():
    df = ishigami_design(2**10)
    x1 = df["run.initial_state.z1"].to_numpy()
    # "Diverges" whenever x1 > 2.5: P = (pi - 2.5) / (2 pi) = 0.1021, driven by x1 only.
    df.loc[x1 > 2.5, "y"] = np.nan
    res = sensitivity(df, KEYS, "y")
    assert res.n_nonfinite == int(np.sum(x1 > 2.5))
    assert res.p_nonfinite == pytest.approx((math.pi - 2.5) / (2 * math.pi), abs=0.005)
    lo, hi = res.p_nonfinite_ci
    assert lo < (math.pi - 2.5) / (2 * math.pi) < hi
    assert res.n_used < res.n_base
    assert np.isfinite(res.indices.to_numpy()).all()  # never NaN indices from NaN outputs
    # The indicator depends on x1 alone: its first-order and total index of x1 ~ 1.
    div = res.divergence
    assert div.loc["run.initial_state.z1", "ST"] == pytest.approx(1.0, abs=0.05)
    assert abs(div.loc["run.initial_state.z2", "ST"]) < 0.01
    d = res.to_dict()
    assert d["n_nonfinite"] == res.n_nonfinite and d["divergence_indices"] is not None
    json.dumps(d, allow_nan=False)


def test_status_column_marks_diverged_rows():
    df = ishigami_design(2**6)
    df["status"] = "ok"
    df.loc[5, "status"] = "diverged"
    res = sensitivity(df, KEYS, "y")
    assert res.n_nonfinite == 1 and res.n_used == res.n_base - 1


def test_layout_is_checked():
    df = ishigami_design(2**6)
    with pytest.raises(ValueError, match="not a Saltelli layout"):
        sensitivity(df.sample(frac=1.0, random_state=1), KEYS, "y")
    with pytest.raises(ValueError, match="multiple of d \\+ 2"):
        sensitivity(df.iloc[:-1], KEYS, "y")
    sobol = ishigami_design(2**6 * 5, method="lhs")
    with pytest.raises(ValueError, match="not a Saltelli layout"):
        sensitivity(sobol, KEYS, "y")
    with pytest.raises(KeyError):
        sensitivity(df, KEYS, "nope")


SMALL = """
[run]
name = "sens"
seed = 2
t_end = 0.5
dt = 2e-4
replications = 2

[plant]
m1 = {{ uniform = [45.0, 55.0] }}
m2 = 500.0
c1 = {{ lognormal = [2e6, 0.2] }}
c2 = 2e5
beta1 = 2e3

[damper]
beta_min = 200.0
beta_max = 2e4

[controller]
law = "passive"
command = {{ uniform = [500.0, 5000.0] }}

[disturbance]
kind = "harmonic"
amplitude = 1e-3
freq_hz = 15.0

[[case]]
name = "passive"

[[case]]
name = "skyhook"
controller = {{ law = "skyhook", c_sky = [1e4, 3e4] }}

[design]
method = "saltelli"
n = {n}
"""


def test_cli_sensitivity_on_a_run(tmp_path, capsys):
    path = tmp_path / "sens.toml"
    path.write_text(SMALL.format(n=32))
    out = sweep(path, output=tmp_path / "run", progress=False)
    js = tmp_path / "idx.json"
    png = tmp_path / "idx.png"
    args = ["sensitivity", str(out), "--metric", "z2_rms", "-o", str(js), "--plot", str(png)]
    assert main(args) == 0
    assert png.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "case 'passive'" in text and "controller.c_sky = 30000" in text
    res = json.loads(js.read_text())
    assert [(r["case"], r["grid_point"]) for r in res] == [
        ("passive", 0),
        ("skyhook", 0),
        ("skyhook", 1),
    ]
    # The passive case uses all three inputs; skyhook ignores controller.command.
    assert set(res[0]["indices"]) == {"controller.command", "plant.c1", "plant.m1"}
    assert set(res[1]["indices"]) == {"plant.c1", "plant.m1"}
    assert all(r["n_base"] == 32 and r["n_nonfinite"] == 0 for r in res)
    # Under a 15 Hz harmonic with a passive damper, the damping coefficient matters.
    assert res[0]["indices"]["controller.command"]["ST"] > 0.1
    # The same indices from mrsweep.sensitivity on the averaged table.
    df = mrsweep.read_results(out)
    cfg = mrsweep.load_config(path)
    p = df[df["case"] == "passive"].groupby("point_id", sort=True)
    frame = p[list(cfg.design.keys)].first()
    frame["y"] = p["z2_rms"].mean()
    direct = sensitivity(frame, list(cfg.design.keys), "y")
    assert direct.indices.loc["plant.c1", "ST"] == pytest.approx(
        res[0]["indices"]["plant.c1"]["ST"], rel=1e-12
    )


def test_cli_sensitivity_refuses_a_run_without_a_saltelli_design(tmp_path, capsys):
    path = tmp_path / "sens.toml"
    path.write_text(SMALL.format(n=8).replace('"saltelli"', '"sobol"'))
    out = sweep(path, output=tmp_path / "run", progress=False)
    assert main(["sensitivity", str(out)]) == 2
    assert "not a run of a Saltelli design" in capsys.readouterr().err
    assert main(["sensitivity", str(out), "--plot", "x.txt"]) == 2
    assert "--plot: must be a .png" in capsys.readouterr().err


def test_readme_snippet_runs(tmp_path, monkeypatch):
    """The README's sensitivity snippet runs as written against a shortened example."""
    import re
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "examples" / "sensitivity.toml").read_text()
    cfg = tomllib.loads(text)
    assert cfg["design"] == {"method": "saltelli", "n": 256, "scramble": True}
    short = text.replace("n = 256", "n = 8").replace("t_end = 5.0", "t_end = 0.2")
    (tmp_path / "examples").mkdir()
    (tmp_path / "examples" / "sensitivity.toml").write_text(short)
    monkeypatch.chdir(tmp_path)
    sweep("examples/sensitivity.toml", progress=False)
    readme = (root / "README.md").read_text()
    sec = readme.split("## Sensitivity and confidence", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```python\n(.*?)```", sec, flags=re.DOTALL)
    ns: dict = {}
    exec(compile(block, "README.md", "exec"), ns)  # noqa: S102 - the guide's own code
    assert ns["res"].n_base == 8 and len(ns["res"].indices) == 8
