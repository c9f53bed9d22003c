//! The laws that carry state from sample to sample or a model of the plant
//! (README.md, "Control laws"): clipped-optimal control (LQR on the measured
//! state, or LQG on a steady-state Kalman estimate), the Lyapunov law and
//! modulated homogeneous friction. Written once over [`Real`], so they run in
//! the lanes.
//!
//! The model-based gains are designed by the Python loader
//! (`python/mrsweep/optimal.py`, scipy's Riccati and Lyapunov solvers) on the
//! linear bilateral 4-state plant x = [z1, v1, z2, v2] with the damper force
//! f (f·ṡ ≥ 0 when it dissipates; it pushes m2 with −f) as input, and handed
//! to the core as derived parameters (`schema::DERIVED`):
//! - `controller.gain_k.i`: the LQR gain, f_c = −K·x;
//! - `controller.kf_phi.i`, `controller.kf_gamma.i`: the Kalman filter
//!   x̂' = A·x̂ + B·f + L·(y − C·x̂ − D·f), y = [a2, s], discretised exactly
//!   over the sample period with f, a2 and s held: x̂ ← Φ·x̂ + Γ·[f, a2, s]
//!   (row-major 4×4 and 4×3);
//! - `controller.lyap_pb.i`: P·B with AᵀP + PA = −Q.
//!
//! Commands. A desired force f_d becomes, on the viscous damper, the
//! coefficient β2 = clip(f_d·ṡ / max(ṡ², V_EPS²), β_min, β_max) (the clip
//! of f_d/ṡ; below a β_min ≥ 0 when f_d·ṡ ≤ 0, so β_min there; on an
//! unbounded range the force is f_d: the active law); on a current- or
//! voltage-driven damper the command is on (cmd_max) when the measured
//! force f should grow toward f_d, H((f_d − f)·f), else off (clamp(0)).
//! - `clipped-optimal`: f_d = −K·x (lqr: the measured state, with the
//!   velocity sensors' noise as skyhook's) or −K·x̂ (lqg: the estimate from
//!   a2 and s, each with its own noise draw, a2's first; f noise-free).
//! - `lyapunov`: on when −xᵀPB·f > 0 (the damper makes V = xᵀPx fall
//!   fastest); on the viscous damper f has ṡ's sign, so −xᵀPB·ṡ > 0.
//! - `modulated-friction` (Inaudi 1997): a friction force g_n·|P[s]| with
//!   P[s] the stroke held at the last zero crossing of ṡ (the sample where
//!   ṡ changed sign or was zero): on when g_n·|P[s]| > |f| (MR); viscous:
//!   the coefficient of the force g_n·|P[s]|·sign(ṡ).

use crate::controller::{Measurement, RangeConsts, V_EPS};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::real::Real;

/// The steady-state Kalman filter, discretised over the sample period.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    /// Row-major 4×4 Φ and 4×3 Γ of x̂ ← Φ·x̂ + Γ·[f, a2, s].
    pub phi: [f64; 16],
    pub gamma: [f64; 12],
}

#[derive(Debug, Clone, PartialEq)]
pub enum ModelLaw {
    ClippedOptimal {
        k: [f64; 4],
        estimator: Option<Estimator>,
    },
    Lyapunov {
        pb: [f64; 4],
    },
    ModulatedFriction {
        g_n: f64,
    },
}

impl ModelLaw {
    pub fn from_params(p: &Params, law: &str) -> Result<Self> {
        match law {
            "clipped-optimal" => {
                let estimator = match p.opt("controller.variant") {
                    Some("lqr") => None,
                    Some("lqg") => Some(Estimator {
                        phi: derived(p, "controller.kf_phi")?,
                        gamma: derived(p, "controller.kf_gamma")?,
                    }),
                    other => {
                        return Err(Error::config(
                            "controller.variant",
                            format!(
                                "must be \"lqr\" or \"lqg\" for controller.law = \
                                 \"clipped-optimal\", got {other:?}"
                            ),
                        ))
                    }
                };
                Ok(ModelLaw::ClippedOptimal {
                    k: derived(p, "controller.gain_k")?,
                    estimator,
                })
            }
            "lyapunov" => Ok(ModelLaw::Lyapunov {
                pb: derived(p, "controller.lyap_pb")?,
            }),
            _ => Ok(ModelLaw::ModulatedFriction {
                g_n: match p.get_opt("controller.g_n")? {
                    Some(g) => g,
                    None => p.get("plant.c2")?,
                },
            }),
        }
    }

    /// Whether a sample reads the damper's force or a2 (one more
    /// derivative evaluation per step).
    pub fn needs_force(&self, viscous: bool) -> bool {
        let lqg = matches!(
            self,
            ModelLaw::ClippedOptimal {
                estimator: Some(_),
                ..
            }
        );
        lqg || !viscous
    }
}

/// A derived parameter `<name>.0`, `<name>.1`, ... (finite; written by the
/// Python loader, never by the user).
fn derived<const N: usize>(p: &Params, name: &str) -> Result<[f64; N]> {
    let mut out = [0.0; N];
    for (i, o) in out.iter_mut().enumerate() {
        let key = format!("{name}.{i}");
        match p.nums.get(&key) {
            Some(v) if v.is_finite() => *o = *v,
            Some(v) => return Err(Error::config(&key, format!("must be finite, got {v}"))),
            None => {
                return Err(Error::config(
                    &key,
                    "missing: derived by the Python loader from the plant and the weights",
                ))
            }
        }
    }
    Ok(out)
}

/// What these laws carry from one sample to the next, one per lane.
#[derive(Debug, Clone, Copy, Default)]
pub struct ModelState<R: Real> {
    /// The Kalman estimate of [z1, v1, z2, v2] (lqg).
    pub xhat: [R; 4],
    /// P[s]: the stroke at the last zero crossing of ṡ, and the last ṡ.
    pub held_stroke: R,
    pub last_rate: R,
}

/// These laws' constants, one per lane (zero for lanes of another law).
#[derive(Debug, Clone, Copy)]
pub struct ModelConsts<R: Real> {
    optimal: R::Mask,
    lqg: R::Mask,
    lyapunov: R::Mask,
    k: [R; 4],
    phi: [R; 16],
    gamma: [R; 12],
    pb: [R; 4],
    g_n: R,
}

impl<R: Real> ModelConsts<R> {
    pub fn gather<'a>(law: impl Fn(usize) -> Option<&'a ModelLaw>) -> Self {
        let optimal = |l: usize| match law(l) {
            Some(ModelLaw::ClippedOptimal { k, estimator }) => Some((k, estimator.as_ref())),
            _ => None,
        };
        let est = |l: usize| optimal(l).and_then(|o| o.1);
        let pb = |l: usize| match law(l) {
            Some(ModelLaw::Lyapunov { pb }) => Some(pb),
            _ => None,
        };
        ModelConsts {
            optimal: R::mask_from_fn(|l| optimal(l).is_some()),
            lqg: R::mask_from_fn(|l| est(l).is_some()),
            lyapunov: R::mask_from_fn(|l| pb(l).is_some()),
            k: std::array::from_fn(|i| R::from_fn(|l| optimal(l).map_or(0.0, |o| o.0[i]))),
            phi: std::array::from_fn(|i| R::from_fn(|l| est(l).map_or(0.0, |e| e.phi[i]))),
            gamma: std::array::from_fn(|i| R::from_fn(|l| est(l).map_or(0.0, |e| e.gamma[i]))),
            pb: std::array::from_fn(|i| R::from_fn(|l| pb(l).map_or(0.0, |p| p[i]))),
            g_n: R::from_fn(|l| match law(l) {
                Some(ModelLaw::ModulatedFriction { g_n }) => *g_n,
                _ => 0.0,
            }),
        }
    }

    /// One sample: `noise`, `noise2` are the sample's two sensor draws (v2
    /// and v1, or a2 and s for lqg); updates `st`, returns the command.
    #[inline(always)]
    pub fn command(
        &self,
        st: &mut ModelState<R>,
        m: &Measurement<R>,
        noise: R,
        noise2: R,
        r: &RangeConsts<R>,
    ) -> R {
        let zero = R::splat(0.0);
        let v1 = m.v1 + noise2;
        let v2 = m.v2 + noise;
        let ds = v2 - v1;
        let stroke = m.z2 - m.z1;
        let x = [m.z1, v1, m.z2, v2];
        // Clipped-optimal: f_d = −K·x, or −K·x̂ with the estimate then advanced.
        let xh = st.xhat;
        let state: [R; 4] = std::array::from_fn(|i| R::select(self.lqg, xh[i], x[i]));
        let kx = self.k[3].mul_add(
            state[3],
            self.k[2].mul_add(state[2], self.k[1].mul_add(state[1], self.k[0] * state[0])),
        );
        let f_opt = -kx;
        let u = [m.f, m.a2 + noise, stroke + noise2];
        st.xhat = std::array::from_fn(|i| {
            let g = &self.gamma[3 * i..3 * i + 3];
            let p = &self.phi[4 * i..4 * i + 4];
            let acc = g[2].mul_add(u[2], g[1].mul_add(u[1], g[0] * u[0]));
            p[3].mul_add(
                xh[3],
                p[2].mul_add(xh[2], p[1].mul_add(xh[1], p[0].mul_add(xh[0], acc))),
            )
        });
        // Modulated friction: hold s where ṡ crossed (or touched) zero.
        let crossed = (ds * st.last_rate).le(zero);
        st.held_stroke = R::select(crossed, stroke, st.held_stroke);
        st.last_rate = ds;
        let f_fric = self.g_n * st.held_stroke.abs();
        // The desired force's command (module documentation).
        let guard = (ds * ds).max(R::splat(V_EPS * V_EPS));
        let (optimal, friction, lyap_force) = if r.viscous {
            (
                (f_opt * ds / guard).clamp_to(r.lo, r.hi),
                (f_fric * ds.abs() / guard).clamp_to(r.lo, r.hi),
                ds,
            )
        } else {
            (
                R::select(((f_opt - m.f) * m.f).gt(zero), r.hi, r.off),
                R::select(f_fric.gt(m.f.abs()), r.hi, r.off),
                m.f,
            )
        };
        let xpb = self.pb[3].mul_add(
            x[3],
            self.pb[2].mul_add(x[2], self.pb[1].mul_add(x[1], self.pb[0] * x[0])),
        );
        let lyapunov = R::select((-xpb * lyap_force).gt(zero), r.hi, r.off);
        R::select(
            self.optimal,
            optimal,
            R::select(self.lyapunov, lyapunov, friction),
        )
    }
}
