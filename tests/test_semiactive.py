"""Semi-active laws (the README's Config, [controller]: skyhook, groundhook, hybrid) through the core.

Sign convention (positive up, element 2 between m1 below and m2 above,
stroke rate v2 − v1): Karnopp's skyhook asks for the force −c_sky·v2 on m2,
which a damper (force −c·(v2 − v1) on m2, c ≥ 0) can give when
v2·(v2 − v1) > 0; Valášek's groundhook asks for −c_ground·v1 on m1, possible
when −v1·(v2 − v1) > 0. The checks below are written from those rules, not
from the core's code.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REFERENCE, core_run
from mrsweep import _core

LAWS = [
    ("skyhook", "on-off"),
    ("skyhook", "continuous"),
    ("groundhook", "on-off"),
    ("groundhook", "continuous"),
    ("hybrid", "on-off"),
    ("hybrid", "continuous"),
]
GAINS = {"controller.c_sky": 1.2e4, "controller.c_ground": 6e3, "controller.alpha": 0.6}
NOISE = {
    "run.t_end": 1.0,
    "disturbance.rms": 1e-3,
    "disturbance.f_lo": 0.5,
    "disturbance.f_hi": 50.0,
}
NOISE_OPTS = {"disturbance.kind": "band-limited-noise"}


def run(law, variant, seed=3, every=1, **params):
    opts = {**NOISE_OPTS, "controller.law": law, "controller.variant": variant}
    p = {**NOISE, **GAINS, **{k.replace("__", "."): v for k, v in params.items()}}
    return core_run(opts, seed=seed, every=every, **{k.replace(".", "__"): v for k, v in p.items()})


def expected_command(law, variant, v1, v2, lo, hi, c_sky, c_ground, alpha):
    """The the README's Config, [controller] rule for the viscous damper, written independently."""
    dv = v2 - v1
    sky = v2 * dv > 0
    gnd = -v1 * dv > 0
    a = {"skyhook": 1.0, "groundhook": 0.0, "hybrid": alpha}[law]
    if variant == "on-off":
        frac = a * sky + (1 - a) * gnd
        off = max(lo, 0.0)
        return off + frac * (hi - off)
    safe = np.where(np.abs(dv) > 1e-6, dv, np.copysign(1e-6, dv))
    c = a * np.where(sky, c_sky * v2 / safe, 0.0) + (1 - a) * np.where(
        gnd, -c_ground * v1 / safe, 0.0
    )
    return np.clip(c, lo, hi)


@pytest.mark.parametrize("law,variant", LAWS)
def test_command_follows_the_switching_rule(law, variant):
    # No lag, no delay, sampled every step: the command at step k is the law
    # applied to the state at step k.
    _, tr = run(law, variant)
    want = expected_command(
        law,
        variant,
        tr["v1"],
        tr["v2"],
        200.0,
        2e4,
        GAINS["controller.c_sky"],
        GAINS["controller.c_ground"],
        GAINS["controller.alpha"],
    )
    np.testing.assert_allclose(tr["cmd"], want, rtol=1e-9, atol=1e-9)
    # Every quadrant of (v2, v2 − v1) occurs in this run.
    dv = tr["v2"] - tr["v1"]
    for s2 in (1, -1):
        for sd in (1, -1):
            assert np.any((np.sign(tr["v2"]) == s2) & (np.sign(dv) == sd))


def test_on_off_skyhook_is_max_exactly_in_the_skyhook_quadrants():
    _, tr = run("skyhook", "on-off")
    on = tr["v2"] * (tr["v2"] - tr["v1"]) > 0
    assert on.any() and (~on).any()
    assert np.all(tr["cmd"][on] == 2e4)
    assert np.all(tr["cmd"][~on] == 200.0)


def test_on_off_groundhook_is_max_exactly_in_the_groundhook_quadrants():
    _, tr = run("groundhook", "on-off")
    on = -tr["v1"] * (tr["v2"] - tr["v1"]) > 0
    assert on.any() and (~on).any()
    assert np.all(tr["cmd"][on] == 2e4)
    assert np.all(tr["cmd"][~on] == 200.0)


def test_continuous_skyhook_gives_the_sky_force_where_unsaturated():
    _, tr = run("skyhook", "continuous")
    dv = tr["v2"] - tr["v1"]
    free = (tr["cmd"] > 200.0 * (1 + 1e-9)) & (tr["cmd"] < 2e4 * (1 - 1e-9))
    assert free.sum() > 100
    # The damper's force on m2, −β2·ṡ2, equals the skyhook force −c_sky·v2.
    np.testing.assert_allclose(
        -tr["damper_force"][free],
        -GAINS["controller.c_sky"] * tr["v2"][free],
        rtol=1e-9,
        atol=1e-12,
    )
    np.testing.assert_allclose(tr["beta2"][free] * dv[free], tr["damper_force"][free], rtol=1e-12)


@pytest.mark.parametrize("law,variant", LAWS)
@pytest.mark.parametrize("tau,delay,noise", [(0.0, 0.0, 0.0), (0.01, 1e-3, 2e-3)])
def test_command_in_range_and_force_dissipative(law, variant, tau, delay, noise):
    m, tr = run(
        law,
        variant,
        seed=11,
        damper__tau=tau,
        controller__delay=delay,
        controller__sensor_noise_rms=noise,
        damper__beta_min=0.0,
    )
    assert m["status"] == "ok"
    assert np.all(np.isfinite(tr["cmd"]))
    assert tr["cmd"].min() >= 0.0 and tr["cmd"].max() <= 2e4
    # The damper never injects energy: force·stroke-rate >= 0 at every point.
    power = tr["damper_force"] * (tr["v2"] - tr["v1"])
    assert power.min() >= 0.0
    assert m["energy_dissipated"] >= 0.0


def test_idealised_range_stays_dissipative_and_finite():
    # beta_min = -inf, beta_max = inf: a semi-active law still never asks for a
    # negative coefficient; the on-off "on" value is then c_sky.
    for variant in ("on-off", "continuous"):
        m, tr = run("skyhook", variant, damper__beta_min=-np.inf, damper__beta_max=np.inf)
        assert m["status"] == "ok"
        assert np.all(np.isfinite(tr["cmd"])) and tr["cmd"].min() >= 0.0
        assert (tr["damper_force"] * (tr["v2"] - tr["v1"])).min() >= 0.0
        if variant == "on-off":
            assert set(np.unique(tr["cmd"])) <= {0.0, GAINS["controller.c_sky"]}


def test_delay_shifts_the_command():
    _, fresh = run("skyhook", "on-off", seed=5)
    _, late = run("skyhook", "on-off", seed=5, controller__delay=5e-4)
    # The delayed law applies the rule to the state 5 steps earlier.
    v1, v2 = late["v1"], late["v2"]
    on = v2 * (v2 - v1) > 0
    want = np.where(on, 2e4, 200.0)
    np.testing.assert_array_equal(late["cmd"][5:], want[:-5])
    assert not np.array_equal(fresh["cmd"], late["cmd"])


def test_bingham_command_is_scaled_into_the_current_range():
    opts = {
        **NOISE_OPTS,
        "controller.law": "skyhook",
        "controller.variant": "continuous",
        "damper.model": "bingham",
    }
    p = {
        **REFERENCE,
        **NOISE,
        "controller.c_sky": 1e4,
        "damper.i_max": 2.0,
        "damper.c0": 300.0,
        "damper.fy0": 20.0,
        "damper.fy_gain": 400.0,
    }
    del p["damper.beta_min"], p["damper.beta_max"], p["controller.command"]
    m, tr = _core.simulate(opts, p, 3, 1)
    assert m["status"] == "ok"
    dv = tr["v2"] - tr["v1"]
    on = tr["v2"] * dv > 0
    safe = np.where(np.abs(dv) > 1e-6, dv, np.copysign(1e-6, dv))
    want = np.where(on, 2.0 * np.clip(tr["v2"] / safe, 0.0, 1.0), 0.0)
    np.testing.assert_allclose(tr["cmd"], want, rtol=1e-9, atol=1e-12)
    assert (tr["damper_force"] * dv).min() >= 0.0


def test_skyhook_beats_every_passive_setting_at_the_object_resonance():
    """Sanity check against a fair passive reference: at the object's
    resonance (≈3.03 Hz on the reference plant) skyhook with the damper's full
    range gives a lower z2_rms than the best constant coefficient in that same
    range. Steady state: metrics over the last 2 s of 4 s."""
    base = {
        "run__t_end": 4.0,
        "run__t_start_metrics": 2.0,
        "disturbance__amplitude": 1e-4,
        "disturbance__freq_hz": 3.03,
    }
    passive = []
    for b in np.geomspace(200.0, 2e4, 9):
        m, _ = core_run(controller__command=b, **base)
        assert m["status"] == "ok" and m["contact_loss_fraction"] == 0.0
        passive.append(m["z2_rms"])
    best = min(passive)
    # The best constant is the largest available: the resonance wants damping.
    assert best == passive[-1]
    for variant in ("on-off", "continuous"):
        m, _ = core_run(
            {"controller.law": "skyhook", "controller.variant": variant},
            controller__c_sky=2e4,
            **base,
        )
        assert m["status"] == "ok"
        # ≈0.80 (on-off) and ≈0.85 (continuous) of the best passive.
        assert m["z2_rms"] < 0.9 * best, (variant, m["z2_rms"], best)
