"""Frequency response (``mrsweep frf``, issue 6): the steady-state
transmissibility of the linear passive mount matches the analytic two-mass
curve within 5e-6 at every frequency; the metric window holds whole periods;
controlled and nonlinear cases run through the same sweep; the CLI writes
frf.parquet and frf.png."""

from __future__ import annotations

import copy
import math

import mrsweep
import numpy as np
import pandas as pd
import pytest
from mrsweep import frf
from mrsweep.cli import main as cli_main

LINEAR = {
    "run": {"name": "frf-test", "t_end": 1.0, "dt": 2e-4},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3, "contact": "bilateral"},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "passive", "command": 2000.0},
    "disturbance": {"kind": "harmonic", "amplitude": 1e-3, "freq_hz": 10.0},
}


def test_linear_passive_matches_analytic_within_half_a_percent():
    df = frf.frequency_response(LINEAR, 1.0, 60.0, 14, jobs=1)
    assert list(df.columns[:5]) == ["case", "freq_hz", "transmissibility", "analytic", "status"]
    assert len(df) == 14 and (df["status"] == "ok").all()
    rel = (df["transmissibility"] / df["analytic"] - 1.0).abs()
    assert rel.max() < 5e-6, df.assign(rel=rel)  # measured 6.7e-7
    # Both resonances are in range and the curve really varies.
    assert df["transmissibility"].max() > 3.0 and df["transmissibility"].min() < 0.01
    # The analytic curve is the textbook one: unity at low frequency.
    assert frf.analytic_transmissibility(1e-4, 50.0, 500.0, 2e6, 2e5, 2e3, 2000.0) == pytest.approx(
        1.0, rel=1e-8
    )  # measured 1.1e-9 (the curve's own slope at 1e-4 Hz)


def test_window_holds_whole_periods_and_skips_the_transient():
    ((cfg, info),) = frf.plan(LINEAR, 1.0, 60.0, 14)
    run = cfg.resolved["run"]
    dt = run["dt"]
    window = run["t_end"] - run["t_start_metrics"] + dt
    assert window == pytest.approx(info["window_s"], rel=1e-12)
    cycles = np.asarray(info["freq_hz"]) * info["window_s"]
    assert np.allclose(cycles, np.rint(cycles), atol=1e-9) and cycles.min() >= frf.WINDOW_PERIODS
    # The slowest mode decays to 1e-4 before the window opens.
    assert math.exp(-info["sigma"] * info["settle_s"]) <= 1.0001e-4
    # Rounded frequencies stay within half a bin of the geometric axis.
    assert np.all(
        np.abs(np.asarray(info["freq_hz"]) - info["geom_hz"]) <= 0.5 / info["window_s"] + 1e-12
    )


def test_unilateral_small_amplitude_stays_linear():
    cfg = copy.deepcopy(LINEAR)
    cfg["plant"]["contact"] = "unilateral"  # 1 mm never lifts m2 (delta2 = 24.5 mm)
    df = frf.frequency_response(cfg, 2.0, 40.0, 6, jobs=1)
    rel = (df["transmissibility"] / df["analytic"] - 1.0).abs()
    assert rel.max() < 5e-3


def test_controlled_and_nonlinear_cases(tmp_path):
    cfg = copy.deepcopy(LINEAR)
    cfg["case"] = [
        {"name": "passive"},
        {"name": "skyhook", "controller": {"law": "skyhook", "c_sky": 1e4}},
        {
            "name": "bouc-wen",
            "damper": {"model": "bouc-wen"},
            "controller": {"law": "passive", "command": 1.0},
        },
    ]
    df = frf.frequency_response(cfg, 2.0, 40.0, 5, output=tmp_path, jobs=1, settle=2.0)
    assert set(df["case"]) == {"passive", "skyhook", "bouc-wen"}
    assert (df["status"] == "ok").all()
    assert df.loc[df["case"] != "passive", "analytic"].isna().all()
    assert df.loc[df["case"] == "passive", "analytic"].notna().all()
    back = pd.read_parquet(tmp_path / "frf.parquet")
    pd.testing.assert_frame_equal(back, df, check_like=False)
    assert (tmp_path / "frf.png").stat().st_size > 10_000
    # Each case went through the sweep engine.
    assert len(list((tmp_path / "sweep").glob("*/manifest.json"))) == 3


def _toml(d: dict) -> str:
    lines = []

    def val(v):
        if isinstance(v, str):
            return f'"{v}"'
        return repr(float(v)) if isinstance(v, float) else repr(v)

    for sec, body in d.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {val(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


def test_cli(tmp_path, capsys):
    path = tmp_path / "mount.toml"
    path.write_text(_toml(LINEAR))
    out = tmp_path / "frf"
    code = cli_main(
        [
            "frf",
            str(path),
            "--f-min",
            "2",
            "--f-max",
            "40",
            "--points",
            "4",
            "-o",
            str(out),
            "--no-progress",
            "-j",
            "1",
        ]
    )
    assert code == 0
    df = pd.read_parquet(out / "frf.parquet")
    assert len(df) == 4 and df["analytic"].notna().all()
    assert (out / "frf.png").is_file()
    assert "peak" in capsys.readouterr().out
    # Bad axis arguments are usage errors (exit 2), nothing written.
    bad = tmp_path / "bad"
    assert (
        cli_main(
            ["frf", str(path), "--f-min", "0", "--f-max", "40", "--points", "4", "-o", str(bad)]
        )
        == 2
    )
    assert (
        cli_main(
            ["frf", str(path), "--f-min", "50", "--f-max", "40", "--points", "4", "-o", str(bad)]
        )
        == 2
    )
    assert not bad.exists()


def test_bad_arguments_name_the_option():
    with pytest.raises(mrsweep.ConfigError, match="--points"):
        frf.frequency_response(LINEAR, 1.0, 10.0, 0)
    with pytest.raises(mrsweep.ConfigError, match="--f-max"):
        frf.frequency_response(LINEAR, 10.0, 1.0, 3)
    swept = copy.deepcopy(LINEAR)
    swept["run"]["dt"] = [1e-4, 2e-4]
    with pytest.raises(mrsweep.ConfigError, match="run.dt"):
        frf.frequency_response(swept, 1.0, 10.0, 3)


def test_one_replicate_unless_inputs_are_random(tmp_path):
    """Harmonic replicates are identical without random inputs: run one."""
    plain = copy.deepcopy(LINEAR)
    plain["run"]["replications"] = 5
    plain["disturbance"]["phase"] = "random"  # replaced by the frf's phase 0
    ((cfg, info),) = frf.plan(plain, 2.0, 40.0, 3)
    assert cfg.replications == 1 and cfg.n_scenarios == 3 and info["replications"] == 1
    df = frf.frequency_response(plain, 2.0, 40.0, 3, output=tmp_path / "plain", jobs=1)
    assert len(df) == 3 and "replicate" not in df.columns
    (run_dir,) = (tmp_path / "plain" / "sweep").iterdir()
    table = mrsweep.read_results(run_dir)
    assert len(table) == 3 and set(table["replicate"]) == {0}

    # Random inputs make replicates differ: they are kept.
    drawn = copy.deepcopy(plain)
    drawn["plant"]["m2"] = {"uniform": [450.0, 550.0]}
    noisy = copy.deepcopy(plain)
    noisy["case"] = [
        {"name": "passive"},
        {
            "name": "pid-noise",
            "controller": {"law": "pid", "kp": 1e5, "sensor_noise_rms": [0.0, 1e-5]},
        },
    ]
    ((cfg, info),) = frf.plan(drawn, 2.0, 40.0, 3)
    assert cfg.replications == 5 and cfg.n_scenarios == 15
    (p_passive, _), (p_noise, _) = frf.plan(noisy, 2.0, 40.0, 3)
    assert p_passive.replications == 1  # per case: the passive one has no noise
    assert p_noise.replications == 5 and p_noise.n_scenarios == 2 * 3 * 5
