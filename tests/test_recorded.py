"""A recorded foundation motion through the whole pipeline (file → config →
core): a sampled sine reproduces the harmonic run."""

from __future__ import annotations

import mrsweep
import numpy as np
import pandas as pd
import pytest

BASE = {
    "run": {"name": "rec", "t_end": 2.0, "dt": 1e-4},
    "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
    "damper": {"beta_min": 200.0, "beta_max": 2e4},
    "controller": {"law": "pid", "bias": 1000.0, "kp": 2e5, "kd": 2e3},
}
A, F = 2e-3, 7.0


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@pytest.mark.parametrize("with_v0", [True, False])
def test_recorded_sampled_sine_reproduces_the_harmonic_run(tmp_path, suffix, with_v0):
    t = np.arange(0.0, 2.5, 1e-3)  # 1 kHz record, 143 samples per period
    rec = {"t": t, "z0": A * np.sin(2 * np.pi * F * t)}
    if with_v0:
        rec["v0"] = A * 2 * np.pi * F * np.cos(2 * np.pi * F * t)
    path = tmp_path / f"sine{suffix}"
    frame = pd.DataFrame(rec)
    frame.to_csv(path, index=False) if suffix == ".csv" else frame.to_parquet(path)

    harmonic = mrsweep.simulate(
        {**BASE, "disturbance": {"kind": "harmonic", "amplitude": A, "freq_hz": F}}, every=0
    ).metrics
    recorded = mrsweep.simulate(
        {**BASE, "disturbance": {"kind": "recorded", "path": str(path)}}, every=0
    ).metrics
    # Cubic Hermite between 1 kHz samples: measured 5.5e-9 relative with the
    # recorded v0 as slopes, 4.7e-8 with slopes from the samples.
    tol = 5e-8 if with_v0 else 4e-7
    for name in ["z2_rms", "z2_peak", "z2_abs_integral", "z0_rms", "a2_rms", "cmd_mean"]:
        assert recorded[name] == pytest.approx(harmonic[name], rel=tol), name
