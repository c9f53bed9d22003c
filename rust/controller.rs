//! Controllers of the README's Config, [controller]. Each is sampled at `rate_hz` (default: every
//! integration step) and holds its command between samples (zero-order
//! hold); the measurement may be delayed by `delay` and carry Gaussian
//! `sensor_noise_rms`. Outputs are clamped to the damper's command range.
//!
//! # Semi-active laws (`skyhook`, `groundhook`, `hybrid`)
//!
//! Sign convention. Element 2 sits between m1 (below) and m2 (above), all
//! coordinates positive up, stroke rate ṡ2 = v2 − v1. A viscous damper of
//! coefficient c ≥ 0 pushes m2 with −c·(v2 − v1) and m1 with +c·(v2 − v1).
//!
//! - Skyhook (Karnopp, Crosby & Harwood 1974): the ideal damper hooks m2 to an
//!   inertial "sky": force on m2 = −c_sky·v2. A semi-active damper can give
//!   it only when the two forces have the same sign, i.e. when
//!   v2·(v2 − v1) > 0; then c = c_sky·v2/(v2 − v1) ≥ 0. Otherwise it is
//!   switched to its minimum (the force would have to be active).
//! - Groundhook (Valášek et al. 1997): the ideal damper hooks m1 to the
//!   ground: force on m1 = −c_ground·v1, which the damper can give when
//!   −v1·(v2 − v1) > 0; then c = −c_ground·v1/(v2 − v1) ≥ 0.
//! - Hybrid (Ahmadian & Vahdati): c = α·c_skyhook + (1 − α)·c_groundhook, each
//!   term zero when its own condition is not met (α = 1 skyhook, 0 groundhook).
//!
//! Variants. `"continuous"` realises the desired coefficient above;
//! `"on-off"` switches between the damper's maximum and minimum: the command
//! fraction is α·[skyhook on] + (1 − α)·[groundhook on] of the way from min to
//! max (so on-off skyhook is max/min, on-off hybrid also takes the middle
//! value α or 1 − α when only one condition holds).
//!
//! Mapping the desired damping to the native command:
//! - viscous (command = coefficient, N·s/m): continuous: cmd = clamp(c);
//!   on-off: cmd = cmd_max when on (c_ref = α·c_sky + (1 − α)·c_ground if
//!   cmd_max = +inf, an idealised range), clamp(0) when off. "Off" is
//!   clamp(0) = max(cmd_min, 0), not cmd_min: a semi-active law never asks
//!   for a negative coefficient, even from an idealised (active) range, so its
//!   force is dissipative whatever the range.
//! - bingham (A), bouc-wen (V): the damper's force grows with the command but
//!   is not a coefficient, so the desired coefficient is scaled linearly into
//!   the range: cmd = cmd_min + (cmd_max − cmd_min)·clamp(c / c_ref, 0, 1),
//!   with c_ref = α·c_sky + (1 − α)·c_ground (c_sky for skyhook, c_ground for
//!   groundhook); on-off: cmd_max / cmd_min.
//!
//! The division by the stroke rate is guarded: c = c_sky·v2·ṡ2 / max(ṡ2²,
//! V_EPS²) with V_EPS = 1e-6 m/s, so near zero relative velocity the demand is
//! large but finite (it saturates at cmd_max on a real damper).
//!
//! Keys: `variant` ("continuous", default, or "on-off"), `c_sky`, `c_ground`
//! (N·s/m, ≥ 0; default cmd_max for a viscous damper with a finite range,
//! otherwise required where the law uses them), `alpha` (hybrid, in [0, 1],
//! default 0.5). The laws read the sampled, delayed measurement; with
//! `sensor_noise_rms` each velocity (v1, v2) gets its own Gaussian noise draw
//! (m/s), v2's first.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::damper::{Damper, DamperModel};
use crate::error::{Error, Result};
use crate::model_laws::{ModelConsts, ModelLaw, ModelState};
use crate::params::Params;
use crate::real::Real;
use crate::rng::{keyed, STREAM_SENSOR_NOISE};

/// What the sensors can see at one instant (of one scenario, or of a lane
/// block).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measurement<R: Real = f64> {
    pub z0: R,
    pub v0: R,
    pub z1: R,
    pub v1: R,
    pub z2: R,
    pub v2: R,
    pub a2: R,
    /// The damper's force (f·ṡ ≥ 0 when it dissipates), read with a2.
    pub f: R,
    /// Bouc–Wen's internal states [y, z, u] (zero for other models), for
    /// force tracking's inverse model.
    pub bw: [R; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    Z2,
    Z2MinusZ0,
    V2,
    A2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AntiWindup {
    /// Stop integrating while the output is saturated and the error would
    /// push it further out.
    Clamping,
    /// İ = e + kb·(u_sat − u): the integrator bleeds off the excess.
    BackCalculation,
    None,
}

/// Parallel PID u = bias + Kp·e + Ki·∫e + Kd·D, with D the derivative through
/// the first-order filter N/(1 + N/s), discretised by forward Euler (as
/// Simulink's discrete PID block does by default).
#[derive(Debug, Clone)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub n: f64,
    pub bias: f64,
    pub anti_windup: AntiWindup,
    pub kb: f64,
    pub measure: Measure,
    integral: f64,
    filter: f64,
}

/// Relative velocity (m/s) below which the skyhook/groundhook division is
/// regularised: c = c_ref·v·ṡ / max(ṡ², V_EPS²).
pub const V_EPS: f64 = 1e-6;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    Continuous,
    OnOff,
}

/// Skyhook's condition: the ideal sky damper's force on m2, −c_sky·v2, has
/// the sign a passive damper can give, −c·(v2 − v1) with c ≥ 0.
#[inline(always)]
pub fn skyhook_on<R: Real>(v1: R, v2: R) -> R::Mask {
    (v2 * (v2 - v1)).gt(R::splat(0.0))
}

/// Groundhook's condition: the ideal ground damper's force on m1, −c_g·v1,
/// has the sign a passive damper can give, +c·(v2 − v1) with c ≥ 0.
#[inline(always)]
pub fn groundhook_on<R: Real>(v1: R, v2: R) -> R::Mask {
    (-v1 * (v2 - v1)).gt(R::splat(0.0))
}

/// max((v2 − v1)², V_EPS²): the guarded divisor of both coefficients.
#[inline(always)]
fn guarded_square<R: Real>(v1: R, v2: R) -> R {
    let dv = v2 - v1;
    (dv * dv).max(R::splat(V_EPS * V_EPS))
}

/// The coefficient c ≥ 0 with c·(v2 − v1) = c_sky·v2 when skyhook is on, else 0.
#[inline(always)]
pub fn skyhook_coefficient<R: Real>(v1: R, v2: R, c_sky: R) -> R {
    let dv = v2 - v1;
    let c = c_sky * v2 * dv / guarded_square(v1, v2);
    R::select(skyhook_on(v1, v2), c, R::splat(0.0))
}

/// The coefficient c ≥ 0 with c·(v2 − v1) = −c_ground·v1 when groundhook is on, else 0.
#[inline(always)]
pub fn groundhook_coefficient<R: Real>(v1: R, v2: R, c_ground: R) -> R {
    let dv = v2 - v1;
    let c = -c_ground * v1 * dv / guarded_square(v1, v2);
    R::select(groundhook_on(v1, v2), c, R::splat(0.0))
}

/// Skyhook, groundhook and their hybrid, in one law: skyhook is α = 1,
/// groundhook α = 0 (see the module documentation for the rules).
#[derive(Debug, Clone)]
pub struct SemiActive {
    pub variant: Variant,
    pub c_sky: f64,
    pub c_ground: f64,
    /// Skyhook weight α in [0, 1].
    pub alpha: f64,
}

impl SemiActive {
    /// Reference coefficient the native-unit mapping scales by.
    #[inline(always)]
    pub fn c_ref(&self) -> f64 {
        self.alpha * self.c_sky + (1.0 - self.alpha) * self.c_ground
    }

    /// Desired damping coefficient (N·s/m, ≥ 0) of the continuous variant.
    pub fn desired_coefficient(&self, v1: f64, v2: f64) -> f64 {
        SemiConsts::<f64>::gather(|_| Some(self)).desired_coefficient(v1, v2)
    }

    /// Share of the way from "off" to "on" of the on-off variant, in [0, 1].
    pub fn on_fraction(&self, v1: f64, v2: f64) -> f64 {
        SemiConsts::<f64>::gather(|_| Some(self)).on_fraction(v1, v2)
    }

    /// The command, in the damper's native unit and inside its range.
    pub fn command(&self, v1: f64, v2: f64, damper: &Damper) -> f64 {
        let range = RangeConsts::<f64>::gather(|_| (damper, Some(self)));
        SemiConsts::<f64>::gather(|_| Some(self)).command(v1, v2, &range)
    }
}

#[derive(Debug, Clone)]
pub enum Law {
    /// Holds `command` (native unit; β2 for the viscous damper).
    Passive {
        command: f64,
    },
    Pid(Pid),
    /// Skyhook, groundhook or hybrid on the measured v1, v2.
    SemiActive(SemiActive),
    /// Maximum energy dissipation, ADD, SH-ADD or PDD (see [`Switching`]).
    Switching(Switching),
    /// Clipped-optimal, Lyapunov, modulated friction (rust/model_laws.rs).
    Model(ModelLaw),
}

/// The switching laws of the semi-active literature, on the stroke rate
/// ṡ = v2 − v1 (measured as the skyhook family measures it: v2 and v1, each
/// with its own noise draw, v2's first; the other signal, f, a2 or s, is
/// read without noise). "Off" is clamp(0), as for on-off skyhook.
/// - `max-energy`: maximum energy dissipation, cmd = cmd_max when f·ṡ ≥ 0
///   (H(0) = 1), else off. A viscous damper's force −β·ṡ always dissipates
///   (f·ṡ = β·ṡ² ≥ 0), so there it holds β_max: `passive` at β_max (the
///   Bingham force too has ṡ's sign: it holds i_max; Bouc–Wen switches).
/// - `add`: acceleration-driven damper (Savaresi et al. 2005): cmd_max when
///   a2·ṡ > 0, else off.
/// - `sh-add`: mixed skyhook–ADD (Savaresi & Spelta 2007): the skyhook test
///   v2·ṡ > 0 where ż2² − α²·z̈2² > 0 (below the crossover frequency), else
///   the ADD test a2·ṡ > 0; α = 1/(2π·`f_cross`), f_cross by default
///   √2·√(c2/m2)/(2π) (element 2's invariant-point frequency).
/// - `pdd`: power-driven damper (Morselli & Zanasi 2008): the coefficient
///   that cancels element 2's spring power, β2 = clip(−k·s/ṡ, β_min, β_max)
///   with s = z2 − z1 and k = `k_pdd` (default plant.c2), never negative;
///   the division is guarded as skyhook's: −k·s·ṡ / max(ṡ², V_EPS²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Switching {
    MaxEnergy,
    Add,
    Pdd { k: f64 },
    ShAdd { alpha: f64 },
}

#[derive(Debug, Clone)]
pub struct Controller {
    pub law: Law,
    damper: Damper,
    dt: f64,
    /// Sample period (s) and the step index of the next sample.
    period: f64,
    samples_taken: u64,
    next_sample: usize,
    /// Delay line of measurements, one per integration step.
    history: Vec<Measurement>,
    head: usize,
    filled: usize,
    noise_rms: f64,
    rng: ChaCha8Rng,
    cmd: f64,
    /// The model-based laws' state between samples (scalar path).
    model_state: ModelState<f64>,
}

impl Controller {
    pub fn from_params(p: &Params, damper: &Damper, dt: f64, seed: u64) -> Result<Self> {
        let law_name = p.pick("controller.law")?;
        let period = match p.get_opt("controller.rate_hz")? {
            None => dt,
            Some(rate) => {
                let period = 1.0 / rate;
                if period < dt * (1.0 - 1e-9) {
                    return Err(Error::config(
                        "controller.rate_hz",
                        format!("sample period 1/rate_hz = {period} must be >= run.dt = {dt}"),
                    ));
                }
                period
            }
        };
        let law = match law_name {
            "passive" => {
                let default = if damper.cmd_min.is_finite() {
                    damper.cmd_min
                } else {
                    0.0
                };
                Law::Passive {
                    command: damper.clamp(p.get_or("controller.command", default)?),
                }
            }
            "skyhook" | "groundhook" | "hybrid" => {
                Law::SemiActive(semi_active_from_params(p, damper, law_name)?)
            }
            "max-energy" | "add" | "pdd" | "sh-add" => {
                Law::Switching(switching_from_params(p, damper, law_name)?)
            }
            "clipped-optimal" | "lyapunov" | "modulated-friction" => {
                Law::Model(ModelLaw::from_params(p, law_name)?)
            }
            _ => {
                let n = p.get("controller.n")?;
                if period * n >= 2.0 {
                    return Err(Error::config(
                        "controller.n",
                        format!(
                            "derivative filter n·h = {} must be < 2 for the forward-Euler filter \
                             to be stable (h = sample period {period} s)",
                            period * n
                        ),
                    ));
                }
                Law::Pid(Pid {
                    kp: p.get("controller.kp")?,
                    ki: p.get("controller.ki")?,
                    kd: p.get("controller.kd")?,
                    n,
                    bias: p.get("controller.bias")?,
                    anti_windup: match p.pick("controller.anti_windup")? {
                        "clamping" => AntiWindup::Clamping,
                        "back-calculation" => AntiWindup::BackCalculation,
                        _ => AntiWindup::None,
                    },
                    kb: p.get("controller.kb")?,
                    measure: match p.pick("controller.measure")? {
                        "z2" => Measure::Z2,
                        "z2-z0" => Measure::Z2MinusZ0,
                        "v2" => Measure::V2,
                        _ => Measure::A2,
                    },
                    integral: 0.0,
                    filter: 0.0,
                })
            }
        };
        if let Law::Pid(pid) = &law {
            // İ = e + kb·(u_sat − u) in discrete time feeds back −h·kb·ki on
            // the integrator per sample: stable only for h·kb·|ki| < 2.
            let gain = period * pid.kb * pid.ki.abs();
            if pid.anti_windup == AntiWindup::BackCalculation && gain >= 2.0 {
                return Err(Error::config(
                    "controller.kb",
                    format!(
                        "back-calculation needs h·kb·|ki| < 2 to be stable, got {gain} \
                         (h = sample period {period} s)"
                    ),
                ));
            }
        }
        let delay = p.get("controller.delay")?;
        let delay_steps = (delay / dt).round();
        // The delay line holds one measurement per step (56 B each).
        if delay_steps > 1e6 {
            return Err(Error::config(
                "controller.delay",
                format!("must be at most 1e6 integration steps (run.dt = {dt} s), got {delay} s"),
            ));
        }
        let noise_rms = p.get("controller.sensor_noise_rms")?;
        Ok(Controller {
            law,
            damper: damper.clone(),
            dt,
            period,
            samples_taken: 0,
            next_sample: 0,
            history: vec![Measurement::default(); delay_steps as usize + 1],
            head: 0,
            filled: 0,
            noise_rms,
            rng: keyed(seed, STREAM_SENSOR_NOISE),
            cmd: 0.0,
            model_state: ModelState::default(),
        })
    }

    /// Whether the law reads the object's acceleration (costs one more
    /// derivative evaluation per step).
    pub fn needs_acceleration(&self) -> bool {
        let viscous = matches!(self.damper.model, DamperModel::Viscous);
        match &self.law {
            Law::Pid(pid) => pid.measure == Measure::A2,
            Law::Switching(Switching::Add | Switching::ShAdd { .. }) => true,
            Law::Model(law) => law.needs_force(viscous),
            // The same evaluation gives the damper's force.
            Law::Switching(Switching::MaxEnergy) => !viscous,
            _ => false,
        }
    }

    /// Whether each sample reads two velocities (two noise draws).
    fn reads_velocities(&self) -> bool {
        matches!(
            self.law,
            Law::SemiActive(_) | Law::Switching(_) | Law::Model(_)
        )
    }

    /// The command held now.
    #[inline(always)]
    pub fn command(&self) -> f64 {
        self.cmd
    }

    /// Called at every integration step k with the current measurement;
    /// samples the law at its own rate and returns the held command.
    #[inline]
    pub fn update(&mut self, k: usize, m: &Measurement) -> f64 {
        // The delay line: the measurement `delay` seconds ago (the first one
        // before t = 0).
        let len = self.history.len();
        self.history[self.head] = *m;
        self.head = (self.head + 1) % len;
        self.filled = (self.filled + 1).min(len);
        let seen = if self.filled == len {
            self.history[self.head % len]
        } else {
            self.history[0]
        };
        if k >= self.next_sample {
            self.cmd = self.sample(&seen);
            self.samples_taken += 1;
            self.next_sample = self.sample_step(self.samples_taken);
        }
        self.cmd
    }

    fn sample(&mut self, m: &Measurement) -> f64 {
        let semi = self.reads_velocities();
        let (noise, noise_v1) = sensor_noise(self.noise_rms, &mut self.rng, semi);
        let consts = LawConsts::<f64>::gather(|_| self, self.period);
        let mut state = PidState {
            model: self.model_state,
            ..PidState::default()
        };
        if let Law::Pid(pid) = &self.law {
            (state.integral, state.filter) = (pid.integral, pid.filter);
        }
        let noise = (self.noise_rms > 0.0).then_some((noise, noise_v1));
        let cmd = consts.sample(&mut state, m, noise);
        if let Law::Pid(pid) = &mut self.law {
            (pid.integral, pid.filter) = (state.integral, state.filter);
        }
        self.model_state = state.model;
        cmd
    }
}

fn semi_active_from_params(p: &Params, damper: &Damper, law: &str) -> Result<SemiActive> {
    let variant = match p.pick("controller.variant")? {
        "continuous" => Variant::Continuous,
        "on-off" => Variant::OnOff,
        other => {
            return Err(Error::config(
                "controller.variant",
                format!("must be \"continuous\" or \"on-off\" for controller.law = \"{law}\", got {other:?}"),
            ))
        }
    };
    // Skyhook is the hybrid at α = 1, groundhook at α = 0.
    let alpha = match law {
        "skyhook" => 1.0,
        "groundhook" => 0.0,
        _ => p.get("controller.alpha")?,
    };
    let viscous = matches!(damper.model, DamperModel::Viscous);
    // A gain is needed by the continuous variant, by the native-unit mapping
    // and by on-off on an unbounded viscous range; a finite viscous range
    // lends its maximum as the default.
    let default_gain = (viscous && damper.cmd_max.is_finite()).then_some(damper.cmd_max);
    let needed = variant == Variant::Continuous || !damper.cmd_max.is_finite();
    let gain = |key: &str, used: bool| -> Result<f64> {
        if let Some(g) = p.get_opt(key)? {
            return Ok(g);
        }
        match default_gain {
            Some(d) => Ok(d),
            None if used && needed => Err(Error::config(
                key,
                "missing: required by this law on this damper (no finite viscous beta_max to default to)",
            )),
            None => Ok(0.0),
        }
    };
    let c_sky = gain("controller.c_sky", alpha > 0.0)?;
    let c_ground = gain("controller.c_ground", alpha < 1.0)?;
    Ok(SemiActive {
        variant,
        c_sky,
        c_ground,
        alpha,
    })
}

fn switching_from_params(p: &Params, damper: &Damper, law: &str) -> Result<Switching> {
    let viscous = matches!(damper.model, DamperModel::Viscous);
    if law == "pdd" {
        if !viscous {
            return Err(Error::config(
                "controller.law",
                "pdd commands a damping coefficient: it needs damper.model = \"viscous\"",
            ));
        }
        let k = match p.get_opt("controller.k_pdd")? {
            Some(k) => k,
            None => p.get("plant.c2")?,
        };
        return Ok(Switching::Pdd { k });
    }
    // Both switch to the highest command, which must be a finite one.
    if !damper.cmd_max.is_finite() {
        return Err(Error::config(
            "damper.beta_max",
            format!("must be finite for controller.law = \"{law}\" (it switches to beta_max)"),
        ));
    }
    Ok(match law {
        "add" => Switching::Add,
        "sh-add" => {
            let f_cross = match p.get_opt("controller.f_cross")? {
                Some(f) => f,
                None => {
                    let w2 = (p.get("plant.c2")? / p.get("plant.m2")?).sqrt();
                    std::f64::consts::SQRT_2 * w2 / std::f64::consts::TAU
                }
            };
            Switching::ShAdd {
                alpha: 1.0 / (std::f64::consts::TAU * f_cross),
            }
        }
        _ => Switching::MaxEnergy,
    })
}

/// One sample's sensor noise: v2's (or the PID measure's) draw, then, for
/// the semi-active laws that read two sensors, v1's; no draw without noise.
pub fn sensor_noise(rms: f64, rng: &mut ChaCha8Rng, semi_active: bool) -> (f64, f64) {
    let mut draw = || {
        if rms > 0.0 {
            let g: f64 = StandardNormal.sample(rng);
            rms * g
        } else {
            0.0
        }
    };
    let noise = draw();
    // Taken only for the semi-active laws, so PID's noise stream is unchanged.
    let noise_v1 = if semi_active { draw() } else { 0.0 };
    (noise, noise_v1)
}

// ------------------------------------------------ the laws, generic over Real

/// A PID's integrator and derivative filter, one per lane (and the
/// model-based laws' state, rust/model_laws.rs).
#[derive(Debug, Clone, Copy, Default)]
pub struct PidState<R: Real> {
    pub integral: R,
    pub filter: R,
    pub model: ModelState<R>,
}

/// A PID's gains, one per lane (zero for lanes of another law).
#[derive(Debug, Clone, Copy)]
pub struct PidConsts<R: Real> {
    kp: R,
    ki: R,
    /// kd·n, h·n and h·kb with h the sample period.
    kdn: R,
    hn: R,
    hkb: R,
    bias: R,
    aw_clamp: R::Mask,
    aw_back: R::Mask,
    m_rel: R::Mask,
    m_v2: R::Mask,
    m_a2: R::Mask,
    /// The anti-windup and measure when every PID lane of the block has the
    /// same (the common case: one branch instead of computing every rule and
    /// selecting; the selects pick the same values, so the same bits).
    aw: Option<AntiWindup>,
    meas: Option<Measure>,
}

impl<R: Real> PidConsts<R> {
    pub fn gather<'a>(pid: impl Fn(usize) -> Option<&'a Pid>, h: f64) -> Self {
        let get = |l: usize, f: &dyn Fn(&Pid) -> f64| pid(l).map_or(0.0, f);
        let is = |l: usize, f: &dyn Fn(&Pid) -> bool| pid(l).is_some_and(f);
        // Lanes of other laws compute a PID nobody reads: only PID lanes count.
        let pids: Vec<&Pid> = (0..R::WIDTH).filter_map(&pid).collect();
        let aw = pids
            .first()
            .map(|p| p.anti_windup)
            .filter(|a| pids.iter().all(|q| q.anti_windup == *a));
        let meas = pids
            .first()
            .map(|p| p.measure)
            .filter(|m| pids.iter().all(|q| q.measure == *m));
        PidConsts {
            aw,
            meas,
            kp: R::from_fn(|l| get(l, &|p| p.kp)),
            ki: R::from_fn(|l| get(l, &|p| p.ki)),
            kdn: R::from_fn(|l| get(l, &|p| p.kd * p.n)),
            hn: R::from_fn(|l| get(l, &|p| h * p.n)),
            hkb: R::from_fn(|l| get(l, &|p| h * p.kb)),
            bias: R::from_fn(|l| get(l, &|p| p.bias)),
            aw_clamp: R::mask_from_fn(|l| is(l, &|p| p.anti_windup == AntiWindup::Clamping)),
            aw_back: R::mask_from_fn(|l| is(l, &|p| p.anti_windup == AntiWindup::BackCalculation)),
            m_rel: R::mask_from_fn(|l| is(l, &|p| p.measure == Measure::Z2MinusZ0)),
            m_v2: R::mask_from_fn(|l| is(l, &|p| p.measure == Measure::V2)),
            m_a2: R::mask_from_fn(|l| is(l, &|p| p.measure == Measure::A2)),
        }
    }

    /// The measured quantity.
    #[inline(always)]
    pub fn measure(&self, m: &Measurement<R>) -> R {
        match self.meas {
            Some(Measure::Z2) => return m.z2,
            Some(Measure::Z2MinusZ0) => return m.z2 - m.z0,
            Some(Measure::V2) => return m.v2,
            Some(Measure::A2) => return m.a2,
            None => {}
        }
        let zero = R::select(self.m_a2, m.a2, m.z2);
        R::select(self.m_rel, m.z2 - m.z0, R::select(self.m_v2, m.v2, zero))
    }

    /// Clamping anti-windup: the integrator holds while the output is
    /// saturated and the error pushes it further out.
    #[inline(always)]
    fn clamped(&self, e: R, raw: R, lo: R, hi: R, before: R, integral: R) -> R {
        let zero = R::splat(0.0);
        let ke = self.ki * e;
        let winding = (raw.gt(hi) & ke.gt(zero)) | (raw.lt(lo) & ke.lt(zero));
        R::select(winding, before, integral)
    }

    /// One sample: error e, sample period h; returns the command clamped to
    /// [lo, hi] and updates the integrator (with its anti-windup) and filter.
    #[inline(always)]
    pub fn step(&self, st: &mut PidState<R>, e: R, h: R, lo: R, hi: R) -> R {
        let integral = e.mul_add(h, st.integral);
        let dd = e - st.filter;
        let derivative = self.kdn * dd;
        st.filter = self.hn.mul_add(dd, st.filter);
        let raw = self.bias + self.kp.mul_add(e, self.ki.mul_add(integral, derivative));
        let cmd = raw.clamp_to(lo, hi);
        // Written out per arm, not as closures: a closure is compiled apart,
        // without the lane kernel's instruction set.
        st.integral = match self.aw {
            Some(AntiWindup::Clamping) => self.clamped(e, raw, lo, hi, st.integral, integral),
            Some(AntiWindup::BackCalculation) => self.hkb.mul_add(cmd - raw, integral),
            Some(AntiWindup::None) => integral,
            None => R::select(
                self.aw_clamp,
                self.clamped(e, raw, lo, hi, st.integral, integral),
                R::select(
                    self.aw_back,
                    self.hkb.mul_add(cmd - raw, integral),
                    integral,
                ),
            ),
        };
        cmd
    }
}

/// The damper's command range and the on-off laws' "off" and viscous "on"
/// commands, one per lane.
#[derive(Debug, Clone, Copy)]
pub struct RangeConsts<R: Real> {
    pub lo: R,
    pub hi: R,
    /// Viscous damper: semi-active laws command coefficients.
    pub viscous: bool,
    pub off: R,
    on: R,
}

impl<R: Real> RangeConsts<R> {
    pub fn gather<'a>(lane: impl Fn(usize) -> (&'a Damper, Option<&'a SemiActive>)) -> Self {
        RangeConsts {
            lo: R::from_fn(|l| lane(l).0.cmd_min),
            hi: R::from_fn(|l| lane(l).0.cmd_max),
            viscous: matches!(lane(0).0.model, DamperModel::Viscous),
            off: R::from_fn(|l| lane(l).0.clamp(0.0)),
            on: R::from_fn(|l| {
                let (d, law) = lane(l);
                if d.cmd_max.is_finite() {
                    d.cmd_max
                } else {
                    law.map_or(0.0, |s| s.c_ref())
                }
            }),
        }
    }
}

/// A semi-active law's constants, one per lane (zero for other laws).
#[derive(Debug, Clone, Copy)]
pub struct SemiConsts<R: Real> {
    on_off: R::Mask,
    alpha: R,
    one_minus_alpha: R,
    alpha_pos: R::Mask,
    alpha_below_1: R::Mask,
    c_sky: R,
    c_ground: R,
    c_ref: R,
    c_ref_pos: R::Mask,
}

impl<R: Real> SemiConsts<R> {
    pub fn gather<'a>(law: impl Fn(usize) -> Option<&'a SemiActive>) -> Self {
        let get = |l: usize, f: &dyn Fn(&SemiActive) -> f64| law(l).map_or(0.0, f);
        SemiConsts {
            on_off: R::mask_from_fn(|l| law(l).is_some_and(|s| s.variant == Variant::OnOff)),
            alpha: R::from_fn(|l| get(l, &|s| s.alpha)),
            one_minus_alpha: R::from_fn(|l| get(l, &|s| 1.0 - s.alpha)),
            alpha_pos: R::mask_from_fn(|l| get(l, &|s| s.alpha) > 0.0),
            alpha_below_1: R::mask_from_fn(|l| get(l, &|s| s.alpha) < 1.0),
            c_sky: R::from_fn(|l| get(l, &|s| s.c_sky)),
            c_ground: R::from_fn(|l| get(l, &|s| s.c_ground)),
            c_ref: R::from_fn(|l| get(l, &|s| s.c_ref())),
            c_ref_pos: R::mask_from_fn(|l| get(l, &|s| s.c_ref()) > 0.0),
        }
    }

    /// Desired damping coefficient (N·s/m, ≥ 0) of the continuous variant.
    #[inline(always)]
    pub fn desired_coefficient(&self, v1: R, v2: R) -> R {
        let zero = R::splat(0.0);
        let sky = zero + self.alpha * skyhook_coefficient(v1, v2, self.c_sky);
        let c = R::select(self.alpha_pos, sky, zero);
        let ground = c + self.one_minus_alpha * groundhook_coefficient(v1, v2, self.c_ground);
        R::select(self.alpha_below_1, ground, c)
    }

    /// Share of the way from "off" to "on" of the on-off variant, in [0, 1].
    #[inline(always)]
    pub fn on_fraction(&self, v1: R, v2: R) -> R {
        let zero = R::splat(0.0);
        let f = R::select(self.alpha_pos & skyhook_on(v1, v2), zero + self.alpha, zero);
        R::select(
            self.alpha_below_1 & groundhook_on(v1, v2),
            f + self.one_minus_alpha,
            f,
        )
    }

    /// The command, in the damper's native unit and inside its range (the
    /// mapping of the module documentation).
    #[inline(always)]
    pub fn command(&self, v1: R, v2: R, r: &RangeConsts<R>) -> R {
        let f = self.on_fraction(v1, v2);
        let c = self.desired_coefficient(v1, v2);
        let (continuous, on_off) = if r.viscous {
            (
                c.clamp_to(r.lo, r.hi),
                (r.off + (r.on - r.off) * f).clamp_to(r.lo, r.hi),
            )
        } else {
            let frac = R::select(
                self.c_ref_pos,
                (c / self.c_ref).clamp(0.0, 1.0),
                R::splat(0.0),
            );
            (
                (r.lo + (r.hi - r.lo) * frac).clamp_to(r.lo, r.hi),
                (r.lo + (r.hi - r.lo) * f).clamp_to(r.lo, r.hi),
            )
        };
        R::select(self.on_off, on_off, continuous)
    }
}

/// The switching laws' constants, one per lane.
#[derive(Debug, Clone, Copy)]
pub struct SwitchConsts<R: Real> {
    add: R::Mask,
    pdd: R::Mask,
    k_pdd: R,
    sh_add: R::Mask,
    /// SH-ADD's α² (s²).
    alpha2: R,
}

impl<R: Real> SwitchConsts<R> {
    pub fn gather<'a>(law: impl Fn(usize) -> Option<&'a Switching>) -> Self {
        SwitchConsts {
            add: R::mask_from_fn(|l| law(l) == Some(&Switching::Add)),
            pdd: R::mask_from_fn(|l| matches!(law(l), Some(Switching::Pdd { .. }))),
            k_pdd: R::from_fn(|l| match law(l) {
                Some(Switching::Pdd { k }) => *k,
                _ => 0.0,
            }),
            sh_add: R::mask_from_fn(|l| matches!(law(l), Some(Switching::ShAdd { .. }))),
            alpha2: R::from_fn(|l| match law(l) {
                Some(Switching::ShAdd { alpha }) => alpha * alpha,
                _ => 0.0,
            }),
        }
    }

    /// The command on the measured v1, v2 (noisy) and the rest of `m`
    /// (the rules of [`Switching`]).
    #[inline(always)]
    pub fn command(&self, m: &Measurement<R>, v1: R, v2: R, r: &RangeConsts<R>) -> R {
        let zero = R::splat(0.0);
        let ds = v2 - v1;
        let max_energy = if r.viscous {
            r.hi
        } else {
            R::select((m.f * ds).ge(zero), r.hi, r.off)
        };
        let add = R::select((m.a2 * ds).gt(zero), r.hi, r.off);
        let c = -self.k_pdd * (m.z2 - m.z1) * ds / (ds * ds).max(R::splat(V_EPS * V_EPS));
        let pdd = c.max(zero).clamp_to(r.lo, r.hi);
        let out = R::select(self.pdd, pdd, R::select(self.add, add, max_energy));
        // SH-ADD: skyhook's test below the crossover, ADD's above.
        let low = (v2 * v2).gt(self.alpha2 * (m.a2 * m.a2));
        let sky = R::select((v2 * ds).gt(zero), r.hi, r.off);
        let sh_add = R::select(low, sky, add);
        R::select(self.sh_add, sh_add, out)
    }
}

/// Every law's constants, one per lane: each lane runs its own law.
#[derive(Debug, Clone)]
pub struct LawConsts<R: Real> {
    passive: R::Mask,
    /// The passive lanes' command.
    command: R,
    is_semi: R::Mask,
    any_pid: bool,
    any_passive: bool,
    any_semi: bool,
    is_switch: R::Mask,
    any_switch: bool,
    switch: SwitchConsts<R>,
    is_model: R::Mask,
    any_model: bool,
    model: ModelConsts<R>,
    period: R,
    pub pid: PidConsts<R>,
    semi: SemiConsts<R>,
    pub range: RangeConsts<R>,
}

impl<R: Real> LawConsts<R> {
    /// Lane l's law from `controller(l)`, sampled every `period` seconds.
    pub fn gather<'a>(controller: impl Fn(usize) -> &'a Controller, period: f64) -> Self {
        let law = |l: usize| &controller(l).law;
        let pid = |l: usize| match law(l) {
            Law::Pid(p) => Some(p),
            _ => None,
        };
        let semi = |l: usize| match law(l) {
            Law::SemiActive(s) => Some(s),
            _ => None,
        };
        let switch = |l: usize| match law(l) {
            Law::Switching(s) => Some(s),
            _ => None,
        };
        let model = |l: usize| match law(l) {
            Law::Model(m) => Some(m),
            _ => None,
        };
        let lanes = 0..R::WIDTH;
        LawConsts {
            is_model: R::mask_from_fn(|l| model(l).is_some()),
            any_model: lanes.clone().any(|l| model(l).is_some()),
            model: ModelConsts::gather(model, |l| &controller(l).damper, period),
            is_switch: R::mask_from_fn(|l| switch(l).is_some()),
            any_switch: lanes.clone().any(|l| switch(l).is_some()),
            switch: SwitchConsts::gather(switch),
            passive: R::mask_from_fn(|l| matches!(law(l), Law::Passive { .. })),
            command: R::from_fn(|l| match law(l) {
                Law::Passive { command } => *command,
                _ => 0.0,
            }),
            is_semi: R::mask_from_fn(|l| semi(l).is_some()),
            any_pid: lanes.clone().any(|l| pid(l).is_some()),
            any_passive: lanes.clone().any(|l| matches!(law(l), Law::Passive { .. })),
            any_semi: lanes.clone().any(|l| semi(l).is_some()),
            period: R::splat(period),
            pid: PidConsts::gather(pid, period),
            semi: SemiConsts::gather(semi),
            range: RangeConsts::gather(|l| (&controller(l).damper, semi(l))),
        }
    }

    /// Whether every lane's law is a PID.
    pub fn pid_only(&self) -> bool {
        self.any_pid && !self.any_passive && !self.any_semi && !self.any_switch && !self.any_model
    }

    /// For a block whose every lane is a PID ([`Self::pid_only`]): the law
    /// family's flags written as constants, so that the kernel's lean loop
    /// (rust/kernel.rs), which calls this, has `sample`'s family branches
    /// folded away. The flags keep their values.
    #[inline(always)]
    pub fn assume_pid_only(&mut self) {
        assert!(self.pid_only(), "a lane's law is not a PID");
        self.any_pid = true;
        self.any_passive = false;
        self.any_semi = false;
        self.any_switch = false;
        self.any_model = false;
    }

    /// One sample of every lane's law on the (delayed) measurement `m` with
    /// the sensor noise drawn for it (v2's or the PID measure's, then v1's;
    /// `None` without sensor noise); returns the new command.
    #[inline(always)]
    pub fn sample(&self, pid: &mut PidState<R>, m: &Measurement<R>, noise: Option<(R, R)>) -> R {
        // Without noise nothing is added: x + 0 is not x for x = −0, so the
        // compiler keeps an addition of zeros (one operation per signal).
        let noisy = |x: R, n: Option<R>| n.map_or(x, |n| x + n);
        let (noise_v2, noise_v1) = (noise.map(|n| n.0), noise.map(|n| n.1));
        let r = &self.range;
        let mut cmd = self.command;
        if self.any_pid {
            let e = -noisy(self.pid.measure(m), noise_v2);
            let u = self.pid.step(pid, e, self.period, r.lo, r.hi);
            cmd = if self.any_passive {
                R::select(self.passive, cmd, u)
            } else {
                u
            };
        }
        if self.any_semi {
            let v2 = noisy(m.v2, noise_v2);
            let v1 = noisy(m.v1, noise_v1);
            let u = self.semi.command(v1, v2, r);
            cmd = R::select(self.is_semi, u, cmd);
        }
        if self.any_switch {
            let v2 = noisy(m.v2, noise_v2);
            let v1 = noisy(m.v1, noise_v1);
            let u = self.switch.command(m, v1, v2, r);
            cmd = R::select(self.is_switch, u, cmd);
        }
        if self.any_model {
            let zero = R::splat(0.0);
            let (n2, n1) = (noise_v2.unwrap_or(zero), noise_v1.unwrap_or(zero));
            let u = self.model.command(&mut pid.model, m, n2, n1, r);
            cmd = R::select(self.is_model, u, cmd);
        }
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn viscous() -> Damper {
        Damper::viscous(200.0, 2e4, 0.0)
    }

    /// A Bingham damper with a 0–2 A range.
    fn bingham() -> Damper {
        let model = crate::damper::DamperModel::Bingham {
            c0: 100.0,
            fy0: 10.0,
            fy_gain: 500.0,
            v_eps: 1e-3,
        };
        Damper::new(model, 0.0, 2.0, 0.0, 0.0)
    }

    fn base(law: &str) -> Params {
        Params::new().with_opt("controller.law", law)
    }

    fn meas(v1: f64, v2: f64) -> Measurement {
        Measurement {
            v1,
            v2,
            ..Measurement::default()
        }
    }

    /// The command after one sample of `m` (delay 0, every step).
    fn one(p: &Params, damper: &Damper, m: Measurement) -> f64 {
        let mut c = Controller::from_params(p, damper, 1e-4, 7).unwrap();
        c.update(0, &m)
    }

    #[test]
    fn skyhook_switching_quadrants() {
        // (v2, v2 − v1) in each quadrant: on when they share a sign.
        let cases = [
            (1.0, 0.5, true),
            (1.0, -0.5, false),
            (-1.0, -0.5, true),
            (-1.0, 0.5, false),
        ];
        let on_off = base("skyhook").with_opt("controller.variant", "on-off");
        for (v2, dv, on) in cases {
            let v1 = v2 - dv;
            assert_eq!(skyhook_on(v1, v2), on, "v2 = {v2}, dv = {dv}");
            let cmd = one(&on_off, &viscous(), meas(v1, v2));
            assert_eq!(cmd, if on { 2e4 } else { 200.0 }, "v2 = {v2}, dv = {dv}");
        }
    }

    #[test]
    fn groundhook_switching_quadrants() {
        // (v1, v2 − v1): on when they have opposite signs.
        let cases = [
            (1.0, 0.5, false),
            (1.0, -0.5, true),
            (-1.0, -0.5, false),
            (-1.0, 0.5, true),
        ];
        let on_off = base("groundhook").with_opt("controller.variant", "on-off");
        for (v1, dv, on) in cases {
            let v2 = v1 + dv;
            assert_eq!(groundhook_on(v1, v2), on, "v1 = {v1}, dv = {dv}");
            let cmd = one(&on_off, &viscous(), meas(v1, v2));
            assert_eq!(cmd, if on { 2e4 } else { 200.0 }, "v1 = {v1}, dv = {dv}");
        }
    }

    #[test]
    fn continuous_skyhook_realises_the_sky_force() {
        let p = base("skyhook").with("controller.c_sky", 1000.0);
        // v2 = 0.2, v2 − v1 = 0.1: c = 1000·0.2/0.1 = 2000; force −c·ṡ2 = −c_sky·v2.
        let cmd = one(&p, &viscous(), meas(0.1, 0.2));
        assert!((cmd - 2000.0).abs() < 1e-9, "{cmd}");
        assert!((cmd * 0.1 - 1000.0 * 0.2).abs() < 1e-9);
        // Saturates above: v2 = 1, ṡ2 = 0.01 → 1e5 → 2e4.
        assert_eq!(one(&p, &viscous(), meas(0.99, 1.0)), 2e4);
        // Off quadrant → minimum.
        assert_eq!(one(&p, &viscous(), meas(0.3, 0.2)), 200.0);
        // Negative velocities, same quadrant: v2 = −0.2, ṡ2 = −0.05 → 4000.
        assert!((one(&p, &viscous(), meas(-0.15, -0.2)) - 4000.0).abs() < 1e-9);
    }

    #[test]
    fn continuous_groundhook_realises_the_ground_force() {
        let p = base("groundhook").with("controller.c_ground", 1500.0);
        // v1 = −0.1, v2 = 0.2: ṡ2 = 0.3, c = −1500·(−0.1)/0.3 = 500; force on m1
        // +c·ṡ2 = −c_ground·v1.
        let cmd = one(&p, &viscous(), meas(-0.1, 0.2));
        assert!((cmd - 500.0).abs() < 1e-9, "{cmd}");
        assert_eq!(one(&p, &viscous(), meas(0.1, 0.2)), 200.0);
    }

    #[test]
    fn hybrid_blends_the_two_demands() {
        let law = SemiActive {
            variant: Variant::Continuous,
            c_sky: 1000.0,
            c_ground: 3000.0,
            alpha: 0.25,
        };
        // v1 = −0.1, v2 = 0.2: both on. sky 1000·0.2/0.3, ground 3000·0.1/0.3.
        let want = 0.25 * 1000.0 * 0.2 / 0.3 + 0.75 * 3000.0 * 0.1 / 0.3;
        assert!((law.desired_coefficient(-0.1, 0.2) - want).abs() < 1e-9);
        let p = base("hybrid")
            .with("controller.c_sky", 1000.0)
            .with("controller.c_ground", 3000.0)
            .with("controller.alpha", 0.25);
        assert!((one(&p, &Damper::viscous(0.0, 1e9, 0.0), meas(-0.1, 0.2)) - want).abs() < 1e-9);
        // α = 1 is skyhook, α = 0 groundhook.
        for (a, v1, v2) in [(1.0, 0.1, 0.2), (0.0, -0.1, 0.2), (1.0, -0.3, -0.2)] {
            let h = SemiActive {
                alpha: a,
                ..law.clone()
            };
            let want = if a == 1.0 {
                skyhook_coefficient(v1, v2, 1000.0)
            } else {
                groundhook_coefficient(v1, v2, 3000.0)
            };
            assert_eq!(h.desired_coefficient(v1, v2), want);
        }
        // On-off hybrid: only skyhook on → α of the way from min to max.
        let oo = SemiActive {
            variant: Variant::OnOff,
            ..law.clone()
        };
        assert!(skyhook_on(0.1, 0.2) && !groundhook_on(0.1, 0.2));
        let cmd = oo.command(0.1, 0.2, &viscous());
        assert!((cmd - (200.0 + 0.25 * (2e4 - 200.0))).abs() < 1e-9, "{cmd}");
    }

    #[test]
    fn zero_relative_velocity_is_guarded() {
        let p = base("skyhook").with("controller.c_sky", 1000.0);
        for dv in [0.0, 1e-300, 1e-12, -1e-12] {
            let c = skyhook_coefficient(0.5 - dv, 0.5, 1000.0);
            assert!(c.is_finite() && c >= 0.0, "dv = {dv}: {c}");
            let cmd = one(&p, &viscous(), meas(0.5 - dv, 0.5));
            assert!((200.0..=2e4).contains(&cmd));
        }
        // Idealised range: finite even without a bound.
        let ideal = Damper::viscous(f64::NEG_INFINITY, f64::INFINITY, 0.0);
        let cmd = one(&p, &ideal, meas(0.5 - 1e-15, 0.5));
        assert!(cmd.is_finite() && cmd > 0.0);
        // Off on an idealised range is zero force, never a negative coefficient.
        assert_eq!(one(&p, &ideal, meas(0.6, 0.5)), 0.0);
    }

    #[test]
    fn native_command_mapping() {
        let bingham = bingham();
        let p = base("skyhook").with("controller.c_sky", 1000.0);
        // c = 1000·0.2/0.4 = 500 → half of c_sky → 1 A.
        assert!((one(&p, &bingham, meas(-0.2, 0.2)) - 1.0).abs() < 1e-12);
        assert_eq!(one(&p, &bingham, meas(0.1, 0.2)), 2.0);
        assert_eq!(one(&p, &bingham, meas(0.3, 0.2)), 0.0);
        let oo = p.clone().with_opt("controller.variant", "on-off");
        assert_eq!(one(&oo, &bingham, meas(-0.2, 0.2)), 2.0);
        assert_eq!(one(&oo, &bingham, meas(0.3, 0.2)), 0.0);
        // Continuous on a native damper needs its gain.
        let err = Controller::from_params(&base("skyhook"), &bingham, 1e-4, 0).unwrap_err();
        assert_eq!(err.key(), "controller.c_sky");
    }

    #[test]
    fn config_rules() {
        let d = viscous();
        let err = |p: Params| {
            Controller::from_params(&p, &d, 1e-4, 0)
                .unwrap_err()
                .key()
                .to_string()
        };
        assert_eq!(
            err(base("hybrid").with("controller.alpha", 1.5)),
            "controller.alpha"
        );
        assert_eq!(
            err(base("skyhook").with("controller.c_sky", -1.0)),
            "controller.c_sky"
        );
        assert_eq!(
            err(base("skyhook").with_opt("controller.variant", "bang")),
            "controller.variant"
        );
        // Finite viscous range: gains default to beta_max.
        let c = Controller::from_params(&base("hybrid"), &d, 1e-4, 0).unwrap();
        match c.law {
            Law::SemiActive(s) => assert_eq!((s.c_sky, s.c_ground, s.alpha), (2e4, 2e4, 0.5)),
            _ => panic!("not semi-active"),
        }
        let ideal = Damper::viscous(f64::NEG_INFINITY, f64::INFINITY, 0.0);
        let e = Controller::from_params(&base("skyhook"), &ideal, 1e-4, 0).unwrap_err();
        assert_eq!(e.key(), "controller.c_sky");
        // The switching laws: a finite beta_max to switch to; PDD viscous only.
        for law in ["max-energy", "add"] {
            let e = Controller::from_params(&base(law), &ideal, 1e-4, 0).unwrap_err();
            assert_eq!(e.key(), "damper.beta_max", "{law}");
        }
        let bingham = bingham();
        let pdd = base("pdd").with("plant.c2", 2e5);
        let e = Controller::from_params(&pdd, &bingham, 1e-4, 0).unwrap_err();
        assert_eq!(e.key(), "controller.law");
        let e = Controller::from_params(&pdd.clone().with("controller.k_pdd", -1.0), &d, 1e-4, 0)
            .unwrap_err();
        assert_eq!(e.key(), "controller.k_pdd");
        match Controller::from_params(&pdd, &d, 1e-4, 0).unwrap().law {
            Law::Switching(Switching::Pdd { k }) => assert_eq!(k, 2e5),
            _ => panic!("not pdd"),
        }
        // SH-ADD's α from its crossover (default: √2·√(c2/m2)).
        let sh = base("sh-add").with("plant.c2", 2e5).with("plant.m2", 500.0);
        match Controller::from_params(&sh, &d, 1e-4, 0).unwrap().law {
            Law::Switching(Switching::ShAdd { alpha }) => {
                assert!(
                    (alpha - 1.0 / (2f64.sqrt() * 20.0)).abs() < 1e-15,
                    "{alpha}"
                )
            }
            _ => panic!("not sh-add"),
        }
        // The model-based laws: gains derived by the loader, variants of their own.
        let e = Controller::from_params(&base("lyapunov"), &d, 1e-4, 0).unwrap_err();
        assert_eq!(e.key(), "controller.lyap_pb.0");
        let opt = base("clipped-optimal").with_opt("controller.variant", "lqg");
        let opt = crate::lane_matrix_tests::with_derived(opt, "controller.gain_k", &[1.0; 4]);
        let e = Controller::from_params(&opt, &d, 1e-4, 0).unwrap_err();
        assert_eq!(e.key(), "controller.kf_phi.0");
        let e = Controller::from_params(&opt.with_opt("controller.variant", "on-off"), &d, 1e-4, 0)
            .unwrap_err();
        assert_eq!(e.key(), "controller.variant");
        let e = Controller::from_params(
            &base("skyhook").with_opt("controller.variant", "lqr"),
            &d,
            1e-4,
            0,
        )
        .unwrap_err();
        assert_eq!(e.key(), "controller.variant");
        assert!(crate::schema::is_known("controller.kf_gamma.11"));
        assert!(!crate::schema::is_known("controller.kf_gamma.12"));
    }

    #[test]
    fn commands_stay_in_range() {
        use rand::RngExt;
        let dampers = [
            viscous(),
            Damper::viscous(0.0, 5e3, 0.01),
            Damper::viscous(f64::NEG_INFINITY, f64::INFINITY, 0.0),
        ];
        let mut rng = keyed(42, 99);
        for d in &dampers {
            for law in ["skyhook", "groundhook", "hybrid"] {
                for variant in ["continuous", "on-off"] {
                    let p = base(law)
                        .with_opt("controller.variant", variant)
                        .with("controller.c_sky", 3000.0)
                        .with("controller.c_ground", 1000.0)
                        .with("controller.alpha", 0.3)
                        .with("controller.sensor_noise_rms", 0.01);
                    let mut c = Controller::from_params(&p, d, 1e-4, 3).unwrap();
                    for k in 0..2000 {
                        let scale: f64 = 10f64.powf(rng.random_range(-8.0..1.0));
                        let m = meas(
                            scale * rng.random_range(-1.0..1.0),
                            scale * rng.random_range(-1.0..1.0),
                        );
                        let cmd = c.update(k, &m);
                        assert!(cmd.is_finite(), "{law} {variant}: {cmd}");
                        assert!(
                            cmd >= d.cmd_min.max(0.0) && cmd <= d.cmd_max,
                            "{law} {variant}: {cmd}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn laws_read_the_delayed_measurement() {
        let dt = 1e-4;
        let p = base("skyhook")
            .with_opt("controller.variant", "on-off")
            .with("controller.delay", 3e-4);
        let mut c = Controller::from_params(&p, &viscous(), dt, 0).unwrap();
        // Skyhook on at steps 0..5, off from step 5: the command follows 3 steps late.
        let cmds: Vec<f64> = (0..10)
            .map(|k| {
                let m = if k < 5 {
                    meas(0.1, 0.2)
                } else {
                    meas(0.3, 0.2)
                };
                c.update(k, &m)
            })
            .collect();
        assert_eq!(&cmds[..8], &[2e4; 8]);
        assert_eq!(&cmds[8..], &[200.0; 2]);
    }

    fn plant(law: &str, variant: &str) -> Params {
        Params::reference_plant()
            .with("damper.beta_min", 0.0)
            .with("damper.beta_max", 2e4)
            .with("damper.tau", 0.005)
            .with("controller.c_sky", 8e3)
            .with("controller.c_ground", 4e3)
            .with("controller.command", 2e3)
            .with("controller.delay", 1e-3)
            .with("controller.sensor_noise_rms", 1e-3)
            .with_opt("controller.law", law)
            .with_opt("controller.variant", variant)
            .with_opt("disturbance.kind", "band-limited-noise")
            .with("disturbance.rms", 1e-3)
            .with("disturbance.f_lo", 1.0)
            .with("disturbance.f_hi", 60.0)
    }

    #[test]
    fn semi_active_forces_are_dissipative() {
        // Every law but the PID (whose command may ask for any force).
        for law in crate::schema::LAWS.iter().copied().filter(|&l| l != "pid") {
            for variant in ["continuous", "on-off"] {
                let mut p = plant(law, variant);
                if law == "clipped-optimal" {
                    let v = if variant == "on-off" { "lqg" } else { "lqr" };
                    p = crate::lane_matrix_tests::optimal(p, v);
                } else if law == "lyapunov" {
                    p = crate::lane_matrix_tests::lyapunov(p);
                }
                let mut sc = Scenario::from_params(&p, 11).unwrap();
                let r = sc.run(1);
                let tr = r.trace.unwrap();
                for i in 0..tr.t.len() {
                    let power = tr.damper_force[i] * (tr.v2[i] - tr.v1[i]);
                    assert!(
                        power >= 0.0,
                        "{law} {variant}: power {power} at t = {}",
                        tr.t[i]
                    );
                }
                let e = r.metrics[crate::metrics::METRIC_NAMES
                    .iter()
                    .position(|n| *n == "energy_dissipated")
                    .unwrap()];
                assert!(e > 0.0, "{law} {variant}: {e}");
            }
        }
    }
}

/// What the kernel (rust/kernel.rs) needs to run this controller.
impl Controller {
    /// Whether the law is a PID.
    pub fn is_pid(&self) -> bool {
        matches!(self.law, Law::Pid(_))
    }

    /// Whether the law samples at every step (`sample_step(n)` = n).
    pub fn samples_every_step(&self) -> bool {
        self.period == self.dt
    }

    /// Sample period (s): 1/rate_hz, or dt when sampled every step.
    pub fn sample_period(&self) -> f64 {
        self.period
    }

    /// Step index of sample number `samples` (the schedule `update` follows).
    #[inline]
    pub fn sample_step(&self, samples: u64) -> usize {
        if self.period == self.dt {
            // Every step: the formula below gives exactly `samples` here
            // (for any run shorter than 5e11 steps), without a division.
            return samples as usize;
        }
        let next_t = samples as f64 * self.period;
        ((next_t / self.dt) * (1.0 - 1e-12)).ceil() as usize
    }

    /// The measurement delay in integration steps.
    pub fn delay_steps(&self) -> usize {
        self.history.len() - 1
    }

    /// The sensor noise's rms, a fresh copy of its keyed generator, and
    /// whether each sample draws twice (the semi-active laws).
    pub fn sensor(&self) -> (f64, ChaCha8Rng, bool) {
        (self.noise_rms, self.rng.clone(), self.reads_velocities())
    }
}
