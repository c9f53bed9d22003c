"""Damper models of issue 6 through the full simulation (``mrsweep._core``):
Bingham with zero yield is the viscous damper, every controller law drives
every damper model within its native range, Bouc–Wen at a coarse dt matches a
fine-step reference (and refuses a dt it cannot integrate), and any stroke rate
runs (tests/test_bouc_wen_dop853.py checks a road bump against DOP853). The model-level checks (passivity,
force rising with voltage, the voltage filter, preset values) are Rust unit
tests in rust/damper.rs, which drive the damper with a prescribed stroke."""

from __future__ import annotations

import math

import mrsweep
import numpy as np
import pytest
from mrsweep import _core
from mrsweep.config import load_config, schema
from mrsweep.errors import ConfigError, UnknownKeyError
from scipy.integrate import solve_ivp

PLANT = {
    "run.t_end": 0.5,
    "run.dt": 1e-4,
    "plant.m1": 50.0,
    "plant.m2": 500.0,
    "plant.c1": 2e6,
    "plant.c2": 2e5,
    "plant.beta1": 2e3,
    "disturbance.amplitude": 2e-3,
    "disturbance.freq_hz": 8.0,
}
DAMPERS = {
    "viscous": {"damper.beta_min": 200.0, "damper.beta_max": 2e4},
    "bingham": {
        "damper.c0": 500.0,
        "damper.fy0": 20.0,
        "damper.fy_gain": 400.0,
        "damper.v_eps": 1e-2,
    },
    "bouc-wen": {},
}
#: Native command scale of each model (N·s/m, A, V).
SCALE = {"viscous": 1e4, "bingham": 1.0, "bouc-wen": 1.0}
#: The laws of README §Config; the core must accept every one.
LAWS = ["passive", "pid", "skyhook", "groundhook", "hybrid", "max-energy", "add", "pdd"]
#: Laws that command a coefficient (viscous dampers only).
VISCOUS_ONLY = {"pdd"}
MAX_ENERGY_HOLDS = {("max-energy", "viscous"), ("max-energy", "bingham")}


def gains(law: str, model: str) -> dict[str, float]:
    s = SCALE[model]
    if law == "passive":
        return {"controller.command": 0.5 * s}
    if law == "pid":
        return {"controller.kp": 2e3 * s, "controller.kd": 50.0 * s, "controller.bias": 0.5 * s}
    if law in ("max-energy", "add", "pdd"):
        return {}
    return {"controller.c_sky": 5e3, "controller.c_ground": 5e3}


def run(model: str, law: str = "passive", every: int = 0, options=None, seed: int = 0, **extra):
    opts = {
        "disturbance.kind": "harmonic",
        "damper.model": model,
        "controller.law": law,
        **(options or {}),
    }
    params = {**PLANT, **DAMPERS[model], **gains(law, model)}
    params.update({k.replace("__", "."): v for k, v in extra.items()})
    return _core.simulate(opts, params, seed, every)


def test_the_core_accepts_every_law_and_refuses_others():
    for law in LAWS:
        m, _ = run("viscous", law, run__t_end=0.01)
        assert m["status"] == "ok", law
    with pytest.raises(ValueError, match=r"^controller\.law: "):
        run("viscous", "lqr", run__t_end=0.01)
    for law in VISCOUS_ONLY:
        with pytest.raises(ValueError, match=r"^controller\.law: .*viscous"):
            run("bingham", law, run__t_end=0.01)


def test_the_switching_laws_keys_come_from_the_schema(tmp_path):
    # k_pdd is PDD's (>= 0, unit N/m); a near-miss is refused with it.
    k = schema.key("controller", "k_pdd")
    assert k.only == ("pdd",) and k.unit == "N/m"
    with pytest.raises(UnknownKeyError) as info:
        run("viscous", "pdd", run__t_end=0.01, controller__k_pd=1.0)
    assert info.value.suggestion == "controller.k_pdd"
    with pytest.raises(ValueError, match=r"^controller\.k_pdd: "):
        run("viscous", "pdd", run__t_end=0.01, controller__k_pdd=-1.0)
    # An idealised viscous range has no beta_max to switch to.
    for law in ("max-energy", "add"):
        with pytest.raises(ValueError, match=r"^damper\.beta_max: .*finite"):
            run("viscous", law, run__t_end=0.01, damper__beta_max=math.inf)
    # Through a config file: the error names the key, and a key of another
    # law is accepted and ignored (README §Config), so one base serves cases.
    path = tmp_path / "pdd.toml"
    path.write_text(
        "[run]\nt_end = 0.01\ndt = 1e-4\n"
        "[plant]\nm1 = 50.0\nm2 = 500.0\nc1 = 2e6\nc2 = 2e5\n"
        "[damper]\nbeta_min = 200.0\nbeta_max = 2e4\n"
        '[controller]\nlaw = "pdd"\nk_pdd = -3.0\nc_sky = 1.0\n'
        '[disturbance]\nkind = "harmonic"\namplitude = 1e-3\nfreq_hz = 5.0\n'
    )
    with pytest.raises(ConfigError, match=r"^controller\.k_pdd: "):
        load_config(path)
    path.write_text(path.read_text().replace("k_pdd = -3.0", "k_pdd = 3e4"))
    load_config(path)


def test_bingham_with_zero_yield_is_the_viscous_damper():
    beta = 3000.0
    v, _ = run("viscous", controller__command=beta)
    b, _ = run(
        "bingham", damper__c0=beta, damper__fy0=0.0, damper__fy_gain=0.0, controller__command=1.0
    )
    assert v["status"] == b["status"] == "ok"
    for name in mrsweep.METRIC_NAMES:
        if name in ("cmd_mean",):  # 3000 N·s/m against 1 A
            continue
        assert v[name] == b[name] or (math.isnan(v[name]) and math.isnan(b[name])), name


def bingham_reference(t_end, dt, current):
    """The mount with a Bingham damper at a held current, integrated by
    DOP853 with numpy's tanh, written here from the README's "The model" and
    docs/dampers.md: F = (c0 + beta2)·ṡ2 + (fy0 + fy_gain·i)·tanh(ṡ2/v_eps)."""
    m1, m2, c1, c2, b1, g = 50.0, 500.0, 2e6, 2e5, 2e3, 9.81
    d1, d2 = (m1 + m2) * g / c1, m2 * g / c2
    d = DAMPERS["bingham"]
    c0, v_eps = d["damper.c0"], d["damper.v_eps"]
    fy = d["damper.fy0"] + d["damper.fy_gain"] * current
    amp, w = PLANT["disturbance.amplitude"], 2 * np.pi * PLANT["disturbance.freq_hz"]

    def damper(r2):
        return c0 * r2 + fy * np.tanh(r2 / v_eps)

    def rhs(t, y):
        z1, v1, z2, v2 = y
        z0, v0 = amp * np.sin(w * t), amp * w * np.cos(w * t)
        s1, s2 = z1 - z0, z2 - z1
        f1 = b1 * (v1 - v0) + c1 * s1 if s1 <= d1 else c1 * d1
        f2 = damper(v2 - v1) + c2 * s2 if s2 <= d2 else c2 * d2
        return [v1, (f2 - f1) / m1, v2, -f2 / m2]

    n = round(t_end / dt)
    t_eval = np.arange(1, n + 1) * dt
    sol = solve_ivp(
        rhs, (0, t_end), [0, 0, 0, 0], method="DOP853", rtol=1e-11, atol=1e-14, t_eval=t_eval
    )
    assert sol.success
    z1, v1, z2, v2 = sol.y
    r2 = v2 - v1
    return {
        "z2_peak": np.abs(z2).max(),
        "z2_rms": np.sqrt(np.mean(z2**2)),
        "v2_rms": np.sqrt(np.mean(v2**2)),
        "stroke2_peak": np.abs(z2 - z1).max(),
        "energy_dissipated": np.sum(np.where(z2 - z1 <= d2, damper(r2) * r2, 0.0)) * dt,
    }


def test_bingham_mount_matches_scipy_dop853():
    # The yield force (420 N at 1 A) is most of the damper force here: the
    # tanh of rust/tanh.rs is what is being checked, against numpy's.
    t_end, dt, current = 0.5, 1e-5, 1.0
    want = bingham_reference(t_end, dt, current)
    got, _ = run("bingham", run__t_end=t_end, run__dt=dt, controller__command=current)
    assert got["status"] == "ok"
    # 10x the measured relative error of each metric (measured in the comment).
    tolerance = {
        "z2_peak": 8e-12,  # 7.8e-13
        "z2_rms": 6e-12,  # 5.4e-13
        "v2_rms": 3e-12,  # 2.3e-13
        "stroke2_peak": 5e-12,  # 4.6e-13
        "energy_dissipated": 1.2e-11,  # 1.2e-12
    }
    for key, rel in tolerance.items():
        assert got[key] == pytest.approx(want[key], rel=rel), key


@pytest.mark.parametrize("model", list(DAMPERS))
def test_every_law_drives_every_model_within_its_native_range(model):
    laws = [law for law in LAWS if model == "viscous" or law not in VISCOUS_ONLY]
    lo, hi = {"viscous": (200.0, 2e4), "bingham": (0.0, 2.0), "bouc-wen": (0.0, 2.25)}[model]
    for law in laws:
        for variant in ("continuous", "on-off"):
            m, tr = run(model, law, every=1, options={"controller.variant": variant})
            tag = f"{model}/{law}/{variant}"
            assert m["status"] == "ok", tag
            cmd = np.asarray(tr["cmd"])
            assert np.all((cmd >= lo) & (cmd <= hi)), tag
            # Maximum energy dissipation holds the maximum on the viscous and
            # Bingham dampers: their force always has the stroke rate's sign.
            if law != "passive" and (law, model) not in MAX_ENERGY_HOLDS:
                assert cmd.max() > cmd.min(), f"{tag}: the command never moves"
            assert np.all(np.isfinite(tr["f2"])), tag


def test_substepped_coarse_dt_matches_fine_reference():
    # The controller samples at 2 kHz in both runs; only the integration differs.
    common = {
        "controller__c_sky": 5e3,
        "controller__rate_hz": 2000.0,
        "run__t_end": 0.4,
        "disturbance__amplitude": 1e-2,
    }
    coarse, _ = run("bouc-wen", "skyhook", run__dt=5e-4, **common)
    fine, _ = run("bouc-wen", "skyhook", run__dt=1e-5, **common)
    assert coarse["status"] == fine["status"] == "ok"
    # Measured: 8.5e-5, 5.0e-5, 3.4e-5, 1.4e-4, 4.8e-4 relative.
    tolerance = {
        "z2_rms": 8e-4,
        "v2_rms": 5e-4,
        "stroke2_peak": 3e-4,
        "energy_dissipated": 1.4e-3,
        "transmissibility": 4e-3,
    }
    for name, rel in tolerance.items():
        assert coarse[name] == pytest.approx(fine[name], rel=rel), name


def test_too_coarse_dt_is_refused_naming_run_dt():
    with pytest.raises(ValueError, match=r"^run\.dt: .*at most 1000"):
        # A pre-yield relaxation alpha_a*A/(c0 + c1) of 1e7 1/s at dt = 1e-3.
        run("bouc-wen", run__dt=1e-3, run__t_end=0.1, damper__alpha_a=1e9)
    with pytest.raises(ValueError, match=r"^damper\.n: "):
        run("bouc-wen", damper__n=0.5)


def test_any_stroke_rate_runs_and_v_ref_sets_no_limit():
    # ~0.6 m/s stroke rate: beyond v_ref = 0.2 (once a stop as "diverged"), it
    # runs to the same bits; z is advanced in its own steps (rust/damper.rs).
    ok, _ = run("bouc-wen", run__dt=5e-4, disturbance__amplitude=1e-2)
    assert ok["status"] == "ok"
    slow, _ = run("bouc-wen", run__dt=5e-4, disturbance__amplitude=1e-2, damper__v_ref=0.2)
    assert slow["status"] == "ok"
    assert all(slow[n] == ok[n] for n in ("z2_rms", "transmissibility"))


#: Spencer, Dyke, Sain & Carlson (1997), J. Eng. Mech. 123(3), Table 1,
#: converted here from N, cm, s, V to SI (the paper's 21.0 N·s/cm = 2100 N·s/m).
SPENCER_1997_SI = {
    "c0a": 21.0e2,
    "c0b": 3.50e2,
    "k0": 46.9e2,
    "c1a": 283.0e2,
    "c1b": 2.95e2,
    "k1": 5.00e2,
    "x0": 14.3e-2,
    "alpha_a": 140.0e2,
    "alpha_b": 695.0e2,
    "gamma": 363.0e4,
    "beta": 363.0e4,
    "a": 301.0,
    "n": 2.0,
    "eta": 190.0,
}


def test_bouc_wen_through_the_config_uses_the_spencer_preset():
    base = {
        "run": {"t_end": 0.3, "dt": 1e-4},
        "plant": {"m1": 50.0, "m2": 500.0, "c1": 2e6, "c2": 2e5, "beta1": 2e3},
        "damper": {"model": "bouc-wen"},
        "controller": {"law": "passive", "command": 2.25},
        "disturbance": {"kind": "harmonic", "amplitude": 1e-3, "freq_hz": 15.0},
    }
    preset = mrsweep.simulate(mrsweep.load_config(base), every=0)
    assert preset.success
    # The preset is the paper's parameters: spelling them out gives the same bits,
    # and a 1 % change of one of them (c1a) changes the response.
    explicit = {**base, "damper": {"model": "bouc-wen", **SPENCER_1997_SI}}
    spelled = mrsweep.simulate(mrsweep.load_config(explicit), every=0)
    assert spelled.metrics.keys() == preset.metrics.keys()
    for name, value in preset.metrics.items():
        assert spelled.metrics[name] == value or (
            math.isnan(value) and math.isnan(spelled.metrics[name])
        ), name
    other = {**base, "damper": {"model": "bouc-wen", "c1a": 1.01 * SPENCER_1997_SI["c1a"]}}
    assert (
        mrsweep.simulate(mrsweep.load_config(other), every=0).metrics["f2_peak"]
        != (preset.metrics["f2_peak"])
    )
    cfg = mrsweep.load_config(base)
    with pytest.raises(mrsweep.ConfigError, match="controller.command"):
        mrsweep.load_config(
            {
                **cfg.resolved,
                "case": [
                    {**cfg.resolved["case"][0], "controller": {"law": "passive", "command": 3.0}}
                ],
            }
        )
