"""Bouc–Wen at the stroke rates of a road bump, against an independent model.

The quarter-car bump case of issue 12 (m1 = 40 kg, m2 = 320 kg, c1 = 190 kN/m,
c2 = 22 kN/m, bilateral; a haversine bump 50 mm high and 1 m long at 12.5 m/s),
at dt = 5e-5 s with the default damper settings, used to stop as "diverged"
from the old stroke-rate guard. Here it runs, and agrees with Spencer et
al.'s equations written out below and integrated by scipy's DOP853 at
rtol = 1e-11 (the damper's parameters are the spencer1997 preset, typed in
from the paper's table, not read from the core)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mrsweep import _core
from scipy.integrate import solve_ivp

M1, M2, C1, C2 = 40.0, 320.0, 190e3, 22e3
HEIGHT, LENGTH, SPEED = 0.05, 1.0, 12.5
T_BUMP = LENGTH / SPEED
T_END, DT = 1.0, 5e-5
#: Spencer, Dyke, Sain & Carlson (1997), in SI.
BW = {
    "c0a": 2100.0,
    "c0b": 350.0,
    "k0": 4690.0,
    "c1a": 28300.0,
    "c1b": 295.0,
    "k1": 500.0,
    "alpha_a": 14000.0,
    "alpha_b": 69500.0,
    "gamma": 3.63e6,
    "beta": 3.63e6,
    "a": 301.0,
    "n": 2.0,
    "eta": 190.0,
}


def base(t: float) -> tuple[float, float]:
    if 0.0 <= t <= T_BUMP:
        w = 2.0 * math.pi / T_BUMP
        return 0.5 * HEIGHT * (1.0 - math.cos(w * t)), 0.5 * HEIGHT * w * math.sin(w * t)
    return (0.0, 0.0)


def rhs(t, s, volts, base=base, with_force=False):
    z1, v1, z2, v2, y, z, u = s
    z0, _ = base(t)
    x, xd = z2 - z1, v2 - v1
    alpha = BW["alpha_a"] + BW["alpha_b"] * u
    c1 = BW["c1a"] + BW["c1b"] * u
    c0 = BW["c0a"] + BW["c0b"] * u
    yd = (alpha * z + c0 * xd + BW["k0"] * (x - y)) / (c0 + c1)
    w = xd - yd
    zd = (
        -BW["gamma"] * abs(w) * z * abs(z) ** (BW["n"] - 1)
        - BW["beta"] * w * abs(z) ** BW["n"]
        + BW["a"] * w
    )
    fd = c1 * yd + BW["k1"] * x
    f1 = C1 * (z1 - z0)
    f2 = C2 * x + fd
    d = [v1, (f2 - f1) / M1, v2, -f2 / M2, yd, zd, -BW["eta"] * (u - volts)]
    return (d, fd) if with_force else d


def reference(volts: float) -> dict[str, float]:
    """a2_rms and z2_peak on the core's grid (its metrics start at step 1)."""
    t = np.arange(1, round(T_END / DT) + 1) * DT
    s0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, volts]
    # Piecewise at the bump's end, where the base's acceleration jumps.
    parts = []
    for lo, hi, s in ((0.0, T_BUMP, s0), (T_BUMP, T_END, None)):
        sol = solve_ivp(
            rhs,
            (lo, hi),
            s if s is not None else parts[-1].y[:, -1],
            method="DOP853",
            rtol=1e-11,
            atol=1e-14,
            dense_output=True,
            args=(volts,),
        )
        assert sol.success, sol.message
        parts.append(sol)
    a2, z2 = [], []
    for sol, lo, hi in ((parts[0], 0.0, T_BUMP), (parts[1], T_BUMP, T_END + 1e-12)):
        ts = t[(t > lo) & (t <= hi)] if lo > 0 else t[t <= hi]
        ys = sol.sol(ts)
        for k, tk in enumerate(ts):
            d = rhs(tk, ys[:, k], volts)
            a2.append(d[3])
            z2.append(ys[2, k])
    a2, z2 = np.array(a2), np.array(z2)
    assert len(a2) == len(t)
    return {"a2_rms": float(np.sqrt(np.mean(a2 * a2))), "z2_peak": float(np.max(np.abs(z2)))}


def core_inputs(kind: str, t_end: float, volts: float) -> tuple[dict, dict]:
    """The core's options and parameters of the passive Bouc–Wen plant above."""
    opts = {
        "disturbance.kind": kind,
        "damper.model": "bouc-wen",
        "plant.contact": "bilateral",
        "controller.law": "passive",
    }
    params = {
        "run.t_end": t_end,
        "run.dt": DT,
        "plant.m1": M1,
        "plant.m2": M2,
        "plant.c1": C1,
        "plant.c2": C2,
        "plant.beta1": 0.0,
        "controller.command": volts,
    }
    return opts, params


def core(volts: float, **extra: float) -> dict:
    opts, params = core_inputs("bump", T_END, volts)
    params.update(
        {
            "disturbance.height": HEIGHT,
            "disturbance.length": LENGTH,
            "disturbance.speed": SPEED,
            **extra,
        }
    )
    return _core.simulate(opts, params, 0, 0)[0]


@pytest.mark.parametrize("volts", [0.0, 2.0])
def test_bump_case_runs_and_matches_dop853(volts):
    got = core(volts)
    assert got["status"] == "ok"
    want = reference(volts)
    for name in ("a2_rms", "z2_peak"):
        err = abs(got[name] / want[name] - 1.0)
        print(f"{volts} V {name}: {got[name]:.6g} vs {want[name]:.6g} ({err:.2e})")
        # Issue 12 asks for 0.5 %. Measured: 2.1e-8 / 7.5e-8 (0 V), 7.4e-8 /
        # 3.0e-8 (2 V); the old RK4-on-z scheme, at damper.v_ref = 4, was 7e-4
        # off on a2_rms (the 1.413 against 1.414). With z's update in
        # closed form (issue 9): 1.9e-8 / 6.5e-8 (0 V), 7.6e-8 / 1.9e-8 (2 V).
        assert err < 7.5e-7, (name, got[name], want[name])


# --- Fast strokes (issue 9) ---------------------------------------------------
# Bouc–Wen at fast strokes (0.5–0.9 m/s: several of the old update's steps in
# φ per stage), against the same equations by DOP853: a harmonic base motion
# of 12 mm at 9 Hz (base velocity 0.68 m/s), bilateral, at dt = 5e-5 s, the
# core's damper force, m2's position and acceleration at every step against
# the reference at rtol = 1e-11. The check that the closed-form z update
# (rust/damper.rs: the spencer1997 class, n = 2 and β = γ) is at least as
# accurate as the RK4-in-φ update it replaced, measured on each.

AMP, FREQ = 12e-3, 9.0
T_FAST = 0.4


def harmonic(t: float) -> tuple[float, float]:
    w = 2.0 * math.pi * FREQ
    return AMP * math.sin(w * t), AMP * w * math.cos(w * t)


def fast_reference(volts: float, t: np.ndarray) -> dict[str, np.ndarray]:
    sol = solve_ivp(
        lambda t, s: rhs(t, s, volts, harmonic),
        (0.0, T_FAST),
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, volts],
        method="DOP853",
        rtol=1e-11,
        atol=1e-14,
        dense_output=True,
    )
    assert sol.success, sol.message
    ys = sol.sol(t)
    f, a2 = [], []
    for k, tk in enumerate(t):
        d, fd = rhs(tk, ys[:, k], volts, harmonic, with_force=True)
        f.append(fd)
        a2.append(d[3])
    return {"damper_force": np.array(f), "z2": ys[2], "a2": np.array(a2)}


def fast_core(volts: float) -> dict[str, np.ndarray]:
    opts, params = core_inputs("harmonic", T_FAST, volts)
    params.update({"disturbance.amplitude": AMP, "disturbance.freq_hz": FREQ})
    metrics, trace = _core.simulate(opts, params, 0, 1)
    assert metrics["status"] == "ok"
    return {k: np.asarray(v) for k, v in trace.items()}


#: max |core − reference| / max |reference| per signal, measured with the
#: RK4-in-φ update (main at 7b985f7) and with the closed form (2026-12-24):
#: 0 V: damper_force 2.037e-5 / 2.037e-5, z2 2.215e-6 / 2.195e-6, a2
#: 1.977e-5 / 1.977e-5; 2 V: 1.230e-4 / 1.230e-4, 4.480e-7 / 4.482e-7,
#: 1.212e-4 / 1.212e-4. Both are dominated by the time integration (RK4 at
#: dt on y and the plant; the net Δφ of a stage where the stroke reverses),
#: not by z's update (rust/damper.rs's unit test: the closed form within
#: 1.5e-15·z_b of z's equation, the RK4-in-φ update 1.2e-3·z_b). The bounds
#: are the RK4-in-φ figures plus 1 %: the closed form must not be less
#: accurate than the update it replaced.
BOUND = {
    0.0: {"damper_force": 2.06e-5, "z2": 2.24e-6, "a2": 2.0e-5},
    2.0: {"damper_force": 1.243e-4, "z2": 4.53e-7, "a2": 1.225e-4},
}


@pytest.mark.parametrize("volts", [0.0, 2.0])
def test_fast_strokes_match_dop853(volts):
    got = fast_core(volts)
    t = got["t"]
    assert np.allclose(got["z0"], AMP * np.sin(2.0 * math.pi * FREQ * t), rtol=0, atol=1e-15)
    rate = np.abs(np.diff(got["z2"] - got["z1"])) / DT
    assert rate.max() > 0.3, rate.max()  # fast enough for several steps in φ
    want = fast_reference(volts, t)
    for name, bound in BOUND[volts].items():
        err = np.max(np.abs(got[name] - want[name])) / np.max(np.abs(want[name]))
        print(f"{volts} V {name}: max rel. error {err:.3e}, stroke rate up to {rate.max():.2f} m/s")
        assert err < bound, (name, err)
