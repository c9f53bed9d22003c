"""``mrsweep run --until METRIC:REL``: the result equals a plain run with the final
replication count bit for bit (table, config hash, traces), batches relabel and
resume, the cap stops it with a warning, bad usage exits 2."""

from __future__ import annotations

import json
import math

import mrsweep
import numpy as np
import pandas as pd
import pytest
from mrsweep import read_results, runner, stats, sweep
from mrsweep.adaptive import parse_until, run_until
from mrsweep.cli import main
from mrsweep.errors import ConfigError, MrsweepWarning

BASE = {
    "run": {"name": "ad", "seed": 4, "t_end": 0.2, "dt": 2e-4, "replications": 4},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "pid", "bias": 1000.0, "kp": [1e4, 1e5]},
    "disturbance": {"kind": "uniform-random", "amplitude": 0.01, "sample_hz": 10.0},
    "case": [
        {"name": "pid"},
        {"name": "passive", "controller": {"law": "passive", "command": 2000.0}},
    ],
}


def config(replications=4, **run):
    top = json.loads(json.dumps(BASE))
    top["run"]["replications"] = replications
    top["run"].update(run)
    return top


def plain(tmp_path, top, name="plain"):
    return sweep(top, output=tmp_path / name, progress=False)


def test_until_equals_a_plain_run_with_the_final_count(tmp_path):
    top = config(record={"scenarios": [5, 10], "every": 10})
    out = run_until(top, "z2_abs_integral", 0.05, output=tmp_path / "until", progress=False)
    m = json.loads((out / "manifest.json").read_text())
    u = m["until"]
    r = u["replications"]
    assert u["reached"] and r > 4 and r % 4 == 0 and len(u["batches"]) >= 2
    assert [b["replications"] for b in u["batches"]][-1] == r
    ref = plain(tmp_path, config(r, record={"scenarios": [5, 10], "every": 10}))
    pd.testing.assert_frame_equal(read_results(out), read_results(ref), check_exact=True)
    assert m["config_hash"] == json.loads((ref / "manifest.json").read_text())["config_hash"]
    assert m["status"] == "complete"
    # The relabelled parts pass the full check (content hashes, page CRCs, config hash, ids).
    assert main(["verify", str(out)]) == 0
    # Traces are of the final layout's scenarios.
    for k in (5, 10):
        name = f"traces/scenario-{k:07d}.parquet"
        pd.testing.assert_frame_equal(
            pd.read_parquet(out / name), pd.read_parquet(ref / name), check_exact=True
        )
    # Every case and grid point now meets the precision, judged independently.
    df = read_results(out)
    for _, g in df[df.status == "ok"].groupby(["case", "point_id"], observed=True):
        x = g["z2_abs_integral"].to_numpy()
        assert x.std(ddof=1) / math.sqrt(len(x)) / abs(x.mean()) <= 0.05
    # ... and one batch earlier it did not (else it would have stopped there).
    prev = u["batches"][-2]
    assert prev["worst_rel_se"] > 0.05


def test_until_stops_at_the_cap_with_a_warning(tmp_path):
    with pytest.warns(MrsweepWarning, match="not reached at the cap of 12"):
        out = run_until(
            config(), "z2_abs_integral", 1e-4, max_replications=14, output=tmp_path / "u",
            progress=False,
        )  # fmt: skip
    u = json.loads((out / "manifest.json").read_text())["until"]
    assert u["replications"] == 12 and not u["reached"]  # the cap rounded down to 4k
    pd.testing.assert_frame_equal(
        read_results(out), read_results(plain(tmp_path, config(12))), check_exact=True
    )


def test_until_with_a_design_and_an_interrupted_batch(tmp_path, monkeypatch):
    top = config(4)
    top["plant"]["m2"] = {"lognormal": [500.0, 0.1]}
    top["design"] = {"method": "sobol", "n": 4}
    real = runner._batch
    calls = []

    def failing(options, params, columns, seeds, arrays):
        calls.append(len(seeds))
        if len(calls) == 16:  # the first batch is 12 chunks of 4: inside the second
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", failing)
    with pytest.raises(runner.ChunkError):
        run_until(top, "z2_rms", 0.05, output=tmp_path / "u", progress=False, jobs=1)
    monkeypatch.setattr(runner, "_batch", real)
    m = json.loads((tmp_path / "u" / "manifest.json").read_text())
    assert m["status"] == "failed" and m["config"]["run"]["replications"] == 12
    out = run_until(top, "z2_rms", 0.05, output=tmp_path / "u", progress=False, resume=True)
    r = json.loads((out / "manifest.json").read_text())["until"]["replications"]
    ref_top = json.loads(json.dumps(top))
    ref_top["run"]["replications"] = r
    pd.testing.assert_frame_equal(
        read_results(out), read_results(plain(tmp_path, ref_top)), check_exact=True
    )
    # Resuming with another config is refused.
    other = json.loads(json.dumps(top))
    other["run"]["seed"] = 5
    with pytest.raises(ConfigError, match="different config"):
        run_until(other, "z2_rms", 0.05, output=tmp_path / "u", progress=False, resume=True)


def test_precision_reading_matches_stats(tmp_path):
    # The worst group's relative SE is the largest of the groups', recomputed by hand.
    from mrsweep.adaptive import precision_of

    out = plain(tmp_path, config(8))
    cfg = mrsweep.load_config(config(8))
    worst = precision_of(out, cfg, "z2_peak", 0.01)
    df = read_results(out)
    rels = [
        stats.mean_se(g["z2_peak"])["rel_se"]
        for _, g in df.groupby(["case", "point_id"], observed=True)
    ]
    assert worst["rel_se"] == pytest.approx(max(rels), rel=1e-12)
    sd_mean = [
        (g["z2_peak"].std(ddof=1) / (0.01 * g["z2_peak"].mean())) ** 2
        for _, g in df.groupby(["case", "point_id"], observed=True)
    ]
    assert worst["needed"] == math.ceil(max(sd_mean))


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--until", "z2_rms"], "--until: must be METRIC:REL"),
        (["--until", "nope:0.1"], "unknown metric 'nope'"),
        (["--until", "z2_rms:2"], "REL must be in (0, 1)"),
        (["--until", "z2_rms:1%", "--max-replications", "3"], "--max-replications: must be"),
        (["--max-replications", "8"], "needs --until"),
        (["--until", "z2_rms:0.1", "--chunk-size", "3"], "must divide run.replications = 4"),
    ],
)
def test_until_usage_errors_exit_2(tmp_path, capsys, args, needle):
    import tomllib  # noqa: F401 - the config below is TOML

    path = tmp_path / "a.toml"
    path.write_text(
        "[run]\nseed = 1\nt_end = 0.1\ndt = 1e-4\nreplications = 4\n"
        "[plant]\nm1 = 50.0\nm2 = 500.0\nc1 = 2e6\nc2 = 2e5\n"
        '[disturbance]\nkind = "harmonic"\namplitude = 1e-3\nfreq_hz = 5.0\n'
    )
    assert main(["run", str(path), "-o", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_parse_until():
    assert parse_until("z2_abs_integral:0.01") == ("z2_abs_integral", 0.01)
    assert parse_until("z2_rms:2.5%") == ("z2_rms", pytest.approx(0.025))
    assert np.isclose(parse_until("z2_peak:.5")[1], 0.5)


def test_cli_until_runs_and_logs_its_batches(tmp_path, capsys):
    path = tmp_path / "a.toml"
    path.write_text(
        '[run]\nseed = 1\nt_end = 0.2\ndt = 2e-4\nreplications = 4\n'
        "[plant]\nm1 = 50.0\nm2 = 500.0\nc1 = 2e6\nc2 = 2e5\nbeta1 = 2e3\n"
        "[damper]\nbeta_min = 200.0\nbeta_max = 2e4\n"
        '[disturbance]\nkind = "uniform-random"\namplitude = 1e-3\nsample_hz = 10.0\n'
    )  # fmt: skip
    out = tmp_path / "o"
    code = main(["run", str(path), "-o", str(out), "--until", "z2_rms:10%", "--no-progress"])
    assert code == 0
    err = capsys.readouterr().err
    assert "--until: 4 replications, worst relative SE of z2_rms" in err
    u = json.loads((out / "manifest.json").read_text())["until"]
    assert u["reached"] and u["rel"] == pytest.approx(0.1)


def test_cli_until_failure_hint_resumes_with_until(tmp_path, capsys, monkeypatch):
    path = tmp_path / "a.toml"
    path.write_text(
        '[run]\nseed = 1\nt_end = 0.2\ndt = 2e-4\nreplications = 4\n'
        "[plant]\nm1 = 50.0\nm2 = 500.0\nc1 = 2e6\nc2 = 2e5\nbeta1 = 2e3\n"
        "[damper]\nbeta_min = 200.0\nbeta_max = 2e4\n"
        '[disturbance]\nkind = "uniform-random"\namplitude = 1e-3\nsample_hz = 10.0\n'
    )  # fmt: skip
    real = runner._batch
    calls = []

    def failing(options, params, columns, seeds, arrays):
        calls.append(1)
        if len(calls) == 2:  # the first batch is one chunk: inside the second
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", failing)
    out = tmp_path / "o"
    args = ["run", str(path), "-o", str(out), "--until", "z2_rms:1%", "--no-progress", "-j", "1"]
    assert main(args) == 1
    assert "--until z2_rms:1% --resume" in capsys.readouterr().err
    monkeypatch.setattr(runner, "_batch", real)
    assert main([*args, "--resume"]) == 0
