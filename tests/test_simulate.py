"""The public one-scenario API: mrsweep.simulate on a config."""

from __future__ import annotations

import mrsweep
import numpy as np
import pytest
from mrsweep import _core

CONFIG = {
    "run": {"name": "t", "seed": 3, "t_end": 0.5, "dt": 1e-4, "replications": 3},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"model": "viscous", "beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "pid", "bias": 1000.0, "kp": [0.0, 3e5], "kd": [0.0, 2e3]},
    "disturbance": {"kind": "band-limited-noise", "rms": 2e-3, "f_lo": 2.0, "f_hi": 40.0},
}
TRACE_COLUMNS = [
    "t",
    "z0",
    "v0",
    "z1",
    "v1",
    "z2",
    "v2",
    "a2",
    "cmd",
    "beta2",
    "damper_force",
    "f2",
]


def test_simulate_returns_every_metric_and_the_trace():
    res = mrsweep.simulate(CONFIG, scenario=5, every=10)
    assert set(mrsweep.METRIC_NAMES) <= set(res.metrics)
    assert res.status == "ok" and res.success and "t_end" in res.message
    assert list(res.trace.columns) == TRACE_COLUMNS
    assert len(res.trace) == 5000 // 10 + 1
    np.testing.assert_allclose(np.diff(res.trace["t"]), 1e-3)
    assert res.trace.attrs["units"]["z2"] == "m"
    # the trace's cmd is the coefficient in effect (no lag): beta2 == cmd
    np.testing.assert_array_equal(res.trace["beta2"], res.trace["cmd"])


def test_simulate_equals_the_sweep_kernel_bit_for_bit():
    # simulate() takes the scalar path, the batch kernel the SIMD lanes:
    # the same operations in the same order give the same bits.
    cfg = mrsweep.load_config(CONFIG)
    chunk = cfg.chunk(0, cfg.n_scenarios)
    out = _core.run_batch(chunk.case.options, chunk.case.params, chunk.columns, chunk.seed)
    for k in range(cfg.n_scenarios):
        m = mrsweep.simulate(cfg, scenario=k, every=0).metrics
        for name in mrsweep.METRIC_NAMES:
            assert m[name] == out[name][k] or (np.isnan(m[name]) and np.isnan(out[name][k])), name


def test_common_random_numbers_across_gains():
    # Every grid point at replicate r sees the same disturbance.
    z0 = [mrsweep.simulate(CONFIG, scenario=k, every=100).trace["z0"] for k in (1, 4, 7, 10)]
    for other in z0[1:]:
        np.testing.assert_array_equal(z0[0], other)
    assert not np.array_equal(z0[0], mrsweep.simulate(CONFIG, scenario=2, every=100).trace["z0"])


@pytest.mark.parametrize("scenario", [-1, 12])
def test_scenario_out_of_range_is_a_config_error(scenario):
    with pytest.raises(mrsweep.ConfigError) as e:
        mrsweep.simulate(CONFIG, scenario=scenario)
    assert e.value.key == "scenario"


def test_diverged_scenario_has_a_message():
    cfg = {
        **CONFIG,
        "damper": {"beta_min": -np.inf, "beta_max": np.inf},
        "controller": {"law": "passive", "command": -1e5},
    }
    with pytest.warns(mrsweep.MrsweepWarning):
        res = mrsweep.simulate(cfg, every=0)
    assert res.status == "diverged" and not res.success
    assert "diverged" in res.message


@pytest.mark.parametrize("n", [5e4, [100.0, 3e4]])
def test_rules_only_the_core_knows_are_config_errors_at_load(n):
    # The forward-Euler derivative filter needs n·dt < 2; the loader asks the
    # core to build every case at its axes' extremes, so this fails at load.
    cfg = {**CONFIG, "controller": {**CONFIG["controller"], "n": n}}
    with pytest.raises(mrsweep.ConfigError) as e:
        mrsweep.load_config(cfg)
    assert e.value.key == "controller.n" and "n·h" in e.value.rule
