"""``metrics.columns``: the metric columns a run computes and writes."""

from __future__ import annotations

import copy
import json
import math
import warnings

import mrsweep
import numpy as np
import pyarrow.parquet as pq
import pytest
from mrsweep import _core
from mrsweep.cli import main as cli_main
from mrsweep.errors import ConfigError
from mrsweep.output import ID_COLUMNS, METRIC_DEFINITIONS, METRIC_NAMES, part_files, summarize
from mrsweep.report import make_report
from mrsweep.runner import read_results, sweep
from mrsweep.tune import tune

pytestmark = pytest.mark.filterwarnings("ignore::mrsweep.errors.MrsweepWarning")

BASE = {
    "run": {"name": "cols", "seed": 3, "t_end": 0.6, "dt": 2e-4, "replications": 4},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "passive", "command": 2000.0},
    "disturbance": {"kind": "uniform-random", "amplitude": 1e-3, "sample_hz": 10.0},
    "case": [
        {"name": "passive", "controller": {"law": "passive", "command": 2000.0}},
        {"name": "skyhook", "controller": {"law": "skyhook", "c_sky": [1e4, 2e4]}},
    ],
}
#: Out of table order, a derived metric and a standards' one among them.
PICKED = ["mtvv", "z2_rms", "transmissibility", "z2_peak"]
IN_ORDER = [m for m in METRIC_NAMES if m in PICKED]


def one_scenario_toml(columns: str) -> str:
    """A one-scenario config file with ``[metrics] columns = <columns>``."""
    return f"{TOML_HEAD}columns = {columns}\n"


TOML_HEAD = """[run]
t_end = 0.1
dt = 1e-4
[plant]
m1 = 50.0
m2 = 500.0
c1 = 2e6
c2 = 2e5
[damper]
model = "viscous"
[controller]
law = "passive"
command = 2000.0
[disturbance]
kind = "harmonic"
amplitude = 1e-3
freq_hz = 15.0
[metrics]
"""


def with_columns(cols, **metrics):
    cfg = copy.deepcopy(BASE)
    cfg["metrics"] = {"columns": list(cols), **metrics}
    return cfg


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("columns")
    full = sweep(BASE, output=root / "full", jobs=1, progress=False)
    sub = sweep(with_columns(PICKED), output=root / "sub", jobs=1, progress=False)
    return full, sub


def test_the_parquet_holds_exactly_the_selected_columns_with_their_metadata(runs):
    full, sub = runs
    schema = pq.read_schema(part_files(sub)[0])
    want = [*ID_COLUMNS, "controller.c_sky", *IN_ORDER, "status", "diverged_at"]
    assert schema.names == want
    for m in IN_ORDER:
        meta = schema.field(m).metadata
        assert meta[b"definition"].decode() == METRIC_DEFINITIONS[m]
        assert b"unit" in meta
    manifest = json.loads((sub / "manifest.json").read_text())
    assert manifest["metrics"] == IN_ORDER
    assert not set(manifest["units"]) & (set(METRIC_NAMES) - set(PICKED))
    # The full run: every metric, as before the key.
    assert pq.read_schema(part_files(full)[0]).names[-27:-2] == list(METRIC_NAMES)


def test_the_selected_columns_equal_the_full_runs_bit_for_bit(runs):
    full, sub = runs
    a, b = read_results(full), read_results(sub)
    assert list(b.columns) == [*ID_COLUMNS, "controller.c_sky", *IN_ORDER, "status", "diverged_at"]
    for m in IN_ORDER:
        x, y = a[m].to_numpy(), b[m].to_numpy()
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), m
    assert np.isfinite(b["transmissibility"]).all()


def test_the_core_hands_back_only_the_selected_columns():
    cfg = mrsweep.load_config(with_columns(["a2_wd_rms", "f2_peak"]))
    case = cfg.cases[0]
    out = _core.run_batch(
        case.options, case.params, {}, np.arange(3, dtype=np.uint64), case.arrays or None
    )
    assert set(out) & set(METRIC_NAMES) == {"a2_wd_rms", "f2_peak"}
    res = mrsweep.simulate(with_columns(["vdv"]), 0, every=0)
    assert set(res.metrics) & set(METRIC_NAMES) == {"vdv"}
    assert math.isfinite(res.metrics["vdv"])


@pytest.mark.parametrize(
    "cols, rule",
    [
        (["z2_rms", "z2_rmss"], "unknown name 'z2_rmss'"),
        ([], "must be a non-empty list of names, got []"),
        (["z2_rms", "vdv", "z2_rms"], "must not list 'z2_rms' twice"),
        ("z2_rms", "must be a list of names"),
        ({"linspace": [0, 1, 2]}, "cannot be swept"),
    ],
)
def test_bad_lists_are_config_errors_naming_the_key(cols, rule):
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(with_columns(cols) if not isinstance(cols, str | dict) else _raw(cols))
    assert e.value.key == "metrics.columns"
    assert rule in e.value.rule


def _raw(value):
    cfg = copy.deepcopy(BASE)
    cfg["metrics"] = {"columns": value}
    return cfg


def test_a_standards_column_with_the_standards_off_is_a_config_error():
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(with_columns(["z2_rms", "vdv"], standards="off"))
    assert e.value.key == "metrics.columns"
    assert "vdv" in e.value.rule and 'metrics.standards = "off"' in e.value.rule
    # The force's and the plain metrics need no filter.
    cfg = mrsweep.load_config(with_columns(["z2_rms", "f1_rms"], standards="off"))
    assert cfg.metric_columns == ("z2_rms", "f1_rms")


def test_cases_must_agree_on_the_columns():
    cfg = with_columns(["z2_rms"])
    cfg["case"][1]["metrics"] = {"columns": ["z2_rms", "z2_peak"]}
    with pytest.raises(ConfigError) as e:
        mrsweep.load_config(cfg)
    assert e.value.key == "case.skyhook.metrics.columns"
    assert "same in every case" in e.value.rule
    # The same list in a case is fine.
    cfg["case"][1]["metrics"] = {"columns": ["z2_rms"]}
    assert mrsweep.load_config(cfg).metric_columns == ("z2_rms",)


def test_cli_config_error_exit_2_no_traceback_nothing_written(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(one_scenario_toml('["z2_rms", "z2_rms"]'))
    out = tmp_path / "out"
    assert cli_main(["run", str(path), "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "metrics.columns" in err and "twice" in err and "Traceback" not in err
    assert not out.exists()


def test_the_hash_changes_with_the_columns_and_resume_refuses_the_other_list(runs, tmp_path):
    a = mrsweep.load_config(with_columns(PICKED))
    b = mrsweep.load_config(with_columns(PICKED[:-1]))
    c = mrsweep.load_config(BASE)
    assert len({a.hash, b.hash, c.hash}) == 3
    # Reordering the list names the same columns, written in one order, but
    # is another config text: a different hash (as any edited key).
    _, sub = runs
    with pytest.raises(ConfigError) as e:
        sweep(with_columns(PICKED[:-1]), output=sub, jobs=1, progress=False, resume=True)
    assert e.value.key == "run.output"
    # The resolved config in the manifest loads back to the same hash.
    manifest = json.loads((sub / "manifest.json").read_text())
    assert mrsweep.load_config(manifest["config"]).hash == a.hash


def test_summary_falls_back_to_a_written_metric_and_refuses_an_absent_one(runs):
    _, sub = runs
    s = summarize(sub, None)
    assert s.objective == "z2_peak"  # z2_abs_integral is not written: the first that is
    assert summarize(sub, "z2_rms").objective == "z2_rms"
    with pytest.raises(ConfigError) as e:
        summarize(sub, "z2_abs_integral")
    assert "metrics.columns" in e.value.rule


def test_read_results_of_an_absent_column_names_the_columns_it_has(runs):
    _, sub = runs
    with pytest.raises(ConfigError) as e:
        read_results(sub, columns=["a2_rms"])
    assert e.value.key == "columns"
    assert read_results(sub, columns=["z2_rms"]).columns.tolist() == ["scenario_id", "z2_rms"]


def test_report_with_a_subset_skips_what_is_absent_with_a_note(runs, tmp_path):
    _, sub = runs
    out = make_report(sub, tmp_path / "rep", frf=False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objective"] == "z2_peak"
    assert "z2_abs_integral" in summary["missing_metrics"]
    md = (out / "summary.md").read_text()
    assert "Not computed by this run (`metrics.columns`)" in md
    # The side-by-side panel needs metrics the run lacks: skipped, no crash.
    assert not any(f.startswith("laws-") for f in summary["figures"])
    assert any(f.startswith("distribution-") for f in summary["figures"])
    with pytest.raises(ConfigError) as e:
        make_report(sub, tmp_path / "rep2", objective="a2_rms", frf=False)
    assert e.value.key == "--objective"
    # The CLI: an absent objective is a usage error (2), no traceback.
    assert cli_main(["report", str(sub), "-o", str(tmp_path / "r3"), "--objective", "a2_rms"]) == 2


def test_report_with_a_subset_and_the_frf(runs, tmp_path):
    # The FRF sweep picks its own two columns, whatever the run's.
    _, sub = runs
    out = make_report(sub, tmp_path / "rep", objective="z2_rms", frf=True)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objective"] == "z2_rms"
    assert any("transmissibility" in f for f in summary["figures"])


def test_tune_needs_its_objective_among_the_columns():
    cfg = copy.deepcopy(BASE)
    cfg.pop("case")
    cfg["run"]["replications"] = 3
    cfg["controller"] = {"law": "pid", "kp": 1e5, "ki": 0.0, "kd": 0.0}
    cfg["metrics"] = {"columns": ["z2_rms", "a2_rms"]}
    with pytest.raises(ConfigError) as e:
        tune(cfg, budget=8, progress=False, jobs=1)  # z2_abs_integral: not computed
    assert e.value.key == "--objective"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = tune(cfg, objective="z2_rms", budget=8, progress=False, jobs=1)
    full = copy.deepcopy(cfg)
    full.pop("metrics")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = tune(full, objective="z2_rms", budget=8, progress=False, jobs=1)
    # The same search: the subset's objective is the full run's, bit for bit.
    assert r.gains == f.gains and r.objective == f.objective


def test_validate_and_the_size_estimate_count_the_selected_columns():
    from mrsweep.capacity import row_bytes

    sub, full = mrsweep.load_config(with_columns(PICKED)), mrsweep.load_config(BASE)
    assert "metrics.columns: z2_peak, z2_rms, transmissibility, mtvv (4 of 25" in sub.describe()
    assert "metrics.columns" not in full.describe()
    assert row_bytes(full) - row_bytes(sub) == 8 * (len(METRIC_NAMES) - len(PICKED))


def test_cli_simulate_prints_only_the_computed_columns(tmp_path, capsys):
    cfg = tmp_path / "one.toml"
    cfg.write_text(one_scenario_toml('["z2_rms", "iso10816_zone"]'))
    assert cli_main(["simulate", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "z2_rms" in out and "iso10816_zone" in out
    assert "z2_peak" not in out and "a2_rms" not in out


def test_report_of_a_force_case_skips_the_force_panel_without_f1(tmp_path):
    cfg = copy.deepcopy(BASE)
    cfg["force"] = {"kind": "harmonic", "amplitude": 500.0, "freq_hz": 20.0}
    cfg["metrics"] = {"columns": ["z2_rms", "v2_rms_iso10816", "iso10816_zone"]}
    out = sweep(cfg, output=tmp_path / "run", jobs=1, progress=False)
    rep = make_report(out, tmp_path / "rep", frf=False)
    summary = json.loads((rep / "summary.json").read_text())
    assert summary["objective"] == "z2_rms"
    assert {"f1_rms", "f1_peak", "force_transmissibility"} <= set(summary["missing_metrics"])
    assert any("transmitted-force panel" in p for p in summary["skipped_panels"])
    assert not any(f.startswith("force-") for f in summary["figures"])
    assert any(f.startswith("zone-") for f in summary["figures"])
    assert "Skipped, " in (rep / "summary.md").read_text()
