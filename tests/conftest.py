"""Shared helpers: the reference plant as flat core parameters."""

from __future__ import annotations

import numpy as np
import pytest
from mrsweep import _core

REFERENCE = {
    "run.t_end": 1.0,
    "run.dt": 1e-4,
    "plant.m1": 50.0,
    "plant.m2": 500.0,
    "plant.c1": 2e6,
    "plant.c2": 2e5,
    "plant.beta1": 2e3,
    "plant.gravity": 9.81,
    "damper.beta_min": 200.0,
    "damper.beta_max": 2e4,
    "controller.command": 2000.0,
    "disturbance.amplitude": 1e-3,
    "disturbance.freq_hz": 15.0,
}
OPTIONS = {
    "disturbance.kind": "harmonic",
    "controller.law": "passive",
    "plant.contact": "unilateral",
}


def core_run(options=None, seed=0, every=0, **params):
    """Run the core on the reference plant with overrides (dots spelled __)."""
    p = dict(REFERENCE)
    p.update({k.replace("__", "."): float(v) for k, v in params.items()})
    o = dict(OPTIONS)
    o.update(options or {})
    return _core.simulate(o, p, seed, every)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
