//! The two-mass mount of SPEC §1: m1 on element 1 (C1, β1) over the
//! foundation, the protected object m2 on element 2 (C2 + MR damper) over m1.
//! Coordinates point up from static equilibrium; s1 = z1 − z0, s2 = z2 − z1.

use crate::damper::Damper;
use crate::error::{Error, Result};
use crate::integrator::OdeSystem;
use crate::params::Params;
pub use crate::state::{State, DAMPER0, LAG, STATE_LEN, V1, V2, Z1, Z2};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    /// An element pushes only while compressed past its static preload.
    Unilateral,
    /// Both elements always connected (linear model, bolted mount).
    Bilateral,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Equations {
    /// m1·z̈1 = f2 − f1 (Newton's third law).
    Newton,
    /// The study's printed system: m1·z̈1 = −f2 − f1. Not conservative.
    AsPrinted,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    pub m1: f64,
    pub m2: f64,
    pub c1: f64,
    pub c2: f64,
    pub beta1: f64,
    pub gravity: f64,
    pub contact: Contact,
    pub equations: Equations,
    /// Static compressions δ1 = (m1+m2)g/C1, δ2 = m2 g/C2.
    pub delta1: f64,
    pub delta2: f64,
    inv_m1: f64,
    inv_m2: f64,
}

impl Plant {
    pub fn from_params(p: &Params) -> Result<Self> {
        let m1 = p.get("plant.m1")?;
        let m2 = p.get("plant.m2")?;
        let c1 = p.get("plant.c1")?;
        let c2 = p.get("plant.c2")?;
        let beta1 = p.get("plant.beta1")?;
        let gravity = p.get("plant.gravity")?;
        let contact = match p.pick("plant.contact")? {
            "unilateral" => Contact::Unilateral,
            _ => Contact::Bilateral,
        };
        let equations = match p.pick("plant.equations")? {
            "newton" => Equations::Newton,
            _ => Equations::AsPrinted,
        };
        Ok(Self::new(
            m1, m2, c1, c2, beta1, gravity, contact, equations,
        ))
    }

    #[allow(clippy::too_many_arguments)]
    pub fn new(
        m1: f64,
        m2: f64,
        c1: f64,
        c2: f64,
        beta1: f64,
        gravity: f64,
        contact: Contact,
        equations: Equations,
    ) -> Self {
        Plant {
            m1,
            m2,
            c1,
            c2,
            beta1,
            gravity,
            contact,
            equations,
            delta1: (m1 + m2) * gravity / c1,
            delta2: m2 * gravity / c2,
            inv_m1: 1.0 / m1,
            inv_m2: 1.0 / m2,
        }
    }

    /// Undamped natural frequencies (rad/s) of the bilateral model, ascending.
    pub fn natural_frequencies(&self) -> (f64, f64) {
        // det(K − ω²M) = 0 for M = diag(m1, m2), K = [[c1+c2, −c2], [−c2, c2]].
        let a = self.m1 * self.m2;
        let b = -(self.m1 * self.c2 + self.m2 * (self.c1 + self.c2));
        let c = self.c1 * self.c2;
        let disc = (b * b - 4.0 * a * c).max(0.0).sqrt();
        let hi = (-b + disc) / (2.0 * a);
        // Vieta (lo·hi = c/a) rather than (−b − disc)/2a, which cancels
        // catastrophically for widely separated modes.
        let lo = c / (a * hi);
        (lo.sqrt(), hi.sqrt())
    }

    /// Refuse an RK4 step beyond the stability limit of the stiffest mode.
    pub fn check_step(&self, dt: f64) -> Result<()> {
        let (_, w) = self.natural_frequencies();
        if dt * w > RK4_STABILITY_LIMIT {
            return Err(Error::config(
                "run.dt",
                format!(
                    "dt = {dt} s is beyond RK4's stability limit for the plant's highest \
                     natural frequency omega_max = {w:.6e} rad/s ({:.6e} Hz): the rule is \
                     dt * omega_max <= {RK4_STABILITY_LIMIT}, i.e. dt <= {:.6e} s",
                    w / std::f64::consts::TAU,
                    RK4_STABILITY_LIMIT / w
                ),
            ));
        }
        Ok(())
    }

    /// Element 1's force and whether it has lifted off.
    #[inline(always)]
    pub fn element1(&self, s1: f64, r1: f64) -> (f64, bool) {
        let lifted = self.contact == Contact::Unilateral && s1 > self.delta1;
        if lifted {
            (self.c1 * self.delta1, true)
        } else {
            (self.beta1.mul_add(r1, self.c1 * s1), false)
        }
    }

    /// Whether element 2 has lifted off at extension s2.
    #[inline(always)]
    pub fn element2_lifted(&self, s2: f64) -> bool {
        self.contact == Contact::Unilateral && s2 > self.delta2
    }

    /// Accelerations of m1 and m2 from the element forces.
    #[inline(always)]
    pub fn accelerations(&self, f1: f64, f2: f64) -> (f64, f64) {
        let a1 = match self.equations {
            Equations::Newton => (f2 - f1) * self.inv_m1,
            Equations::AsPrinted => (-f2 - f1) * self.inv_m1,
        };
        (a1, -f2 * self.inv_m2)
    }

    /// Mechanical energy of the bilateral model relative to equilibrium
    /// (kinetic plus elastic) with the foundation at z0.
    pub fn energy(&self, x: &State, z0: f64) -> f64 {
        let s1 = x[Z1] - z0;
        let s2 = x[Z2] - x[Z1];
        0.5 * self.m1 * x[V1] * x[V1]
            + 0.5 * self.m2 * x[V2] * x[V2]
            + 0.5 * self.c1 * s1 * s1
            + 0.5 * self.c2 * s2 * s2
    }
}

/// RK4 is stable for |λ·dt| up to ≈ 2.785 on the negative real axis and
/// 2√2 on the imaginary axis; the smaller bound is the documented rule.
pub const RK4_STABILITY_LIMIT: f64 = 2.785;

/// Inputs held over an RK4 stage: base motion at the stage time and the
/// damper command (zero-order hold over the whole step).
#[derive(Debug, Clone, Copy, Default)]
pub struct StageInput {
    pub z0: f64,
    pub v0: f64,
    pub cmd: f64,
}

/// What the metrics and traces need at one point, beyond the state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs {
    pub a2: f64,
    /// Element 2's force (spring + damper), zero-dynamic value C2·δ2 when lifted off.
    pub f2: f64,
    /// The damper's force (0 when element 2 carries nothing).
    pub damper_force: f64,
    /// The command the damper actually follows (after the lag).
    pub effective_cmd: f64,
    pub lifted: bool,
}

/// Plant plus damper: the ODE the integrator advances.
#[derive(Debug, Clone)]
pub struct Mount {
    pub plant: Plant,
    pub damper: Damper,
}

impl Mount {
    /// Derivative and the point outputs in one evaluation.
    #[inline(always)]
    pub fn eval(&self, x: &State, u: &StageInput, dx: &mut State) -> Outputs {
        let s1 = x[Z1] - u.z0;
        let r1 = x[V1] - u.v0;
        let s2 = x[Z2] - x[Z1];
        let r2 = x[V2] - x[V1];
        let (f1, lifted1) = self.plant.element1(s1, r1);
        let effective_cmd = self.damper.effective_command(x, u.cmd);
        let fd = self
            .damper
            .force_and_deriv(s2, r2, x, u.cmd, effective_cmd, dx);
        let lifted2 = self.plant.element2_lifted(s2);
        let (f2, damper_force) = if lifted2 {
            (self.plant.c2 * self.plant.delta2, 0.0)
        } else {
            (self.plant.c2.mul_add(s2, fd), fd)
        };
        let (a1, a2) = self.plant.accelerations(f1, f2);
        dx[Z1] = x[V1];
        dx[V1] = a1;
        dx[Z2] = x[V2];
        dx[V2] = a2;
        Outputs {
            a2,
            f2,
            damper_force,
            effective_cmd,
            lifted: lifted1 || lifted2,
        }
    }
}

impl OdeSystem<STATE_LEN> for Mount {
    type Input = StageInput;
    #[inline(always)]
    fn rhs(&self, x: &State, u: &StageInput, dx: &mut State) {
        self.eval(x, u, dx);
    }
}
