"""Designs of the model-based laws (README.md, "Control laws"), solved at load
time for each case and, by :func:`with_gains`, for each distinct value of a
swept key they depend on, and handed to the core as derived parameters (the
names of ``_core.schema()["derived"]``, read by ``rust/model_laws.rs``).

The design model is the linear bilateral mount x = [z1, v1, z2, v2] (from
static equilibrium, the foundation at rest) with the damper's force f as
input (f·ṡ >= 0 when it dissipates; it pushes m2 with -f and m1 with +f, or
-f under the as-printed equations):

- ``clipped-optimal``: the LQR gain K of J = ∫ xᵀQx + yᵀWy + r·f² dt with
  Q = diag(q_z1, q_v1, q_z2, q_v2), outputs y = [z2, a2, z2 - z1] weighted by
  W = diag(w_z2, w_a2, w_stroke) and r = w_force (a2 depends on f: the cross
  term is scipy's ``s``); f_c = -K·x. ``variant = "lqg"`` adds the
  steady-state Kalman filter from y_m = [a2, s] with f known, the base motion
  modelled as white acceleration noise on m1 (intensity kf_w) and sensor
  noise of kf_a2_rms, kf_stroke_rms per sample (intensity rms²·h at sample
  period h), discretised exactly over h with its inputs held.
- ``lyapunov``: P of AᵀP + PA = -Q (Q as above, default the identity); the
  core switches on -xᵀPB·f.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mrsweep.errors import ConfigError

#: Laws whose gains are derived here.
MODEL_LAWS = ("clipped-optimal", "lyapunov")

_STATE_WEIGHTS = ("q_z1", "q_v1", "q_z2", "q_v2")


def plant_matrices(params: Mapping[str, float], options: Mapping[str, str]) -> tuple:
    """(A, B, E) of ẋ = A·x + B·f + E·[z0, ż0] on the bilateral plant."""
    m1, m2 = params["plant.m1"], params["plant.m2"]
    c1, c2 = params["plant.c1"], params["plant.c2"]
    b1 = params.get("plant.beta1", 0.0)
    sgn = -1.0 if options.get("plant.equations") == "as-printed" else 1.0
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-(c1 + sgn * c2) / m1, -b1 / m1, sgn * c2 / m1, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [c2 / m2, 0.0, -c2 / m2, 0.0],
        ]
    )
    b = np.array([[0.0], [sgn / m1], [0.0], [-1.0 / m2]])
    e = np.array([[0.0, 0.0], [c1 / m1, b1 / m1], [0.0, 0.0], [0.0, 0.0]])
    return a, b, e


def outputs(params: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(C, D) of [z2, a2, s] = C·x + D·f."""
    m2, c2 = params["plant.m2"], params["plant.c2"]
    c = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [c2 / m2, 0.0, -c2 / m2, 0.0],
            [-1.0, 0.0, 1.0, 0.0],
        ]
    )
    d = np.array([[0.0], [-1.0 / m2], [0.0]])
    return c, d


def _state_weights(params: Mapping[str, float], default: float) -> np.ndarray:
    return np.diag([params.get(f"controller.{k}", default) for k in _STATE_WEIGHTS])


def lqr_gain(params: Mapping[str, float], options: Mapping[str, str]) -> np.ndarray:
    """K (1×4) of the clipped-optimal law's ideal force f_c = -K·x."""
    a, b, _ = plant_matrices(params, options)
    c, d = outputs(params)
    w = np.diag([params.get(f"controller.{k}", 0.0) for k in ("w_z2", "w_a2", "w_stroke")])
    q = _state_weights(params, 0.0) + c.T @ w @ c
    n = c.T @ w @ d
    r = params.get("controller.w_force", 1e-9) + d.T @ w @ d
    import scipy.linalg as sla  # imported where used: the package imports lazily

    p = sla.solve_continuous_are(a, b, q, r, s=n)
    return np.linalg.solve(r, b.T @ p + n.T)


def kalman_filter(
    params: Mapping[str, float], options: Mapping[str, str], period: float
) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of x̂ ← Φ·x̂ + Γ·[f, a2, s] over one sample period."""
    a, b, _ = plant_matrices(params, options)
    c_all, d_all = outputs(params)
    c, d = c_all[1:], d_all[1:]  # the measured a2 and s
    noise = params.get("controller.sensor_noise_rms", 0.0)
    a2_rms = params.get("controller.kf_a2_rms", noise if noise > 0 else 0.01)
    s_rms = params.get("controller.kf_stroke_rms", noise if noise > 0 else 1e-5)
    v = np.diag([a2_rms**2 * period, s_rms**2 * period])
    g = np.array([[0.0], [1.0], [0.0], [0.0]])
    w = params.get("controller.kf_w", 10.0) * (g @ g.T)
    import scipy.linalg as sla

    p = sla.solve_continuous_are(a.T, c.T, w, v)
    gain = p @ c.T @ np.linalg.inv(v)
    # x̂' = (A - L·C)·x̂ + [B - L·D, L]·[f, a2, s], inputs held over the period.
    f_mat = a - gain @ c
    g_mat = np.hstack([b - gain @ d, gain])
    aug = np.zeros((7, 7))
    aug[:4, :4] = f_mat * period
    aug[:4, 4:] = g_mat * period
    ex = sla.expm(aug)
    return ex[:4, :4], ex[:4, 4:]


def lyapunov_pb(params: Mapping[str, float], options: Mapping[str, str]) -> np.ndarray:
    """P·B (4) with AᵀP + PA = -Q."""
    a, b, _ = plant_matrices(params, options)
    import scipy.linalg as sla

    p = sla.solve_continuous_lyapunov(a.T, -_state_weights(params, 1.0))
    return (p @ b).ravel()


def sample_period(params: Mapping[str, float]) -> float:
    rate = params.get("controller.rate_hz")
    return 1.0 / rate if rate else params["run.dt"]


def design_keys(law: str) -> tuple[str, ...]:
    """Keys a model-based law's design depends on (a swept one: a design per
    distinct value)."""
    plant = tuple(f"plant.{k}" for k in ("m1", "m2", "c1", "c2", "beta1"))
    ctl = tuple(f"controller.{k}" for k in _STATE_WEIGHTS)
    if law == "clipped-optimal":
        ctl += tuple(
            f"controller.{k}"
            for k in (
                "w_z2",
                "w_a2",
                "w_stroke",
                "w_force",
                "kf_w",
                "kf_a2_rms",
                "kf_stroke_rms",
                "sensor_noise_rms",
                "rate_hz",
            )
        ) + ("run.dt",)
    return plant + ctl


def derived_params(options: Mapping[str, str], params: Mapping[str, float]) -> dict[str, float]:
    """The derived parameters of the case's law (empty for other laws)."""
    law = options.get("controller.law")
    out: dict[str, float] = {}

    def put(name: str, values: np.ndarray) -> None:
        for i, x in enumerate(np.asarray(values, dtype=float).ravel()):
            out[f"{name}.{i}"] = float(x)

    try:
        if law == "clipped-optimal":
            put("controller.gain_k", lqr_gain(params, options))
            if options.get("controller.variant") == "lqg":
                phi, gamma = kalman_filter(params, options, sample_period(params))
                put("controller.kf_phi", phi)
                put("controller.kf_gamma", gamma)
        elif law == "lyapunov":
            if params.get("plant.beta1", 0.0) <= 0.0:
                raise ConfigError(
                    "plant.beta1",
                    'must be > 0 for controller.law = "lyapunov" (its Lyapunov equation needs '
                    "a damped plant)",
                )
            put("controller.lyap_pb", lyapunov_pb(params, options))
    except ConfigError:
        raise
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ConfigError(
            "controller.law", f"{law}: the design of its gains failed ({e}); check the weights"
        ) from None
    if not all(np.isfinite(v) for v in out.values()):
        raise ConfigError("controller.law", f"{law}: the design gave non-finite gains")
    return out


def with_gains(
    options: Mapping[str, str],
    params: Mapping[str, float],
    columns: Mapping[str, Any] | None = None,
) -> tuple[dict[str, float], dict[str, Any] | None]:
    """What the core is handed for a chunk (``columns``: one array per swept
    key) or one scenario (``columns`` None, its values in ``params``): the
    derived parameters of the scenario's design, solved once per distinct
    combination of the swept keys it depends on (as extra columns)."""
    law = options.get("controller.law")
    params = dict(params)
    if law not in MODEL_LAWS:
        return params, None if columns is None else dict(columns)
    if columns is None:
        params.update(derived_params(options, params))
        return params, None
    columns = dict(columns)
    swept = [k for k in design_keys(law) if k in columns]
    if not swept:
        return params, columns
    table = np.column_stack([np.asarray(columns[k], dtype=float) for k in swept])
    rows, inverse = np.unique(table, axis=0, return_inverse=True)
    designs = [derived_params(options, {**params, **dict(zip(swept, row))}) for row in rows]
    for name in designs[0]:
        values = np.array([d[name] for d in designs])
        columns[name] = np.ascontiguousarray(values[inverse.ravel()])
    return params, columns
