"""The sweep engine (issue 3): identical tables whatever the jobs, backend or
chunk size; the table's columns, units, manifest and traces; output-directory
rules; a failing chunk; the pandas guide's snippets."""

from __future__ import annotations

import copy
import json
import os
import re
import tomllib
import warnings
from pathlib import Path

import mrsweep
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from mrsweep import ConfigError, MrsweepWarning, read_results, runner, sweep
from mrsweep.output import METRIC_NAMES

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "run": {"name": "t", "seed": 11, "t_end": 0.3, "dt": 1e-4, "replications": 3},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {
        "law": "pid",
        "bias": 1000.0,
        "kp": {"geomspace": [1e4, 1e6, 3]},
        "kd": [1e2, 1e3],
    },
    "disturbance": {"kind": "uniform-random", "amplitude": 0.01, "sample_hz": 20.0},
}


def config(**run):
    d = copy.deepcopy(BASE)
    d["run"].update(run)
    return d


def cases_config():
    """Two cases with different axes: the passive one has no kp/kd axis but a
    swept command, and a random-draw axis shared by both."""
    d = copy.deepcopy(BASE)
    d["plant"]["m2"] = {"uniform": [450.0, 550.0]}
    d["case"] = [
        {"name": "passive", "controller": {"law": "passive", "command": [500.0, 5000.0]}},
        {"name": "pid", "controller": {"kp": [1e4, 1e5], "kd": 1e2}},
    ]
    return d


def run(tmp_path, cfg, name="out", **kw):
    kw.setdefault("progress", False)
    return sweep(cfg, output=tmp_path / name, **kw)


# ---------------------------------------------------------------- identical results


def test_identical_across_jobs(tmp_path):
    a = read_results(run(tmp_path, config(), "j1", jobs=1))
    b = read_results(run(tmp_path, config(), "j2", jobs=2))
    assert len(a) == 18
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_identical_across_chunk_sizes(tmp_path):
    cfg = cases_config()
    n = mrsweep.load_config(cfg).n_scenarios
    frames = [read_results(run(tmp_path, cfg, f"c{k}", chunk_size=k, jobs=2)) for k in (1, 7, n)]
    assert len(frames[0]) == n
    assert len(list((tmp_path / "c1" / "scenarios").glob("part-*.parquet"))) == n
    assert len(list((tmp_path / f"c{n}" / "scenarios").glob("part-*.parquet"))) == 2  # one per case
    for f in frames[1:]:
        pd.testing.assert_frame_equal(frames[0], f, check_exact=True)


def test_identical_across_backends(tmp_path):
    pytest.importorskip("dask.distributed")
    cfg = config()
    ref = read_results(run(tmp_path, cfg, "threads", backend="threads", jobs=2, chunk_size=4))
    loky = read_results(run(tmp_path, cfg, "loky", backend="loky", jobs=2, chunk_size=5))
    dask = read_results(run(tmp_path, cfg, "dask", backend="dask", jobs=2, chunk_size=3))
    pd.testing.assert_frame_equal(ref, loky, check_exact=True)
    pd.testing.assert_frame_equal(ref, dask, check_exact=True)
    assert json.loads((tmp_path / "dask" / "manifest.json").read_text())["backend"] == "dask"


def test_dask_scheduler_address(tmp_path):
    """--scheduler ADDR: the run goes to an existing cluster, which stays up."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        out = run(tmp_path, config(), backend="dask", scheduler=address, chunk_size=4)
        assert cluster.scheduler.status.name == "running"
    ref = read_results(run(tmp_path, config(), "ref", jobs=1))
    pd.testing.assert_frame_equal(read_results(out), ref, check_exact=True)
    assert json.loads((out / "manifest.json").read_text())["scheduler"] == address


def test_rows_equal_single_simulations(tmp_path):
    """A sweep row is the scenario simulate() runs on its own, bit for bit."""
    cfg = mrsweep.load_config(cases_config())
    df = read_results(run(tmp_path, cfg, chunk_size=5))
    for k in (0, 5, cfg.n_scenarios - 1):
        res = mrsweep.simulate(cfg, k, every=0)
        sc = cfg.scenario(k)
        row = df.iloc[k]
        assert row["scenario_id"] == k and row["case"] == sc.case.name
        assert row["seed"] == sc.seed and row["replicate"] == sc.replicate
        for m in METRIC_NAMES:
            assert row[m] == res.metrics[m] or (np.isnan(row[m]) and np.isnan(res.metrics[m])), m


# ---------------------------------------------------------------- the table


def test_columns_types_and_order(tmp_path):
    cfg = mrsweep.load_config(cases_config())
    out = run(tmp_path, cfg, chunk_size=4)
    df = read_results(out)
    swept = ["plant.m2", "controller.command", "controller.kp"]
    assert cfg.swept_keys == swept
    assert list(df.columns) == [
        "scenario_id",
        "case",
        "point_id",
        "replicate",
        "seed",
        *swept,
        *METRIC_NAMES,
        "status",
        "diverged_at",
    ]
    assert df["scenario_id"].tolist() == list(range(cfg.n_scenarios))
    for c in ("scenario_id", "point_id", "replicate"):
        assert df[c].dtype == np.int64
    assert df["seed"].dtype == np.uint64
    assert isinstance(df["case"].dtype, pd.CategoricalDtype)
    assert list(df["case"].cat.categories) == ["passive", "pid"]
    assert set(df["status"].astype(str)) == {"ok"}
    # a case without an axis carries its base value (or NaN: no such parameter)
    passive = df[df["case"] == "passive"]
    pid = df[df["case"] == "pid"]
    assert passive["controller.command"].tolist() == [500.0] * 3 + [5000.0] * 3
    assert passive["controller.kp"].isna().all()
    assert pid["controller.command"].isna().all()
    assert pid["controller.kp"].tolist() == [1e4] * 3 + [1e5] * 3
    # the random draw depends on (seed, replicate, key) only: the same in every case
    m2 = df.pivot_table(index="replicate", columns="case", values="plant.m2", observed=True)
    assert (m2["passive"] == m2["pid"]).all() and m2["pid"].between(450, 550).all()
    # pandas reads the directory directly, temporary files and all, to the same rows
    raw = pd.read_parquet(out / "scenarios").sort_values("scenario_id", ignore_index=True)
    pd.testing.assert_frame_equal(raw, df, check_exact=True)


def test_units_in_arrow_metadata(tmp_path):
    out = run(tmp_path, cases_config())
    schema = pq.read_schema(next((out / "scenarios").glob("part-*.parquet")))
    units = {f.name: f.metadata[b"unit"].decode() for f in schema}
    assert units["plant.m2"] == "kg"
    assert units["controller.command"] == "N*s/m"
    assert units["controller.kp"] == "N*s/m^2"
    assert units["z2_abs_integral"] == "m*s"
    assert units["z2_peak"] == "m" and units["a2_rms"] == "m/s^2" and units["f2_peak"] == "N"
    assert units["cmd_mean"] == "N*s/m"
    assert units["diverged_at"] == "s"
    assert set(units) == set(schema.names)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["units"]["plant.m2"] == "kg"


def test_read_results_sorted(tmp_path):
    out = run(tmp_path, config(), chunk_size=2, jobs=2)
    # shuffle the order pyarrow would see by renaming parts? read_results sorts anyway:
    df = read_results(out)
    assert df["scenario_id"].is_monotonic_increasing
    assert df.index.tolist() == list(range(len(df)))
    sub = read_results(out, columns=["z2_rms"])
    assert list(sub.columns) == ["scenario_id", "z2_rms"]


def test_diverged_scenarios_are_kept(tmp_path):
    d = config(t_end=0.5, replications=1)
    d["plant"]["contact"] = "bilateral"
    d["damper"].update(beta_min=float("-inf"), beta_max=float("inf"))
    d["controller"].update(kp=[0.0, -1e9], kd=0.0)
    with pytest.warns(MrsweepWarning, match="idealised actuator"):
        out = run(tmp_path, d)
    df = read_results(out)
    assert df["status"].astype(str).tolist() == ["ok", "diverged"]
    assert np.isnan(df.loc[0, "diverged_at"]) and 0 < df.loc[1, "diverged_at"] <= 0.5
    assert np.isnan(df.loc[1, "z2_rms"])
    ok = df[df["status"] == "ok"]
    assert len(ok) == 1
    # the manifest is strict JSON: -inf as a string, turned back into the same config
    text = (out / "manifest.json").read_text()
    assert "Infinity" not in text
    resolved = json.loads(text)["config"]
    assert resolved["case"][0]["damper"]["beta_min"] == "-inf"
    resolved["case"][0]["damper"].update(beta_min=float("-inf"), beta_max=float("inf"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MrsweepWarning)
        assert mrsweep.load_config(resolved).hash == json.loads(text)["config_hash"]


# ---------------------------------------------------------------- manifest, traces


def test_manifest(tmp_path):
    cfg = mrsweep.load_config(config())
    out = run(tmp_path, cfg, chunk_size=5, jobs=2)
    m = json.loads((out / "manifest.json").read_text())
    assert m["mrsweep_version"] == mrsweep.__version__
    assert m["config_hash"] == cfg.hash
    assert m["config"]["run"]["seed"] == 11
    assert m["scenarios"] == 18 and m["scenarios_done"] == 18
    assert m["chunk_size"] == 5 and m["chunks"] == {"total": 4, "done": 4}
    assert m["backend"] == "threads" and m["jobs"] == 2
    assert m["status"] == "complete" and m["error"] is None
    t = m["timings"]
    assert t["wall_seconds"] > 0 and t["scenario_steps"] == 18 * 3000
    assert t["scenario_steps_per_second"] > 0 and t["started"] and t["finished"]
    assert m["warnings"] == []
    assert not list(out.rglob("*.tmp"))


def test_traces_long_format(tmp_path):
    cfg = mrsweep.load_config(config(record={"scenarios": [4, 1], "every": 10}))
    out = run(tmp_path, cfg)
    files = sorted(p.name for p in (out / "traces").iterdir())
    assert files == ["scenario-0000001.parquet", "scenario-0000004.parquet"]
    tr = pd.read_parquet(out / "traces")
    assert tr["scenario_id"].unique().tolist() == [1, 4]
    one = tr[tr["scenario_id"] == 4].drop(columns="scenario_id").reset_index(drop=True)
    ref = mrsweep.simulate(cfg, 4, every=10).trace
    pd.testing.assert_frame_equal(one, ref, check_exact=True, check_dtype=False)
    assert len(one) == 3000 // 10 + 1
    schema = pq.read_schema(out / "traces" / files[0])
    assert schema.field("t").metadata[b"unit"] == b"s"


# ---------------------------------------------------------------- chunk sizes


def test_default_chunk_size():
    cfg = mrsweep.load_config(config(replications=1000, t_end=2.0))  # 6000 x 20000 steps
    size = runner.default_chunk_size(cfg, jobs=2)
    assert size * 20_000 <= runner.TARGET_CHUNK_STEPS + 20_000  # a worthwhile Rust call ...
    assert size >= 100
    short = mrsweep.load_config(config(replications=200_000, t_end=0.01, dt=1e-3))
    assert runner.default_chunk_size(short, jobs=2) == runner.MAX_CHUNK_SIZE  # ... capped
    tiny = mrsweep.load_config(config())
    assert runner.default_chunk_size(tiny, jobs=2) == 2  # >= 4 chunks per worker
    assert len(tiny.chunks(runner.default_chunk_size(tiny, jobs=2))) >= 8


def test_grid_chunks_hold_whole_replicate_groups():
    # 64 grid points x 10 replicates: chunks of 16 whole points, so each chunk
    # holds 16 scenarios of every replicate (one lane block per replicate, its
    # lanes reading one base-motion table).
    d = config(replications=10, t_end=0.1, dt=1e-3)
    d["controller"]["kp"] = {"geomspace": [1e4, 1e6, 8]}
    d["controller"]["kd"] = {"linspace": [1e2, 1e3, 8]}
    cfg = mrsweep.load_config(d)
    size = runner.default_chunk_size(cfg, jobs=2)
    assert size == runner.LANE_BLOCK * 10
    for start, stop in cfg.chunks(size):
        ch = cfg.chunk(start, stop)
        assert np.bincount(ch.replicate).tolist() == [runner.LANE_BLOCK] * 10
    # Too few scenarios for two such chunks per worker: the usual size.
    assert runner.default_chunk_size(cfg, jobs=4) % (runner.LANE_BLOCK * 10) != 0


def test_calibrated_estimate_is_within_a_factor_of_the_measured_run():
    # What `validate` prints: each case's rate measured on one lane block as the
    # run forms it, against the core's CPU time over the run's chunks (a grid of
    # 16 points, whose blocks share a few tables, and a single point, whose
    # lanes read a table each; 48 replicates). The estimate it replaced, 4
    # scenarios in a 16-lane block, said several times the time.
    import time

    from mrsweep.capacity import estimate

    d = config(replications=48, t_end=1.0, dt=2e-4)
    d["controller"]["kp"] = {"geomspace": [1e4, 1e6, 4]}
    d["controller"]["kd"] = {"linspace": [1e2, 1e3, 4]}
    d["case"] = [
        {"name": "grid"},
        {"name": "one", "controller": {"kp": 1e5, "kd": 1e3}},
    ]
    cfg = mrsweep.load_config(d)
    est = estimate(cfg, jobs=1, calibrate=True)
    assert est.calibrated
    measured = []
    for _ in range(3):
        t = time.thread_time()
        for start, stop in cfg.chunks(runner.default_chunk_size(cfg, 1)):
            ch = cfg.chunk(start, stop)
            c = ch.case
            runner._batch(c.options, c.params, ch.columns, ch.seed, c.arrays or None)
        measured.append(time.thread_time() - t)
    assert min(measured) / 2 < est.seconds < 2 * min(measured), (est, measured)


def _core_seconds(cfg, jobs=1):
    """The core's CPU time over the run's chunks, the best of three."""
    import time

    best = float("inf")
    for _ in range(3):
        t = time.thread_time()
        for start, stop in cfg.chunks(runner.default_chunk_size(cfg, jobs)):
            ch = cfg.chunk(start, stop)
            c = ch.case
            runner._batch(c.options, c.params, ch.columns, ch.seed, c.arrays or None)
        best = min(best, time.thread_time() - t)
    return best


def test_calibrated_estimate_samples_a_block_as_the_core_forms_it():
    # A design whose rows draw the measurement delay: the core sorts a chunk's
    # scenarios by delay (a block shares its delay line) before seed, so the
    # run's blocks are full; 16 scenarios of one seed would hold many delays,
    # blocks of a lane or two, and say several times the run's time.
    from mrsweep.capacity import estimate

    d = config(replications=4, t_end=1.0, dt=2e-4)
    d["controller"].update(kp=1e5, kd=1e3, delay={"uniform": [0.0, 2e-3]})
    d["design"] = {"method": "sobol", "n": 128}
    cfg = mrsweep.load_config(d)
    est = estimate(cfg, jobs=1, calibrate=True)
    measured = _core_seconds(cfg)
    assert measured / 2 < est.seconds < 2 * measured, (est, measured)


def test_resume_keeps_chunk_size(tmp_path):
    out = run(tmp_path, config(), chunk_size=4)
    (out / "scenarios" / "part-00001.parquet").unlink()
    with pytest.warns(MrsweepWarning, match="chunk size 4"):
        sweep(config(), output=out, resume=True, chunk_size=9, progress=False)
    assert json.loads((out / "manifest.json").read_text())["chunk_size"] == 4
    assert len(read_results(out)) == 18


# ---------------------------------------------------------------- output directory


def test_existing_directory_refused_then_overwritten(tmp_path):
    out = run(tmp_path, config())
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError) as e:
        run(tmp_path, config())
    assert e.value.key == "run.output" and "--overwrite" in e.value.rule
    before = json.loads((out / "manifest.json").read_text())["timings"]["started"]
    run(tmp_path, config(seed=12), overwrite=True)
    assert (out / "notes.txt").read_text() == "mine"  # only what mrsweep wrote is replaced
    m = json.loads((out / "manifest.json").read_text())
    assert m["config"]["run"]["seed"] == 12 and m["timings"]["started"] >= before


def test_foreign_directory_needs_overwrite(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "data.csv").write_text("x\n1\n")
    with pytest.raises(ConfigError, match="already exists"):
        run(tmp_path, config())
    run(tmp_path, config(), overwrite=True)
    assert (tmp_path / "out" / "data.csv").exists()


def test_empty_directory_is_used(tmp_path):
    (tmp_path / "out").mkdir()
    assert len(read_results(run(tmp_path, config()))) == 18


def test_bad_arguments_write_nothing(tmp_path):
    for kw in (
        {"jobs": 0},
        {"chunk_size": 0},
        {"backend": "mpi"},
        {"scheduler": "tcp://x:1"},
        {"resume": True},
        {"resume": True, "overwrite": True},
    ):
        with pytest.raises(ConfigError):
            run(tmp_path, config(), **kw)
        assert not (tmp_path / "out").exists(), kw
    with pytest.raises(ConfigError) as e:
        run(tmp_path, config(dt=0.0))
    assert e.value.key == "run.dt"
    assert not (tmp_path / "out").exists()


def test_large_grid_warns_before_running(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "LARGE_GRID", 10)
    with pytest.warns(MrsweepWarning, match=r"18 scenarios \(more than 10\)"):
        out = run(tmp_path, config())
    assert any(
        "18 scenarios" in w for w in json.loads((out / "manifest.json").read_text())["warnings"]
    )


def test_failing_chunk_keeps_finished_parts(tmp_path, monkeypatch):
    real = runner._batch

    def batch(options, params, columns, seeds, arrays):
        if columns["controller.kp"][0] > 2e5:  # the last third of the ids
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", batch)
    with pytest.raises(runner.ChunkError, match="injected failure") as e:
        run(tmp_path, config(), chunk_size=3, jobs=1)
    assert e.value.start == 12
    out = tmp_path / "out"
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "failed" and "injected failure" in m["error"]
    parts = sorted(p.name for p in (out / "scenarios").iterdir())
    assert parts == [f"part-{i:05d}.parquet" for i in range(4)]
    monkeypatch.setattr(runner, "_batch", real)
    sweep(config(), output=out, resume=True, progress=False)
    pd.testing.assert_frame_equal(
        read_results(out), read_results(run(tmp_path, config(), "ref")), check_exact=True
    )


def test_one_worker_computes_the_next_chunk_while_a_part_is_written(tmp_path, monkeypatch):
    """jobs = 1 (threads): the chunks run on a helper thread, one ahead, so a
    part write (Parquet, digest, manifest fsync) overlaps the next chunk
    (benches/README.md, "sweep(jobs=1) and its kernel"). Each part write waits
    here until the next chunk has started: in this thread, one after the
    other, it never would. The table is the jobs=2 one."""
    import threading

    real_batch, real_write = runner._batch, runner.write_parquet_atomic
    cond = threading.Condition()
    started: list[str] = []
    overlapped: list[bool] = []

    def batch(options, params, columns, seeds, arrays):
        with cond:
            started.append(threading.current_thread().name)
            cond.notify_all()
        return real_batch(options, params, columns, seeds, arrays)

    def write(table, path):
        k = len(overlapped) + 1  # this is part write k of 6
        if k < 6:
            with cond:
                overlapped.append(cond.wait_for(lambda: len(started) > k, timeout=5))
        else:
            overlapped.append(True)
        return real_write(table, path)

    monkeypatch.setattr(runner, "_batch", batch)
    monkeypatch.setattr(runner, "write_parquet_atomic", write)
    out = run(tmp_path, config(), "j1", chunk_size=3, jobs=1)
    assert overlapped == [True] * 6
    assert threading.main_thread().name not in started
    monkeypatch.setattr(runner, "_batch", real_batch)
    monkeypatch.setattr(runner, "write_parquet_atomic", real_write)
    ref = run(tmp_path, config(), "j2", chunk_size=3, jobs=2)
    pd.testing.assert_frame_equal(read_results(out), read_results(ref), check_exact=True)


def test_one_worker_failure_in_the_chunk_ahead_writes_nothing_after_it(tmp_path, monkeypatch):
    """The chunk dispatched ahead of a failing one never becomes a part, and the
    manifest counts exactly the parts written before the failure."""
    real = runner._batch

    def batch(options, params, columns, seeds, arrays):
        if columns["controller.kp"][0] == 1e5:  # chunk 2 of 6 (ids 6..8)
            raise RuntimeError("injected failure")
        return real(options, params, columns, seeds, arrays)

    monkeypatch.setattr(runner, "_batch", batch)
    with pytest.raises(runner.ChunkError, match="injected failure") as e:
        run(tmp_path, config(), chunk_size=3, jobs=1)
    assert e.value.index == 2
    out = tmp_path / "out"
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "failed" and m["chunks"]["done"] == 2
    assert sorted(m["parts"]) == ["part-00000.parquet", "part-00001.parquet"]
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == sorted(m["parts"])


# ---------------------------------------------------------------- examples and docs


def test_examples_validate():
    grid = mrsweep.load_config(ROOT / "examples" / "grid.toml")
    assert grid.n_scenarios == 6 * 6 * 20
    assert grid.swept_keys == ["controller.kp", "controller.kd"]
    assert grid.cases[0].options["disturbance.kind"] in ("band-limited-noise", "uniform-random")
    quick = mrsweep.load_config(ROOT / "examples" / "quick.toml")
    assert quick.n_scenarios <= 100


def test_pandas_guide_snippets_run(tmp_path, monkeypatch):
    """The README's pandas section runs as written against (a shortened) grid example."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    with open(ROOT / "examples" / "grid.toml", "rb") as fh:
        cfg = tomllib.load(fh)
    cfg["run"].update(replications=3, t_end=0.2)
    monkeypatch.chdir(tmp_path)
    sweep(cfg, output="results/grid", progress=False)
    readme = (ROOT / "README.md").read_text()
    text = readme.split("## Analysing results with pandas", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)
    assert len(blocks) >= 4
    ns: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no pandas deprecation in the guide
        for block in blocks:
            exec(compile(block, "README.md", "exec"), ns)  # noqa: S102 - the guide's own code
    assert "heat" in ns and ns["heat"].shape == (6, 6)
    assert os.path.exists("grid_heatmap.png")
