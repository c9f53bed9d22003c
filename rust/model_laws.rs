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
//!
//! Force tracking (`controller.force_tracking = true`, for the laws with a
//! desired force: clipped-optimal and modulated friction) replaces the MR
//! dampers' on/off rule by the command the damper's inverse model gives for
//! f_d at the measured stroke, stroke rate and Bouc–Wen states
//! ([`DamperConsts::inverse`]); on the viscous damper the clip above is
//! already its inverse. The lag `damper.tau` is not inverted.

use crate::controller::{Measurement, RangeConsts, V_EPS};
use crate::damper::{Damper, DamperConsts, DamperModel};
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
        force_tracking: bool,
    },
    Lyapunov {
        pb: [f64; 4],
    },
    ModulatedFriction {
        g_n: f64,
        force_tracking: bool,
    },
}

impl ModelLaw {
    pub fn from_params(p: &Params, law: &str) -> Result<Self> {
        let force_tracking = match p.opt("controller.force_tracking") {
            None | Some("false") => false,
            Some("true") if law == "lyapunov" => {
                return Err(Error::config(
                    "controller.force_tracking",
                    "needs a law that produces a desired force (clipped-optimal, \
                     modulated-friction); lyapunov switches on a sign",
                ))
            }
            Some("true") => true,
            Some(other) => {
                return Err(Error::config(
                    "controller.force_tracking",
                    format!("must be true or false, got {other:?}"),
                ))
            }
        };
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
                    force_tracking,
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
                force_tracking,
            }),
        }
    }

    /// Whether a sample reads the damper's force or a2 (one more
    /// derivative evaluation per step): lqg's estimator reads both; on an
    /// MR damper the on/off rules and Lyapunov's test read the force, but a
    /// force-tracking law's command is the inverse model's, from the desired
    /// force and the measured stroke and rate alone (`ModelConsts::command`
    /// selects it over the on/off rule in every tracking lane, so the force
    /// is never read there: not measuring it keeps every bit).
    pub fn needs_force(&self, viscous: bool) -> bool {
        match self {
            ModelLaw::ClippedOptimal {
                estimator: Some(_), ..
            } => true,
            ModelLaw::ClippedOptimal { force_tracking, .. }
            | ModelLaw::ModulatedFriction { force_tracking, .. } => !viscous && !force_tracking,
            ModelLaw::Lyapunov { .. } => !viscous,
        }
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
#[derive(Debug, Clone)]
pub struct ModelConsts<R: Real> {
    /// Force tracking: the damper's inverse model, and Bouc–Wen's
    /// filter decay exp(−η·h) over the sample period h.
    tracking: R::Mask,
    /// Some lane of the block tracks a force.
    any_tracking: bool,
    damper: DamperConsts<R>,
    decay: R,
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
    pub fn gather<'a>(
        law: impl Fn(usize) -> Option<&'a ModelLaw>,
        damper: impl Fn(usize) -> &'a Damper,
        period: f64,
    ) -> Self {
        let optimal = |l: usize| match law(l) {
            Some(ModelLaw::ClippedOptimal { k, estimator, .. }) => Some((k, estimator.as_ref())),
            _ => None,
        };
        let tracking = |l: usize| {
            matches!(
                law(l),
                Some(
                    ModelLaw::ClippedOptimal {
                        force_tracking: true,
                        ..
                    } | ModelLaw::ModulatedFriction {
                        force_tracking: true,
                        ..
                    }
                )
            )
        };
        let est = |l: usize| optimal(l).and_then(|o| o.1);
        let pb = |l: usize| match law(l) {
            Some(ModelLaw::Lyapunov { pb }) => Some(pb),
            _ => None,
        };
        ModelConsts {
            tracking: R::mask_from_fn(tracking),
            any_tracking: (0..R::WIDTH).any(tracking),
            damper: DamperConsts::gather(&damper),
            decay: R::from_fn(|l| match &damper(l).model {
                DamperModel::BoucWen(bw) => (-bw.eta * period).exp(),
                _ => 0.0,
            }),
            optimal: R::mask_from_fn(|l| optimal(l).is_some()),
            lqg: R::mask_from_fn(|l| est(l).is_some()),
            lyapunov: R::mask_from_fn(|l| pb(l).is_some()),
            k: std::array::from_fn(|i| R::from_fn(|l| optimal(l).map_or(0.0, |o| o.0[i]))),
            phi: std::array::from_fn(|i| R::from_fn(|l| est(l).map_or(0.0, |e| e.phi[i]))),
            gamma: std::array::from_fn(|i| R::from_fn(|l| est(l).map_or(0.0, |e| e.gamma[i]))),
            pb: std::array::from_fn(|i| R::from_fn(|l| pb(l).map_or(0.0, |p| p[i]))),
            g_n: R::from_fn(|l| match law(l) {
                Some(ModelLaw::ModulatedFriction { g_n, .. }) => *g_n,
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
        // Plain loops, not array::from_fn: a closure is compiled outside the
        // lanes' target features, and its intrinsics would not inline.
        let xh = st.xhat;
        let mut state = x;
        for i in 0..4 {
            state[i] = R::select(self.lqg, xh[i], x[i]);
        }
        // (−K·x only in a block with a clipped-optimal lane, −xᵀPB only with
        // a Lyapunov lane: elsewhere the final selects drop them.)
        let f_opt = if R::all(!self.optimal) {
            zero
        } else {
            -self.k[3].mul_add(
                state[3],
                self.k[2].mul_add(state[2], self.k[1].mul_add(state[1], self.k[0] * state[0])),
            )
        };
        // (Skipped in a block with no lqg lane: the estimate is read only
        // where lqg selects it, so no lane's bits change.)
        if !R::all(!self.lqg) {
            let u = [m.f, m.a2 + noise, stroke + noise2];
            for i in 0..4 {
                let (g, p) = (&self.gamma[3 * i..3 * i + 3], &self.phi[4 * i..4 * i + 4]);
                let acc = g[2].mul_add(u[2], g[1].mul_add(u[1], g[0] * u[0]));
                st.xhat[i] = p[3].mul_add(
                    xh[3],
                    p[2].mul_add(xh[2], p[1].mul_add(xh[1], p[0].mul_add(xh[0], acc))),
                );
            }
        }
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
        let lyapunov = if R::all(!self.lyapunov) {
            zero
        } else {
            let xpb = self.pb[3].mul_add(
                x[3],
                self.pb[2].mul_add(x[2], self.pb[1].mul_add(x[1], self.pb[0] * x[0])),
            );
            R::select((-xpb * lyap_force).gt(zero), r.hi, r.off)
        };
        // Force tracking: the desired force through the damper's inverse.
        // (Skipped when no lane of the block tracks: the selects would drop
        // it; and each inverse when no lane of the block is of its law.)
        let (optimal, friction) = if r.viscous || !self.any_tracking {
            (optimal, friction)
        } else {
            let signed = R::select(ds.lt(zero), -f_fric, f_fric);
            let d = &self.damper;
            let inv_opt = if R::all(!self.optimal) {
                optimal
            } else {
                d.inverse(f_opt, stroke, ds, m.bw, self.decay)
            };
            let inv_fric = if R::all(self.optimal | self.lyapunov) {
                friction
            } else {
                d.inverse(signed, stroke, ds, m.bw, self.decay)
            };
            (
                R::select(self.tracking, inv_opt, optimal),
                R::select(self.tracking, inv_fric, friction),
            )
        };
        R::select(
            self.optimal,
            optimal,
            R::select(self.lyapunov, lyapunov, friction),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::damper::{BW_PHI, BW_U, BW_Y, BW_Z};
    use crate::rng::keyed;
    use crate::scenario::Scenario;
    use crate::state::STATE_LEN;
    use rand::RngExt;

    fn bingham() -> Damper {
        let model = DamperModel::Bingham {
            c0: 800.0,
            fy0: 40.0,
            fy_gain: 400.0,
            v_eps: 0.02,
        };
        Damper::new(model, 0.0, 2.0, 0.0, 50.0)
    }

    fn bouc_wen() -> Damper {
        Damper::from_params(&Params::new().with_opt("damper.model", "bouc-wen")).unwrap()
    }

    /// The damper's force at (s2, r2, [y, z, u]) with the command `eff`.
    fn force(d: &DamperConsts<f64>, s2: f64, r2: f64, bw: [f64; 3], eff: f64) -> f64 {
        let mut x = [0.0; STATE_LEN];
        (x[BW_Y], x[BW_Z], x[BW_U]) = (bw[0], bw[1], bw[2]);
        // At a step's start z is current: φ₀ = s2 − y (rust/damper.rs).
        x[BW_PHI] = s2 - bw[0];
        let mut dx = [0.0; STATE_LEN];
        d.force_and_deriv::<STATE_LEN>(s2, r2, &x, eff, eff, &mut dx)
    }

    #[test]
    fn each_damper_driven_by_its_own_inverse_reproduces_a_reachable_force() {
        let mut rng = keyed(5, 13);
        let mut worst: f64 = 0.0;
        for d in [bingham(), bouc_wen()] {
            let c = DamperConsts::<f64>::gather(|_| &d);
            let bw_model = matches!(d.model, DamperModel::BoucWen(_));
            for _ in 0..20_000 {
                let s2 = rng.random_range(-0.02..0.02);
                let r2 = rng.random_range(-0.5..0.5) * 10f64.powf(rng.random_range(-3.0..0.0));
                let want_cmd = rng.random_range(0.0..d.cmd_max);
                // Bouc–Wen's filtered voltage u is its force's command; y, z
                // anywhere near the stroke and within z's bound.
                let bw = [
                    s2 + rng.random_range(-1e-3..1e-3),
                    rng.random_range(-1.0..1.0) * 0.02,
                    want_cmd,
                ];
                let f_d = force(&c, s2, r2, bw, want_cmd);
                // decay 0: the command is the wanted u* itself.
                let cmd = c.inverse(f_d, s2, r2, bw, 0.0);
                let got = if bw_model {
                    force(&c, s2, r2, [bw[0], bw[1], cmd], cmd)
                } else {
                    force(&c, s2, r2, bw, cmd)
                };
                let rel = (got - f_d).abs() / f_d.abs().max(1e-300);
                worst = worst.max(rel);
                // (The issue asks for 1e-6.)
                assert!(rel < 5e-12, "{:?}: f_d {f_d}, got {got}", d.kind());
            }
        }
        // Measured: 4.2e-13 (near tanh's zero and where Bouc–Wen's force
        // hardly depends on u).
        assert!(worst > 0.0);
    }

    #[test]
    fn the_bouc_wen_command_takes_the_filter_to_its_target_in_one_sample() {
        let d = bouc_wen();
        let c = DamperConsts::<f64>::gather(|_| &d);
        let DamperModel::BoucWen(bw) = &d.model else {
            unreachable!()
        };
        let h = 1e-2;
        let decay = (-bw.eta * h).exp();
        let (s2, r2, y, z, u) = (0.004, 0.05, 0.0039, 0.01, 0.8);
        let target = 1.1;
        let f_d = force(&c, s2, r2, [y, z, target], target);
        let v = c.inverse(f_d, s2, r2, [y, z, u], decay);
        // u̇ = −η(u − v) held over h: u(h) = v + (u − v)·e^(−ηh).
        let u_next = v + (u - v) * decay;
        assert!((u_next - target).abs() < 1e-12, "{u_next}");
        // Unreachable forces: the nearer end of the range.
        assert_eq!(c.inverse(1e9, s2, r2, [y, z, u], 0.0), d.cmd_max);
        assert_eq!(c.inverse(-1e9, s2, r2, [y, z, u], 0.0), 0.0);
    }

    #[test]
    fn force_tracking_needs_a_desired_force() {
        let p = Params::new()
            .with_opt("controller.force_tracking", "true")
            .with("controller.lyap_pb.0", 1.0);
        let e = ModelLaw::from_params(&p, "lyapunov").unwrap_err();
        assert_eq!(e.key(), "controller.force_tracking");
        let p = p.with_opt("controller.force_tracking", "yes");
        let e = ModelLaw::from_params(&p, "modulated-friction").unwrap_err();
        assert_eq!(e.key(), "controller.force_tracking");
    }

    /// The mount with clipped-optimal on a Bingham damper: every sample's
    /// damper force is the LQR force wherever a current in [0, i_max] gives it.
    #[test]
    fn force_tracking_on_bingham_realises_the_lqr_force_in_the_mount() {
        let k = [-626.1, -14.95, -2484.6, -1633.9];
        let mut p = Params::reference_plant()
            .with_opt("plant.contact", "bilateral")
            .with_opt("damper.model", "bingham")
            .with("damper.c0", 800.0)
            .with("damper.fy0", 40.0)
            .with("damper.fy_gain", 400.0)
            .with("damper.v_eps", 0.02)
            .with_opt("controller.law", "clipped-optimal")
            .with_opt("controller.variant", "lqr")
            .with_opt("controller.force_tracking", "true")
            .with("disturbance.freq_hz", 4.0)
            .with("disturbance.amplitude", 5e-3);
        for (i, v) in k.iter().enumerate() {
            p.set(&format!("controller.gain_k.{i}"), *v);
        }
        let mut sc = Scenario::from_params(&p, 1).unwrap();
        let tr = sc.run(1).trace.unwrap();
        let (mut tracked, mut clipped) = (0, 0);
        for i in 0..tr.t.len() {
            let ds = tr.v2[i] - tr.v1[i];
            let fc = -(k[0] * tr.z1[i] + k[1] * tr.v1[i] + k[2] * tr.z2[i] + k[3] * tr.v2[i]);
            let t = (ds / 0.02).tanh();
            let (f_lo, f_hi) = (800.0 * ds + 40.0 * t, 800.0 * ds + 840.0 * t);
            let (a, b) = (f_lo.min(f_hi), f_lo.max(f_hi));
            let f = tr.damper_force[i];
            if fc > a * (1.0 + 1e-9) && fc < b * (1.0 - 1e-9) {
                tracked += 1;
                assert!(
                    (f - fc).abs() <= 1e-9 * fc.abs(),
                    "t = {}: {f} vs {fc}",
                    tr.t[i]
                );
            } else {
                clipped += 1;
                assert!(
                    (f - a).abs() < 1e-9 * a.abs().max(1.0)
                        || (f - b).abs() < 1e-9 * b.abs().max(1.0)
                );
            }
        }
        assert!(tracked > 1000 && clipped > 1000, "{tracked} {clipped}");
    }
}
