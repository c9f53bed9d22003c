"""pytest-benchmark of the Python path: one ``simulate`` with its trace, and a
small ``sweep`` end to end (expansion, chunks, Parquet, manifest).

    pytest benches/test_bench_python.py --benchmark-enable

(pyproject's addopts disable benchmarks by default; without the flag each runs once.)
"""

from __future__ import annotations

import copy
import itertools
import warnings

import mrsweep
import pytest

CONFIG = {
    "run": {"name": "bench", "seed": 1, "t_end": 1.0, "dt": 1e-4, "replications": 8},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {
        "law": "pid",
        "bias": 1000.0,
        "kp": {"geomspace": [1e4, 1e7, 4]},
        "kd": {"geomspace": [1e3, 1e7, 4]},
    },
    "disturbance": {"kind": "uniform-random", "amplitude": 0.01, "sample_hz": 10.0},
}


@pytest.fixture(scope="module")
def cfg():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mrsweep.load_config(copy.deepcopy(CONFIG))


def test_simulate_with_trace(benchmark, cfg):
    res = benchmark(mrsweep.simulate, cfg, 5, 1)
    assert res.success and len(res.trace) == 10_001


def test_simulate_metrics_only(benchmark, cfg):
    res = benchmark(mrsweep.simulate, cfg, 5, 0)
    assert res.success and res.metrics["z2_rms"] > 0


def test_small_sweep(benchmark, cfg, tmp_path):
    """128 scenarios x 10,000 steps on the default thread pool, into Parquet."""
    counter = itertools.count()

    def run():
        return mrsweep.sweep(cfg, output=tmp_path / f"run{next(counter)}", progress=False)

    out = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    assert len(mrsweep.read_results(out)) == 128


@pytest.fixture(scope="module")
def part_table():
    """One full chunk's table (5,000 scenarios, the bench config's 23 columns)."""
    import numpy as np
    import pyarrow as pa

    rng = np.random.default_rng(0)
    return pa.table({f"c{i}": rng.random(5_000) for i in range(23)})


@pytest.mark.benchmark(group="part-write")
def test_part_write_plain(benchmark, part_table, tmp_path):
    """A part as before the integrity checks: pq.write_table to a file, renamed."""
    import os

    import pyarrow.parquet as pq

    def write():
        pq.write_table(part_table, tmp_path / ".p.tmp")
        os.replace(tmp_path / ".p.tmp", tmp_path / "p.parquet")

    benchmark(write)


@pytest.mark.benchmark(group="part-write")
def test_part_write_checked(benchmark, part_table, tmp_path):
    """A part as mrsweep writes it: CRC32 page checksums, its BLAKE2b content
    hash (for the manifest), then the rename."""
    from mrsweep.output import write_parquet_atomic

    digest = benchmark(write_parquet_atomic, part_table, tmp_path / "p.parquet")
    assert digest.startswith("blake2b-128:")


@pytest.fixture(scope="module")
def bench_case_10_steps():
    """benches/bench.toml (2,000 scenarios) cut to 10 steps a scenario: the
    sweep's fixed costs beyond its kernel, nearly alone (benches/README.md,
    "sweep(jobs=1) and its kernel")."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import peers

    cfg, _ = peers.load_bench(10)
    return peers.bench_toml(10), cfg, peers.kernel_runner(cfg, cfg.n_scenarios)


@pytest.mark.benchmark(group="sweep-fixed")
def test_bench_case_sweep_jobs1_10_steps(benchmark, bench_case_10_steps, tmp_path):
    """sweep(jobs=1) end to end; compare with the kernel row below."""
    top, _, _ = bench_case_10_steps
    counter = itertools.count()

    def run():
        return mrsweep.sweep(top, output=tmp_path / f"run{next(counter)}", jobs=1, progress=False)

    out = benchmark.pedantic(run, rounds=9, iterations=1, warmup_rounds=1)
    assert len(mrsweep.read_results(out)) == 2_000


@pytest.mark.benchmark(group="sweep-fixed")
def test_bench_case_kernel_10_steps(benchmark, bench_case_10_steps):
    """The same scenarios in one _core.run_batch call."""
    _, _, run = bench_case_10_steps
    out = benchmark.pedantic(run, rounds=9, iterations=1, warmup_rounds=1)
    assert len(out["status"]) == 2_000
