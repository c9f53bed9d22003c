//! MR damper models of SPEC §2. The controller's command is in the damper's
//! native unit (viscous: N·s/m, bingham: A, bouc-wen: V), clamped to
//! [cmd_min, cmd_max]; the damper follows it through a first-order lag `tau`
//! integrated with the state (tau = 0: instantly).
//!
//! # Bouc–Wen (Spencer, Dyke, Sain & Carlson 1997)
//!
//! The modified Bouc–Wen model of "Phenomenological model for magnetorheological
//! dampers", J. Eng. Mech. 123(3):230–238, with the stroke x = s2 (ẋ = ṡ2):
//!
//! ```text
//! F  = c1·ẏ + k1·x                         (+ beta2·ẋ, optional parallel passive part)
//! ẏ  = [α·z + c0·ẋ + k0·(x − y)] / (c0 + c1)
//! ż  = −γ·|ẋ − ẏ|·z·|z|^(n−1) − β·(ẋ − ẏ)·|z|^n + A·(ẋ − ẏ)
//! α  = αa + αb·u,  c1 = c1a + c1b·u,  c0 = c0a + c0b·u
//! u̇  = −η·(u − v)                          (v: the commanded voltage after the `tau` lag)
//! ```
//!
//! The paper writes F = c1·ẏ + k1·(x − x0): k1·x0 is the accumulator's constant
//! preload. Like every element force here it is measured from the static load,
//! so the constant −k1·x0 is part of the static equilibrium and is not applied
//! (`damper.x0` is accepted, validated and documented, and changes nothing).
//! The internal states live in the state vector: y at DAMPER0, z at DAMPER0+1,
//! u at DAMPER0+2; at t = 0 the damper is at rest (y = x, z = 0, u = command).
//!
//! # Stiffness and sub-steps
//!
//! [`Damper::substeps`] linearises the mount with the damper (plant masses and
//! springs from the scenario's `plant.*` keys when present, else a prescribed
//! stroke) at a grid of states that covers what the model can reach: the
//! command at both ends of its range, the hysteretic variable z over its
//! invariant bound |z| ≤ (A/(β+γ))^(1/n) (0, half and all of it; the model is
//! odd, so negative z mirrors), rates ẋ − ẏ of ±`damper.v_ref` (default
//! 1 m/s) and 0, element 2 in contact and lifted off. It takes the
//! eigenvalues λ of each Jacobian and returns the smallest number of RK4
//! sub-steps for which every 1.25·h·λ lies in RK4's stability region
//! (|1 + q + q²/2 + q³/6 + q⁴/24| ≤ 1); a dt that would need more than 1000 is
//! refused (`run.dt`). The rule needs a rate scale because z's relaxation
//! rate grows with |ẋ − ẏ| (≈ n·(β+γ)·z_b·|ẋ − ẏ|, 9.4e4 1/s at 1 m/s for
//! the Spencer preset); the plant is read only for its masses and springs.
//! The guard: a Bouc–Wen state with |ẋ − ẏ| beyond 1.25·v_ref (outside what the
//! rule covers) or |z| beyond three times its bound (which the exact solution
//! never leaves) makes the force and the damper's derivatives NaN, so the run
//! stops as "diverged" instead of returning numbers from outside RK4's
//! stability region; raise `damper.v_ref` for faster strokes. Bingham's
//! stiffness (its slope fy/v_eps at zero rate) does not grow with the rate.
//! The last answer is cached per thread (sweeps repeat the same damper).

use std::cell::RefCell;

use nalgebra::{Complex, SMatrix, Schur};

use crate::error::{Error, Result};
use crate::model::{State, DAMPER0, LAG, STATE_LEN, V1, V2, Z1, Z2};
use crate::params::Params;
use crate::select::clamp_to;

/// Bouc–Wen's internal states in the state vector.
pub const BW_Y: usize = DAMPER0;
pub const BW_Z: usize = DAMPER0 + 1;
pub const BW_U: usize = DAMPER0 + 2;

/// At most this many RK4 sub-steps per integration step.
pub const MAX_SUBSTEPS: usize = 1000;
/// Eigenvalues are scaled by this before the RK4 stability test (margin for
/// states between the sampled ones and for the linearisation).
pub const STABILITY_SAFETY: f64 = 1.25;
/// Default stroke-rate scale (m/s) the sub-step rule covers.
pub const DEFAULT_V_REF: f64 = 1.0;
/// The Bouc–Wen guard: |z| beyond this multiple of its bound is divergence.
const Z_GUARD: f64 = 3.0;
/// The Bouc–Wen guard: a rate |ẋ − ẏ| beyond this multiple of `v_ref` leaves
/// what the sub-step rule covers (its eigenvalues, scaled by
/// [`STABILITY_SAFETY`], grow in proportion to the rate).
pub const V_GUARD: f64 = STABILITY_SAFETY;

/// Named parameter sets for `damper.model = "bouc-wen"` (`damper.preset`),
/// in SI units. docs/dampers.md gives each number's source and conversion.
pub const BOUC_WEN_PRESETS: &[(&str, &[(&str, f64)])] = &[(
    // Spencer, Dyke, Sain & Carlson (1997), J. Eng. Mech. 123(3):230–238: the
    // identified parameters of the prototype damper (published in N, cm, s, V).
    "spencer1997",
    &[
        ("c0a", 2100.0),      // 21.0 N·s/cm
        ("c0b", 350.0),       // 3.50 N·s/(cm·V)
        ("k0", 4690.0),       // 46.9 N/cm
        ("c1a", 28300.0),     // 283 N·s/cm
        ("c1b", 295.0),       // 2.95 N·s/(cm·V)
        ("k1", 500.0),        // 5.00 N/cm
        ("x0", 0.143),        // 14.3 cm
        ("alpha_a", 14000.0), // 140 N/cm
        ("alpha_b", 69500.0), // 695 N/(cm·V)
        ("gamma", 3.63e6),    // 363 cm⁻²
        ("beta", 3.63e6),     // 363 cm⁻²
        ("a", 301.0),         // dimensionless
        ("n", 2.0),           // dimensionless
        ("eta", 190.0),       // 190 s⁻¹
        ("v_max", 2.25),      // highest voltage of the identification tests (V)
    ],
)];

/// Spencer et al.'s modified Bouc–Wen parameters (SI: N, m, s, V; γ and β in
/// m⁻ⁿ, so z is in m).
#[derive(Debug, Clone, PartialEq)]
pub struct BoucWen {
    pub c0a: f64,
    pub c0b: f64,
    pub k0: f64,
    pub c1a: f64,
    pub c1b: f64,
    pub k1: f64,
    /// Accumulator offset (m); its preload k1·x0 is static and not applied.
    pub x0: f64,
    pub alpha_a: f64,
    pub alpha_b: f64,
    pub gamma: f64,
    pub beta: f64,
    pub a: f64,
    pub n: f64,
    /// Voltage filter rate (1/s).
    pub eta: f64,
    /// Highest command voltage (V).
    pub v_max: f64,
}

impl BoucWen {
    /// The preset's parameters.
    pub fn preset(name: &str) -> Option<BoucWen> {
        let (_, values) = BOUC_WEN_PRESETS.iter().find(|(n, _)| *n == name)?;
        let get = |k: &str| values.iter().find(|(key, _)| *key == k).map(|(_, v)| *v);
        Some(BoucWen {
            c0a: get("c0a")?,
            c0b: get("c0b")?,
            k0: get("k0")?,
            c1a: get("c1a")?,
            c1b: get("c1b")?,
            k1: get("k1")?,
            x0: get("x0")?,
            alpha_a: get("alpha_a")?,
            alpha_b: get("alpha_b")?,
            gamma: get("gamma")?,
            beta: get("beta")?,
            a: get("a")?,
            n: get("n")?,
            eta: get("eta")?,
            v_max: get("v_max")?,
        })
    }

    pub fn spencer1997() -> BoucWen {
        BoucWen::preset("spencer1997").expect("the spencer1997 preset is complete")
    }

    /// Reads every key, each defaulting to `damper.preset`'s value.
    pub fn from_params(p: &Params) -> Result<Self> {
        let names: Vec<&str> = BOUC_WEN_PRESETS.iter().map(|(n, _)| *n).collect();
        let preset_name = p.choice("damper.preset", "spencer1997", &names)?;
        let base = BoucWen::preset(preset_name).expect("listed presets are complete");
        let non_negative = |k: &str, d: f64| p.non_negative_or(&format!("damper.{k}"), d);
        let bw = BoucWen {
            c0a: non_negative("c0a", base.c0a)?,
            c0b: non_negative("c0b", base.c0b)?,
            k0: non_negative("k0", base.k0)?,
            c1a: non_negative("c1a", base.c1a)?,
            c1b: non_negative("c1b", base.c1b)?,
            k1: non_negative("k1", base.k1)?,
            x0: p.finite_or("damper.x0", base.x0)?,
            alpha_a: non_negative("alpha_a", base.alpha_a)?,
            alpha_b: non_negative("alpha_b", base.alpha_b)?,
            gamma: non_negative("gamma", base.gamma)?,
            beta: p.finite_or("damper.beta", base.beta)?,
            a: p.positive_or("damper.a", base.a)?,
            n: p.finite_or("damper.n", base.n)?,
            eta: p.positive_or("damper.eta", base.eta)?,
            v_max: p.positive_or("damper.v_max", base.v_max)?,
        };
        if bw.c0a + bw.c1a <= 0.0 {
            return Err(Error::config(
                "damper.c0a",
                format!(
                    "c0a + c1a must be > 0 (ẏ divides by c0 + c1), got {} + {}",
                    bw.c0a, bw.c1a
                ),
            ));
        }
        if bw.beta + bw.gamma <= 0.0 {
            return Err(Error::config(
                "damper.beta",
                format!(
                    "beta + gamma must be > 0 (with gamma >= 0 this bounds z), got {} + {}",
                    bw.beta, bw.gamma
                ),
            ));
        }
        if !(1.0..=64.0).contains(&bw.n) {
            return Err(Error::config(
                "damper.n",
                format!("must be in [1, 64], got {}", bw.n),
            ));
        }
        Ok(bw)
    }

    /// The invariant bound of the hysteretic variable: |z| ≤ (A/(β+γ))^(1/n)
    /// (for γ ≥ 0, β + γ > 0 and |z(0)| within it).
    pub fn z_bound(&self) -> f64 {
        (self.a / (self.beta + self.gamma)).powf(1.0 / self.n)
    }

    /// Force and the derivatives (ẏ, ż, u̇) at stroke x, rate xd, internal
    /// states (y, z, u) and followed voltage v; also the rate ẋ − ẏ that
    /// drives z. The force leaves out the static preload k1·x0.
    #[inline(always)]
    pub fn eval(
        &self,
        x: f64,
        xd: f64,
        y: f64,
        z: f64,
        u: f64,
        v: f64,
    ) -> (f64, f64, f64, f64, f64) {
        let alpha = self.alpha_a + self.alpha_b * u;
        let c1 = self.c1a + self.c1b * u;
        let c0 = self.c0a + self.c0b * u;
        let yd = (alpha * z + c0 * xd + self.k0 * (x - y)) / (c0 + c1);
        let w = xd - yd;
        let az = z.abs();
        // z·|z|^(n−1) and |z|^n; n = 2 (the published value) without powf.
        let (zz, zn) = if self.n == 2.0 {
            (z * az, z * z)
        } else if self.n == 1.0 {
            (z, az)
        } else {
            let p = az.powf(self.n - 1.0);
            (z * p, az * p)
        };
        let zd = -self.gamma * w.abs() * zz - self.beta * w * zn + self.a * w;
        let ud = -self.eta * (u - v);
        (c1 * yd + self.k1 * x, yd, zd, ud, w)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum DamperModel {
    /// The study's damper: the command is the coefficient β2, force β2·ṡ2.
    Viscous,
    /// Coil current i: force c0·ṡ2 + f_y(i)·tanh(ṡ2/v_eps), f_y = fy0 + fy_gain·i.
    Bingham {
        c0: f64,
        fy0: f64,
        fy_gain: f64,
        v_eps: f64,
    },
    /// Voltage v: Spencer et al. (1997) modified Bouc–Wen with internal
    /// states y, z and the filtered voltage u.
    BoucWen(BoucWen),
}

/// What the sub-step rule needs to know of the plant (bilateral linearisation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantHint {
    pub m1: f64,
    pub m2: f64,
    pub c1: f64,
    pub c2: f64,
    pub beta1: f64,
    pub as_printed: bool,
}

impl PlantHint {
    /// The scenario's plant keys, if they are all there and valid (the plant
    /// itself reports bad ones).
    pub fn from_params(p: &Params) -> Option<Self> {
        Some(PlantHint {
            m1: p.positive("plant.m1").ok()?,
            m2: p.positive("plant.m2").ok()?,
            c1: p.positive("plant.c1").ok()?,
            c2: p.positive("plant.c2").ok()?,
            beta1: p.non_negative_or("plant.beta1", 0.0).ok()?,
            as_printed: p.opt("plant.equations") == Some("as-printed"),
        })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Damper {
    pub model: DamperModel,
    pub cmd_min: f64,
    pub cmd_max: f64,
    /// First-order lag of the damper behind its command (s).
    pub tau: f64,
    inv_tau: f64,
    /// Optional parallel passive viscous coefficient (bingham, bouc-wen).
    pub beta2: f64,
    /// Stroke-rate scale (m/s) the sub-step rule covers (`damper.v_ref`,
    /// bouc-wen only; a rate beyond 1.25·v_ref stops the run as diverged).
    pub v_ref: f64,
    /// The plant, for the sub-step rule (None: the stroke is prescribed).
    pub plant: Option<PlantHint>,
    /// Bouc–Wen's guard on |z| (∞ for the other models).
    z_guard: f64,
}

impl Damper {
    pub fn from_params(p: &Params) -> Result<Self> {
        let tau = p.non_negative_or("damper.tau", 0.0)?;
        let model = p.choice(
            "damper.model",
            "viscous",
            &["viscous", "bingham", "bouc-wen"],
        )?;
        let mut damper = match model {
            "viscous" => {
                let lo = p.num_or("damper.beta_min", 0.0)?;
                let hi = p.num_or("damper.beta_max", f64::INFINITY)?;
                if lo > hi {
                    return Err(Error::config(
                        "damper.beta_min",
                        format!("must be <= damper.beta_max, got {lo} > {hi}"),
                    ));
                }
                if lo == f64::INFINITY || hi == f64::NEG_INFINITY {
                    return Err(Error::config("damper.beta_min", "command range is empty"));
                }
                Damper::new(DamperModel::Viscous, lo, hi, tau, 0.0)
            }
            "bingham" => {
                let i_max = p.positive_or("damper.i_max", 2.0)?;
                let model = DamperModel::Bingham {
                    c0: p.non_negative_or("damper.c0", 0.0)?,
                    fy0: p.non_negative_or("damper.fy0", 0.0)?,
                    fy_gain: p.non_negative_or("damper.fy_gain", 0.0)?,
                    v_eps: p.positive_or("damper.v_eps", 1e-3)?,
                };
                let beta2 = p.non_negative_or("damper.beta2", 0.0)?;
                Damper::new(model, 0.0, i_max, tau, beta2)
            }
            _ => {
                let bw = BoucWen::from_params(p)?;
                let beta2 = p.non_negative_or("damper.beta2", 0.0)?;
                let v_max = bw.v_max;
                Damper::new(DamperModel::BoucWen(bw), 0.0, v_max, tau, beta2)
            }
        };
        if let DamperModel::BoucWen(_) = damper.model {
            damper.v_ref = p.positive_or("damper.v_ref", DEFAULT_V_REF)?;
        }
        if !matches!(damper.model, DamperModel::Viscous) {
            damper.plant = PlantHint::from_params(p);
        }
        Ok(damper)
    }

    pub fn new(model: DamperModel, cmd_min: f64, cmd_max: f64, tau: f64, beta2: f64) -> Self {
        let z_guard = match &model {
            DamperModel::BoucWen(bw) => Z_GUARD * bw.z_bound(),
            _ => f64::INFINITY,
        };
        Damper {
            model,
            cmd_min,
            cmd_max,
            tau,
            inv_tau: if tau > 0.0 { 1.0 / tau } else { 0.0 },
            beta2,
            v_ref: DEFAULT_V_REF,
            plant: None,
            z_guard,
        }
    }

    pub fn viscous(beta_min: f64, beta_max: f64, tau: f64) -> Self {
        Damper::new(DamperModel::Viscous, beta_min, beta_max, tau, 0.0)
    }

    /// A Bouc–Wen damper (command range [0, v_max]).
    pub fn bouc_wen(bw: BoucWen, tau: f64, beta2: f64) -> Self {
        let v_max = bw.v_max;
        Damper::new(DamperModel::BoucWen(bw), 0.0, v_max, tau, beta2)
    }

    /// Bouc–Wen's invariant bound on |z| (m), None for the other models.
    pub fn z_bound(&self) -> Option<f64> {
        match &self.model {
            DamperModel::BoucWen(bw) => Some(bw.z_bound()),
            _ => None,
        }
    }

    /// The same damper with the plant the sub-step rule linearises with.
    pub fn with_plant(mut self, plant: Option<PlantHint>) -> Self {
        self.plant = plant;
        self
    }

    /// An unbounded or sign-changing coefficient is an active actuator, not
    /// an MR damper; results say so.
    pub fn is_idealised(&self) -> bool {
        matches!(self.model, DamperModel::Viscous)
            && (self.cmd_min < 0.0 || !self.cmd_max.is_finite())
    }

    /// Clamp a raw controller output to the command range (NaN → cmd_min).
    #[inline(always)]
    pub fn clamp(&self, raw: f64) -> f64 {
        clamp_to(raw, self.cmd_min, self.cmd_max)
    }

    /// Integration sub-steps per step `dt` this model needs to stay stable:
    /// the smallest count that puts every sampled eigenvalue of the
    /// linearised mount + damper (scaled by [`STABILITY_SAFETY`]) inside RK4's
    /// stability region. More than [`MAX_SUBSTEPS`] is a `run.dt` error.
    pub fn substeps(&self, dt: f64) -> Result<usize> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::config(
                "run.dt",
                format!("must be finite and > 0, got {dt}"),
            ));
        }
        if matches!(self.model, DamperModel::Viscous) {
            return self.substeps_uncached(dt);
        }
        // A sweep builds many scenarios with the same damper and plant (only
        // gains or disturbances vary): the last answer is kept per thread.
        thread_local! {
            static LAST: RefCell<Option<(Damper, u64, Result<usize>)>> = const { RefCell::new(None) };
        }
        LAST.with(|last| {
            if let Some((d, bits, res)) = last.borrow().as_ref() {
                if *bits == dt.to_bits() && d == self {
                    return res.clone();
                }
            }
            let res = self.substeps_uncached(dt);
            *last.borrow_mut() = Some((self.clone(), dt.to_bits(), res.clone()));
            res
        })
    }

    fn substeps_uncached(&self, dt: f64) -> Result<usize> {
        let eigs = self.stiff_spectrum();
        let rho = eigs.iter().map(|l| l.norm()).fold(0.0, f64::max) * STABILITY_SAFETY;
        if rho == 0.0 {
            return Ok(1);
        }
        if !rho.is_finite() {
            return Err(Error::config(
                "damper.model",
                "the damper's linearisation is not finite: no sub-step count can be chosen",
            ));
        }
        let stable = |h: f64| eigs.iter().all(|l| rk4_stable(*l * (h * STABILITY_SAFETY)));
        // RK4's region lies within |q| < 3, so fewer sub-steps cannot do.
        let lower = (dt * rho / 3.0).floor().max(1.0);
        let mut sub = if lower > MAX_SUBSTEPS as f64 {
            usize::MAX
        } else {
            lower as usize
        };
        while sub <= MAX_SUBSTEPS && !stable(dt / sub as f64) {
            sub += 1;
        }
        if sub <= MAX_SUBSTEPS {
            return Ok(sub);
        }
        // The largest stable sub-step, by bisection, for the message.
        let (mut lo, mut hi) = (0.0, dt / MAX_SUBSTEPS as f64);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if stable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let what = match self.model {
            DamperModel::Viscous => "the viscous damper's lag (damper.tau)".to_string(),
            DamperModel::Bingham { .. } => "the bingham damper".to_string(),
            DamperModel::BoucWen(_) => format!(
                "the bouc-wen damper, covering stroke rates up to damper.v_ref = {} m/s",
                self.v_ref
            ),
        };
        Err(Error::config(
            "run.dt",
            format!(
                "dt = {dt} s would need about {} RK4 sub-steps for {what} (fastest time scale \
                 {:.3e} s); at most {MAX_SUBSTEPS} are allowed (rule: every 1.25·h·λ of the \
                 linearised mount in RK4's stability region): use run.dt <= {:.3e} s",
                (dt / lo.max(f64::MIN_POSITIVE)).ceil(),
                STABILITY_SAFETY / rho,
                lo * MAX_SUBSTEPS as f64,
            ),
        ))
    }

    /// Eigenvalues of the linearised mount + damper over the sampled states
    /// (only the lag for the viscous damper, whose damped plant the config
    /// check covers).
    pub fn stiff_spectrum(&self) -> Vec<Complex<f64>> {
        let mut eigs = Vec::new();
        if matches!(self.model, DamperModel::Viscous) {
            if self.tau > 0.0 {
                eigs.push(Complex::new(-self.inv_tau, 0.0));
            }
            return eigs;
        }
        let w = self.v_ref;
        let zs: Vec<f64> = match &self.model {
            DamperModel::BoucWen(bw) => {
                let zb = bw.z_bound();
                // The model is odd in (x, ẋ, y, z) and the plant linear, so
                // the mirrored states have the same Jacobian: z >= 0 suffices.
                vec![0.0, 0.5 * zb, zb]
            }
            _ => vec![0.0],
        };
        let contacts: &[bool] = if self.plant.is_some() {
            &[true, false]
        } else {
            &[false]
        };
        for cmd in [self.cmd_min, self.cmd_max] {
            for &z in &zs {
                for rate in [-w, 0.0, w] {
                    // Bouc–Wen: the stroke rate that makes ẋ − ẏ = rate
                    // (at y = x), the rate its z-dynamics and guard see.
                    let r2 = match &self.model {
                        DamperModel::BoucWen(bw) => {
                            let c1 = bw.c1a + bw.c1b * cmd;
                            let c0 = bw.c0a + bw.c0b * cmd;
                            let alpha = bw.alpha_a + bw.alpha_b * cmd;
                            if c1 > 0.0 {
                                ((c0 + c1) * rate + alpha * z) / c1
                            } else {
                                rate
                            }
                        }
                        _ => rate,
                    };
                    for &coupled in contacts {
                        let mut x = State::zeros();
                        x[V2] = r2;
                        x[LAG] = cmd;
                        if let DamperModel::BoucWen(_) = self.model {
                            x[BW_Z] = z;
                            x[BW_U] = cmd;
                        }
                        let j = self.jacobian(&x, cmd, coupled);
                        push_eigenvalues(&j, &mut eigs);
                    }
                }
            }
        }
        eigs
    }

    /// Derivative of the bilateral mount with this damper (base at rest; the
    /// stroke prescribed when the plant is unknown; `coupled` = false: element
    /// 2 lifted off, the damper carrying nothing).
    fn local_rhs(&self, x: &State, cmd: f64, coupled: bool, dx: &mut State) {
        dx.fill(0.0);
        let s2 = x[Z2] - x[Z1];
        let r2 = x[V2] - x[V1];
        let eff = self.effective_command(x, cmd);
        let fd = self.force_and_deriv_impl::<false>(s2, r2, x, cmd, eff, dx);
        if let Some(pl) = self.plant {
            let f1 = pl.beta1 * x[V1] + pl.c1 * x[Z1];
            let f2 = if coupled { pl.c2 * s2 + fd } else { 0.0 };
            let a1 = if pl.as_printed { -f2 - f1 } else { f2 - f1 } / pl.m1;
            dx[Z1] = x[V1];
            dx[V1] = a1;
            dx[Z2] = x[V2];
            dx[V2] = -f2 / pl.m2;
        }
    }

    /// Central-difference Jacobian of [`Self::local_rhs`] at `x`.
    fn jacobian(&self, x: &State, cmd: f64, coupled: bool) -> SMatrix<f64, STATE_LEN, STATE_LEN> {
        let mut scale = [1e-3, self.v_ref, 1e-3, self.v_ref, 1.0, 1e-3, 1.0, 1.0];
        let range = self.cmd_max - self.cmd_min;
        if range.is_finite() && range > 0.0 {
            scale[LAG] = range;
        }
        if let DamperModel::BoucWen(bw) = &self.model {
            scale[BW_Z] = bw.z_bound();
            scale[BW_U] = bw.v_max;
        }
        let mut j = SMatrix::<f64, STATE_LEN, STATE_LEN>::zeros();
        let (mut fp, mut fm) = (State::zeros(), State::zeros());
        for (c, s) in scale.iter().enumerate() {
            let d = 1e-6 * s;
            let mut xp = *x;
            xp[c] += d;
            let mut xm = *x;
            xm[c] -= d;
            self.local_rhs(&xp, cmd, coupled, &mut fp);
            self.local_rhs(&xm, cmd, coupled, &mut fm);
            for r in 0..STATE_LEN {
                j[(r, c)] = (fp[r] - fm[r]) / (2.0 * d);
            }
        }
        j
    }

    /// Damper states at t = 0 for an initial command: the lag at the command,
    /// Bouc–Wen at rest (y = stroke, z = 0, u = command).
    pub fn init_state(&self, x: &mut State, cmd: f64) {
        x[LAG] = cmd;
        if let DamperModel::BoucWen(_) = self.model {
            x[BW_Y] = x[Z2] - x[Z1];
            x[BW_Z] = 0.0;
            x[BW_U] = cmd;
        }
    }

    /// The command the damper follows now: the lag state, or the held command.
    #[inline(always)]
    pub fn effective_command(&self, x: &State, cmd: f64) -> f64 {
        if self.tau > 0.0 {
            x[LAG]
        } else {
            cmd
        }
    }

    /// Viscous coefficient in effect (β2), NaN for the other models.
    pub fn coefficient(&self, effective_cmd: f64) -> f64 {
        match self.model {
            DamperModel::Viscous => effective_cmd,
            _ => f64::NAN,
        }
    }

    /// The damper's force at stroke s2 and rate r2; writes the derivatives of
    /// the lag and of the internal states into `dx`.
    #[inline(always)]
    pub fn force_and_deriv(
        &self,
        s2: f64,
        r2: f64,
        x: &State,
        cmd: f64,
        eff: f64,
        dx: &mut State,
    ) -> f64 {
        self.force_and_deriv_impl::<true>(s2, r2, x, cmd, eff, dx)
    }

    /// [`Self::force_and_deriv`]; `GUARD` = false skips the Bouc–Wen guard
    /// (the sub-step rule linearises at the guard's edge).
    #[inline(always)]
    fn force_and_deriv_impl<const GUARD: bool>(
        &self,
        s2: f64,
        r2: f64,
        x: &State,
        cmd: f64,
        eff: f64,
        dx: &mut State,
    ) -> f64 {
        dx[LAG] = (cmd - x[LAG]) * self.inv_tau;
        match &self.model {
            DamperModel::Viscous => {
                dx[BW_Y] = 0.0;
                dx[BW_Z] = 0.0;
                dx[BW_U] = 0.0;
                eff * r2
            }
            DamperModel::Bingham {
                c0,
                fy0,
                fy_gain,
                v_eps,
            } => {
                dx[BW_Y] = 0.0;
                dx[BW_Z] = 0.0;
                dx[BW_U] = 0.0;
                (c0 + self.beta2) * r2 + (fy0 + fy_gain * eff) * (r2 / v_eps).tanh()
            }
            DamperModel::BoucWen(bw) => {
                let z = x[BW_Z];
                let (f, yd, zd, ud, w) = bw.eval(s2, r2, x[BW_Y], z, x[BW_U], eff);
                if !GUARD || (z.abs() <= self.z_guard && w.abs() <= V_GUARD * self.v_ref) {
                    dx[BW_Y] = yd;
                    dx[BW_Z] = zd;
                    dx[BW_U] = ud;
                    f + self.beta2 * r2
                } else {
                    // Past what the sub-step rule covers (a rate beyond
                    // 1.25·v_ref) or what the exact solution can reach (|z|
                    // beyond its bound): stop as "diverged", never return
                    // numbers from outside RK4's stability region.
                    dx[BW_Y] = f64::NAN;
                    dx[BW_Z] = f64::NAN;
                    dx[BW_U] = f64::NAN;
                    f64::NAN
                }
            }
        }
    }
}

/// Whether RK4's amplification at q = h·λ stays within the exact one's
/// (|R(q)| ≤ max(1, e^Re q)): the stability test of [`Damper::substeps`].
pub fn rk4_stable(q: Complex<f64>) -> bool {
    let one = Complex::new(1.0, 0.0);
    let r = one + q * (one + q * (0.5 + q * (1.0 / 6.0 + q / 24.0)));
    r.norm() <= q.re.exp().max(1.0) + 1e-12
}

fn push_eigenvalues(j: &SMatrix<f64, STATE_LEN, STATE_LEN>, out: &mut Vec<Complex<f64>>) {
    if !j.iter().all(|v| v.is_finite()) {
        out.push(Complex::new(f64::INFINITY, 0.0));
        return;
    }
    match Schur::try_new(*j, f64::EPSILON, 10_000) {
        Some(s) => {
            // The quasi-triangular factor's 1×1 and 2×2 diagonal blocks
            // (nalgebra's own complex_eigenvalues can return NaN for a 2×2
            // block with a near-double real root).
            let t = s.unpack().1;
            let mut i = 0;
            while i < STATE_LEN {
                let sub = if i + 1 < STATE_LEN {
                    t[(i + 1, i)]
                } else {
                    0.0
                };
                if sub == 0.0 {
                    out.push(Complex::new(t[(i, i)], 0.0));
                    i += 1;
                    continue;
                }
                let (a, b, c, d) = (t[(i, i)], t[(i, i + 1)], sub, t[(i + 1, i + 1)]);
                let mid = 0.5 * (a + d);
                let disc = 0.25 * (a - d) * (a - d) + b * c;
                let r = disc.abs().sqrt();
                if disc >= 0.0 {
                    out.push(Complex::new(mid + r, 0.0));
                    out.push(Complex::new(mid - r, 0.0));
                } else {
                    out.push(Complex::new(mid, r));
                    out.push(Complex::new(mid, -r));
                }
                i += 2;
            }
        }
        None => {
            // No convergence: the infinity norm bounds |λ|; test it on the
            // rays where RK4's region is tightest.
            let rho = (0..STATE_LEN)
                .map(|r| j.row(r).iter().map(|v| v.abs()).sum::<f64>())
                .fold(0.0, f64::max);
            for deg in [90.0f64, 126.0, 180.0] {
                out.push(Complex::from_polar(rho, deg.to_radians()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::{OdeSystem, Rk4};
    use crate::metrics::{Status, METRIC_NAMES};
    use crate::model::V1;
    use crate::scenario::Scenario;
    use std::f64::consts::PI;

    /// The damper alone with a prescribed stroke x(t); the energy it absorbs,
    /// ∫F·ẋ dt, is integrated in slot V1 (unused by the damper).
    struct Rig<'a> {
        d: &'a Damper,
    }

    /// (stroke, stroke rate, command) at a stage.
    type RigInput = (f64, f64, f64);

    impl OdeSystem<STATE_LEN> for Rig<'_> {
        type Input = RigInput;
        fn rhs(&self, x: &State, u: &RigInput, dx: &mut State) {
            let eff = self.d.effective_command(x, u.2);
            let f = self.d.force_and_deriv(u.0, u.1, x, u.2, eff, dx);
            dx[Z1] = 0.0;
            dx[Z2] = 0.0;
            dx[V2] = 0.0;
            dx[V1] = f * u.1;
        }
    }

    struct Loop {
        /// max |F| over the last cycle (N).
        peak: f64,
        /// ∮F dx over the last cycle (J).
        energy: f64,
        /// max |z| over the run, and the bound.
        z_max: f64,
    }

    /// `cycles` cycles of x = amp·sin(2π f t) at constant voltage `v`
    /// (the filter starts at v, so the last cycle is steady).
    fn sine_loop(d: &Damper, amp: f64, f: f64, v: f64, cycles: usize) -> Loop {
        let w = 2.0 * PI * f;
        let steps_per_cycle = 20_000;
        let h = 1.0 / (f * steps_per_cycle as f64);
        let mut covered = d.clone();
        covered.v_ref = 1.5 * amp * w;
        assert_eq!(
            covered.substeps(h).unwrap(),
            1,
            "the rig's step must be stable"
        );
        let rig = Rig { d };
        let mut rk = Rk4::new();
        let mut x = State::zeros();
        d.init_state(&mut x, v);
        let input = |t: f64| (amp * (w * t).sin(), amp * w * (w * t).cos(), v);
        let mut scratch = State::zeros();
        let (mut peak, mut e_start, mut z_max) = (0.0f64, 0.0, 0.0f64);
        let n = cycles * steps_per_cycle;
        for k in 0..n {
            let t = k as f64 * h;
            if k == n - steps_per_cycle {
                e_start = x[V1];
                peak = 0.0;
            }
            let u0 = input(t);
            let eff = d.effective_command(&x, v);
            let f = d.force_and_deriv(u0.0, u0.1, &x, v, eff, &mut scratch);
            peak = peak.max(f.abs());
            z_max = z_max.max(x[BW_Z].abs());
            rk.step(&rig, &mut x, h, &u0, &input(t + 0.5 * h), &input(t + h));
        }
        Loop {
            peak,
            energy: x[V1] - e_start,
            z_max,
        }
    }

    fn spencer() -> Damper {
        Damper::bouc_wen(BoucWen::spencer1997(), 0.0, 0.0)
    }

    #[test]
    fn preset_is_spencer_1997_in_si() {
        let bw = BoucWen::from_params(&Params::new()).unwrap();
        assert_eq!(bw, BoucWen::spencer1997());
        // The published values (N, cm, s, V) converted by hand.
        assert_eq!(bw.c0a, 21.0 * 100.0);
        assert_eq!(bw.c1a, 283.0 * 100.0);
        assert_eq!(bw.k0, 46.9 * 100.0);
        assert_eq!(bw.alpha_b, 695.0 * 100.0);
        assert!((bw.gamma - 363.0 * 1e4).abs() < 1e-6);
        assert_eq!(bw.x0, 0.143);
        // z's bound is (A/(β+γ))^(1/n) = sqrt(301/726 cm⁻²) ≈ 0.644 cm.
        assert!((bw.z_bound() - (301.0f64 / 726.0).sqrt() * 1e-2).abs() < 1e-12);
        // A key overrides the preset; the rest stays.
        let p = Params::new().with("damper.a", 150.0);
        let bw2 = BoucWen::from_params(&p).unwrap();
        assert_eq!(bw2.a, 150.0);
        assert_eq!(bw2.c0a, bw.c0a);
    }

    #[test]
    fn bad_bouc_wen_keys_are_config_errors() {
        let p = |k: &str, v: f64| {
            Params::new()
                .with_opt("damper.model", "bouc-wen")
                .with(k, v)
        };
        let key = |p: Params| Damper::from_params(&p).unwrap_err().key().to_string();
        assert_eq!(key(p("damper.a", 0.0)), "damper.a");
        assert_eq!(key(p("damper.n", 0.5)), "damper.n");
        assert_eq!(key(p("damper.eta", -1.0)), "damper.eta");
        assert_eq!(key(p("damper.v_max", 0.0)), "damper.v_max");
        assert_eq!(key(p("damper.gamma", -1.0)), "damper.gamma");
        assert_eq!(key(p("damper.beta", -4e6)), "damper.beta");
        assert_eq!(key(p("damper.c0b", f64::NAN)), "damper.c0b");
        assert_eq!(key(p("damper.v_ref", 0.0)), "damper.v_ref");
        assert_eq!(
            key(p("damper.c0a", 0.0).with("damper.c1a", 0.0)),
            "damper.c0a"
        );
        let unknown = Params::new()
            .with_opt("damper.model", "bouc-wen")
            .with_opt("damper.preset", "nope");
        assert_eq!(key(unknown), "damper.preset");
        let d = Damper::from_params(&Params::new().with_opt("damper.model", "bouc-wen")).unwrap();
        assert_eq!((d.cmd_min, d.cmd_max), (0.0, 2.25));
    }

    #[test]
    fn bouc_wen_loop_dissipates_energy() {
        // ∮F dx > 0 at every voltage and stroke: the model is passive.
        let d = spencer();
        for v in [0.0, 1.0, 2.25] {
            for (amp, f) in [(0.015, 2.5), (0.005, 10.0), (0.001, 1.0)] {
                let lp = sine_loop(&d, amp, f, v, 3);
                assert!(
                    lp.energy > 0.0,
                    "v = {v}, amp = {amp}, f = {f}: {}",
                    lp.energy
                );
                // The hysteretic variable never leaves its invariant bound.
                let zb = d.z_bound().unwrap();
                assert!(lp.z_max <= zb * (1.0 + 1e-6), "{} > {zb}", lp.z_max);
            }
        }
    }

    #[test]
    fn bouc_wen_force_rises_with_voltage() {
        let d = spencer();
        let loops: Vec<Loop> = [0.0, 0.5, 1.0, 1.5, 2.25]
            .iter()
            .map(|&v| sine_loop(&d, 0.015, 2.5, v, 3))
            .collect();
        for pair in loops.windows(2) {
            assert!(
                pair[1].peak > pair[0].peak,
                "{} !> {}",
                pair[1].peak,
                pair[0].peak
            );
            assert!(
                pair[1].energy > pair[0].energy,
                "{} !> {}",
                pair[1].energy,
                pair[0].energy
            );
        }
        // The order of the published loops (2.5 Hz, ±1.5 cm): a ~kN device
        // whose force grows several-fold from 0 to 2.25 V.
        assert!(
            (200.0..1000.0).contains(&loops[0].peak),
            "0 V: {}",
            loops[0].peak
        );
        assert!(
            (1000.0..3000.0).contains(&loops[4].peak),
            "2.25 V: {}",
            loops[4].peak
        );
    }

    #[test]
    fn voltage_filter_step_response_is_exponential() {
        // Stroke at rest, command steps 0 → 1 V at t = 0 (u starts at 0):
        // u(t) = 1 − exp(−ηt).
        let d = spencer();
        let eta = 190.0;
        let rig = Rig { d: &d };
        let mut rk = Rk4::new();
        let mut x = State::zeros();
        d.init_state(&mut x, 0.0);
        let h = 1e-5;
        let inp = (0.0, 0.0, 1.0);
        let mut worst = 0.0f64;
        for k in 1..=5000 {
            rk.step(&rig, &mut x, h, &inp, &inp, &inp);
            let t = k as f64 * h;
            worst = worst.max((x[BW_U] - (1.0 - (-eta * t).exp())).abs());
        }
        // Measured: 4.0e-14.
        assert!(worst < 4e-13, "max |u − (1 − e^−ηt)| = {worst}");
        // With a lag tau, the filter follows the lagged command.
        let lagged = Damper::bouc_wen(BoucWen::spencer1997(), 0.01, 0.0);
        let mut x = State::zeros();
        lagged.init_state(&mut x, 0.0);
        let rig = Rig { d: &lagged };
        for _ in 0..10_000 {
            rk.step(&rig, &mut x, h, &inp, &inp, &inp);
        }
        // Two first-order lags in series (τ = 0.01 s, 1/η) at t = 0.1 s.
        let (a, b, t) = (100.0f64, eta, 0.1);
        let want = 1.0 - (b * (-a * t).exp() - a * (-b * t).exp()) / (b - a);
        // Measured: 1.1e-16.
        assert!((x[BW_U] - want).abs() < 1e-15, "{} vs {want}", x[BW_U]);
    }

    fn mount(model: &str) -> Params {
        let p = Params::reference_plant()
            .with("run.t_end", 0.5)
            .with("disturbance.amplitude", 2e-3)
            .with("disturbance.freq_hz", 8.0)
            .with_opt("damper.model", model);
        match model {
            "viscous" => p
                .with("damper.beta_min", 200.0)
                .with("damper.beta_max", 2e4),
            "bingham" => p
                .with("damper.c0", 500.0)
                .with("damper.fy0", 20.0)
                .with("damper.fy_gain", 400.0)
                .with("damper.v_eps", 1e-2),
            _ => p,
        }
    }

    fn metric(r: &crate::scenario::SimResult, name: &str) -> f64 {
        r.metrics[METRIC_NAMES.iter().position(|n| *n == name).unwrap()]
    }

    #[test]
    fn bingham_with_zero_yield_is_viscous() {
        let beta = 3000.0;
        let viscous = mount("viscous")
            .with_opt("controller.law", "passive")
            .with("controller.command", beta);
        let bingham = mount("bingham")
            .with("damper.c0", beta)
            .with("damper.fy0", 0.0)
            .with("damper.fy_gain", 0.0)
            .with_opt("controller.law", "passive")
            .with("controller.command", 1.0);
        let a = crate::simulate(&viscous, 7, 0).unwrap();
        let b = crate::simulate(&bingham, 7, 0).unwrap();
        assert_eq!(a.status, Status::Ok);
        for (i, name) in METRIC_NAMES.iter().enumerate() {
            if *name == "cmd_mean" {
                continue; // β2 = 3000 N·s/m against i = 1 A
            }
            assert_eq!(a.metrics[i].to_bits(), b.metrics[i].to_bits(), "{name}");
        }
    }

    /// Laws of SPEC §3 the controller accepts now; extend here when new ones land.
    const LAWS: [&str; 5] = ["passive", "pid", "skyhook", "groundhook", "hybrid"];

    fn with_law(p: Params, law: &str, model: &str) -> Params {
        let p = p.with_opt("controller.law", law);
        let scale = match model {
            "viscous" => 1e4, // N·s/m per unit
            "bingham" => 1.0, // A
            _ => 1.0,         // V
        };
        match law {
            "passive" => p.with("controller.command", 0.5 * scale),
            "pid" => p
                .with("controller.kp", 2e3 * scale)
                .with("controller.kd", 50.0 * scale)
                .with("controller.bias", 0.5 * scale),
            _ => p
                .with("controller.c_sky", 5e3)
                .with("controller.c_ground", 5e3),
        }
    }

    #[test]
    fn every_law_drives_every_model_within_its_range() {
        for model in ["viscous", "bingham", "bouc-wen"] {
            for law in LAWS {
                for variant in ["continuous", "on-off"] {
                    let p =
                        with_law(mount(model), law, model).with_opt("controller.variant", variant);
                    let mut sc = Scenario::from_params(&p, 3).unwrap();
                    let (lo, hi) = (sc.mount.damper.cmd_min, sc.mount.damper.cmd_max);
                    let r = sc.run(1);
                    let tag = format!("{model}/{law}/{variant}");
                    assert_eq!(r.status, Status::Ok, "{tag}");
                    let tr = r.trace.as_ref().unwrap();
                    assert!(
                        tr.cmd.iter().all(|c| (lo..=hi).contains(c)),
                        "{tag}: cmd out of range"
                    );
                    assert!(tr.f2.iter().all(|f| f.is_finite()), "{tag}");
                    let (cmin, cmax) = tr
                        .cmd
                        .iter()
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
                            (a.min(*c), b.max(*c))
                        });
                    if law != "passive" {
                        assert!(cmax > cmin, "{tag}: the command never moves");
                    }
                    if model == "bouc-wen" {
                        // The filtered voltage follows the command.
                        assert!(metric(&r, "cmd_mean") > 0.0, "{tag}");
                    }
                }
            }
        }
    }

    #[test]
    fn substep_rule() {
        // Viscous: only its lag can need sub-steps.
        assert_eq!(
            Damper::viscous(0.0, f64::INFINITY, 0.0)
                .substeps(1e-3)
                .unwrap(),
            1
        );
        assert_eq!(Damper::viscous(0.0, 1e4, 1e-3).substeps(1e-3).unwrap(), 1);
        assert!(Damper::viscous(0.0, 1e4, 1e-5).substeps(1e-3).unwrap() > 1);
        // Bouc–Wen: the z-dynamics rate ~ n(γ+β)z_b·v_ref ≈ 9.4e4 1/s at 1 m/s.
        let d = Damper::from_params(&mount("bouc-wen")).unwrap();
        assert!(d.plant.is_some());
        let s4 = d.substeps(1e-4).unwrap();
        assert!((3..=10).contains(&s4), "{s4}");
        let s3 = d.substeps(1e-3).unwrap();
        // Proportional to dt (each count is rounded up).
        assert_eq!((s3 as f64 / 10.0).ceil() as usize, s4, "{s3} vs {s4}");
        // Each chosen sub-step is stable; one fewer is not.
        let eigs = d.stiff_spectrum();
        let ok = |h: f64| eigs.iter().all(|l| rk4_stable(*l * (h * STABILITY_SAFETY)));
        assert!(ok(1e-3 / s3 as f64) && !ok(1e-3 / (s3 - 1) as f64));
        // Faster strokes need more.
        let fast = Damper::from_params(&mount("bouc-wen").with("damper.v_ref", 3.0)).unwrap();
        assert!(fast.substeps(1e-3).unwrap() > 2 * s3);
        // Too coarse: refused, naming run.dt.
        let err = d.substeps(0.1).unwrap_err();
        assert_eq!(err.key(), "run.dt");
        assert!(err.to_string().contains("at most 1000"), "{err}");
        // Within the plant's own RK4 limit (2.785/210 rad/s), beyond the damper's.
        let coarse = mount("bouc-wen")
            .with("run.dt", 0.012)
            .with("damper.v_ref", 3.0);
        let err = Scenario::from_params(&coarse, 0).unwrap_err();
        assert_eq!(err.key(), "run.dt");
        assert!(err.to_string().contains("sub-steps"), "{err}");
        // Bingham's smoothed yield is stiff near zero rate: a sharp one sub-steps.
        let sharp = mount("bingham").with("damper.v_eps", 1e-5);
        assert!(Damper::from_params(&sharp).unwrap().substeps(1e-4).unwrap() > 1);
        assert_eq!(
            Damper::from_params(&mount("bingham"))
                .unwrap()
                .substeps(1e-4)
                .unwrap(),
            1
        );
    }

    #[test]
    fn substepped_coarse_run_matches_fine_reference() {
        let law = |p: Params| {
            // The controller samples at 2 kHz in both runs, so only the
            // integration differs.
            p.with_opt("controller.law", "skyhook")
                .with("controller.c_sky", 5e3)
                .with("controller.rate_hz", 2000.0)
                .with("run.t_end", 0.4)
        };
        let coarse = law(mount("bouc-wen").with("run.dt", 5e-4));
        let fine = law(mount("bouc-wen").with("run.dt", 1e-5));
        let mut sc = Scenario::from_params(&coarse, 1).unwrap();
        assert!(sc.substeps > 5, "{}", sc.substeps);
        let a = sc.clone().run(0);
        let b = Scenario::from_params(&fine, 1).unwrap().run(0);
        assert_eq!(a.status, Status::Ok);
        assert_eq!(b.status, Status::Ok);
        // 10× the measured relative differences: 1.3e-4, 4.1e-4, 5.1e-8,
        // 1.9e-4, 4.3e-4.
        for (name, tol) in [
            ("z2_rms", 1.3e-3),
            ("v2_rms", 4e-3),
            ("stroke2_peak", 5e-7),
            ("energy_dissipated", 1.9e-3),
            ("transmissibility", 4e-3),
        ] {
            let (x, y) = (metric(&a, name), metric(&b, name));
            assert!((x - y).abs() <= tol * y.abs(), "{name}: {x} vs {y}");
        }
        // The same dt without sub-steps leaves RK4's stability region: the
        // guard stops it as diverged instead of returning numbers.
        sc.substeps = 1;
        let c = sc.run(0);
        assert_eq!(c.status, Status::Diverged);
        assert!(c.metrics.iter().all(|v| v.is_nan()));
    }
}
