"""The peers of benches/peers.py compute the same physics as mrsweep's kernel.

The numpy and numba peers transcribe the kernel operation by operation (a
fair speed comparison), so their agreement is bit-level identity of two
implementations, not evidence that either is right; the truths are in
test_physics.py and rust/truth_tests.rs. scipy's solve_ivp and the C
reference are written independently.

The peers benchmark is only meaningful if every peer does the same work; this
checks it on a tiny case (16 scenarios of the bench grid x 2,000 steps) in a
few seconds: numpy (and numba, where installed) to 1e-9 relative on every
metric, scipy's adaptive solve_ivp (continuous-time PID) to 1e-3, and the
hand-written C reference (the directory $MRSWEEP_PERF_REFERENCE names, where it
and gcc are present) through its checksum, over its whole gain grid.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mrsweep import _core

BENCHES = Path(__file__).resolve().parent.parent / "benches"
STEPS = 2000


def _load_peers():
    spec = importlib.util.spec_from_file_location("peers", BENCHES / "peers.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["peers"] = mod
    spec.loader.exec_module(mod)
    return mod


peers = _load_peers()


@pytest.fixture(scope="module")
def tiny():
    """(BenchCase of 16 scenarios spread over the grid, the kernel's metrics)."""
    cfg, bc = peers.load_bench(STEPS)
    ids = np.linspace(0, bc.n - 1, 16).round().astype(int)
    case = cfg.cases[0]
    ch = cfg.chunk(0, cfg.n_scenarios)
    cols = {k: v[ids].copy() for k, v in ch.columns.items()}
    want = _core.run_batch(case.options, case.params, cols, ch.seed[ids].copy())
    assert (want["status"] == 0).all()
    return bc.subset(ids), {k: want[k] for k in peers.METRICS}


def test_bench_config_is_the_issue_case():
    cfg, bc = peers.load_bench()
    assert cfg.n_scenarios == 2000 and bc.n_steps == 50_000 and bc.dt == 1e-4
    assert sorted(set(bc.kp)) == [1e5 * i for i in range(10)]
    assert sorted(set(bc.ki)) == [1e4 * i for i in range(10)]
    assert sorted(set(bc.kd)) == [500.0 * i for i in range(20)]
    assert (bc.m1, bc.m2, bc.c1, bc.c2, bc.beta1) == (50.0, 500.0, 2e6, 2e5, 2e3)
    assert (bc.beta_min, bc.beta_max, bc.bias, bc.n_filter) == (200.0, 2e4, 1000.0, 100.0)
    assert (bc.amplitude, bc.freq_hz) == (1e-3, 15.0)


def test_numpy_peer_agrees_with_kernel(tiny):
    bc, want = tiny
    got = peers.run_numpy(bc)
    d, where = peers.max_rel_diff(got, want)
    assert d <= peers.AGREE_EXACT, (d, where)


def test_numba_peers_agree_with_kernel(tiny):
    pytest.importorskip("numba")
    sys.path.insert(0, str(BENCHES))
    try:
        import peers_numba as pn
    finally:
        sys.path.remove(str(BENCHES))
    bc, want = tiny
    for name, (acc, bad) in {
        "lanes": pn.lanes(bc),
        "scalar": pn.scalar(bc),
        "scalar-table": pn.scalar(bc, table=True),
    }.items():
        got = peers.metrics_from_matrix(acc, bc.n_steps, bc.dt, bad)
        d, where = peers.max_rel_diff(got, want)
        assert d <= peers.AGREE_EXACT, (name, d, where)


def test_scipy_peer_agrees_with_kernel(tiny):
    pytest.importorskip("scipy")
    bc, want = tiny
    ids = np.array([0, 15])  # no gains, and the largest gains
    got = peers.run_scipy(bc.subset(ids))
    d, where = peers.max_rel_diff(got, peers.pick(want, ids))
    assert d <= peers.AGREE_SCIPY, (d, where)


@pytest.mark.parametrize("amplitude", [None, 1e-2], ids=["bench-1mm", "saturating-1cm"])
def test_c_reference_checksum_matches_kernel(tmp_path, amplitude):
    # All 2,000 of the C reference's own scenarios: its whole kp x ki x kd grid
    # (kd up to 9,500), once on the bench case and once on a copy built with a
    # 1 cm base, where the PID saturates at both ends and element 1 lifts off.
    if not (peers.PERF_REFERENCE / "limit.c").is_file() or shutil.which("gcc") is None:
        pytest.skip("the C reference ($MRSWEEP_PERF_REFERENCE) or gcc not available")
    exe, msg = peers.build_c_reference(tmp_path, amplitude=amplitude)
    assert exe is not None, msg
    n = 2000
    c = peers.run_c_reference(exe, n, 1)
    cfg, _ = peers.load_bench()  # limit.c always runs the full 50,000 steps
    case = cfg.cases[0]
    seeds = np.zeros(n, dtype=np.uint64) + cfg.chunk(0, 1).seed[0]
    work = peers.c_reference_work(n, amplitude)
    assert len(set(work["controller.kd"])) == 20 and work["controller.kd"].max() == 9500.0
    m = _core.run_batch(case.options, case.params, work, seeds)
    assert (m["status"] == 0).all()
    if amplitude is not None:
        assert (m["saturation_fraction"] > 0).mean() > 0.5, "the case must saturate"
        assert m["saturation_fraction"].max() > 0.2
        assert (m["contact_loss_fraction"] > 0).any(), "the case must lose contact"
    mine = float(np.sum((m["z2_peak"] + m["z2_rms"]) + m["z2_abs_integral"]))
    # Measured: 1.3e-15 (1 mm) and 3.1e-15 (1 cm) relative: the same
    # operations, summed in another order.
    assert abs(mine - c["checksum"]) <= 3e-14 * abs(mine), (mine, c["checksum"])


def _predefined(flags: list[str]) -> set[str]:
    """The macros gcc predefines under `flags` (what the build may use)."""
    r = subprocess.run(
        ["gcc", *flags, "-dM", "-E", "-x", "c", "/dev/null"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(r.stdout.splitlines())


def test_c_reference_avx2_build_is_the_native_build_without_avx512():
    # ab.py's c-ref-avx2-1t row: on an AVX-512 machine the C reference's
    # -march=native build may use AVX-512VL's 32 ymm registers, where the
    # kernel's avx2 variant has AVX2's 16; the row builds it without them and
    # otherwise alike (AVX2, FMA, the host's tuning).
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    cpu_flags = peers.cpu_flags()
    if not {"avx2", "fma"} <= cpu_flags:
        pytest.skip("this CPU has no AVX2 + FMA")
    native = _predefined(peers.C_FLAGS)
    avx2 = _predefined(peers.C_AVX2_FLAGS)
    assert {"#define __AVX2__ 1", "#define __FMA__ 1"} <= avx2
    assert not any(m.startswith("#define __AVX512") for m in avx2), sorted(avx2)
    # Only AVX-512 (and the alignment it brings) removed; nothing added.
    assert avx2 - native <= {"#define __BIGGEST_ALIGNMENT__ 32"}
    gone = {m.split()[1] for m in native - avx2}
    assert all(g.startswith("__AVX512") or g == "__BIGGEST_ALIGNMENT__" for g in gone), gone
    if "avx512f" in cpu_flags:
        assert "__AVX512F__" in gone


def test_max_rel_diff():
    a = {k: np.array([1.0, 0.0, np.nan]) for k in peers.METRICS}
    b = {k: np.array([1.0, 0.0, np.nan]) for k in peers.METRICS}
    assert peers.max_rel_diff(a, b)[0] == 0.0
    b["cmd_mean"] = np.array([1.0 + 1e-6, 0.0, np.nan])
    d, where = peers.max_rel_diff(a, b)
    assert where == "cmd_mean" and d == pytest.approx(1e-6, rel=1e-5)
    b["z2_rms"] = np.array([1.0, 0.0, 1.0])
    assert peers.max_rel_diff(a, b)[0] == np.inf


def test_scaling_row_runs():
    r = subprocess.run(
        [
            sys.executable,
            str(BENCHES / "peers.py"),
            "--scaling-row",
            "16",
            "100",
            "--scaling-min-time",
            "0",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    row = json.loads(r.stdout.strip().splitlines()[-1])
    assert row["scenarios"] == 16 and row["steps_checked"] == 1600
    assert row["ns_per_scenario_step"] > 0 and row["rss_peak_mib"] > 0


def test_paper_like_for_like_copy_is_the_paper_with_the_baselines_columns(tmp_path):
    """ab.py's like-for-like paper row runs the same 20,100 scenarios as
    examples/paper.toml, computing the baseline's 14 metric columns with the
    standards off: everything but [metrics] is the paper's."""
    import warnings

    from mrsweep.config import load_config

    peers = _load_peers()
    spec = importlib.util.spec_from_file_location("ab", BENCHES / "ab.py")
    ab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab)
    paper = BENCHES.parent / "examples" / "paper.toml"
    copy = ab.paper_base14(paper, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = load_config(paper), load_config(copy)
    assert set(peers.METRICS) < set(a.metric_columns)  # the default: every metric
    assert list(b.metric_columns) == peers.METRICS
    assert (b.n_scenarios, b.seed, b.replications) == (a.n_scenarios, a.seed, a.replications)
    assert [c.name for c in b.cases] == [c.name for c in a.cases]

    def without_metrics(d):
        return {k: v for k, v in d.items() if not k.startswith("metrics.")}

    for ca, cb in zip(a.cases, b.cases, strict=True):
        assert (ca.first_id, ca.n_scenarios) == (cb.first_id, cb.n_scenarios)
        assert ca.axis_keys == cb.axis_keys
        assert without_metrics(ca.params) == without_metrics(cb.params)
        assert without_metrics(ca.options) == without_metrics(cb.options)
        assert cb.options["metrics.standards"] == "off"
    with pytest.raises(SystemExit, match="metrics"):
        ab.paper_base14(copy, tmp_path / "again")
