"""Units of every output column, derived here by hand and read back from a real
run's Parquet field metadata (and manifest.json) — the public path, whatever
module computes them.

Every numeric key a config may sweep is swept (as a one-value axis) for each
damper model, control law and PID measure; the disturbance kinds take turns.
The derivation: a controller command u is in the damper's native unit U
(viscous N·s/m, bingham A, bouc-wen V); the PID error e = −y is in the
measure's unit Y; u = bias + Kp·e + Ki·∫e dt + Kd·ė gives Kp = U/Y,
Ki = U/(Y·s), Kd = U·s/Y, bias = U; back-calculation İ = e + kb·(u_sat − u)
gives kb = Y/U; skyhook/groundhook gains are damping coefficients (force per
velocity, N·s/m) whatever the damper; semi-active laws read velocity sensors,
so their sensor noise is m/s, a PID's is Y.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import mrsweep
import pyarrow.parquet as pq
import pytest

NSM = {"N": 1, "s": 1, "m": -1}  # N*s/m
COMMAND = {"viscous": NSM, "bingham": {"A": 1}, "bouc-wen": {"V": 1}}
MEASURE = {"z2": {"m": 1}, "z2-z0": {"m": 1}, "v2": {"m": 1, "s": -1}, "a2": {"m": 1, "s": -2}}
SEC = {"s": 1}
M, S, KG, HZ, RAD, ONE = {"m": 1}, {"s": 1}, {"kg": 1}, {"Hz": 1}, {"rad": 1}, {}


def times(*factors: tuple[dict[str, int], int]) -> dict[str, int]:
    """Product of units raised to powers, zero exponents dropped."""
    out: dict[str, int] = {}
    for unit, power in factors:
        for sym, e in unit.items():
            out[sym] = out.get(sym, 0) + power * e
    return {k: v for k, v in out.items() if v}


def parse(text: str) -> dict[str, int]:
    """'N*s/(m*V)' -> {'N': 1, 's': 1, 'm': -1, 'V': -1}; '1' -> {}."""
    num, _, den = text.partition("/")
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den.strip("()"), -1)):
        for tok in filter(None, part.split("*")):
            sym, _, exp = tok.partition("^")
            if sym == "1":
                continue
            assert re.fullmatch(r"[A-Za-z]+", sym), (text, tok)
            out[sym] = out.get(sym, 0) + sign * int(exp or 1)
    return {k: v for k, v in out.items() if v}


RUN = {
    "t_end": (3e-4, S),
    "dt": (1e-4, S),
    "t_start_metrics": (0.0, S),
}
INITIAL = {
    "z1": (0.0, M),
    "v1": (0.0, times((M, 1), (S, -1))),
    "z2": (0.0, M),
    "v2": (0.0, times((M, 1), (S, -1))),
}
PLANT = {
    "m1": (50.0, KG),
    "m2": (500.0, KG),
    "c1": (2e6, {"N": 1, "m": -1}),
    "c2": (2e5, {"N": 1, "m": -1}),
    "beta1": (2e3, NSM),
    "gravity": (9.81, {"m": 1, "s": -2}),
}
MPS = {"m": 1, "s": -1}
N_PER_M = {"N": 1, "m": -1}
DAMPER = {
    "viscous": {"tau": (0.0, S), "beta_min": (200.0, NSM), "beta_max": (2e4, NSM)},
    "bingham": {
        "tau": (0.0, S),
        "beta2": (0.0, NSM),
        "c0": (500.0, NSM),
        "fy0": (20.0, {"N": 1}),
        "fy_gain": (400.0, {"N": 1, "A": -1}),
        "i_max": (2.0, {"A": 1}),
        "v_eps": (1e-2, MPS),
        # No v_ref: the core reads it for bouc-wen only (rust/schema.rs).
    },
    # Spencer et al. (1997): F = c1·ẏ + k1·x, ẏ from α·z + c0·ẋ + k0·(x − y)
    # over c0 + c1 (z in m), ż = −γ|ẋ−ẏ|z|z|^(n−1) − β(ẋ−ẏ)|z|^n + A(ẋ−ẏ),
    # α = αa + αb·u, c = ca + cb·u (u in V), u̇ = −η(u − v). So γ, β are m^−n
    # (n = 2 here) and A is dimensionless.
    "bouc-wen": {
        "tau": (0.0, S),
        "beta2": (0.0, NSM),
        "c0a": (2100.0, NSM),
        "c0b": (350.0, times((NSM, 1), ({"V": 1}, -1))),
        "k0": (4690.0, N_PER_M),
        "c1a": (28300.0, NSM),
        "c1b": (295.0, times((NSM, 1), ({"V": 1}, -1))),
        "k1": (500.0, N_PER_M),
        "x0": (0.143, M),
        "alpha_a": (14000.0, N_PER_M),
        "alpha_b": (69500.0, times((N_PER_M, 1), ({"V": 1}, -1))),
        "gamma": (3.63e6, {"m": -2}),
        "beta": (3.63e6, {"m": -2}),
        "a": (301.0, ONE),
        "n": (2.0, ONE),
        "eta": (190.0, {"s": -1}),
        "v_max": (2.25, {"V": 1}),
        "v_ref": (1.0, MPS),
    },
}
SCALE = {"viscous": 2000.0, "bingham": 1.0, "bouc-wen": 1.0}
DISTURBANCES = [
    ("harmonic", {"amplitude": (1e-3, M), "freq_hz": (15.0, HZ), "phase": (0.0, RAD)}),
    ("band-limited-noise", {"rms": (1e-3, M), "f_lo": (1.0, HZ), "f_hi": (20.0, HZ)}),
    ("uniform-random", {"amplitude": (1e-3, M), "sample_hz": (10.0, HZ)}),
    ("shock", {"amplitude": (1e-3, M), "duration": (1e-2, S), "start": (0.0, S)}),
    ("bump", {"height": (1e-3, M), "length": (1.0, M), "speed": (10.0, MPS), "start": (0.0, S)}),
    (
        "chirp",
        {"amplitude": (1e-3, M), "f_start": (1.0, HZ), "f_end": (20.0, HZ), "phase": (0.0, RAD)},
    ),
]
METRICS = {
    "z2_peak": M,
    "z2_rms": M,
    "z2_abs_integral": times((M, 1), (S, 1)),
    "v2_rms": MPS,
    "a2_rms": {"m": 1, "s": -2},
    "a2_peak": {"m": 1, "s": -2},
    "stroke2_peak": M,
    "z0_rms": M,
    "transmissibility": ONE,
    "f2_peak": {"N": 1},
    "energy_dissipated": {"J": 1},
    "saturation_fraction": ONE,
    "contact_loss_fraction": ONE,
    "diverged_at": S,
}


def controller_keys(law: str, model: str, measure: str) -> dict[str, tuple[float, dict]]:
    u, y = COMMAND[model], MEASURE[measure]
    s = SCALE[model]
    keys = {"rate_hz": (1e4, HZ), "delay": (0.0, S)}
    if law == "passive":
        # The passive law reads no sensor: its sensor noise has no unit to check.
        return {**keys, "command": (s, u)}
    if law == "pid":
        return {
            **keys,
            "sensor_noise_rms": (0.0, y),
            "kp": (1.0, times((u, 1), (y, -1))),
            "ki": (1.0, times((u, 1), (y, -1), (SEC, -1))),
            "kd": (1.0, times((u, 1), (y, -1), (SEC, 1))),
            "n": (100.0, times((RAD, 1), (SEC, -1))),
            "bias": (s, u),
            "kb": (1e-3, times((y, 1), (u, -1))),
        }
    keys["sensor_noise_rms"] = (0.0, MPS)
    if law in ("skyhook", "hybrid"):
        keys["c_sky"] = (5e3, NSM)
    if law in ("groundhook", "hybrid"):
        keys["c_ground"] = (5e3, NSM)
    if law == "hybrid":
        keys["alpha"] = (0.5, ONE)
    return keys


COMBOS = [
    (model, law, measure)
    for model in COMMAND
    for law, measure in [
        ("passive", "z2"),
        *[("pid", m) for m in MEASURE],
        ("skyhook", "z2"),
        ("groundhook", "z2"),
        ("hybrid", "z2"),
    ]
]


def axes(spec: dict[str, tuple[float, dict]]) -> dict[str, list[float]]:
    return {k: [v] for k, (v, _) in spec.items()}


@pytest.mark.parametrize("i", range(len(COMBOS)), ids=["/".join(c) for c in COMBOS])
def test_every_swept_key_carries_its_hand_derived_unit(i, tmp_path):
    model, law, measure = COMBOS[i]
    kind, dist = DISTURBANCES[i % len(DISTURBANCES)]
    ctrl = controller_keys(law, model, measure)
    options = {"law": law}
    if law == "pid":
        options |= {"measure": measure, "anti_windup": "back-calculation"}
    damper = DAMPER[model]
    cfg = mrsweep.load_config(
        {
            "run": {**axes(RUN), "initial_state": axes(INITIAL), "output": str(tmp_path / "out")},
            "plant": axes(PLANT),
            "damper": {"model": model, **axes(damper)},
            "controller": {**options, **axes(ctrl)},
            "disturbance": {"kind": kind, **axes(dist)},
        }
    )
    want = {f"run.{k}": u for k, (_, u) in RUN.items()}
    want |= {f"run.initial_state.{k}": u for k, (_, u) in INITIAL.items()}
    want |= {f"plant.{k}": u for k, (_, u) in PLANT.items()}
    want |= {f"damper.{k}": u for k, (_, u) in damper.items()}
    want |= {f"controller.{k}": u for k, (_, u) in ctrl.items()}
    want |= {f"disturbance.{k}": u for k, (_, u) in dist.items()}
    want |= METRICS | {"cmd_mean": COMMAND[model]}
    assert set(cfg.swept_keys) == {k for k in want if "." in k}, "every key must be a column"

    out = Path(mrsweep.sweep(cfg, jobs=1, progress=False))
    part = next((out / "scenarios").glob("part-*.parquet"))
    units = {f.name: f.metadata[b"unit"].decode() for f in pq.read_schema(part) if f.metadata}
    manifest = json.loads((out / "manifest.json").read_text())["units"]
    for key, unit in want.items():
        assert parse(units[key]) == unit, f"{key}: Parquet says {units[key]!r}, derived {unit}"
        assert manifest[key] == units[key], key
