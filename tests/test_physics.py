"""The core against truths that do not come from it: the linear model's
analytic frequency response, an independent scipy integration of the
nonlinear (contact-loss) model, RK4's order, energy, statistics."""

from __future__ import annotations

import math

import mrsweep
import numpy as np
import pytest
from conftest import core_run
from scipy.integrate import solve_ivp


def analytic_transmissibility(f_hz, m1, m2, c1, c2, b1, b2):
    """|Z2/Z0| of the linear 2-DOF base-excited model, solved independently."""
    w = 2 * np.pi * f_hz
    jw = 1j * w
    a = np.array(
        [
            [-(w**2) * m1 + jw * (b1 + b2) + c1 + c2, -(jw * b2 + c2)],
            [-(jw * b2 + c2), -(w**2) * m2 + jw * b2 + c2],
        ]
    )
    rhs = np.array([c1 + jw * b1, 0.0])
    z = np.linalg.solve(a, rhs)
    return abs(z[1])


#: Frequency (Hz) -> tolerance: 10x the measured relative error (in the
#: comment), the transient left of the slow mode after 5 s and RK4's error.
FRF_TOLERANCE = {
    1.0: 4e-6,  # measured 3.5e-7
    3.2: 7e-5,  # measured 7.0e-6
    8.0: 1.2e-5,  # measured 1.1e-6
    32.0: 7e-6,  # measured 6.7e-7
    60.0: 1.6e-4,  # measured 1.6e-5 (|H| is small there: the decaying slow mode shows)
}


@pytest.mark.parametrize("f_hz", list(FRF_TOLERANCE))
def test_bilateral_steady_state_matches_analytic_frequency_response(f_hz):
    # Frequencies span both resonances (≈3.1 Hz and ≈33 Hz); the metric
    # window [5 s, 10 s] holds a whole number of periods at each.
    m, _ = core_run(
        {"plant.contact": "bilateral"},
        run__t_end=10.0,
        run__t_start_metrics=5.0,
        disturbance__freq_hz=f_hz,
        disturbance__amplitude=1e-3,
    )
    want = analytic_transmissibility(f_hz, 50, 500, 2e6, 2e5, 2e3, 2000.0)
    assert m["status"] == "ok"
    assert m["transmissibility"] == pytest.approx(want, rel=FRF_TOLERANCE[f_hz])


def reference_metrics(t_end, dt, amplitude, f_hz, beta2):
    """The unilateral model integrated by DOP853, written here from the README's "The model"."""
    m1, m2, c1, c2, b1, g = 50.0, 500.0, 2e6, 2e5, 2e3, 9.81
    d1, d2 = (m1 + m2) * g / c1, m2 * g / c2
    w = 2 * np.pi * f_hz

    def rhs(t, y):
        z1, v1, z2, v2 = y
        z0, v0 = amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)
        s1, s2 = z1 - z0, z2 - z1
        f1 = b1 * (v1 - v0) + c1 * s1 if s1 <= d1 else c1 * d1
        f2 = beta2 * (v2 - v1) + c2 * s2 if s2 <= d2 else c2 * d2
        return [v1, (f2 - f1) / m1, v2, -f2 / m2]

    n = round(t_end / dt)
    t_eval = np.arange(1, n + 1) * dt
    sol = solve_ivp(
        rhs,
        (0, t_end),
        [0, 0, 0, 0],
        method="DOP853",
        rtol=1e-11,
        atol=1e-14,
        t_eval=t_eval,
        max_step=2e-3,
    )
    assert sol.success
    z1, v1, z2, v2 = sol.y
    return {
        "z2_peak": np.abs(z2).max(),
        "z2_rms": np.sqrt(np.mean(z2**2)),
        "z2_abs_integral": np.abs(z2).sum() * dt,
        "v2_rms": np.sqrt(np.mean(v2**2)),
        "stroke2_peak": np.abs(z2 - z1).max(),
        "energy_dissipated": np.sum(np.where(z2 - z1 <= d2, beta2 * (v2 - v1) ** 2, 0.0)) * dt,
        "contact_loss_fraction": np.mean(
            (z1 - amplitude * np.sin(w * t_eval) > d1) | (z2 - z1 > d2)
        ),
    }


def test_unilateral_contact_loss_matches_scipy_dop853():
    # 1.5 cm at the object's resonance: m2 leaves its mount every cycle.
    t_end, dt, amp, f = 2.0, 1e-5, 0.015, 3.0
    want = reference_metrics(t_end, dt, amp, f, 2000.0)
    got, _ = core_run(
        run__t_end=t_end, run__dt=dt, disturbance__amplitude=amp, disturbance__freq_hz=f
    )
    assert want["contact_loss_fraction"] > 0.05, "scenario must lose contact"
    # 10x the measured relative error of each metric (measured in the comment);
    # the contact-loss fraction agrees exactly (measured 0), allowed one sample.
    tolerance = {
        "z2_peak": 1.6e-5,  # 1.6e-6
        "z2_rms": 4e-6,  # 3.8e-7
        "z2_abs_integral": 5e-7,  # 5.3e-8
        "v2_rms": 5e-6,  # 5.6e-7
        "stroke2_peak": 2e-4,  # 2.4e-5
        "energy_dissipated": 4e-5,  # 4.4e-6
    }
    assert set(tolerance) | {"contact_loss_fraction"} == set(want)
    for key, rel in tolerance.items():
        assert got[key] == pytest.approx(want[key], rel=rel), key
    n = round(t_end / dt)
    assert abs(got["contact_loss_fraction"] - want["contact_loss_fraction"]) <= 1.0 / n


def final_z2(dt):
    _, tr = core_run({"plant.contact": "bilateral"}, every=1, run__dt=dt, run__t_end=0.4)
    return tr["z2"][-1]


def test_rk4_observed_order_is_four():
    a, b, c = final_z2(8e-4), final_z2(4e-4), final_z2(2e-4)
    order = np.log2(abs(a - b) / abs(b - c))
    assert order == pytest.approx(4.0, abs=0.3)  # measured 3.92


def energy(tr, m1=50.0, m2=500.0, c1=2e6, c2=2e5):
    s1, s2 = tr["z1"], tr["z2"] - tr["z1"]
    return 0.5 * (m1 * tr["v1"] ** 2 + m2 * tr["v2"] ** 2 + c1 * s1**2 + c2 * s2**2)


@pytest.mark.parametrize("equations", ["newton", "as-printed"])
def test_undamped_free_vibration_energy(equations):
    _, tr = core_run(
        {"plant.contact": "bilateral", "plant.equations": equations},
        every=1,
        run__t_end=5.0,
        run__dt=5e-5,
        plant__beta1=0,
        damper__beta_min=0,
        controller__command=0,
        disturbance__amplitude=0,
        run__initial_state__z1=1e-3,
        run__initial_state__z2=-2e-3,
        run__initial_state__v2=0.05,
    )
    e = energy(tr)
    drift = np.max(np.abs(e - e[0])) / e[0]
    if equations == "newton":
        assert drift < 1e-8  # measured 1.1e-9
    else:
        assert drift > 1e-2, "the printed system should visibly gain or lose energy"


def test_heavily_preloaded_unilateral_equals_bilateral_exactly():
    uni, tu = core_run({"plant.contact": "unilateral"}, every=1, plant__gravity=1e4)
    bil, tb = core_run({"plant.contact": "bilateral"}, every=1, plant__gravity=1e4)
    assert uni == bil or all(
        (uni[k] == bil[k]) or (np.isnan(uni[k]) and np.isnan(bil[k])) for k in uni
    )
    np.testing.assert_array_equal(tu["z2"], tb["z2"])


@pytest.mark.parametrize("anti_windup", ["clamping", "back-calculation", "none"])
def test_pid_command_never_leaves_the_damper_range(anti_windup):
    m, tr = core_run(
        {"controller.law": "pid", "controller.anti_windup": anti_windup},
        every=1,
        controller__kp=5e7,
        controller__ki=1e6,
        controller__kd=1e6,
        controller__bias=1000,
        controller__kb=1e-3,
        disturbance__amplitude=5e-3,
        disturbance__freq_hz=3.0,
    )
    assert tr["cmd"].min() >= 200.0 and tr["cmd"].max() <= 2e4
    assert 0 < m["saturation_fraction"] < 1


def test_pid_anti_windup_none_recovers_later_than_clamping():
    # A slow 0.5 Hz base motion of 5 mm keeps e one-signed for a second: the
    # integrator saturates the command; count steps stuck at the limit.
    stuck = {}
    for mode in ["clamping", "none"]:
        _, tr = core_run(
            {"controller.law": "pid", "controller.anti_windup": mode},
            every=1,
            run__t_end=4.0,
            controller__ki=2e6,
            controller__bias=1000,
            disturbance__amplitude=5e-3,
            disturbance__freq_hz=0.5,
        )
        at_limit = (tr["cmd"] >= 2e4) | (tr["cmd"] <= 200)
        stuck[mode] = at_limit.mean()
    assert stuck["none"] > stuck["clamping"] + 0.02, stuck


def test_band_limited_noise_statistics_and_seeds():
    opts = {"disturbance.kind": "band-limited-noise"}
    params = {
        "run__t_end": 100.0,
        "run__dt": 1e-3,
        "disturbance__rms": 1e-3,
        "disturbance__f_lo": 5.0,
        "disturbance__f_hi": 20.0,
    }
    m, tr = core_run(opts, seed=11, every=1, **params)
    assert m["z0_rms"] == pytest.approx(1e-3, rel=0.02)  # measured 3.3e-3 (finite window)
    z0 = tr["z0"] - tr["z0"].mean()
    spec = np.abs(np.fft.rfft(z0)) ** 2
    freqs = np.fft.rfftfreq(len(z0), d=1e-3)
    inside = spec[(freqs >= 5.0) & (freqs <= 20.0)].sum() / spec.sum()
    assert inside >= 0.995  # measured 0.99939: 6e-4 leaks out of the band (window edges)
    again, _ = core_run(opts, seed=11, **params)
    other, _ = core_run(opts, seed=12, **params)
    assert again["z2_rms"] == m["z2_rms"]
    assert other["z2_rms"] != m["z2_rms"]


def test_diverging_run_is_marked_not_raised():
    m, _ = core_run(damper__beta_min=-np.inf, controller__command=-1e5, run__t_end=5.0)
    assert m["status"] == "diverged"
    assert 0 < m["diverged_at"] < 5.0
    assert np.isnan(m["z2_rms"])


def test_every_metric_is_its_definition_on_the_recorded_trace():
    # A PID run that saturates at both ends of [200, 2e4] and lifts m2 off:
    # each metric recomputed from README §Metrics on the trace's points
    # t_k = k·dt >= t_start_metrics (k >= 1).
    dt, t_start = 1e-4, 0.3
    m, tr = core_run(
        {"controller.law": "pid"},
        every=1,
        run__t_end=1.5,
        run__t_start_metrics=t_start,
        controller__kp=1e6,
        controller__kd=1e4,
        controller__bias=1000,
        disturbance__amplitude=0.02,
        disturbance__freq_hz=3.0,
    )
    w = {k: np.asarray(v)[round(t_start / dt) :] for k, v in tr.items()}
    d1, d2 = (50.0 + 500.0) * 9.81 / 2e6, 500.0 * 9.81 / 2e5
    stroke, rate = w["z2"] - w["z1"], w["v2"] - w["v1"]
    sat = (w["cmd"] <= 200.0) | (w["cmd"] >= 2e4)
    assert (w["cmd"] == 200.0).any() and (w["cmd"] == 2e4).any() and not sat.all()
    lifted = (w["z1"] - w["z0"] > d1) | (stroke > d2)
    assert 0.05 < lifted.mean() < 0.95
    rms = lambda x: np.sqrt(np.mean(x**2))
    want = {
        "z2_peak": np.abs(w["z2"]).max(),
        "z2_rms": rms(w["z2"]),
        "z2_abs_integral": np.abs(w["z2"]).sum() * dt,
        "v2_rms": rms(w["v2"]),
        "a2_rms": rms(w["a2"]),
        "a2_peak": np.abs(w["a2"]).max(),
        "stroke2_peak": np.abs(stroke).max(),
        "z0_rms": rms(w["z0"]),
        "transmissibility": rms(w["z2"]) / rms(w["z0"]),
        "f2_peak": np.abs(w["f2"]).max(),
        # The viscous damper's β2·ṡ2 times ṡ2 while in contact (not the force column).
        "energy_dissipated": np.sum(np.where(stroke <= d2, w["beta2"] * rate**2, 0.0)) * dt,
        "cmd_mean": w["cmd"].mean(),
        "saturation_fraction": sat.mean(),
        "contact_loss_fraction": lifted.mean(),
    }
    # Element 1's force into the foundation; C1·δ1 while lifted off.
    s1, r1 = w["z1"] - w["z0"], w["v1"] - w["v0"]
    f1 = np.where(s1 > d1, 2e6 * d1, 2e6 * s1 + 2e3 * r1)
    want["f1_rms"] = rms(f1)
    want["f1_peak"] = np.abs(f1).max()
    # No [force]: no transmissibility.
    want["force_transmissibility"] = want["transmissibility_db"] = math.nan
    standards = _standards_from_trace(tr, dt, round(t_start / dt))
    want.update(standards)
    assert set(want) == set(mrsweep.METRIC_NAMES)
    for name, value in want.items():
        if name in standards:
            continue
        # Measured: at most 2.1e-15 relative (summation order, fused multiply-adds).
        assert m[name] == pytest.approx(value, rel=2e-14, nan_ok=True), name
    for name, value in standards.items():
        # Measured: at most 1.9e-11 relative (9.7e-11 before the sections
        # were normalised; scipy's bilinear rounds its coefficients otherwise,
        # and the 0.4 Hz poles sit near z = 1).
        assert m[name] == pytest.approx(value, rel=2e-10), name


def _standards_from_trace(tr, dt: float, first: int) -> dict[str, float]:
    """The ISO 2631-1 and ISO 10816 metrics of README's metric table, from the
    standards' analog filters (ISO 2631-1:1997 Annex A, discretised by
    scipy.signal.bilinear; the ISO 10816 band's 2nd-order Butterworth edges
    by scipy.signal.butter at fs) run over the whole trace, then evaluated on
    the window k >= first."""
    from scipy.signal import bilinear, butter, lfilter

    fs, tau = 1.0 / dt, 2 * math.pi

    def cascade(x, sections):
        for b, a in sections:
            bz, az = bilinear(b, a, fs)
            x = lfilter(bz, az, x)
        return x

    def butter2(f, kind):
        return butter(2, tau * f, kind, analog=True)

    def transition(f3, f4, q4):
        w3, w4 = tau * f3, tau * f4
        return [1 / w3, 1.0], [1 / w4**2, 1 / (q4 * w4), 1.0]

    def step(f5, q5, f6, q6):
        w5, w6 = tau * f5, tau * f6
        g = (w5 / w6) ** 2
        return [g / w5**2, g / (q5 * w5), g], [1 / w6**2, 1 / (q6 * w6), 1.0]

    a2, v2 = np.asarray(tr["a2"]), np.asarray(tr["v2"])
    band = [butter2(0.4, "highpass"), butter2(100.0, "lowpass")]
    wk = cascade(a2, [*band, transition(12.5, 12.5, 0.63), step(2.37, 0.91, 3.35, 0.91)])[first:]
    wd = cascade(a2, [*band, transition(2.0, 2.0, 0.63)])[first:]
    # The ISO 10816 edges are prewarped: scipy's digital Butterworth design.
    vb = v2
    for f, kind in ((10.0, "highpass"), (1000.0, "lowpass")):
        vb = lfilter(*butter(2, f, kind, fs=fs), vb)
    vb = vb[first:]
    rms = lambda x: float(np.sqrt(np.mean(x**2)))
    n1 = round(1.0 / dt)
    running = np.convolve(wk**2, np.ones(n1), "valid") / n1
    v_rms = rms(vb)
    # ISO 10816-3:2009 Table A.2, group 2, flexible support (the defaults).
    zone = 1.0 + sum(v_rms * 1e3 >= b for b in (2.3, 4.5, 7.1))
    return {
        "v2_rms_iso10816": v_rms,
        "iso10816_zone": zone,
        "a2_wk_rms": rms(wk),
        "a2_wd_rms": rms(wd),
        "vdv": float(np.sum(wk**4) * dt) ** 0.25,
        "crest_factor": float(np.abs(wk).max()) / rms(wk),
        "mtvv": float(np.sqrt(running.max())),
    }


def test_pid_command_is_the_difference_equation():
    # README §Config: u = bias + Kp·e + Ki·I + Kd·D on e = −z2, with
    # I_k = I_{k−1} + h·e_k and the derivative filter N/(1 + N/s) by forward
    # Euler: D_k = N·(e_k − F_k), F_{k+1} = F_k + h·N·(e_k − F_k); without
    # anti-windup the command is clip(u). Evaluated as linear filters.
    from scipy.signal import lfilter

    h, n, kp, ki, kd, bias = 1e-4, 100.0, 3e7, 1e7, 2e4, 1000.0
    _, tr = core_run(
        {"controller.law": "pid", "controller.anti_windup": "none"},
        every=1,
        run__t_end=0.5,
        controller__kp=kp,
        controller__ki=ki,
        controller__kd=kd,
        controller__n=n,
        controller__bias=bias,
        disturbance__freq_hz=3.0,
    )
    e = -np.asarray(tr["z2"])
    integral = np.cumsum(e) * h
    # F_k = Σ_{j<k} hN(1 − hN)^{k−1−j} e_j: a one-pole filter delayed by one sample.
    f = lfilter([0.0, h * n], [1.0, -(1.0 - h * n)], e)
    u = bias + kp * e + ki * integral + kd * n * (e - f)
    want = np.clip(u, 200.0, 2e4)
    assert (
        (want == 200.0).any() and (want == 2e4).any() and ((want > 200) & (want < 2e4)).sum() > 100
    )
    # Measured: at most 3.6e-16 of the range (cumsum and lfilter rounding).
    np.testing.assert_allclose(tr["cmd"], want, rtol=0, atol=2e4 * 3e-15)
