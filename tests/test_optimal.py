"""The model-based laws (rust/model_laws.rs, python/mrsweep/optimal.py) against
outside truth: python-control's LQR, Kalman and Lyapunov solutions and its
closed-loop simulations of the same linear plant; the switching rules
recomputed from recorded traces."""

from __future__ import annotations

import warnings

import control
import mrsweep
import numpy as np
import pytest
from mrsweep import _core
from mrsweep.errors import ConfigError
from mrsweep.optimal import kalman_filter, lqr_gain, lyapunov_pb, outputs, plant_matrices

V_EPS = 1e-6  # the core's guard on the stroke rate (rust/controller.rs)

PLANT = {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3, "contact": "bilateral"}
FLAT = {f"plant.{k}": v for k, v in PLANT.items() if k != "contact"}


def config(controller: dict, *, dt: float = 1e-4, t_end: float = 0.3, damper=None, dist=None):
    return {
        "run": {"t_end": t_end, "dt": dt},
        "plant": dict(PLANT),
        "damper": damper or {"model": "viscous", "beta_min": 0.0, "beta_max": 2e4},
        "controller": controller,
        "disturbance": dist or {"kind": "harmonic", "amplitude": 1e-3, "freq_hz": 4.0},
    }


def load(cfg: dict) -> mrsweep.Config:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the idealised (unbounded) range warns
        return mrsweep.load_config(cfg)


def trace(cfg: dict, every: int = 1):
    c = load(cfg)
    r = mrsweep.simulate(c, 0, every=every)
    assert r.metrics["status"] == "ok"
    return c, r.trace


WEIGHTS = {"w_z2": 1.0, "w_a2": 1e-6, "w_stroke": 0.5, "q_v2": 0.1, "w_force": 1e-9}


def test_the_lqr_gain_is_python_controls():
    p = {**FLAT, **{f"controller.{k}": v for k, v in WEIGHTS.items()}}
    a, b, _ = plant_matrices(p, {})
    c, d = outputs(p)
    w = np.diag([1.0, 1e-6, 0.5])
    q = np.diag([0, 0, 0, 0.1]) + c.T @ w @ c
    k_ref, _, _ = control.lqr(a, b, q, 1e-9 + d.T @ w @ d, c.T @ w @ d)
    k = lqr_gain(p, {})
    # Measured: 4e-14 relative.
    np.testing.assert_allclose(k, k_ref, rtol=1e-10)


def test_clipped_optimal_on_an_unbounded_viscous_range_is_the_active_lqr():
    """Free response from an initial state: the z2 trace against python-control's
    continuous closed-loop LQR simulation (A - BK) of the same plant."""
    dt, t_end = 2e-6, 0.5
    cfg = config(
        {"law": "clipped-optimal", "w_z2": 1.0, "w_force": 1e-9},
        dt=dt,
        t_end=t_end,
        damper={"model": "viscous", "beta_min": -np.inf, "beta_max": np.inf},
        dist={"kind": "harmonic", "amplitude": 0.0, "freq_hz": 5.0},
    )
    cfg["run"]["initial_state"] = {"z2": 1e-3, "v1": 0.01}
    c, tr = trace(cfg, every=50)
    case = c.cases[0]
    a, b, _ = plant_matrices(case.params, case.options)
    k = lqr_gain(case.params, case.options)
    closed = control.ss(a - b @ k, np.zeros((4, 1)), np.eye(4), 0)
    t = tr["t"].to_numpy()
    ref = control.initial_response(closed, T=t, X0=[0.0, 0.01, 1e-3, 0.0]).outputs[2]
    err = np.max(np.abs(tr["z2"].to_numpy() - ref)) / np.max(np.abs(ref))
    # Measured: 1.2e-6 of peak (the command is held over each step, and the
    # stroke-rate guard acts at the zero crossings).
    assert err < 1e-5, err


def test_clipped_optimal_under_base_motion_is_the_active_lqr():
    dt, t_end, f, amp = 2e-6, 0.5, 8.0, 1e-3
    cfg = config(
        {"law": "clipped-optimal", **WEIGHTS},
        dt=dt,
        t_end=t_end,
        damper={"model": "viscous", "beta_min": -np.inf, "beta_max": np.inf},
        dist={"kind": "harmonic", "amplitude": amp, "freq_hz": f},
    )
    c, tr = trace(cfg, every=50)
    case = c.cases[0]
    a, b, e = plant_matrices(case.params, case.options)
    k = lqr_gain(case.params, case.options)
    closed = control.ss(a - b @ k, e, np.eye(4), 0)
    t = np.arange(0.0, t_end + dt / 2, dt)
    w = 2 * np.pi * f
    u = np.vstack([amp * np.sin(w * t), amp * w * np.cos(w * t)])
    ref = control.forced_response(closed, T=t, U=u).outputs[2][::50]
    err = np.max(np.abs(tr["z2"].to_numpy() - ref)) / np.max(np.abs(ref))
    # Measured: 5.0e-5 of peak (1.4e-5 at dt = 1e-6: the held command's O(dt^2)).
    assert err < 1e-4, err


def test_clipped_optimal_on_a_bounded_viscous_damper_is_the_clip_of_fc_over_sdot():
    cfg = config({"law": "clipped-optimal", **WEIGHTS})
    c, tr = trace(cfg)
    k = lqr_gain(c.cases[0].params, c.cases[0].options).ravel()
    x = tr[["z1", "v1", "z2", "v2"]].to_numpy()
    fc = -(x @ k)
    ds = x[:, 3] - x[:, 1]
    want = np.clip(fc * ds / np.maximum(ds * ds, V_EPS**2), 0.0, 2e4)
    got = tr["cmd"].to_numpy()
    # Measured: 2e-12 N*s/m (the core's fused multiply-adds).
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    # Both ends are reached, and the clip is the issue's rule: beta_min when fc*sdot <= 0.
    assert (got == 0.0).any() and (got == 2e4).any() and ((got > 0) & (got < 2e4)).any()
    assert np.all(got[fc * ds <= 0] == 0.0)


def test_the_kalman_filter_is_python_controls_and_its_discretisation_exact():
    p = {**FLAT, "controller.kf_w": 10.0, "controller.kf_a2_rms": 0.01}
    p["controller.kf_stroke_rms"] = 1e-5
    h = 1e-4
    a, b, _ = plant_matrices(p, {})
    c_all, d_all = outputs(p)
    c, d = c_all[1:], d_all[1:]
    g = np.array([[0.0], [1.0], [0.0], [0.0]])
    v = np.diag([0.01**2 * h, 1e-5**2 * h])
    gain, _, _ = control.lqe(a, g, c, 10.0, v)
    phi, gamma = kalman_filter(p, {}, h)
    observer = control.ss(a - gain @ c, np.hstack([b - gain @ d, gain]), np.eye(4), 0)
    disc = control.sample_system(observer, h, method="zoh")
    # Measured: 1e-13 and 2e-12 relative.
    np.testing.assert_allclose(phi, disc.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(gamma, disc.B, rtol=1e-8, atol=1e-14)


def test_lqg_on_an_unbounded_viscous_range_is_the_continuous_lqg_loop():
    """The estimator integrated in the core (x̂ from 0, the plant from an
    initial state): z2 against python-control's 8-state LQG closed loop."""
    dt, t_end = 2e-6, 0.5
    cfg = config(
        {"law": "clipped-optimal", "variant": "lqg", "w_z2": 1.0, "w_force": 1e-9},
        dt=dt,
        t_end=t_end,
        damper={"model": "viscous", "beta_min": -np.inf, "beta_max": np.inf},
        dist={"kind": "harmonic", "amplitude": 0.0, "freq_hz": 5.0},
    )
    cfg["run"]["initial_state"] = {"z2": 1e-3}
    c, tr = trace(cfg, every=50)
    p, o = c.cases[0].params, c.cases[0].options
    a, b, _ = plant_matrices(p, o)
    k = lqr_gain(p, o)
    c_all, _ = outputs(p)
    cm = c_all[1:]
    g = np.array([[0.0], [1.0], [0.0], [0.0]])
    gain, _, _ = control.lqe(a, g, cm, 10.0, np.diag([0.01**2 * dt, 1e-5**2 * dt]))
    loop = np.block([[a, -b @ k], [gain @ cm, a - b @ k - gain @ cm]])
    closed = control.ss(loop, np.zeros((8, 1)), np.eye(8), 0)
    t = tr["t"].to_numpy()
    ref = control.initial_response(closed, T=t, X0=[0, 0, 1e-3, 0, 0, 0, 0, 0]).outputs[2]
    err = np.max(np.abs(tr["z2"].to_numpy() - ref)) / np.max(np.abs(ref))
    # Measured: 1.1e-5 of peak.
    assert err < 1e-4, err


def test_the_lyapunov_solution_is_python_controls():
    q = np.diag([1.0, 2.0, 3.0, 4.0])
    p = {**FLAT, **{f"controller.q_{s}": q[i, i] for i, s in enumerate(["z1", "v1", "z2", "v2"])}}
    a, b, _ = plant_matrices(p, {})
    ref = control.lyap(a.T, q) @ b
    np.testing.assert_allclose(lyapunov_pb(p, {}), ref.ravel(), rtol=1e-9)


def test_lyapunov_switches_on_minus_xPB_times_stroke_rate():
    cfg = config({"law": "lyapunov"})
    c, tr = trace(cfg)
    pb = lyapunov_pb(c.cases[0].params, c.cases[0].options)
    x = tr[["z1", "v1", "z2", "v2"]].to_numpy()
    on = -(x @ pb) * (x[:, 3] - x[:, 1]) > 0
    got = tr["cmd"].to_numpy()
    assert on.any() and (~on).any()
    np.testing.assert_array_equal(got, np.where(on, 2e4, 0.0))


def test_modulated_friction_holds_the_stroke_at_the_zeros_of_the_stroke_rate():
    cfg = config({"law": "modulated-friction", "g_n": 5e4})
    _, tr = trace(cfg)
    s = (tr["z2"] - tr["z1"]).to_numpy()
    ds = (tr["v2"] - tr["v1"]).to_numpy()
    held = np.empty_like(s)
    last, h = 0.0, 0.0
    for i in range(len(s)):  # the rule, step by step (a test, not the tool)
        if ds[i] * last <= 0:
            h = s[i]
        held[i], last = h, ds[i]
    want = np.clip(5e4 * np.abs(held) * np.abs(ds) / np.maximum(ds * ds, V_EPS**2), 0.0, 2e4)
    got = tr["cmd"].to_numpy()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    assert len(np.unique(held)) > 4


@pytest.mark.parametrize(
    ("f_cross", "same_as"),
    [(1e9, {"law": "skyhook", "variant": "on-off"}), (1e-9, {"law": "add"})],
)
def test_sh_add_is_skyhook_below_its_crossover_and_add_above(f_cross, same_as):
    """f_cross far above every frequency: skyhook's test always; far below: ADD's."""
    dist = {"kind": "band-limited-noise", "rms": 1e-3, "f_lo": 1.0, "f_hi": 40.0}
    a = mrsweep.simulate(load(config({"law": "sh-add", "f_cross": f_cross}, dist=dist)), 0)
    b = mrsweep.simulate(load(config(same_as, dist=dist)), 0)
    np.testing.assert_array_equal(a.trace["cmd"].to_numpy(), b.trace["cmd"].to_numpy())
    assert a.metrics.keys() == b.metrics.keys()
    for k, v in a.metrics.items():  # NaN where a metric is undefined, in both
        np.testing.assert_array_equal(v, b.metrics[k], err_msg=k)


def test_sh_add_switches_by_its_crossover_on_the_recorded_trace():
    f_cross = 6.0
    dist = {"kind": "band-limited-noise", "rms": 1e-3, "f_lo": 1.0, "f_hi": 40.0}
    _, tr = trace(config({"law": "sh-add", "f_cross": f_cross}, dist=dist))
    cmd = tr["cmd"].to_numpy()
    s = (tr["z2"] - tr["z1"]).to_numpy()
    v2 = tr["v2"].to_numpy()
    ds = v2 - tr["v1"].to_numpy()
    # a2 as the law read it: under the command held before this sample.
    held = np.concatenate([[cmd[0]], cmd[:-1]])
    a2 = -(2e5 * s + held * ds) / 500.0
    alpha = 1.0 / (2 * np.pi * f_cross)
    low = v2**2 > alpha**2 * a2**2
    on = np.where(low, v2 * ds > 0, a2 * ds > 0)
    # Steps where a2's test is within rounding of 0 are left out (measured: none).
    np.testing.assert_array_equal(cmd[1:], np.where(on, 2e4, 0.0)[1:])
    assert low.any() and (~low).any()


def test_config_rules_of_the_model_laws():
    with pytest.raises(ConfigError) as e:
        load(config({"law": "clipped-optimal", "variant": "on-off"}))
    assert e.value.key == "controller.variant"
    with pytest.raises(ConfigError) as e:
        load(config({"law": "skyhook", "variant": "lqg"}))
    assert e.value.key == "controller.variant"
    with pytest.raises(ConfigError) as e:
        load(config({"law": "clipped-optimal", "gain_k": 1.0}))
    assert e.value.key == "controller.gain_k"
    cfg = config({"law": "lyapunov"})
    cfg["plant"]["beta1"] = 0.0
    with pytest.raises(ConfigError) as e:
        load(cfg)
    assert e.value.key == "plant.beta1"
    bingham = {"model": "bingham", "c0": 800.0, "fy0": 40.0, "fy_gain": 400.0}
    c = load(config({"law": "modulated-friction", "force_tracking": True}, damper=bingham))
    assert c.cases[0].options["controller.force_tracking"] == "true"
    c = load(config({"law": "clipped-optimal"}))
    assert c.cases[0].options["controller.variant"] == "lqr"


def test_a_swept_weight_gets_its_own_design_per_value(tmp_path):
    """Sweeping w_force (and q_v2) equals one case per value, bit for bit."""
    cfg = config({"law": "clipped-optimal", "variant": "lqg", "w_force": [1e-10, 1e-9]})
    cfg["controller"]["q_v2"] = {"uniform": [0.0, 1.0]}
    cfg["run"].update(replications=3, t_end=0.2, seed=4)
    swept = mrsweep.read_results(mrsweep.sweep(cfg, output=tmp_path / "a", progress=False))
    for i, row in swept.iterrows():
        one = config(
            {
                "law": "clipped-optimal",
                "variant": "lqg",
                "w_force": float(row["controller.w_force"]),
                "q_v2": float(row["controller.q_v2"]),
            }
        )
        one["run"].update(t_end=0.2)
        case = load(one).cases[0]
        m, _ = _core.simulate(case.options, case.params, int(row["seed"]), 0)
        for k in ("z2_abs_integral", "a2_rms", "f2_peak"):
            assert m[k] == row[k], (i, k)
    assert swept["z2_abs_integral"].nunique() == len(swept)
    # mrsweep.simulate designs the scenario's own gains too.
    r = mrsweep.simulate(load(cfg), 4, every=0)
    assert (
        r.metrics["z2_abs_integral"] == swept.loc[swept.scenario_id == 4, "z2_abs_integral"].item()
    )


def test_the_derived_names_are_the_cores():
    from mrsweep.optimal import derived_params

    known = {f"{n}.{i}" for n, c in _core.schema()["derived"].items() for i in range(c)}
    p = {**FLAT, "run.dt": 1e-4}
    lqg = derived_params({"controller.law": "clipped-optimal", "controller.variant": "lqg"}, p)
    lyap = derived_params({"controller.law": "lyapunov"}, p)
    assert set(lqg) | set(lyap) == known
