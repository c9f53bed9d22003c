"""Forces on the machine and the standards' metrics through the whole
pipeline: the ``[force]`` and ``[metrics]`` sections (config, errors,
recorded files), the metric table and Arrow metadata, and examples/pump.toml
with its report figures."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import mrsweep
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from mrsweep import _core
from mrsweep.errors import ConfigError, MissingKeyError
from mrsweep.output import METRIC_DEFINITIONS, METRIC_UNITS
from mrsweep.report import make_report

ROOT = Path(__file__).resolve().parents[1]
BASE = {
    "run": {"name": "force", "t_end": 4.0, "dt": 1e-4, "t_start_metrics": 3.0},
    "plant": {
        "m1": 50.0,
        "m2": 500.0,
        "c1": 2e6,
        "c2": 2e5,
        "beta1": 2e3,
        "contact": "bilateral",
    },
    "damper": {"beta_min": 0.0, "beta_max": 2e4},
    "controller": {"law": "passive", "command": 5e3},
    "disturbance": {"kind": "harmonic", "amplitude": 0.0, "freq_hz": 1.0},
}
F_HZ, AMP = 7.0, 150.0


def _with(**sections: dict) -> dict:
    return {**BASE, **sections}


def test_a_config_without_force_or_metrics_resolves_without_them() -> None:
    cfg = mrsweep.load_config(ROOT / "examples" / "quick.toml")
    case = cfg.resolved["case"][0]
    assert set(case) == {"name", "plant", "damper", "controller", "disturbance"}
    # PIN: quick.toml's hash (the resolved config is what it was before the
    # optional sections existed).
    assert cfg.hash == "5f3cd674ffe8d1143a9fe178627cfde6e8ef4049cbd6d020836ee13c34051bca"
    forced = mrsweep.load_config(
        _with(force={"kind": "harmonic", "amplitude": AMP, "freq_hz": F_HZ})
    )
    assert forced.resolved["case"][0]["force"]["kind"] == "harmonic"
    assert "metrics" not in forced.resolved["case"][0]


@pytest.mark.parametrize(
    ("force", "key", "cls"),
    [
        ({"kind": "spin"}, "force.kind", ConfigError),
        ({"kind": "unbalance", "f_start": 0.0, "f_end": 10.0}, "force.me", ConfigError),
        ({"kind": "unbalance", "me": -1.0, "f_start": 0.0, "f_end": 10.0}, "force.me", ConfigError),
        ({"kind": "harmonic", "amplitude": 1.0, "freq_hz": 0.0}, "force.freq_hz", ConfigError),
        (
            {"kind": "harmonic", "amplitude": 1.0, "freq_hz": 3.0, "phase": "any"},
            "force.phase",
            ConfigError,
        ),
        ({"kind": "harmonic", "amplitude": 1.0, "freq_hz": 3.0, "fq": 1}, "force.fq", ConfigError),
        ({"kind": "recorded"}, "force.path", MissingKeyError),
    ],
)
def test_force_errors_name_the_key(force, key, cls) -> None:
    with pytest.raises(cls) as e:
        mrsweep.load_config(_with(force=force))
    assert e.value.key == key, e.value


def test_a_random_phase_is_drawn_per_replicate() -> None:
    force = {"kind": "unbalance", "me": 0.02, "f_start": 5.0, "f_end": 9.0, "ramp": 2.0}
    cfg = mrsweep.load_config(
        _with(run={**BASE["run"], "replications": 2}, force={**force, "phase": "random"})
    )
    a, b = (mrsweep.simulate(cfg, scenario=k).metrics for k in (0, 1))
    # Another phase, another run-up transient; the same steady state
    # (measured: 4.4e-7 apart, the transient's remnant after 1 s of hold).
    assert a["f1_peak"] != b["f1_peak"]
    assert a["force_transmissibility"] == pytest.approx(b["force_transmissibility"], rel=4.4e-6)


def test_a_force_too_fast_for_dt_is_warned() -> None:
    cfg = mrsweep.load_config(
        _with(force={"kind": "harmonic", "amplitude": 1.0, "freq_hz": 2000.0}),
    )
    assert any("force frequency 2000 Hz gets only 5 steps" in w for w in cfg.warnings)
    quiet = mrsweep.load_config(_with(force={"kind": "harmonic", "amplitude": 1.0, "freq_hz": 9.0}))
    assert not quiet.warnings


def test_standards_off_skips_the_filtered_metrics() -> None:
    force = {"kind": "harmonic", "amplitude": AMP, "freq_hz": F_HZ}
    on = mrsweep.simulate(_with(force=force)).metrics
    off = mrsweep.simulate(_with(force=force, metrics={"standards": "off"})).metrics
    assert math.isnan(off["a2_wk_rms"]) and math.isnan(off["iso10816_zone"])
    assert off["f1_rms"] == on["f1_rms"] and off["z2_rms"] == on["z2_rms"]
    assert off["force_transmissibility"] == on["force_transmissibility"]


def test_metrics_errors_name_the_key() -> None:
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(_with(metrics={"iso10816_group": 3}))
    assert e.value.key == "metrics.iso10816_group"
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(_with(metrics={"iso10816_band": "1-100"}))
    assert e.value.key == "metrics.iso10816_band"


def test_a_bad_force_exits_2_and_writes_nothing(tmp_path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text((ROOT / "examples" / "pump.toml").read_text().replace("me = 0.05", "me = -0.05"))
    r = subprocess.run(
        [sys.executable, "-m", "mrsweep.cli", "run", str(cfg), "-o", str(tmp_path / "out")],
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "force.me" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_recorded_force_reproduces_the_harmonic_force(tmp_path, suffix) -> None:
    t = np.arange(0.0, 4.5, 5e-4)  # 2 kHz, 286 samples per period
    frame = pd.DataFrame({"t": t, "f": AMP * np.sin(2 * np.pi * F_HZ * t)})
    path = tmp_path / f"force{suffix}"
    frame.to_csv(path, index=False) if suffix == ".csv" else frame.to_parquet(path)
    harmonic = mrsweep.simulate(
        _with(force={"kind": "harmonic", "amplitude": AMP, "freq_hz": F_HZ}), every=0
    ).metrics
    recorded = mrsweep.simulate(_with(force={"kind": "recorded", "path": str(path)})).metrics
    for name in ("f1_rms", "f1_peak", "z2_rms", "v2_rms_iso10816", "a2_wk_rms"):
        # Cubic Hermite between 2 kHz samples: measured at most 2.9e-9 relative.
        assert recorded[name] == pytest.approx(harmonic[name], rel=2.9e-8), name
    # A record has no single tone: no transmissibility.
    assert math.isnan(recorded["force_transmissibility"])
    # The transmissibility of the harmonic force is the linear plant's
    # |F1/F| (rust/force_tests.rs checks it against the analytic response).
    assert 0 < harmonic["force_transmissibility"] < 10
    frame.rename(columns={"f": "force"}).to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(_with(force={"kind": "recorded", "path": str(tmp_path / "bad.csv")}))
    assert e.value.key == "force.path" and "no column 'f'" in e.value.rule


def _unit(text: str) -> str:
    """README's rendering of a unit -> the core's spelling."""
    return text.replace("²", "^2").replace("·", "*").strip("` ")


def test_the_readme_metric_table_lists_every_metric_with_its_unit() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    table = text.split("| column | unit | definition |", 1)[1].split("\n\n", 1)[0]
    units: dict[str, str] = {}
    for row in table.splitlines()[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        for name in re.findall(r"`([a-z0-9_]+)`", cells[0]):
            units[name] = _unit(cells[1])
    assert list(units) == list(_core.METRIC_NAMES)
    for name, unit in METRIC_UNITS.items():
        assert units[name] == unit, name


def test_pump_example_runs_and_reports_force_and_zone(tmp_path) -> None:
    out = mrsweep.sweep(ROOT / "examples" / "pump.toml", output=tmp_path / "pump", jobs=1)
    schema = pq.read_schema(next((out / "scenarios").glob("*.parquet")))
    for name in _core.METRIC_NAMES:
        meta = schema.field(name).metadata
        assert meta[b"definition"].decode() == METRIC_DEFINITIONS[name]
        # cmd_mean is in the damper's own command unit (A for the Bingham damper).
        assert meta[b"unit"].decode() == ("A" if name == "cmd_mean" else METRIC_UNITS[name])
    df = mrsweep.read_results(out).set_index("case")
    assert (df["status"] == "ok").all()
    assert set(df["iso10816_zone"]) <= {1.0, 2.0, 3.0, 4.0}
    # The MR damper stiffens the mount: more force reaches the foundation at
    # the held speed than with it off (the isolation trade-off) ...
    assert (
        df.loc["mr-damping", "force_transmissibility"]
        > 2 * df.loc["passive", "force_transmissibility"]
    )
    # ... and through the resonance it keeps the pump still.
    assert df.loc["mr-damping", "z2_peak"] < 0.5 * df.loc["passive", "z2_peak"]
    # The spring tuned to speed/sqrt(2) sits at the edge of isolation: the
    # force transmissibility of an undamped mount there is 1.
    assert df.loc["mr-spring", "force_transmissibility"] == pytest.approx(1.0, abs=0.1)
    assert df.loc["both", "z2_peak"] < df.loc["mr-spring", "z2_peak"]
    report = make_report(out, frf=False)
    assert (report / "force-harmonic.png").stat().st_size > 0
    assert (report / "zone-harmonic.png").stat().st_size > 0
    md = (report / "summary.md").read_text()
    assert "## Forces on the machine" in md and "| passive |" in md
