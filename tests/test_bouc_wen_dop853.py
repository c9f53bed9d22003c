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


def rhs(t, s, volts):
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
    return [v1, (f2 - f1) / M1, v2, -f2 / M2, yd, zd, -BW["eta"] * (u - volts)]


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


def core(volts: float, **extra: float) -> dict:
    opts = {
        "disturbance.kind": "bump",
        "damper.model": "bouc-wen",
        "plant.contact": "bilateral",
        "controller.law": "passive",
    }
    params = {
        "run.t_end": T_END,
        "run.dt": DT,
        "plant.m1": M1,
        "plant.m2": M2,
        "plant.c1": C1,
        "plant.c2": C2,
        "plant.beta1": 0.0,
        "disturbance.height": HEIGHT,
        "disturbance.length": LENGTH,
        "disturbance.speed": SPEED,
        "controller.command": volts,
        **extra,
    }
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
        # off on a2_rms (the 1.413 against 1.414).
        assert err < 7.5e-7, (name, got[name], want[name])
