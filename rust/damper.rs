//! MR damper models of docs/dampers.md. The controller's command is in the damper's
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
//! u at DAMPER0+2 and φ₀ at DAMPER0+3; at t = 0 the damper is at rest (y = x,
//! z = 0, u = command, φ₀ = 0).
//!
//! # The hysteretic variable, at any stroke rate
//!
//! z's equation is rate-independent: with φ = x − y (so φ̇ = ẋ − ẏ),
//!
//! ```text
//! dz/dφ = A − β·|z|^n − γ·sgn(φ̇)·z·|z|^(n−1)
//! ```
//!
//! Its stiffness in time, n·(β+γ)·z_b^(n−1)·|ẋ − ẏ| (9.4e4 1/s per m/s for
//! the Spencer preset), grows with the stroke rate without bound, so RK4 on z
//! needs sub-steps in proportion to the fastest rate a run reaches. Instead, z
//! is not an RK4 state: every RK4 stage takes it from z at the sub-step's
//! start, φ₀, and the stage's φ, z = Z(z(φ₀), φ − φ₀), the solution of dz/dφ
//! over the stage's Δφ (z's ODE at the sign of Δφ), and after the sub-step z
//! and φ₀ move on to its end ([`DamperConsts::end_substep`]). For n = 2 with
//! β = γ (the published parameters) Z is the exact solution in closed form
//! (a linear stretch, then a Riccati equation's tanh flow: one division,
//! the same cost at any stroke rate; [`BoucWenConsts::advance_z`]).
//! Otherwise Z is integrated
//! in φ by RK4 in as many steps as |Δφ| needs, each with h_φ·L ≤ 1 for L =
//! n·(β+γ)·max(|z|, z_b)^(n−1), the Lipschitz bound of dz/dφ: at rest one
//! step, in a fast stroke as many as its Δφ asks for, so the update is stable
//! at any rate. The count is each lane's own (a lane block loops to its
//! largest, the other lanes held), so a scenario computes the same bits in
//! any lane, block or chunk. Z is exact where φ̇ keeps its sign over the
//! stage (a sub-step where the stroke reverses takes the net Δφ). The rest of
//! the model — y, whose pre-yield relaxation α·A/(c0 + c1) is stiff but
//! does not grow with the rate — is RK4, sub-stepped by the rule of
//! `rust/substeps.rs` ([`crate::model::Mount::substeps`]). No guard is left:
//! a Bouc–Wen run stops only when it really diverges. Bingham's stiffness
//! (its slope fy/v_eps at zero rate) does not grow with the rate.

use crate::error::{Error, Result};
use crate::params::Params;
use crate::real::Real;
use crate::select::clamp_to;
use crate::state::{State, DAMPER0, LAG, STATE_LEN, Z1, Z2};

/// Bouc–Wen's internal states in the state vector: y, z at the sub-step's
/// start, the filtered voltage u, and φ₀ = x − y where z was taken.
pub const BW_Y: usize = DAMPER0;
pub const BW_Z: usize = DAMPER0 + 1;
pub const BW_U: usize = DAMPER0 + 2;
pub const BW_PHI: usize = DAMPER0 + 3;

/// At most this many RK4 sub-steps per integration step.
pub const MAX_SUBSTEPS: usize = 1000;
/// Eigenvalues are scaled by this before the RK4 stability test (margin for
/// states between the sampled ones and for the linearisation).
pub const STABILITY_SAFETY: f64 = 1.25;
/// Default stroke-rate scale (m/s) of the sub-step rule's linearisation.
pub const DEFAULT_V_REF: f64 = 1.0;
/// The z update's steps in φ keep h_φ·L at most this (L: the Lipschitz
/// bound of dz/dφ): RK4 then follows a decaying mode within 2 % of its
/// deviation per step (the bump case of tests/test_bouc_wen_dop853.py reads
/// the same to 1e-7 at 1.0 and at 0.25, which costs 2× more).
const Z_STEP_LIP: f64 = 1.0;
/// At most this many steps in φ per stage (reached only at |Δφ| beyond
/// ~1e-2 m per sub-step for the Spencer preset: a run flying apart).
pub const MAX_Z_STEPS: usize = 4096;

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
        let preset_name = p.pick("damper.preset")?;
        let base = BoucWen::preset(preset_name).expect("listed presets are complete");
        // Each key under its schema rule, defaulting to the preset's value.
        let get = |k: &str, d: f64| p.get_or(&format!("damper.{k}"), d);
        let bw = BoucWen {
            c0a: get("c0a", base.c0a)?,
            c0b: get("c0b", base.c0b)?,
            k0: get("k0", base.k0)?,
            c1a: get("c1a", base.c1a)?,
            c1b: get("c1b", base.c1b)?,
            k1: get("k1", base.k1)?,
            x0: get("x0", base.x0)?,
            alpha_a: get("alpha_a", base.alpha_a)?,
            alpha_b: get("alpha_b", base.alpha_b)?,
            gamma: get("gamma", base.gamma)?,
            beta: get("beta", base.beta)?,
            a: get("a", base.a)?,
            n: get("n", base.n)?,
            eta: get("eta", base.eta)?,
            v_max: get("v_max", base.v_max)?,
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
        Ok(bw)
    }

    /// c1(u)/(c0(u) + c1(u)) at the filtered voltage u: the force's share of
    /// ẏ's numerator.
    pub fn share(&self, u: f64) -> f64 {
        let (c1, c0) = (self.c1b.mul_add(u, self.c1a), self.c0b.mul_add(u, self.c0a));
        c1 / (c0 + c1)
    }

    /// The invariant bound of the hysteretic variable: |z| ≤ (A/(β+γ))^(1/n)
    /// (for γ ≥ 0, β + γ > 0 and |z(0)| within it).
    pub fn z_bound(&self) -> f64 {
        (self.a / (self.beta + self.gamma)).powf(1.0 / self.n)
    }

    /// Force and the derivatives (ẏ, ż, u̇) at stroke x, rate xd, internal
    /// states (y, z, u) and followed voltage v; also the rate ẋ − ẏ that
    /// drives z. The force leaves out the static preload k1·x0. (The width-1
    /// instance of [`BoucWenConsts::eval`].)
    pub fn eval(
        &self,
        x: f64,
        xd: f64,
        y: f64,
        z: f64,
        u: f64,
        v: f64,
    ) -> (f64, f64, f64, f64, f64) {
        BoucWenConsts::<f64>::gather(|_| self).eval(BwPower::of(self), x, xd, y, z, u, v)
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
    /// Stroke-rate scale (m/s) of the sub-step rule's linearisation
    /// (`damper.v_ref`, bouc-wen only; not a limit).
    pub v_ref: f64,
}

impl Damper {
    pub fn from_params(p: &Params) -> Result<Self> {
        let tau = p.get("damper.tau")?;
        let model = p.pick("damper.model")?;
        let mut damper = match model {
            "viscous" => {
                let lo = p.get("damper.beta_min")?;
                let hi = p.get("damper.beta_max")?;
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
                let i_max = p.get("damper.i_max")?;
                let model = DamperModel::Bingham {
                    c0: p.get("damper.c0")?,
                    fy0: p.get("damper.fy0")?,
                    fy_gain: p.get("damper.fy_gain")?,
                    v_eps: p.get("damper.v_eps")?,
                };
                let beta2 = p.get("damper.beta2")?;
                Damper::new(model, 0.0, i_max, tau, beta2)
            }
            "mr-spring" => {
                // The MR spring (rust/spring.rs) with only the passive
                // viscous beta2 beside it: a viscous damper held at beta2.
                let beta2 = p.get("damper.beta2")?;
                Damper::new(DamperModel::Viscous, beta2, beta2, tau, 0.0)
            }
            _ => {
                let bw = BoucWen::from_params(p)?;
                let beta2 = p.get("damper.beta2")?;
                let v_max = bw.v_max;
                Damper::new(DamperModel::BoucWen(bw), 0.0, v_max, tau, beta2)
            }
        };
        if let DamperModel::BoucWen(_) = damper.model {
            damper.v_ref = p.get_or("damper.v_ref", DEFAULT_V_REF)?;
        }
        Ok(damper)
    }

    /// The unit of the command (the model's native one).
    pub fn command_unit(&self) -> &'static str {
        match self.model {
            DamperModel::Viscous => "N*s/m",
            DamperModel::Bingham { .. } => "A",
            DamperModel::BoucWen(_) => "V",
        }
    }

    /// The viscous coefficient (N·s/m) of the damper's linear part at a held
    /// command: what a linear estimate of the mount's damping may count on
    /// (viscous: the command; Bingham: c0, its yield ignored; Bouc–Wen: c0
    /// and c1 in series, its hysteresis ignored), plus beta2.
    pub fn linear_damping(&self, cmd: f64) -> f64 {
        let own = match &self.model {
            DamperModel::Viscous => cmd,
            DamperModel::Bingham { c0, .. } => *c0,
            DamperModel::BoucWen(bw) => {
                let c0 = bw.c0b.mul_add(cmd, bw.c0a);
                let c1 = bw.c1b.mul_add(cmd, bw.c1a);
                if c0 + c1 > 0.0 {
                    c0 * c1 / (c0 + c1)
                } else {
                    0.0
                }
            }
        };
        if own.is_finite() {
            own.max(0.0) + self.beta2
        } else {
            self.beta2
        }
    }

    pub fn new(model: DamperModel, cmd_min: f64, cmd_max: f64, tau: f64, beta2: f64) -> Self {
        Damper {
            model,
            cmd_min,
            cmd_max,
            tau,
            inv_tau: if tau > 0.0 { 1.0 / tau } else { 0.0 },
            beta2,
            v_ref: DEFAULT_V_REF,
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

    /// Clamp a raw controller output to the command range (NaN → cmd_min).
    #[inline(always)]
    pub fn clamp(&self, raw: f64) -> f64 {
        clamp_to(raw, self.cmd_min, self.cmd_max)
    }

    /// Damper states at t = 0 for an initial command: the lag at the command,
    /// Bouc–Wen at rest (y = stroke, z = 0, u = command).
    pub fn init_state(&self, x: &mut State, cmd: f64) {
        x[LAG] = cmd;
        if let DamperModel::BoucWen(_) = self.model {
            x[BW_Y] = x[Z2] - x[Z1];
            x[BW_Z] = 0.0;
            x[BW_U] = cmd;
            x[BW_PHI] = 0.0;
        }
    }

    /// After an RK4 (sub-)step to stroke `s2`: Bouc–Wen's z and φ₀ move on
    /// to the step's end (the width-1 instance of
    /// [`DamperConsts::end_substep`]).
    pub fn end_substep(&self, x: &mut State, s2: f64) {
        let c = DamperConsts::<f64>::gather(|_| self);
        let mut xs: [f64; STATE_LEN] = (*x).into();
        c.end_substep(&mut xs, s2);
        *x = State::from(xs);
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
    /// the lag and of the internal states into `dx` (the width-1 instance of
    /// [`DamperConsts::force_and_deriv`]).
    pub fn force_and_deriv(
        &self,
        s2: f64,
        r2: f64,
        x: &State,
        cmd: f64,
        eff: f64,
        dx: &mut State,
    ) -> f64 {
        let c = DamperConsts::<f64>::gather(|_| self);
        let xs: [f64; STATE_LEN] = (*x).into();
        let mut d = [0.0; STATE_LEN];
        let f = c.force_and_deriv::<STATE_LEN>(s2, r2, &xs, cmd, eff, &mut d);
        for i in [LAG, BW_Y, BW_Z, BW_U, BW_PHI] {
            dx[i] = d[i];
        }
        f
    }
}

/// How Bouc–Wen's z·|z|^(n−1) and |z|^n are formed — n = 2 (the published
/// value) and n = 1 without powf — and how z is advanced in φ: in closed
/// form for n = 2 with β = γ (the published values, `TwoEqual`:
/// [`BoucWenConsts::advance_z`]), by RK4 in φ otherwise. Uniform over a lane
/// block (scenarios of different classes are grouped into different blocks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum BwPower {
    Two,
    One,
    General,
    /// n = 2 and β = γ.
    TwoEqual,
}

impl BwPower {
    pub fn of(bw: &BoucWen) -> Self {
        if bw.n == 2.0 && bw.beta == bw.gamma {
            BwPower::TwoEqual
        } else if bw.n == 2.0 {
            BwPower::Two
        } else if bw.n == 1.0 {
            BwPower::One
        } else {
            BwPower::General
        }
    }
}

/// Which model a damper (or every damper of a lane block) is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DamperKind {
    Viscous,
    Bingham,
    BoucWen(BwPower),
}

impl Damper {
    pub fn kind(&self) -> DamperKind {
        match &self.model {
            DamperModel::Viscous => DamperKind::Viscous,
            DamperModel::Bingham { .. } => DamperKind::Bingham,
            DamperModel::BoucWen(bw) => DamperKind::BoucWen(BwPower::of(bw)),
        }
    }
}

/// Bouc–Wen's parameters, one per lane (negations precomputed: exact).
#[derive(Debug, Clone, Copy)]
pub struct BoucWenConsts<R: Real> {
    c0a: R,
    c0b: R,
    k0: R,
    c1a: R,
    c1b: R,
    k1: R,
    alpha_a: R,
    alpha_b: R,
    neg_gamma: R,
    gamma: R,
    beta: R,
    a: R,
    n_minus_1: R,
    neg_eta: R,
    /// n·(β + γ) and z's bound: the Lipschitz bound of dz/dφ.
    n_beta_gamma: R,
    z_bound: R,
    /// The closed form's constants (n = 2, β = γ): 1/A, 1/z_b and
    /// k = √(A·(β + γ)).
    inv_a: R,
    inv_z_bound: R,
    k: R,
    /// c1/(c0 + c1) at u = 0 and at u = cmd_max (the inverse's ends;
    /// `share_hi` set by [`DamperConsts::gather`], which knows cmd_max).
    share_lo: R,
    share_hi: R,
}

impl<R: Real> BoucWenConsts<R> {
    /// Lane l's parameters from `bw(l)`.
    pub fn gather<'a>(bw: impl Fn(usize) -> &'a BoucWen) -> Self {
        BoucWenConsts {
            c0a: R::from_fn(|l| bw(l).c0a),
            c0b: R::from_fn(|l| bw(l).c0b),
            k0: R::from_fn(|l| bw(l).k0),
            c1a: R::from_fn(|l| bw(l).c1a),
            c1b: R::from_fn(|l| bw(l).c1b),
            k1: R::from_fn(|l| bw(l).k1),
            alpha_a: R::from_fn(|l| bw(l).alpha_a),
            alpha_b: R::from_fn(|l| bw(l).alpha_b),
            neg_gamma: R::from_fn(|l| -bw(l).gamma),
            gamma: R::from_fn(|l| bw(l).gamma),
            beta: R::from_fn(|l| bw(l).beta),
            a: R::from_fn(|l| bw(l).a),
            n_minus_1: R::from_fn(|l| bw(l).n - 1.0),
            neg_eta: R::from_fn(|l| -bw(l).eta),
            n_beta_gamma: R::from_fn(|l| bw(l).n * (bw(l).beta + bw(l).gamma)),
            z_bound: R::from_fn(|l| bw(l).z_bound()),
            inv_a: R::from_fn(|l| 1.0 / bw(l).a),
            inv_z_bound: R::from_fn(|l| 1.0 / bw(l).z_bound()),
            k: R::from_fn(|l| (bw(l).a * (bw(l).beta + bw(l).gamma)).sqrt()),
            share_lo: R::from_fn(|l| bw(l).share(0.0)),
            share_hi: R::from_fn(|l| bw(l).share(bw(l).v_max)),
        }
    }

    /// z·|z|^(n−1) and |z|^n.
    #[inline(always)]
    fn powers(&self, power: BwPower, z: R) -> (R, R) {
        let az = z.abs();
        match power {
            BwPower::Two | BwPower::TwoEqual => (z * az, z * z),
            BwPower::One => (z, az),
            BwPower::General => {
                let p = az.powf(self.n_minus_1);
                (z * p, az * p)
            }
        }
    }

    /// dz/dφ at z, with −γ·sgn(Δφ) given.
    #[inline(always)]
    fn z_slope(&self, power: BwPower, neg_gamma_s: R, z: R) -> R {
        let (zz, zn) = self.powers(power, z);
        neg_gamma_s.mul_add(zz, self.a - self.beta * zn)
    }

    /// One RK4 step of dz/dφ from z by h (per lane).
    #[inline(always)]
    fn z_rk4_step(&self, power: BwPower, neg_gamma_s: R, z: R, h: R) -> R {
        let half = h * R::splat(0.5);
        let sixth = h * R::splat(1.0 / 6.0);
        let two = R::splat(2.0);
        let k1 = self.z_slope(power, neg_gamma_s, z);
        let k2 = self.z_slope(power, neg_gamma_s, half.mul_add(k1, z));
        let k3 = self.z_slope(power, neg_gamma_s, half.mul_add(k2, z));
        let k4 = self.z_slope(power, neg_gamma_s, h.mul_add(k3, z));
        sixth.mul_add(((k1 + two * k2) + two * k3) + k4, z)
    }

    /// Z(z0, Δφ): z after the relative displacement Δφ = Δ(x − y), the
    /// solution of dz/dφ = A − β·|z|^n − γ·sgn(Δφ)·z·|z|^(n−1) by RK4 in φ,
    /// in each lane's own number of steps (module doc). Δφ = 0 returns z0.
    ///
    /// No closures here: a closure is compiled outside the lanes' target
    /// features, and its vector operations would not inline (each one a
    /// call: this update ran at a third of its speed).
    #[inline(always)]
    pub fn advance_z(&self, power: BwPower, z0: R, dphi: R) -> R {
        // An RK4 step's first stage is where z was taken (Δφ = +0 in every
        // lane): RK4 by h = 0 would return z0 too (z is finite and never
        // −0 in a run that has not diverged).
        let zero = R::splat(0.0);
        if R::all(dphi.eq(zero)) {
            return z0;
        }
        if power == BwPower::TwoEqual {
            return self.advance_z_closed(z0, dphi);
        }
        let zhat = z0.abs().max(self.z_bound);
        let lip = match power {
            BwPower::Two | BwPower::TwoEqual => self.n_beta_gamma * zhat,
            BwPower::One => self.n_beta_gamma,
            BwPower::General => self.n_beta_gamma * zhat.powf(self.n_minus_1),
        };
        let want = dphi.abs() * lip * R::splat(1.0 / Z_STEP_LIP);
        // −γ·sgn(Δφ), the sign of the stroke over the stage.
        let neg_gamma_s = R::select(dphi.lt(zero), self.gamma, self.neg_gamma);
        // Each lane's own count m = min(⌈want⌉, MAX_Z_STEPS), at least 1
        // (NaN, a run already lost: 1, and it stays NaN), formed in the
        // lanes: ⌈q⌉ of 1 < q ≤ MAX_Z_STEPS is q rounded to an integer by
        // adding and taking away 2^52, plus 1 where that fell below q. The
        // common case, one step in every lane, skips it (h = Δφ / 1 = Δφ).
        let one = R::splat(1.0);
        let (h, m) = if R::all(want.le(one)) {
            (dphi, one)
        } else {
            let cap = R::splat(MAX_Z_STEPS as f64);
            let q = R::select(want.gt(cap), cap, want);
            let two52 = R::splat(4_503_599_627_370_496.0);
            let r = (q + two52) - two52;
            let m = R::select(want.gt(one), R::select(r.lt(q), r + one, r), one);
            (dphi / m, m)
        };
        // A block loops to its largest count, the other lanes held (the
        // first step moves every lane).
        let mut z = z0;
        let mut taken = zero;
        loop {
            let next = self.z_rk4_step(power, neg_gamma_s, z, h);
            z = R::select(taken.lt(m), next, z);
            taken = taken + one;
            if R::all(taken.ge(m)) {
                return z;
            }
        }
    }

    /// Z(z0, Δφ) in closed form for n = 2 and β = γ, the exact solution of
    /// dz/dφ over Δφ at the sign of Δφ, in the same time whatever the
    /// stroke rate (no steps in φ). With σ = sgn(Δφ), w = σ·z and
    /// s = |Δφ|, z's equation is dw/ds = A − β·w² − γ·w·|w|:
    /// - w < 0: dw/ds = A (β = γ), so w = w0 + A·s until w reaches 0 at
    ///   s = −w0/A;
    /// - w ≥ 0: the Riccati equation dw/ds = A − (β + γ)·w², whose flow is
    ///   the Möbius map w = (w1 + z_b·T)/(1 + w1·T/z_b), T = tanh(k·s),
    ///   k = √(A·(β + γ)), z_b = √(A/(β + γ)) (the tanh addition theorem
    ///   on w = z_b·tanh(k·s + atanh(w1/z_b)); it holds for w1 > z_b too).
    ///
    /// T = n/d comes unquotiented from [`crate::tanh::tanh_fraction`], so
    /// the update takes one division: w = (w1·d + z_b·n)/(d + (w1/z_b)·n).
    /// A block whose every lane has k·s below the tanh's split skips the exp
    /// branch (the same bits: those lanes take the rational branch anyway).
    /// A lane with Δφ = 0 returns z0; NaN in z0 or Δφ gives NaN.
    #[inline(always)]
    fn advance_z_closed(&self, z0: R, dphi: R) -> R {
        let zero = R::splat(0.0);
        let neg = dphi.lt(zero);
        let s = dphi.abs();
        let w0 = R::select(neg, -z0, z0);
        // The linear stretch's length to w = 0 (> 0 only where w0 < 0);
        // selects, not max: the same bits at ±0 in every ISA.
        let reach = -w0 * self.inv_a;
        let linear = reach.ge(s);
        let w1 = R::select(w0.lt(zero), zero, w0);
        let s2 = s - R::select(reach.gt(zero), reach, zero);
        let s2 = R::select(s2.lt(zero), zero, s2);
        let x = self.k * s2;
        let (n, d) = if crate::tanh::all_rational(x) {
            crate::tanh::tanh_fraction::<R, false>(x)
        } else {
            crate::tanh::tanh_fraction::<R, true>(x)
        };
        let riccati = w1.mul_add(d, self.z_bound * n) / (w1 * self.inv_z_bound).mul_add(n, d);
        let w = R::select(linear, self.a.mul_add(s, w0), riccati);
        let z = R::select(neg, -w, w);
        // Δφ = 0: z0; NaN (a run already lost) stays NaN.
        R::select(dphi.eq(zero), z0, R::select(dphi.eq(dphi), z, dphi))
    }

    /// Spencer et al.'s equations (module documentation): force and
    /// (ẏ, ż, u̇), and the rate ẋ − ẏ.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn eval(&self, power: BwPower, x: R, xd: R, y: R, z: R, u: R, v: R) -> (R, R, R, R, R) {
        let alpha = self.alpha_a + self.alpha_b * u;
        let c1 = self.c1a + self.c1b * u;
        let c0 = self.c0a + self.c0b * u;
        let yd = (alpha * z + c0 * xd + self.k0 * (x - y)) / (c0 + c1);
        let w = xd - yd;
        let (zz, zn) = self.powers(power, z);
        let zd = self.neg_gamma * w.abs() * zz - self.beta * w * zn + self.a * w;
        let ud = self.neg_eta * (u - v);
        (c1 * yd + self.k1 * x, yd, zd, ud, w)
    }
}

/// A damper's constants, one per lane; every lane of one model.
#[derive(Debug, Clone)]
pub struct DamperConsts<R: Real> {
    pub kind: DamperKind,
    /// Lanes whose damper lags its command (tau > 0).
    pub lagged: R::Mask,
    pub inv_tau: R,
    pub cmd_min: R,
    pub cmd_max: R,
    /// Bingham: c0 + beta2, fy0, fy_gain, 1/v_eps (a multiply at every
    /// stage, not a division on the RK4 chain).
    c0_beta2: R,
    fy0: R,
    fy_gain: R,
    inv_v_eps: R,
    /// 1/fy_gain, for the inverse model.
    inv_fy_gain: R,
    /// Bouc–Wen and its parallel viscous part.
    bw: Option<BoucWenConsts<R>>,
    beta2: R,
}

impl<R: Real> DamperConsts<R> {
    pub fn gather<'a>(damper: impl Fn(usize) -> &'a Damper) -> Self {
        let kind = damper(0).kind();
        let bingham = |l: usize| match damper(l).model {
            DamperModel::Bingham {
                c0,
                fy0,
                fy_gain,
                v_eps,
            } => [c0 + damper(l).beta2, fy0, fy_gain, v_eps],
            _ => [0.0, 0.0, 0.0, 1.0],
        };
        let bw = match kind {
            DamperKind::BoucWen(_) => {
                let mut c = BoucWenConsts::gather(|l| match &damper(l).model {
                    DamperModel::BoucWen(bw) => bw,
                    _ => unreachable!("a lane block holds one damper model"),
                });
                c.share_hi = R::from_fn(|l| match &damper(l).model {
                    DamperModel::BoucWen(bw) => bw.share(damper(l).cmd_max),
                    _ => unreachable!("a lane block holds one damper model"),
                });
                Some(c)
            }
            _ => None,
        };
        DamperConsts {
            kind,
            lagged: R::mask_from_fn(|l| damper(l).tau > 0.0),
            inv_tau: R::from_fn(|l| damper(l).inv_tau),
            cmd_min: R::from_fn(|l| damper(l).cmd_min),
            cmd_max: R::from_fn(|l| damper(l).cmd_max),
            c0_beta2: R::from_fn(|l| bingham(l)[0]),
            fy0: R::from_fn(|l| bingham(l)[1]),
            fy_gain: R::from_fn(|l| bingham(l)[2]),
            inv_v_eps: R::from_fn(|l| 1.0 / bingham(l)[3]),
            inv_fy_gain: R::from_fn(|l| 1.0 / bingham(l)[2]),
            bw,
            beta2: R::from_fn(|l| damper(l).beta2),
        }
    }

    /// After an RK4 (sub-)step of the `N` live components to stroke `s2`:
    /// Bouc–Wen's z moves on by the step's Δφ and φ₀ to its end (module
    /// doc); nothing for the other models.
    #[inline(always)]
    pub fn end_substep<const N: usize>(&self, x: &mut [R; N], s2: R) {
        if let (DamperKind::BoucWen(power), Some(bw)) = (self.kind, self.bw.as_ref()) {
            assert!(N == STATE_LEN, "Bouc–Wen needs its internal states");
            let phi = s2 - x[BW_Y];
            x[BW_Z] = bw.advance_z(power, x[BW_Z], phi - x[BW_PHI]);
            x[BW_PHI] = phi;
        }
    }

    /// The command the damper follows now: the lag state, or the held command.
    #[inline(always)]
    pub fn effective_command<const N: usize>(&self, x: &[R; N], cmd: R) -> R {
        if N > LAG {
            R::select(self.lagged, x[LAG], cmd)
        } else {
            cmd
        }
    }

    /// The damper's force at stroke s2 and rate r2, the models' one copy;
    /// writes the derivatives of the lag and of the internal states (those
    /// of the `N` live components) into `dx`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn force_and_deriv<const N: usize>(
        &self,
        s2: R,
        r2: R,
        x: &[R; N],
        cmd: R,
        eff: R,
        dx: &mut [R; N],
    ) -> R {
        self.force_and_deriv_at(s2, r2, x, cmd, eff, None, dx)
    }

    /// Bingham's smoothed yield tanh(r2/v_eps) at stroke rate `r2`: the part
    /// of its force that does not depend on the command (the costly part).
    #[inline(always)]
    pub fn yield_shape(&self, r2: R) -> R {
        (r2 * self.inv_v_eps).tanh()
    }

    /// [`Self::force_and_deriv`], with Bingham's [`Self::yield_shape`] at
    /// this `r2` given when the caller has it already (`shape`: the same
    /// value, so the same bits; the kernel's measurement and the step's
    /// first stage evaluate the mount at one state under two commands).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn force_and_deriv_at<const N: usize>(
        &self,
        s2: R,
        r2: R,
        x: &[R; N],
        cmd: R,
        eff: R,
        shape: Option<R>,
        dx: &mut [R; N],
    ) -> R {
        if N > LAG {
            dx[LAG] = (cmd - x[LAG]) * self.inv_tau;
        }
        match self.kind {
            DamperKind::Viscous => eff * r2,
            DamperKind::Bingham => {
                let shape = match shape {
                    Some(t) => t,
                    None => self.yield_shape(r2),
                };
                self.c0_beta2 * r2 + (self.fy0 + self.fy_gain * eff) * shape
            }
            DamperKind::BoucWen(power) => {
                assert!(N == STATE_LEN, "Bouc–Wen needs its internal states");
                let bw = self.bw.as_ref().expect("Bouc–Wen constants");
                // z at this stage: from z at the sub-step's start over the
                // stage's Δφ (module doc); z and φ₀ are held through the
                // stages and moved on by `end_substep`.
                let phi = s2 - x[BW_Y];
                let z = bw.advance_z(power, x[BW_Z], phi - x[BW_PHI]);
                let (f, yd, _, ud, _) = bw.eval(power, s2, r2, x[BW_Y], z, x[BW_U], eff);
                dx[BW_Y] = yd;
                dx[BW_Z] = R::splat(0.0);
                dx[BW_U] = ud;
                dx[BW_PHI] = R::splat(0.0);
                f + self.beta2 * r2
            }
        }
    }
}

// ------------------------------------------- force tracking: the inverse models

impl<R: Real> DamperConsts<R> {
    /// The command whose force at this instant is `f_d` (force tracking,
    /// rust/model_laws.rs), inside [cmd_min, cmd_max]: at stroke `s2`, rate
    /// `r2` and, for Bouc–Wen, its states `bw` = [y, z, u].
    /// - Bingham: the closed form i = ((f_d − (c0 + β2)·ṡ)/tanh(ṡ/v_eps) − fy0)/fy_gain
    ///   (the lowest current where tanh = 0: no current moves the force),
    ///   with tanh = n/d as the fraction of rust/tanh.rs's two branches, so
    ///   the quotient by tanh is one division, (f_d − (c0 + β2)·ṡ)·d/n.
    /// - Bouc–Wen: α, c0 and c1 are linear in u, so F(u) = f_d is the
    ///   quadratic c1(u)·(α(u)·z + c0(u)·ẋ + k0·(x − y)) = g·(c0(u) + c1(u)),
    ///   g = f_d − k1·x − β2·ẋ; its root in [0, v_max] (else the end whose
    ///   force is nearer) is the filtered voltage u* wanted, and the command
    ///   v = (u* − u·e)/(1 − e), e = `decay` = exp(−η·h), takes u there in
    ///   one sample period h (the filter u̇ = −η·(u − v) solved exactly).
    /// - Viscous: f_d/ṡ (the clip of rust/model_laws.rs does it there).
    #[inline(always)]
    pub fn inverse(&self, f_d: R, s2: R, r2: R, bw: [R; 3], decay: R) -> R {
        let (lo, hi) = (self.cmd_min, self.cmd_max);
        match self.kind {
            DamperKind::Viscous => f_d / r2,
            DamperKind::Bingham => {
                // tanh(x) = ±n/d (odd: the fraction at |x|, the sign on the
                // numerator), so dividing by tanh is multiplying by d and
                // dividing by n: one division, not tanh's and 1/tanh's.
                let x = r2 * self.inv_v_eps;
                let (n, d) = crate::tanh::tanh_fraction::<R, true>(x.abs());
                let g = f_d - self.c0_beta2 * r2;
                let g = R::select(x.lt(R::splat(0.0)), -g, g);
                let i = ((g * d) / n - self.fy0) * self.inv_fy_gain;
                R::select(i.is_finite(), i, lo).clamp_to(lo, hi)
            }
            DamperKind::BoucWen(_) => {
                let c = self.bw.as_ref().expect("Bouc–Wen constants");
                let [y, z, u] = bw;
                let p0 = c.alpha_a * z + c.c0a * r2 + c.k0 * (s2 - y);
                let q0 = c.alpha_b * z + c.c0b * r2;
                let base = c.k1 * s2 + self.beta2 * r2;
                let g = f_d - base;
                let qa = c.c1b * q0;
                let qb = c.c1a * q0 + c.c1b * p0 - g * (c.c0b + c.c1b);
                let qc = c.c1a * p0 - g * (c.c0a + c.c1a);
                let zero = R::splat(0.0);
                let sq = (qb * qb - R::splat(4.0) * qa * qc).max(zero).sqrt();
                let q = R::splat(-0.5) * (qb + R::select(qb.ge(zero), sq, -sq));
                let (r1, r2_) = (q / qa, qc / q);
                // Written out, no closures: a closure is compiled outside the
                // lanes' target features (its intrinsics would not inline).
                // The ends' forces: c1/(c0 + c1) at 0 and at cmd_max are
                // constants (multiplies, not divisions).
                let f_lo = p0.mul_add(c.share_lo, base);
                let f_hi = q0.mul_add(hi, p0).mul_add(c.share_hi, base);
                let nearer_low = (f_lo - f_d).abs().le((f_hi - f_d).abs());
                let end = R::select(nearer_low, zero, hi);
                let in1 = r1.ge(zero) & r1.le(hi);
                let in2 = r2_.ge(zero) & r2_.le(hi);
                let target = R::select(in2, r2_, R::select(in1, r1, end));
                let v = (target - u * decay) / (R::splat(1.0) - decay);
                R::select(v.is_finite(), v, target).clamp_to(lo, hi)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::{OdeSystem, Rk4};
    use crate::metrics::{Status, METRIC_NAMES};
    use crate::model::{Mount, Plant};
    use crate::scenario::Scenario;
    use crate::state::{STATE_LEN, V1, V2};
    use crate::substeps::{prescribed_stroke_substeps, rk4_stable};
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
            prescribed_stroke_substeps(&covered, h).unwrap(),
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
            d.end_substep(&mut x, input(t + h).0);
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

    /// The z update against a plain scalar RK4 in φ whose step count is
    /// written with `f64::ceil` (`(⌈want⌉ as usize).min(MAX_Z_STEPS)`),
    /// bit for bit, at counts just below, at and above integers, past the
    /// cap, at Δφ = 0 and NaN, in 16-lane blocks whose lanes need different
    /// counts (the held lanes) and one lane at a time.
    #[test]
    fn z_update_takes_the_ceiling_count_of_steps_in_phi_in_every_lane() {
        use crate::real::Lanes;
        let bw = BoucWen::spencer1997();
        // The RK4-in-φ update (n = 2 with β ≠ γ; the preset's own class,
        // β = γ, takes the closed form: the next test).
        assert_eq!(BwPower::of(&bw), BwPower::TwoEqual);
        let power = BwPower::Two;
        let lip_of = |z0: f64| bw.n * (bw.beta + bw.gamma) * z0.abs().max(bw.z_bound());
        let reference = |z0: f64, dphi: f64| -> f64 {
            let want = dphi.abs() * lip_of(z0);
            let m = if want > 1.0 {
                (want.ceil() as usize).min(MAX_Z_STEPS)
            } else {
                1
            };
            let h = dphi / m as f64;
            let g = if dphi < 0.0 { bw.gamma } else { -bw.gamma };
            let f = |z: f64| g.mul_add(z * z.abs(), bw.a - bw.beta * (z * z));
            let mut z = z0;
            for _ in 0..m {
                let k1 = f(z);
                let k2 = f((h * 0.5).mul_add(k1, z));
                let k3 = f((h * 0.5).mul_add(k2, z));
                let k4 = f(h.mul_add(k3, z));
                z = (h * (1.0 / 6.0)).mul_add(((k1 + 2.0 * k2) + 2.0 * k3) + k4, z);
            }
            z
        };
        let zb = bw.z_bound();
        let mut cases = vec![(0.3 * zb, 0.0), (-0.5 * zb, f64::NAN), (zb, 1e300)];
        for z0 in [0.0, 0.7 * zb, -zb, 1.5 * zb] {
            for k in [0.25, 1.0, 2.0, 3.0, 7.0, 4095.0, 4096.0, 4097.0, 1e6] {
                let d = k / lip_of(z0);
                for dphi in [d, d.next_up(), d.next_down(), 1.5 * d] {
                    cases.push((z0, dphi));
                    cases.push((z0, -dphi));
                }
            }
        }
        while cases.len() % 16 != 0 {
            cases.push((0.0, 1e-9));
        }
        let c1 = BoucWenConsts::<f64>::gather(|_| &bw);
        let c16 = BoucWenConsts::<Lanes<16>>::gather(|_| &bw);
        for block in cases.chunks(16) {
            let z0 = Lanes::<16>::from_fn(|l| block[l].0);
            let dphi = Lanes::<16>::from_fn(|l| block[l].1);
            let got = c16.advance_z(power, z0, dphi);
            for (l, &(z0, dphi)) in block.iter().enumerate() {
                let want = reference(z0, dphi);
                let one = c1.advance_z(power, z0, dphi);
                assert_eq!(one.to_bits(), want.to_bits(), "z0 {z0}, dphi {dphi}");
                assert_eq!(got.lane(l).to_bits(), want.to_bits(), "lane {l}");
            }
        }
    }

    /// The closed-form update (n = 2, β = γ: the preset) against z's
    /// equation integrated independently (RK4 in φ in 20,000 steps on
    /// dz/dφ = A − β·|z|^n − γ·sgn(Δφ)·z·|z|^(n−1) with powf, as written in
    /// the paper), from inside, at and beyond z's bound, both signs, with
    /// and without a zero crossing, from one φ-step's worth of Δφ to a
    /// thousand; it is more accurate than the RK4-in-φ update at its step
    /// rule. Every lane's bits are its width-1 bits, in blocks of small
    /// steps only (no exp) and mixed with large ones; Δφ = 0 returns z0
    /// and NaN stays NaN.
    #[test]
    fn closed_form_z_update_is_exact_and_the_same_in_every_lane() {
        use crate::real::Lanes;
        let bw = BoucWen::spencer1997();
        assert_eq!(BwPower::of(&bw), BwPower::TwoEqual);
        let zb = bw.z_bound();
        let reference = |z0: f64, dphi: f64| -> f64 {
            let m = 20_000;
            let h = dphi / m as f64;
            let sg = dphi.signum();
            let f = |z: f64| {
                bw.a - bw.beta * z.abs().powf(bw.n) - bw.gamma * sg * z * z.abs().powf(bw.n - 1.0)
            };
            // z carried with a Kahan compensation (20,000 small increments).
            let (mut z, mut c) = (z0, 0.0);
            for _ in 0..m {
                let k1 = f(z);
                let k2 = f(z + 0.5 * h * k1);
                let k3 = f(z + 0.5 * h * k2);
                let k4 = f(z + h * k3);
                let inc = h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4) - c;
                let t = z + inc;
                c = (t - z) - inc;
                z = t;
            }
            z
        };
        let c1 = BoucWenConsts::<f64>::gather(|_| &bw);
        let c16 = BoucWenConsts::<Lanes<16>>::gather(|_| &bw);
        let mut cases = Vec::new();
        for z0 in [0.0, 0.3, -0.3, 0.999, -0.999, 1.0, -1.0, 1.2, -1.2] {
            for d in [1e-9, 1e-7, 3e-6, 1e-5, 1.3e-5, 3e-5, 1e-4, 1e-3, 1e-2] {
                cases.push((z0 * zb, d));
                cases.push((z0 * zb, -d));
            }
        }
        let (mut worst_closed, mut worst_rk4) = (0.0f64, 0.0f64);
        for &(z0, dphi) in &cases {
            let want = reference(z0, dphi);
            let got = c1.advance_z(BwPower::TwoEqual, z0, dphi);
            let rk4 = c1.advance_z(BwPower::Two, z0, dphi);
            let err = (got - want).abs() / zb;
            assert!(
                err < 2e-14,
                "z0 {z0}, dphi {dphi}: {got} vs {want} ({err:e})"
            );
            worst_closed = worst_closed.max(err);
            worst_rk4 = worst_rk4.max((rk4 - want).abs() / zb);
        }
        eprintln!("closed form: worst |Δz|/z_b {worst_closed:e}; RK4 in φ: {worst_rk4:e}");
        assert!(
            worst_closed < worst_rk4 / 1e3,
            "{worst_closed:e} vs {worst_rk4:e}"
        );
        // Lanes: blocks of small steps only (the rational branch alone),
        // then the same lanes beside large steps (both branches).
        let small: Vec<(f64, f64)> = cases
            .iter()
            .copied()
            .filter(|c| c.1.abs() < 1.3e-5)
            .collect();
        for chunk in small.chunks(8) {
            let mut only = chunk.to_vec();
            while only.len() < 16 {
                only.push((0.1 * zb, 2e-6));
            }
            let mut mixed = only.clone();
            for i in 8..16 {
                mixed[i] = (-0.5 * zb, 5e-4 * (i as f64 - 7.5));
            }
            for block in [only, mixed] {
                let z0 = Lanes::<16>::from_fn(|l| block[l].0);
                let dphi = Lanes::<16>::from_fn(|l| block[l].1);
                let got = c16.advance_z(BwPower::TwoEqual, z0, dphi);
                for (l, &(z0, dphi)) in block.iter().enumerate() {
                    let one = c1.advance_z(BwPower::TwoEqual, z0, dphi);
                    assert_eq!(
                        got.lane(l).to_bits(),
                        one.to_bits(),
                        "lane {l}: {z0} {dphi}"
                    );
                }
            }
        }
        let z0 = Lanes::<16>::from_fn(|l| [0.3 * zb, f64::NAN, 0.2 * zb][l % 3]);
        let dphi = Lanes::<16>::from_fn(|l| [0.0, 1e-5, f64::NAN][l % 3]);
        let got = c16.advance_z(BwPower::TwoEqual, z0, dphi);
        for l in 0..16 {
            match l % 3 {
                0 => assert_eq!(got.lane(l), 0.3 * zb),
                _ => assert!(got.lane(l).is_nan(), "lane {l}"),
            }
        }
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
            d.end_substep(&mut x, 0.0);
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
            lagged.end_substep(&mut x, 0.0);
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

    /// Laws of the README's Config, [controller] the controller accepts now; extend here when new ones land.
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
        let viscous = |tau: f64| Damper::viscous(0.0, f64::INFINITY, tau);
        assert_eq!(prescribed_stroke_substeps(&viscous(0.0), 1e-3).unwrap(), 1);
        assert_eq!(prescribed_stroke_substeps(&viscous(1e-3), 1e-3).unwrap(), 1);
        assert!(prescribed_stroke_substeps(&viscous(1e-5), 1e-3).unwrap() > 1);
        // Bouc–Wen: z is not an RK4 state (module doc); what is left is
        // the pre-yield relaxation α·A/(c0 + c1), 1.6e3 1/s at 2.25 V, so
        // dt = 1e-4 and 1e-3 need no sub-steps.
        let whole = |p: &Params| Mount {
            plant: Plant::from_params(p).unwrap(),
            damper: Damper::from_params(p).unwrap(),
            spring: None,
        };
        let d = whole(&mount("bouc-wen"));
        assert_eq!(d.substeps(1e-4).unwrap(), 1);
        assert_eq!(d.substeps(1e-3).unwrap(), 1);
        let s2 = d.substeps(1e-2).unwrap();
        let s1 = d.substeps(1e-1).unwrap();
        assert!(s2 > 1, "{s2}");
        // Proportional to dt (each count is rounded up).
        assert_eq!((s1 as f64 / 10.0).ceil() as usize, s2, "{s1} vs {s2}");
        // Each chosen sub-step is stable; one fewer is not.
        let eigs = d.stiff_spectrum();
        let ok = |h: f64| eigs.iter().all(|l| rk4_stable(*l * (h * STABILITY_SAFETY)));
        assert!(ok(1e-1 / s1 as f64) && !ok(1e-1 / (s1 - 1) as f64));
        // The stroke rate no longer sets the count.
        let fast = whole(&mount("bouc-wen").with("damper.v_ref", 3.0));
        assert_eq!(fast.substeps(1e-1).unwrap(), s1);
        // Too coarse: refused, naming run.dt.
        let err = d.substeps(10.0).unwrap_err();
        assert_eq!(err.key(), "run.dt");
        assert!(err.to_string().contains("at most 1000"), "{err}");
        // Bingham's smoothed yield is stiff near zero rate: a sharp one sub-steps.
        let sharp = mount("bingham").with("damper.v_eps", 1e-5);
        assert!(whole(&sharp).substeps(1e-4).unwrap() > 1);
        assert_eq!(whole(&mount("bingham")).substeps(1e-4).unwrap(), 1);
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
        assert_eq!(sc.substeps, 1);
        let a = sc.run(0);
        let b = Scenario::from_params(&fine, 1).unwrap().run(0);
        assert_eq!(a.status, Status::Ok);
        assert_eq!(b.status, Status::Ok);
        // The coarse run needs no sub-steps now (z is advanced in φ, module
        // doc). 10× the measured relative differences: 1.55e-4, 4.3e-4,
        // 9.1e-6, 2.1e-4, 4.1e-4.
        for (name, tol) in [
            ("z2_rms", 1.55e-3),
            ("v2_rms", 4.3e-3),
            ("stroke2_peak", 9.1e-5),
            ("energy_dissipated", 2.1e-3),
            ("transmissibility", 4.1e-3),
        ] {
            let (x, y) = (metric(&a, name), metric(&b, name));
            assert!((x - y).abs() <= tol * y.abs(), "{name}: {x} vs {y}");
        }
    }
}
