#!/usr/bin/env python
"""mrsweep against its peers on the bench case (benches/bench.toml), side by side.

    python benches/peers.py [--scenarios N] [--repeats R] [--steps S] [--skip-slow]
                            [--json OUT]

One process runs, on the same machine at the same time, the same work — the
bench case of the performance issue: reference plant with gravity preload and
unilateral contact, viscous MR damper [200, 2e4], PID on beta2 sampled every
step (bias 1000, n = 100, clamping anti-windup) over a 10 x 10 x 20 kp x ki x kd
grid, harmonic base 1 mm at 15 Hz, dt = 1e-4 over 5 s, every the README's metric table metric:

  c-ref-1t / c-ref-2t   the hand-written C reference limit.c (the directory
                        $MRSWEEP_PERF_REFERENCE names), built as its `run`
                        script builds it, on 1 and 2 threads (it computes three
                        of the metrics; see benches/README.md)
  numpy                 arrays of all scenarios, a Python loop over the steps
  numba-scalar          @njit, one scenario at a time, the obvious loop
  numba-lanes           @njit, scenarios in blocks of 8 lanes (fastmath off)
  scipy-<method>        solve_ivp per scenario (a few scenarios; steps/s
                        extrapolated as simulated steps per second)
  mrsweep-kernel-1c     _core.run_batch on all scenarios in one call
  mrsweep-kernel-2c     two threads, each running half (the GIL is released)
  mrsweep-run-j2        `mrsweep run benches/bench.toml -j 2` as a subprocess

Every timing is repeated (--repeats, median reported); ratios are to the
one-core kernel measured in the same run. The slow peers run on fewer
scenarios or steps (steps/s is per RK4 step, so it is comparable). Every
peer's metrics are checked against mrsweep's on the scenarios it ran.

The peers mirror mrsweep's discrete algorithm operation by operation (no FMA),
so numpy and numba agree with the kernel to ~1e-13; see ``_step_doc`` below.
Exit status 1 when an agreement check fails (the speed targets are reported
as PASS/FAIL, not enforced). numba is an optional bench extra
(``pip install numba``): without it those peers are skipped with a message.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mrsweep import _core

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
BENCH_TOML = HERE / "bench.toml"
#: The hand-written C reference of the bench case (limit.c, model.h), not part
#: of this repository: the directory MRSWEEP_PERF_REFERENCE names, if set.
PERF_REFERENCE = Path(os.environ.get("MRSWEEP_PERF_REFERENCE", "/nonexistent"))

# The metric columns every peer computes, in the core's order: the README's
# metric table up to contact_loss_fraction (the force and standards' metrics
# after it are the core's alone, checked against outside truth in its tests).
METRICS = list(_core.METRIC_NAMES[: _core.METRIC_NAMES.index("contact_loss_fraction") + 1])

# Targets of the issue: the one-core kernel's steps/s over the peer's.
TARGETS = {
    "c-ref-1t": 0.8,
    "numba-lanes": 1.3,
    "numba-scalar": 5.0,
    "numpy": 12.0,
}
RUN_TARGET = 1.6  # mrsweep run -j 2 over the one-core kernel
VARIANT_TARGET = 2.0  # noise / 1 kHz PID within 2x of the harmonic kernel
AGREE_EXACT = 1e-9  # numpy / numba against the kernel
AGREE_SCIPY = 1e-3  # adaptive solve_ivp (continuous PID) against fixed-step RK4: measured 3.2e-4

_step_doc = """
The discrete algorithm (mrsweep's, mirrored by every peer). At step k, t = k*dt:
  z0, v0 = base(t)
  controller (every step): e = -z2; In = I + e*dt; dd = e - F; D = kdn*dd
      (kdn = kd*n); F += (dt*n)*dd; raw = bias + ((kp*e + ki*In) + D);
      cmd = min(max(raw, lo), hi); I = I if winding else In, winding =
      (raw > hi and ki*e > 0) or (raw < lo and ki*e < 0)
  k1 = f(x_k, base(t), cmd); if k >= 1 record the metrics of point k from x_k
      and k1; if k == n stop
  RK4 with cmd held, base at t, t + dt/2 (stages 2, 3), t + dt (stage 4).
Element k: f = beta*r + C*s while s <= delta, else C*delta (f2 = C2*s2 + cmd*r2);
a1 = (f2 - f1)*(1/m1), a2 = -f2*(1/m2).
"""


# ------------------------------------------------------------------ the case


@dataclass
class BenchCase:
    """The bench case as plain numbers, read from the mrsweep config so every
    implementation does exactly the work mrsweep does."""

    m1: float
    m2: float
    c1: float
    c2: float
    beta1: float
    gravity: float
    beta_min: float
    beta_max: float
    bias: float
    n_filter: float
    amplitude: float
    freq_hz: float
    phase: float
    dt: float
    n_steps: int
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n(self) -> int:
        return len(self.kp)

    @property
    def delta1(self) -> float:
        return (self.m1 + self.m2) * self.gravity / self.c1

    @property
    def delta2(self) -> float:
        return self.m2 * self.gravity / self.c2

    def subset(self, ids: np.ndarray, n_steps: int | None = None) -> BenchCase:
        ids = np.asarray(ids, dtype=np.int64)
        d = dict(self.__dict__)
        d.update(
            kp=self.kp[ids].copy(),
            ki=self.ki[ids].copy(),
            kd=self.kd[ids].copy(),
            ids=self.ids[ids].copy(),
        )
        if n_steps is not None:
            d["n_steps"] = int(n_steps)
        return BenchCase(**d)

    def consts(self) -> np.ndarray:
        """Plant/damper/controller constants as one float64 vector (for numba)."""
        return np.array(
            [
                1.0 / self.m1,
                1.0 / self.m2,
                self.c1,
                self.c2,
                self.beta1,
                self.delta1,
                self.delta2,
                self.c1 * self.delta1,
                self.c2 * self.delta2,
                self.beta_min,
                self.beta_max,
                self.bias,
                self.n_filter,
                self.dt,
            ],
            dtype=np.float64,
        )


def bench_toml(steps: int | None = None) -> dict[str, Any]:
    """benches/bench.toml as a dict, optionally with t_end = steps*dt."""
    with open(BENCH_TOML, "rb") as f:
        top = tomllib.load(f)
    if steps is not None:
        top["run"]["t_end"] = steps * float(top["run"]["dt"])
    return top


def load_bench(steps: int | None = None, top: dict[str, Any] | None = None):
    """(mrsweep Config, BenchCase) for the bench config (t_end = steps*dt)."""
    import mrsweep

    cfg = mrsweep.load_config(top if top is not None else bench_toml(steps))
    case = cfg.cases[0]
    ch = cfg.chunk(0, cfg.n_scenarios)
    p = case.params
    o = case.options
    if (
        o.get("disturbance.kind") != "harmonic"
        or o.get("controller.law") != "pid"
        or o.get("damper.model", "viscous") != "viscous"
        or o.get("plant.contact", "unilateral") != "unilateral"
        or o.get("controller.anti_windup", "clamping") != "clamping"
        or o.get("controller.measure", "z2") != "z2"
        or o.get("plant.equations", "newton") != "newton"
        or p.get("damper.tau", 0.0) != 0.0
        or "controller.rate_hz" in p
    ):
        raise SystemExit("peers.py implements the bench case only (see benches/bench.toml)")
    cols = {
        k: ch.columns.get(k, np.full(cfg.n_scenarios, p[k]))
        for k in ("controller.kp", "controller.ki", "controller.kd")
    }
    dt = p["run.dt"]
    bc = BenchCase(
        m1=p["plant.m1"],
        m2=p["plant.m2"],
        c1=p["plant.c1"],
        c2=p["plant.c2"],
        beta1=p["plant.beta1"],
        gravity=p["plant.gravity"],
        beta_min=p["damper.beta_min"],
        beta_max=p["damper.beta_max"],
        bias=p["controller.bias"],
        n_filter=p["controller.n"],
        amplitude=p["disturbance.amplitude"],
        freq_hz=p["disturbance.freq_hz"],
        phase=p.get("disturbance.phase", 0.0),
        dt=dt,
        n_steps=round(p["run.t_end"] / dt),
        kp=np.ascontiguousarray(cols["controller.kp"], dtype=np.float64),
        ki=np.ascontiguousarray(cols["controller.ki"], dtype=np.float64),
        kd=np.ascontiguousarray(cols["controller.kd"], dtype=np.float64),
        ids=np.arange(cfg.n_scenarios, dtype=np.int64),
    )
    return cfg, bc


# ------------------------------------------------------------- base motion


def _two_prod(a: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray]:
    """p, e with a*b = p + e exactly (Dekker's product; numpy has no fma)."""
    split = 134217729.0  # 2^27 + 1

    def halves(x):
        c = split * x
        hi = c - (c - x)
        return hi, x - hi

    p = a * b
    ah, al = halves(a)
    bh, bl = halves(np.float64(b))
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


def base_angle(freq_hz: float, t: np.ndarray, phase: float) -> np.ndarray:
    """2*pi*(f*t + phase/2pi) reduced to [-pi, pi] with f*t split exactly, as
    mrsweep reduces it (so the angle keeps its digits at late t)."""
    p, e = _two_prod(np.asarray(t, dtype=np.float64), freq_hz)
    r = (p - np.round(p)) + (e + phase / (2.0 * math.pi))
    return 2.0 * math.pi * (r - np.round(r))


def base_table(bc: BenchCase) -> tuple[np.ndarray, np.ndarray]:
    """z0, v0 at t_j = j*dt/2, j = 0..2n (shared by every scenario: the phase
    is fixed, so every scenario sees the same base motion)."""
    j = np.arange(2 * bc.n_steps + 1, dtype=np.float64)
    t = j * (0.5 * bc.dt)
    th = base_angle(bc.freq_hz, t, bc.phase)
    omega = 2.0 * math.pi * bc.freq_hz
    z0 = bc.amplitude * np.sin(th)
    v0 = (bc.amplitude * omega) * np.cos(th)
    return np.ascontiguousarray(z0), np.ascontiguousarray(v0)


def base_at(bc: BenchCase, t: float) -> tuple[float, float]:
    th = float(base_angle(bc.freq_hz, np.array([t]), bc.phase)[0])
    omega = 2.0 * math.pi * bc.freq_hz
    return bc.amplitude * math.sin(th), bc.amplitude * omega * math.cos(th)


# ------------------------------------------------------------------- metrics


def finish_metrics(acc: dict[str, np.ndarray], count: int, dt: float) -> dict[str, np.ndarray]:
    """Accumulated sums -> the README's metric table metrics, the same operations as mrsweep's
    Metrics::finish (rectangle rule)."""
    n = float(count)
    z2_rms = np.sqrt(acc["z2_sq"] / n)
    z0_rms = np.sqrt(acc["z0_sq"] / n)
    with np.errstate(invalid="ignore", divide="ignore"):
        tr = np.where(z0_rms > 0.0, z2_rms / z0_rms, np.nan)
    out = {
        "z2_peak": acc["z2_peak"],
        "z2_rms": z2_rms,
        "z2_abs_integral": acc["z2_abs"] * dt,
        "v2_rms": np.sqrt(acc["v2_sq"] / n),
        "a2_rms": np.sqrt(acc["a2_sq"] / n),
        "a2_peak": acc["a2_peak"],
        "stroke2_peak": acc["stroke_peak"],
        "z0_rms": z0_rms,
        "transmissibility": tr,
        "f2_peak": acc["f2_peak"],
        "energy_dissipated": acc["energy"] * dt,
        "cmd_mean": acc["cmd_sum"] / n,
        "saturation_fraction": acc["saturated"] / n,
        "contact_loss_fraction": acc["lifted"] / n,
    }
    bad = acc.get("bad")
    if bad is not None and np.any(bad):
        out = {k: np.where(bad, np.nan, v) for k, v in out.items()}
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


ACC_NAMES = [
    "z2_peak",
    "z2_sq",
    "z2_abs",
    "v2_sq",
    "a2_sq",
    "a2_peak",
    "stroke_peak",
    "z0_sq",
    "f2_peak",
    "energy",
    "cmd_sum",
    "saturated",
    "lifted",
]


def metrics_from_matrix(
    acc: np.ndarray, count: int, dt: float, bad: np.ndarray
) -> dict[str, np.ndarray]:
    """acc: (n_scenarios, 13) in ACC_NAMES order (the numba peers' layout)."""
    d = {name: acc[:, i].copy() for i, name in enumerate(ACC_NAMES)}
    d["bad"] = np.asarray(bad, dtype=bool)
    return finish_metrics(d, count, dt)


# ---------------------------------------------------------------- numpy peer


def run_numpy(bc: BenchCase) -> dict[str, np.ndarray]:
    """numpy vectorised across scenarios: one array per state, a Python loop
    over the steps (the peer a numpy user writes)."""
    z0t, v0t = base_table(bc)
    n = bc.n_steps
    N = bc.n
    dt = bc.dt
    h = dt
    half = 0.5 * h
    h6 = h / 6.0
    inv_m1 = 1.0 / bc.m1
    inv_m2 = 1.0 / bc.m2
    c1, c2, beta1 = bc.c1, bc.c2, bc.beta1
    d1, d2 = bc.delta1, bc.delta2
    f1_off, f2_off = c1 * d1, c2 * d2
    lo, hi = bc.beta_min, bc.beta_max
    kp, ki = bc.kp, bc.ki
    kdn = bc.kd * bc.n_filter
    hn = dt * bc.n_filter
    bias = bc.bias

    z1 = np.zeros(N)
    v1 = np.zeros(N)
    z2 = np.zeros(N)
    v2 = np.zeros(N)
    integ = np.zeros(N)
    filt = np.zeros(N)
    acc = {k: np.zeros(N) for k in ACC_NAMES}
    bad = np.zeros(N, dtype=bool)
    where = np.where

    def stage(tz1, tv1, tz2, tv2, bz, bv, cmd):
        s1 = tz1 - bz
        r1 = tv1 - bv
        s2 = tz2 - tz1
        r2 = tv2 - tv1
        f1 = where(s1 > d1, f1_off, beta1 * r1 + c1 * s1)
        f2 = where(s2 > d2, f2_off, c2 * s2 + cmd * r2)
        return (f2 - f1) * inv_m1, -f2 * inv_m2

    for k in range(n + 1):
        z0 = z0t[2 * k]
        v0 = v0t[2 * k]
        # PID, sampled every step.
        e = -z2
        int_new = integ + e * dt
        dd = e - filt
        deriv = kdn * dd
        filt = filt + hn * dd
        raw = bias + ((kp * e + ki * int_new) + deriv)
        cmd = np.minimum(np.maximum(raw, lo), hi)
        kie = ki * e
        winding = ((raw > hi) & (kie > 0.0)) | ((raw < lo) & (kie < 0.0))
        integ = where(winding, integ, int_new)
        # Stage 1, with the point outputs.
        s1 = z1 - z0
        r1 = v1 - v0
        s2 = z2 - z1
        r2 = v2 - v1
        lifted1 = s1 > d1
        f1 = where(lifted1, f1_off, beta1 * r1 + c1 * s1)
        fd = cmd * r2
        lifted2 = s2 > d2
        f2 = where(lifted2, f2_off, c2 * s2 + fd)
        a1k1 = (f2 - f1) * inv_m1
        a2k1 = -f2 * inv_m2
        if k >= 1:
            az2 = np.abs(z2)
            np.maximum(acc["z2_peak"], az2, out=acc["z2_peak"])
            acc["z2_sq"] += z2 * z2
            acc["z2_abs"] += az2
            acc["v2_sq"] += v2 * v2
            acc["a2_sq"] += a2k1 * a2k1
            np.maximum(acc["a2_peak"], np.abs(a2k1), out=acc["a2_peak"])
            np.maximum(acc["stroke_peak"], np.abs(s2), out=acc["stroke_peak"])
            acc["z0_sq"] += z0 * z0
            np.maximum(acc["f2_peak"], np.abs(f2), out=acc["f2_peak"])
            acc["energy"] += where(lifted2, 0.0, fd) * r2
            acc["cmd_sum"] += cmd
            acc["saturated"] += (cmd <= lo) | (cmd >= hi)
            acc["lifted"] += lifted1 | lifted2
        if k == n:
            break
        zm, vm, ze, ve = z0t[2 * k + 1], v0t[2 * k + 1], z0t[2 * k + 2], v0t[2 * k + 2]
        k2z1 = v1 + half * a1k1
        k2z2 = v2 + half * a2k1
        a1k2, a2k2 = stage(z1 + half * v1, k2z1, z2 + half * v2, k2z2, zm, vm, cmd)
        k3z1 = v1 + half * a1k2
        k3z2 = v2 + half * a2k2
        a1k3, a2k3 = stage(z1 + half * k2z1, k3z1, z2 + half * k2z2, k3z2, zm, vm, cmd)
        k4z1 = v1 + h * a1k3
        k4z2 = v2 + h * a2k3
        a1k4, a2k4 = stage(z1 + h * k3z1, k4z1, z2 + h * k3z2, k4z2, ze, ve, cmd)
        z1 = z1 + h6 * (((v1 + 2.0 * k2z1) + 2.0 * k3z1) + k4z1)
        z2 = z2 + h6 * (((v2 + 2.0 * k2z2) + 2.0 * k3z2) + k4z2)
        v1 = v1 + h6 * (((a1k1 + 2.0 * a1k2) + 2.0 * a1k3) + a1k4)
        v2 = v2 + h6 * (((a2k1 + 2.0 * a2k2) + 2.0 * a2k3) + a2k4)
        # Divergence (the README's metric table): a non-finite state or |z| > 1e3 m.
        bad |= ~((np.abs(z1) <= 1e3) & (np.abs(z2) <= 1e3) & np.isfinite(v1) & np.isfinite(v2))
    acc["bad"] = bad
    return finish_metrics(acc, n, dt)


# ---------------------------------------------------------------- scipy peer


def run_scipy(
    bc: BenchCase, method: str = "DOP853", rtol: float = 1e-10, atol: float = 1e-13
) -> dict[str, np.ndarray]:
    """solve_ivp per scenario, the way a scipy user writes it: one adaptive
    solve over [0, t_end] with the PID as continuous-time states (integral I,
    derivative filter F: dI/dt = e unless winding, dF/dt = n (e - F)), the
    metrics sampled at the bench's points t_k = k dt (k = 1..n, t_eval) with
    the same formulas. It therefore differs from mrsweep's discrete PID
    (forward-Euler states, zero-order hold) by O(dt) besides the integrator;
    the agreement check allows 1e-3."""
    from scipy.integrate import solve_ivp

    m1, m2, c1, c2, b1 = bc.m1, bc.m2, bc.c1, bc.c2, bc.beta1
    d1, d2 = bc.delta1, bc.delta2
    f1o, f2o = c1 * d1, c2 * d2
    lo, hi, bias, nf = bc.beta_min, bc.beta_max, bc.bias, bc.n_filter
    amp, w, ph = bc.amplitude, 2.0 * math.pi * bc.freq_hz, bc.phase
    n, dt = bc.n_steps, bc.dt
    t_eval = np.arange(1, n + 1) * dt
    th = base_angle(bc.freq_hz, t_eval, ph)
    z0 = amp * np.sin(th)
    rows = []
    sin, cos = math.sin, math.cos
    for i in range(bc.n):
        kp, ki, kdn = float(bc.kp[i]), float(bc.ki[i]), float(bc.kd[i]) * nf

        def rhs(t, y, kp=kp, ki=ki, kdn=kdn):
            z1, v1, z2, v2, integ, filt = y
            zb = amp * sin(w * t + ph)
            vb = amp * w * cos(w * t + ph)
            e = -z2
            raw = bias + kp * e + ki * integ + kdn * (e - filt)
            cmd = lo if raw < lo else (min(raw, hi))
            s1 = z1 - zb
            s2 = z2 - z1
            f1 = b1 * (v1 - vb) + c1 * s1 if s1 <= d1 else f1o
            f2 = cmd * (v2 - v1) + c2 * s2 if s2 <= d2 else f2o
            wind = (raw > hi and ki * e > 0.0) or (raw < lo and ki * e < 0.0)
            return (v1, (f2 - f1) / m1, v2, -f2 / m2, 0.0 if wind else e, nf * (e - filt))

        sol = solve_ivp(
            rhs, (0.0, n * dt), [0.0] * 6, method=method, rtol=rtol, atol=atol, t_eval=t_eval
        )
        if not sol.success:
            rows.append(None)
            continue
        z1, v1, z2, v2, integ, filt = sol.y
        e = -z2
        raw = bias + kp * e + ki * integ + kdn * (e - filt)
        cmd = np.clip(raw, lo, hi)
        s1 = z1 - z0
        s2 = z2 - z1
        r2 = v2 - v1
        l1 = s1 > d1
        l2 = s2 > d2
        fd = cmd * r2
        f2 = np.where(l2, f2o, c2 * s2 + fd)
        a2 = -f2 / m2
        rows.append(
            {
                "z2_peak": np.abs(z2).max(),
                "z2_sq": (z2 * z2).sum(),
                "z2_abs": np.abs(z2).sum(),
                "v2_sq": (v2 * v2).sum(),
                "a2_sq": (a2 * a2).sum(),
                "a2_peak": np.abs(a2).max(),
                "stroke_peak": np.abs(s2).max(),
                "z0_sq": (z0 * z0).sum(),
                "f2_peak": np.abs(f2).max(),
                "energy": (np.where(l2, 0.0, fd) * r2).sum(),
                "cmd_sum": cmd.sum(),
                "saturated": float(((cmd <= lo) | (cmd >= hi)).sum()),
                "lifted": float((l1 | l2).sum()),
            }
        )
    acc = {k: np.array([r[k] if r else np.nan for r in rows]) for k in ACC_NAMES}
    return finish_metrics(acc, n, dt)


# ------------------------------------------------------------ C reference


# The `run` script's flags. GCC contracts a*b + c into FMA by default (GNU C,
# -ffp-contract=fast) and -march=native may use AVX-512VL's 32 registers even
# at 256-bit width; STRICT_FLAGS builds the same source under the kernel's
# constraints (AVX2 only, no FMA contraction), for an informational row.
C_FLAGS = ["-O3", "-march=native", "-mprefer-vector-width=256", "-fopenmp", "-DL=8"]
# The `run` script's build without AVX-512 (its VL extension gives ymm16-31):
# on an AVX-512 machine the C reference as issue 9 describes it ("itself
# AVX2, 8 lanes"), with AVX2's 16 ymm registers as the kernel's avx2 variant
# has; the same host tuning and FMA contraction. On an AVX2-only CPU the
# same code as C_FLAGS.
C_AVX2_FLAGS = [*C_FLAGS, "-mno-avx512f"]
STRICT_FLAGS = [
    "-O3",
    "-march=x86-64-v3",
    "-ffp-contract=off",
    "-mprefer-vector-width=256",
    "-fopenmp",
    "-DL=8",
]


def build_c_reference(
    tmp: Path, flags: list[str] | None = None, name: str = "limit", amplitude: float | None = None
) -> tuple[Path | None, str]:
    """Builds the C reference's limit.c as its `run` script does (or with
    `flags`). `amplitude` (m) builds a copy whose base amplitude AMP is that
    instead of 1 mm (e.g. 1 cm: the PID saturates at both ends and element 1
    lifts off). Returns (binary or None, message)."""
    src = PERF_REFERENCE / "limit.c"
    if not src.is_file():
        return None, f"C reference skipped: {src} not found (set MRSWEEP_PERF_REFERENCE)"
    if amplitude is not None:
        copy = tmp / f"{name}-src"
        copy.mkdir(exist_ok=True)
        shutil.copy2(src, copy / "limit.c")
        header = (PERF_REFERENCE / "model.h").read_text()
        if header.count("#define AMP 1e-3\n") != 1:
            return None, "C reference skipped: model.h has no '#define AMP 1e-3' to change"
        (copy / "model.h").write_text(
            header.replace("#define AMP 1e-3\n", f"#define AMP {amplitude!r}\n")
        )
        src = copy / "limit.c"
    gcc = shutil.which("gcc")
    if gcc is None:
        return None, "C reference skipped: gcc not found"
    exe = tmp / name
    cmd = [gcc, *(C_FLAGS if flags is None else flags), str(src), "-o", str(exe), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        return None, f"C reference skipped: build failed: {r.stderr.strip()[:500]}"
    return exe, " ".join(cmd)


def run_c_reference(exe: Path, n: int, threads: int) -> dict[str, float]:
    r = subprocess.run(
        [str(exe), str(n), "0", str(threads)], capture_output=True, text=True, check=True
    )
    fields = dict(kv.split("=", 1) for kv in r.stdout.split() if "=" in kv)
    return {
        "time_s": float(fields["time_s"]),
        "steps_per_s": float(fields["steps_per_s"]),
        "checksum": float(fields["checksum17"]),
    }


def c_reference_work(n: int, amplitude: float | None = None) -> dict[str, np.ndarray]:
    """The C reference's own scenarios (limit.c `scen`): kp = 1e6 (i%10)/10,
    ki = 1e5 ((i/10)%10)/10, kd = 1e4 ((i/100)%20)/20 and a per-scenario base
    phase 2 pi i / N, as columns for the kernel (and the base amplitude of a
    build_c_reference(amplitude=...) copy)."""
    i = np.arange(n)
    extra = {} if amplitude is None else {"disturbance.amplitude": np.full(n, float(amplitude))}
    return {
        **extra,
        "controller.kp": 1e6 * (i % 10).astype(np.float64) / 10.0,
        "controller.ki": 1e5 * ((i // 10) % 10).astype(np.float64) / 10.0,
        "controller.kd": 1e4 * ((i // 100) % 20).astype(np.float64) / 20.0,
        "disturbance.phase": 2.0 * math.pi * i.astype(np.float64) / float(n),
    }


# --------------------------------------------------------- mrsweep itself


def tile_columns(ch, n: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The bench chunk's columns and seeds cut or tiled to n scenarios."""
    cols = {k: np.ascontiguousarray(np.resize(v, n)) for k, v in ch.columns.items()}
    return cols, np.ascontiguousarray(np.resize(ch.seed, n))


def kernel_runner(cfg, n: int, threads: int = 1) -> Callable[[], dict[str, np.ndarray]]:
    """A closure running _core.run_batch on the first n bench scenarios (in one
    call, or split in `threads` halves on a thread pool)."""
    from mrsweep import _core

    case = cfg.cases[0]
    cols, seeds = tile_columns(cfg.chunk(0, cfg.n_scenarios), n)
    if threads == 1:
        return lambda: _core.run_batch(case.options, case.params, cols, seeds)
    bounds = np.linspace(0, n, threads + 1).round().astype(int)
    parts = [
        ({k: v[a:b].copy() for k, v in cols.items()}, seeds[a:b].copy())
        for a, b in itertools.pairwise(bounds)
    ]
    pool = ThreadPoolExecutor(threads)

    def run():
        outs = list(
            pool.map(lambda p: _core.run_batch(case.options, case.params, p[0], p[1]), parts)
        )
        # The metric columns the config computes (metrics.columns may pick some).
        return {k: np.concatenate([o[k] for o in outs]) for k in METRICS if k in outs[0]}

    run.pool = pool  # type: ignore[attr-defined]
    return run


def variant_toml(steps: int, kind: str) -> dict[str, Any]:
    top = bench_toml(steps)
    if kind == "noise":
        top["disturbance"] = {"kind": "band-limited-noise", "rms": 1e-3, "f_lo": 5.0, "f_hi": 50.0}
    elif kind == "pid-1khz":
        top["controller"]["rate_hz"] = 1000.0
    else:
        raise ValueError(kind)
    return top


def toml_text(steps: int) -> str:
    """bench.toml's text with t_end = steps*dt (for the CLI subprocess)."""
    text = BENCH_TOML.read_text()
    dt = float(bench_toml()["run"]["dt"])
    out, k = re.subn(r"(?m)^t_end\s*=.*$", f"t_end = {steps * dt!r}", text)
    if k != 1:
        raise RuntimeError("bench.toml: expected one t_end line")
    return out


def mrsweep_command() -> list[str]:
    exe = Path(sys.executable).with_name("mrsweep")
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "import sys; from mrsweep.cli import main; sys.exit(main())"]


def run_cli(toml: Path, out: Path, jobs: int = 2) -> float:
    cmd = mrsweep_command() + [
        "run",
        str(toml),
        "-j",
        str(jobs),
        "--no-progress",
        "-o",
        str(out),
        "--overwrite",
    ]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    el = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    return el


# --------------------------------------------------------------- agreement


def max_rel_diff(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[float, str]:
    """max over metrics and scenarios of |a - b| / max(|a|, |b|) (0 where equal,
    inf where only one is NaN), and the metric where it occurs."""
    worst, where = 0.0, METRICS[0]
    for k in METRICS:
        x = np.asarray(a[k], dtype=np.float64)
        y = np.asarray(b[k], dtype=np.float64)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.abs(x - y) / np.maximum(np.abs(x), np.abs(y))
        r = np.where(same, 0.0, np.where(np.isnan(r), np.inf, r))
        m = float(r.max()) if r.size else 0.0
        if m > worst:
            worst, where = m, k
    return worst, where


def pick(m: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    return {k: np.asarray(m[k])[idx] for k in METRICS}


# ----------------------------------------------------------- scaling rows


def peak_rss_mib() -> float:
    """This process's peak resident set (VmHWM: per address space, so unlike
    ru_maxrss it does not inherit the parent's peak across fork + exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def scaling_row(n: int, steps: int, chunk: int, min_time: float) -> dict[str, Any]:
    """One row of the scaling table, run in its own process (peak RSS): the
    one-core kernel on n bench scenarios x steps, in chunks of `chunk`
    scenarios as `mrsweep run` makes them, results reduced and dropped."""
    from mrsweep import _core

    cfg, _ = load_bench(steps)
    case = cfg.cases[0]
    ch = cfg.chunk(0, cfg.n_scenarios)
    k = min(chunk, n)
    cols, seeds = tile_columns(ch, k)
    last = n - (n // k) * k
    cols_last, seeds_last = tile_columns(ch, last) if last else (None, None)
    rss0 = peak_rss_mib()  # imports, config and columns; no kernel call yet
    times = []
    total = 0.0
    while True:
        t = time.perf_counter()
        steps_done = 0
        for _ in range(n // k):
            out = _core.run_batch(case.options, case.params, cols, seeds)
            steps_done += int(out["steps"])
            total += float(out["z2_rms"].sum())
        if last:
            out = _core.run_batch(case.options, case.params, cols_last, seeds_last)
            steps_done += int(out["steps"])
        times.append(time.perf_counter() - t)
        if sum(times) >= min_time and len(times) >= 1:
            break
    rss1 = peak_rss_mib()
    med = statistics.median(times)
    return {
        "scenarios": n,
        "steps": steps,
        "chunk": k,
        "repeats": len(times),
        "median_s": med,
        "ns_per_scenario_step": med / (n * steps) * 1e9,
        "steps_checked": steps_done,
        "rss_before_mib": rss0,
        "rss_peak_mib": rss1,
    }


def run_scaling(rows: list[tuple[int, int]], chunk: int, min_time: float) -> list[dict[str, Any]]:
    out = []
    for n, steps in rows:
        cmd = [
            sys.executable,
            str(Path(__file__).resolve()),
            "--scaling-row",
            str(n),
            str(steps),
            "--scaling-chunk",
            str(chunk),
            "--scaling-min-time",
            str(min_time),
        ]
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            out.append({"scenarios": n, "steps": steps, "error": r.stderr.strip()[-500:]})
            last = r.stderr.strip().splitlines()[-1:] or ["?"]
            print(f"  scaling {n:>9,d} scenarios x {steps:>9,d} steps: FAILED: {last[0]}")
            continue
        row = json.loads(r.stdout.strip().splitlines()[-1])
        out.append(row)
        print(
            f"  scaling {n:>9,d} scenarios x {steps:>9,d} steps: "
            f"{row['ns_per_scenario_step']:7.2f} ns/scenario-step, "
            f"peak RSS {row['rss_peak_mib']:7.1f} MiB "
            f"(+{row['rss_peak_mib'] - row['rss_before_mib']:.1f} over the process before "
            "its first kernel call)",
            flush=True,
        )
    return out


# -------------------------------------------------------------------- main


@dataclass
class Impl:
    name: str
    scenarios: int
    steps: int
    run: Callable[[], tuple[float, Any]]  # -> (seconds, metrics or extra)
    note: str = ""
    times: list[float] = field(default_factory=list)
    first: Any = None

    @property
    def work(self) -> float:
        return float(self.scenarios) * float(self.steps)

    def median(self) -> float:
        return statistics.median(self.times)

    def sps(self) -> float:
        return self.work / self.median()


def timed(fn: Callable[[], Any]) -> Callable[[], tuple[float, Any]]:
    def run():
        t = time.perf_counter()
        out = fn()
        return time.perf_counter() - t, out

    return run


def spread(xs: list[float]) -> str:
    return f"{min(xs):.2f}-{max(xs):.2f}" if xs else "-"


def cpu_flags() -> set[str]:
    """The CPU's feature flags (/proc/cpuinfo's first `flags` line; empty
    where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    f = re.search(r"(?m)^flags\s*:(.*)$", text)
    return set(f.group(1).split()) if f else set()


def machine_info() -> dict[str, Any]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    have = cpu_flags()
    flags = " ".join(x for x in ("avx2", "fma", "avx512f") if x in have)
    return {
        "cpu": cpu,
        "simd": flags,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--scenarios",
        type=int,
        default=2000,
        help="scenarios for the full-size runs (first N of the grid, tiled past 2000)",
    )
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats (median reported)")
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="RK4 steps per scenario (default: the config's 50,000)",
    )
    ap.add_argument(
        "--skip-slow", action="store_true", help="skip numpy, scipy and the scalar numba loop"
    )
    ap.add_argument(
        "--numpy-steps",
        type=int,
        default=5000,
        help="steps for the numpy peer (all scenarios; default 5000)",
    )
    ap.add_argument(
        "--scalar-scenarios",
        type=int,
        default=200,
        help="scenarios for the scalar numba loop (default 200, evenly spaced)",
    )
    ap.add_argument(
        "--scipy-scenarios",
        type=int,
        default=3,
        help="scenarios for solve_ivp (default 3, evenly spaced)",
    )
    ap.add_argument("--scipy-method", default="DOP853", choices=["RK45", "DOP853"])
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling table")
    ap.add_argument(
        "--no-variants",
        action="store_true",
        help="skip the band-limited-noise and 1 kHz PID kernel rows",
    )
    ap.add_argument("--json", metavar="OUT", help="write every figure as JSON")
    ap.add_argument(
        "--scaling-row", nargs=2, type=int, metavar=("N", "STEPS"), help=argparse.SUPPRESS
    )
    ap.add_argument("--scaling-chunk", type=int, default=25_000, help=argparse.SUPPRESS)
    ap.add_argument("--scaling-min-time", type=float, default=1.0, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.scaling_row:
        n, steps = args.scaling_row
        print(json.dumps(scaling_row(n, steps, args.scaling_chunk, args.scaling_min_time)))
        return 0
    if args.repeats < 1 or args.scenarios < 1:
        raise SystemExit("--repeats and --scenarios must be >= 1")

    import mrsweep
    from mrsweep import _core

    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    load0 = os.getloadavg()
    cfg, bc_all = load_bench(args.steps)
    steps = bc_all.n_steps
    N = args.scenarios
    idx_all = np.resize(np.arange(bc_all.n), N)
    bc = bc_all.subset(idx_all)
    info = machine_info()
    print(f"mrsweep {mrsweep.__version__} peers benchmark, {started}")
    print(
        f"machine: {info['cpu']} ({info['simd']}), {info['cores']} cores, "
        f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}"
    )
    print(
        f"bench case: {N:,d} scenarios x {steps:,d} steps (dt {bc.dt:g} s), "
        f"{args.repeats} repeats\n",
        flush=True,
    )
    messages: list[str] = []
    tmp = Path(tempfile.mkdtemp(prefix="mrsweep-peers-"))
    impls: list[Impl] = []
    extra: dict[str, Any] = {}
    kernel_pools = []
    try:
        # (a) the C reference
        exe, msg = build_c_reference(tmp)
        extra["c_build"] = msg
        if exe is None:
            messages.append(msg)
            print(msg)
        else:
            for threads in (1, 2):

                def run_c(threads=threads):
                    r = run_c_reference(exe, N, threads)
                    return r["time_s"], r

                impls.append(
                    Impl(
                        f"c-ref-{threads}t",
                        N,
                        50_000,
                        run_c,
                        "limit.c, 3 metrics, per-scenario phase",
                    )
                )
            strict, smsg = build_c_reference(tmp, STRICT_FLAGS, "limit-strict")
            extra["c_build_strict"] = smsg
            if strict is not None:

                def run_strict():
                    r = run_c_reference(strict, N, 1)
                    return r["time_s"], r

                impls.append(
                    Impl(
                        "c-ref-1t-strict",
                        N,
                        50_000,
                        run_strict,
                        "the same, -march=x86-64-v3 -ffp-contract=off (no FMA)",
                    )
                )
            if steps != 50_000:
                messages.append("the C reference always runs 50,000 steps (compiled in)")

        # (f) the kernel, one core and two threads
        k1 = kernel_runner(cfg, N, 1)
        k2 = kernel_runner(cfg, N, 2)
        kernel_pools.append(k2)
        impls.append(Impl("mrsweep-kernel-1c", N, steps, timed(k1), "_core.run_batch, one call"))
        impls.append(Impl("mrsweep-kernel-2c", N, steps, timed(k2), "2 threads x half"))
        # the kernel on the C reference's own scenarios (same work as limit.c)
        if exe is not None and steps == 50_000:
            cw = c_reference_work(N)
            case = cfg.cases[0]
            seeds = np.zeros(N, dtype=np.uint64) + cfg.chunk(0, 1).seed[0]
            impls.append(
                Impl(
                    "mrsweep-kernel-1c-cwork",
                    N,
                    steps,
                    timed(lambda: _core.run_batch(case.options, case.params, cw, seeds)),
                    "limit.c's scenarios (per-scenario phase)",
                )
            )

        # (c, d) numba
        try:
            import numba

            sys.path.insert(0, str(HERE))
            import peers_numba as pn

            t = time.perf_counter()
            tiny = bc.subset(np.arange(min(2, N)), 10)
            pn.lanes(tiny)
            pn.scalar(tiny)
            pn.scalar(tiny, table=True)
            extra["numba_compile_s"] = time.perf_counter() - t
            extra["numba_version"] = numba.__version__

            def lanes_metrics():
                acc, bad = pn.lanes(bc)
                return metrics_from_matrix(acc, bc.n_steps, bc.dt, bad)

            impls.append(
                Impl("numba-lanes", N, steps, timed(lanes_metrics), "@njit, 8 lanes, branchless")
            )
            if not args.skip_slow:
                m = min(args.scalar_scenarios, N)
                sidx = np.unique(np.linspace(0, N - 1, m).round().astype(int))
                bcs = bc.subset(sidx)

                def scalar_metrics(table=False):
                    acc, bad = pn.scalar(bcs, table=table)
                    return metrics_from_matrix(acc, bcs.n_steps, bcs.dt, bad)

                impls.append(
                    Impl(
                        "numba-scalar",
                        len(sidx),
                        steps,
                        timed(scalar_metrics),
                        "@njit, one scenario at a time",
                    )
                )
                impls.append(
                    Impl(
                        "numba-scalar-table",
                        len(sidx),
                        steps,
                        timed(lambda: scalar_metrics(True)),
                        "the same + shared base table",
                    )
                )
                extra["scalar_ids"] = sidx
        except ImportError:
            msg = "numba peers skipped: numba is not installed (pip install numba)"
            messages.append(msg)
            print(msg)

        if not args.skip_slow:
            # (b) numpy
            np_steps = min(args.numpy_steps, steps)
            bcn = bc.subset(np.arange(N), np_steps)
            impls.append(
                Impl(
                    "numpy", N, np_steps, timed(lambda: run_numpy(bcn)), "vectorised over scenarios"
                )
            )
            extra["numpy_steps"] = np_steps
            # (e) scipy
            try:
                import scipy  # noqa: F401

                m = min(args.scipy_scenarios, N)
                qidx = np.unique(np.linspace(0, N - 1, m).round().astype(int))
                bcq = bc.subset(qidx)
                impls.append(
                    Impl(
                        f"scipy-{args.scipy_method}",
                        len(qidx),
                        steps,
                        timed(lambda: run_scipy(bcq, args.scipy_method)),
                        "solve_ivp per scenario, rtol 1e-10",
                    )
                )
                extra["scipy_ids"] = qidx
            except ImportError:
                msg = "scipy peer skipped: scipy is not installed"
                messages.append(msg)
                print(msg)

        # (h) kernel variants
        if not args.no_variants:
            for kind in ("noise", "pid-1khz"):
                vcfg = mrsweep.load_config(variant_toml(steps, kind))
                impls.append(
                    Impl(
                        f"mrsweep-kernel-1c-{kind}",
                        N,
                        steps,
                        timed(kernel_runner(vcfg, N, 1)),
                        {
                            "noise": "band-limited noise 1 mm rms, 5-50 Hz",
                            "pid-1khz": "PID sampled at 1 kHz",
                        }[kind],
                    )
                )

        # (g) mrsweep run end to end
        reps = max(1, math.ceil(N / bc_all.n))
        text = toml_text(steps)
        if reps > 1:
            text = text.replace('name = "bench"', f'name = "bench"\nreplications = {reps}', 1)
        cli_toml = tmp / "bench.toml"
        cli_toml.write_text(text)
        cli_out = tmp / "out"
        impls.append(
            Impl(
                "mrsweep-run-j2",
                reps * bc_all.n,
                steps,
                lambda: (run_cli(cli_toml, cli_out), None),
                "CLI subprocess: expansion, 2 threads, Parquet",
            )
        )

        # the timed repeats: every implementation once per round, the order
        # reversed on every other round
        for r in range(args.repeats):
            order = impls if r % 2 == 0 else impls[::-1]
            print(f"round {r + 1}/{args.repeats}:", end="", flush=True)
            for im in order:
                el, out = im.run()
                im.times.append(el)
                if im.first is None:
                    im.first = out
                print(f" {im.name} {el:.2f}s", end=";", flush=True)
            print(flush=True)
        load1 = os.getloadavg()

        # (j) agreement with the kernel, on the scenarios each peer ran
        by = {im.name: im for im in impls}
        kern = by["mrsweep-kernel-1c"].first
        agree: dict[str, dict[str, Any]] = {}

        def check(
            name: str,
            got: dict[str, np.ndarray],
            want: dict[str, np.ndarray],
            tol: float,
            what: str,
        ) -> None:
            d, where = max_rel_diff(got, want)
            agree[name] = {
                "max_rel_diff": d,
                "metric": where,
                "tol": tol,
                "pass": d <= tol,
                "compared": what,
            }

        check(
            "mrsweep-kernel-2c",
            by["mrsweep-kernel-2c"].first,
            kern,
            0.0,
            "2 threads x half vs one call: bit-identical",
        )
        if "numba-lanes" in by:
            check(
                "numba-lanes",
                by["numba-lanes"].first,
                kern,
                AGREE_EXACT,
                f"all {N} scenarios, every metric",
            )
        if "numba-scalar" in by:
            ids = extra["scalar_ids"]
            for nm in ("numba-scalar", "numba-scalar-table"):
                check(
                    nm,
                    by[nm].first,
                    pick(kern, ids),
                    AGREE_EXACT,
                    f"{len(ids)} scenarios, every metric",
                )
        if "numpy" in by:
            ncfg, _ = load_bench(extra["numpy_steps"])
            want = kernel_runner(ncfg, N, 1)()
            check(
                "numpy",
                by["numpy"].first,
                want,
                AGREE_EXACT,
                f"all {N} scenarios at {extra['numpy_steps']} steps, every metric",
            )
        sname = f"scipy-{args.scipy_method}"
        if sname in by:
            ids = extra["scipy_ids"]
            got_s, want_s = by[sname].first, pick(kern, ids)
            per = [
                max_rel_diff(pick(got_s, np.array([j])), pick(want_s, np.array([j])))[0]
                for j in range(len(ids))
            ]
            check(
                sname,
                got_s,
                want_s,
                AGREE_SCIPY,
                f"scenarios {list(map(int, ids))} (each {', '.join(f'{x:.1e}' for x in per)}): "
                f"adaptive {args.scipy_method} with a continuous-time PID vs fixed-step RK4 "
                "with mrsweep's discrete PID",
            )
            agree[sname]["per_scenario"] = per
        if "mrsweep-run-j2" in by:
            res = mrsweep.read_results(cli_out)
            res = res[res["replicate"] == 0].sort_values("point_id")
            m = min(N, bc_all.n)
            got = {k: res[k].to_numpy()[:m] for k in METRICS}
            check(
                "mrsweep-run-j2",
                got,
                pick(kern, np.arange(m)),
                0.0,
                "the Parquet table (replicate 0) vs the kernel's columns: bit-identical",
            )
        if "mrsweep-kernel-1c-cwork" in by:
            mk = by["mrsweep-kernel-1c-cwork"].first
            mine = float(np.sum((mk["z2_peak"] + mk["z2_rms"]) + mk["z2_abs_integral"]))
            for nm in ("c-ref-1t", "c-ref-2t", "c-ref-1t-strict"):
                if nm not in by:
                    continue
                theirs = by[nm].first["checksum"]
                d = abs(mine - theirs) / max(abs(mine), abs(theirs))
                agree[nm] = {
                    "max_rel_diff": d,
                    "metric": "checksum",
                    "tol": AGREE_EXACT,
                    "pass": d <= AGREE_EXACT,
                    "compared": "limit.c's checksum (sum of z2 peak + rms + integral) vs "
                    "the kernel on limit.c's own scenarios",
                }

        # the table
        ref = by["mrsweep-kernel-1c"]
        ksps = ref.sps()
        rows = []
        print(
            f"\n{'implementation':26s} {'scen.':>6s} {'steps':>7s} {'median s':>9s} "
            f"{'M steps/s':>10s} {'kernel x':>9s}  note"
        )
        for im in impls:
            sps = im.sps()
            row = {
                "name": im.name,
                "scenarios": im.scenarios,
                "steps": im.steps,
                "median_s": im.median(),
                "times_s": im.times,
                "steps_per_s": sps,
                "kernel_over_this": ksps / sps,
                "note": im.note,
            }
            rows.append(row)
            print(
                f"{im.name:26s} {im.scenarios:6d} {im.steps:7d} {im.median():9.3f} "
                f"{sps / 1e6:10.2f} {ksps / sps:9.2f}  {im.note}"
            )
        print("('kernel x' = the one-core kernel's steps/s over this row's)")

        def paired(name: str, inverse: bool = False) -> list[float]:
            a = by[name]
            out = []
            for ta, tk in zip(a.times, ref.times):
                x = (a.work / ta) / (ref.work / tk)
                out.append(x if inverse else 1.0 / x)
            return out

        targets = []

        def target(label: str, value: float, want: float, pairs: list[float]) -> None:
            ok = value >= want
            targets.append(
                {
                    "target": label,
                    "value": value,
                    "want": want,
                    "pass": ok,
                    "paired_range": [min(pairs), max(pairs)] if pairs else None,
                }
            )
            print(
                f"  {label:48s} {value:7.2f}  (>= {want:g})  {'PASS' if ok else 'FAIL'}"
                f"   per round {spread(pairs)}"
            )

        print("\ntargets (ratios of median steps/s; 'per round': the same ratio within each round)")
        for name, want in TARGETS.items():
            if name in by:
                target(f"kernel 1 core / {name}", ksps / by[name].sps(), want, paired(name))
            else:
                print(f"  kernel 1 core / {name:32s}       -  (>= {want:g})  SKIPPED")
        if "mrsweep-run-j2" in by:
            target(
                "mrsweep run -j 2 / kernel 1 core",
                by["mrsweep-run-j2"].sps() / ksps,
                RUN_TARGET,
                paired("mrsweep-run-j2", inverse=True),
            )
        for kind in ("noise", "pid-1khz"):
            nm = f"mrsweep-kernel-1c-{kind}"
            if nm in by:
                target(
                    f"kernel {kind} / harmonic (within 2x)",
                    by[nm].sps() / ksps,
                    1.0 / VARIANT_TARGET,
                    paired(nm, inverse=True),
                )
        if "mrsweep-kernel-2c" in by:
            print(
                f"  (kernel 2 threads / 1 core: {by['mrsweep-kernel-2c'].sps() / ksps:.2f}; "
                + (
                    f"C 2t / 1t: {by['c-ref-2t'].sps() / by['c-ref-1t'].sps():.2f})"
                    if "c-ref-2t" in by
                    else ")"
                )
            )

        if "c-ref-1t-strict" in by:
            print(
                f"  (kernel 1 core / c-ref-1t-strict, the C under the kernel's constraints: "
                f"{ksps / by['c-ref-1t-strict'].sps():.2f})"
            )
        print(
            "\nagreement with the kernel's metrics (max relative difference over metrics and "
            "scenarios)"
        )
        for name, a in agree.items():
            ok = "PASS" if a["pass"] else "FAIL"
            print(
                f"  {name:26s} {a['max_rel_diff']:9.2e} ({a['metric']}) tol {a['tol']:g}  {ok}"
                f"   {a['compared']}"
            )

        scaling: list[dict[str, Any]] = []
        if not args.no_scaling:
            print(
                "\nscaling of the one-core kernel (each row in its own process; chunks of "
                f"{args.scaling_chunk:,d} scenarios as mrsweep run makes them)",
                flush=True,
            )
            # scenarios 1e3..1e6 at a short horizon; steps 1e3..1e6 (and 5e6,
            # past the kernel's whole-run base table cap) for two lane blocks
            rows_sc = [(n, 200) for n in (1_000, 10_000, 100_000, 1_000_000)]
            rows_sc += [(16, s) for s in (1_000, 10_000, 100_000, 1_000_000, 5_000_000)]
            scaling = run_scaling(rows_sc, args.scaling_chunk, args.scaling_min_time)

        for m in messages:
            print("note:", m)
        if args.json:
            doc = {
                "started": started,
                "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:])
                if argv is None
                else "peers.py " + " ".join(argv),
                "machine": info,
                "load_average_start": load0,
                "load_average_end": load1,
                "mrsweep": mrsweep.__version__,
                "numpy": np.__version__,
                "scenarios": N,
                "steps": steps,
                "repeats": args.repeats,
                "rows": rows,
                "targets": targets,
                "agreement": agree,
                "scaling": scaling,
                "messages": messages,
                "extra": {
                    k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in extra.items()
                },
            }
            Path(args.json).write_text(json.dumps(doc, indent=2, default=float) + "\n")
            print(f"wrote {args.json}")
        failed = [a for a in agree.values() if not a["pass"]]
        return 1 if failed else 0
    finally:
        for k in kernel_pools:
            k.pool.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
