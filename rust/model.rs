//! The two-mass mount of the README's "The model": m1 on element 1 (C1, β1) over the
//! foundation, the protected object m2 on element 2 (C2 + MR damper) over m1.
//! Coordinates point up from static equilibrium; s1 = z1 − z0, s2 = z2 − z1.

use crate::damper::{Damper, DamperConsts};
use crate::error::{Error, Result};
use crate::integrator::OdeSystem;
use crate::params::Params;
use crate::real::Real;
use crate::spring::{MrSpring, SpringConsts};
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

    /// The same plant with element 2's stiffness `c2` (its static compression
    /// recomputed).
    pub fn with_c2(&self, c2: f64) -> Plant {
        Plant::new(
            self.m1,
            self.m2,
            self.c1,
            c2,
            self.beta1,
            self.gravity,
            self.contact,
            self.equations,
        )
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
    /// The force on m2 (README "Forces on the machine").
    pub force: f64,
    /// The MR spring's stiffness command u (ignored without one).
    pub kcmd: f64,
}

/// What the metrics and traces need at one point, beyond the state.
#[derive(Debug, Clone, Copy)]
pub struct Outputs<R: Real = f64> {
    pub a2: R,
    /// Element 1's dynamic force (spring + damper) into the foundation, its
    /// zero-dynamic value C1·δ1 when lifted off.
    pub f1: R,
    /// Element 2's force (spring + damper), zero-dynamic value C2·δ2 when lifted off.
    pub f2: R,
    /// The damper's force (0 when element 2 carries nothing).
    pub damper_force: R,
    /// The command the damper actually follows (after the lag).
    pub effective_cmd: R,
    /// Element 2's stiffness in effect (N/m).
    pub stiffness: R,
    pub lifted: R::Mask,
}

/// Plant plus damper: the ODE the integrator advances.
#[derive(Debug, Clone)]
pub struct Mount {
    pub plant: Plant,
    pub damper: Damper,
    /// Element 2's MR spring (None: the plant's fixed c2).
    pub spring: Option<MrSpring>,
}

impl Mount {
    /// Derivative and the point outputs in one evaluation (the width-1
    /// instance of [`MountConsts::eval`]).
    pub fn eval(&self, x: &State, u: &StageInput, dx: &mut State) -> Outputs {
        let c = MountConsts::<f64>::gather(|_| self);
        let xs: [f64; STATE_LEN] = (*x).into();
        let mut d = [0.0; STATE_LEN];
        let out = c.eval(
            &xs,
            u.z0,
            u.v0,
            u.cmd,
            u.kcmd,
            (u.force != 0.0).then_some(u.force),
            &mut d,
        );
        *dx = State::from(d);
        out
    }
}

/// The plant's constants, one per lane.
#[derive(Debug, Clone, Copy)]
pub struct PlantConsts<R: Real> {
    pub inv_m1: R,
    pub inv_m2: R,
    /// −1/m2: a2 = f2·(−1/m2) is −f2/m2's bits without the sign flip's
    /// operation (and, in the AVX2 lanes, its sign mask's load) per stage.
    pub neg_inv_m2: R,
    pub c1: R,
    pub c2: R,
    pub beta1: R,
    /// Lift-off thresholds; ∞ for a bilateral plant (an infinite preload
    /// never lifts off).
    pub delta1: R,
    pub delta2: R,
    /// The lifted elements' forces C1·δ1, C2·δ2.
    pub f1_off: R,
    pub f2_off: R,
    /// Sign of f2 in m1's equation: +1 Newton, −1 as printed.
    pub sgn2: R,
}

impl<R: Real> PlantConsts<R> {
    pub fn gather<'a>(plant: impl Fn(usize) -> &'a Plant) -> Self {
        let unilateral = |l: usize| plant(l).contact == Contact::Unilateral;
        PlantConsts {
            inv_m1: R::from_fn(|l| plant(l).inv_m1),
            inv_m2: R::from_fn(|l| plant(l).inv_m2),
            neg_inv_m2: R::from_fn(|l| -plant(l).inv_m2),
            c1: R::from_fn(|l| plant(l).c1),
            c2: R::from_fn(|l| plant(l).c2),
            beta1: R::from_fn(|l| plant(l).beta1),
            delta1: R::from_fn(|l| {
                if unilateral(l) {
                    plant(l).delta1
                } else {
                    f64::INFINITY
                }
            }),
            delta2: R::from_fn(|l| {
                if unilateral(l) {
                    plant(l).delta2
                } else {
                    f64::INFINITY
                }
            }),
            f1_off: R::from_fn(|l| plant(l).c1 * plant(l).delta1),
            f2_off: R::from_fn(|l| plant(l).c2 * plant(l).delta2),
            sgn2: R::from_fn(|l| match plant(l).equations {
                Equations::Newton => 1.0,
                Equations::AsPrinted => -1.0,
            }),
        }
    }
}

/// Plant and damper constants of one scenario (R = f64) or a lane block.
#[derive(Debug, Clone)]
pub struct MountConsts<R: Real> {
    pub plant: PlantConsts<R>,
    pub damper: DamperConsts<R>,
    /// Every lane's MR spring, or None (every lane's spring fixed).
    pub spring: Option<SpringConsts<R>>,
}

impl<R: Real> MountConsts<R> {
    /// Lane l's constants from `mount(l)`; every lane's damper must be of
    /// one model (rust/lanes.rs groups blocks so).
    pub fn gather<'a>(mount: impl Fn(usize) -> &'a Mount) -> Self {
        let mut plant = PlantConsts::gather(|l| &mount(l).plant);
        let spring = mount(0).spring.as_ref().map(|_| {
            let spring = |l: usize| {
                mount(l)
                    .spring
                    .as_ref()
                    .expect("a lane block's springs are all MR or all fixed")
            };
            // Element 2 lifts off at the spring's unstretched length, where
            // its force is m2·g.
            plant.delta2 = R::from_fn(|l| {
                if mount(l).plant.contact == Contact::Unilateral {
                    spring(l).delta_free
                } else {
                    f64::INFINITY
                }
            });
            plant.f2_off = R::from_fn(|l| mount(l).plant.m2 * mount(l).plant.gravity);
            SpringConsts::gather(spring)
        });
        MountConsts {
            plant,
            damper: DamperConsts::gather(|l| &mount(l).damper),
            spring,
        }
    }

    /// The mount's derivative and point outputs: the model's one copy of
    /// its forces. `N` state components are live (4: positions and
    /// velocities, 5: and the lag, [`STATE_LEN`]: and Bouc–Wen's states);
    /// `force`: the force on m2, None for a mount without one (kept apart
    /// so such a mount computes exactly the operations it always did).
    #[inline(always)]
    pub fn eval<const N: usize>(
        &self,
        x: &[R; N],
        z0: R,
        v0: R,
        cmd: R,
        kcmd: R,
        force: Option<R>,
        dx: &mut [R; N],
    ) -> Outputs<R> {
        self.eval_in::<N, true>(x, z0, v0, cmd, kcmd, force, dx)
    }

    /// [`Self::eval`]; `SPRING` = false: the caller knows no lane has an MR
    /// spring (the lane kernel's commonest blocks are compiled without the
    /// spring's path).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn eval_in<const N: usize, const SPRING: bool>(
        &self,
        x: &[R; N],
        z0: R,
        v0: R,
        cmd: R,
        kcmd: R,
        force: Option<R>,
        dx: &mut [R; N],
    ) -> Outputs<R> {
        self.eval_in_at::<N, SPRING>(x, z0, v0, cmd, kcmd, force, None, dx)
    }

    /// [`Self::eval_in`] with the damper's [`DamperConsts::yield_shape`] at
    /// this state given (`shape`, Bingham: the same value, so the same
    /// bits), for a second evaluation at one state under another command.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn eval_in_at<const N: usize, const SPRING: bool>(
        &self,
        x: &[R; N],
        z0: R,
        v0: R,
        cmd: R,
        kcmd: R,
        force: Option<R>,
        shape: Option<R>,
        dx: &mut [R; N],
    ) -> Outputs<R> {
        let p = &self.plant;
        let s1 = x[Z1] - z0;
        let r1 = x[V1] - v0;
        let s2 = x[Z2] - x[Z1];
        let r2 = x[V2] - x[V1];
        let lifted1 = s1.gt(p.delta1);
        let f1 = R::select(lifted1, p.f1_off, p.beta1.mul_add(r1, p.c1 * s1));
        let effective_cmd = self.damper.effective_command(x, cmd);
        let fd = self
            .damper
            .force_and_deriv_at::<N>(s2, r2, x, cmd, effective_cmd, shape, dx);
        let lifted2 = s2.gt(p.delta2);
        let spring = if SPRING { self.spring.as_ref() } else { None };
        let (stiffness, spring_force) = match spring {
            None => (p.c2, p.c2.mul_add(s2, fd)),
            Some(sp) => {
                let c2 = sp.stiffness(x, kcmd, dx);
                (c2, sp.force(c2, s2) + fd)
            }
        };
        let f2 = R::select(lifted2, p.f2_off, spring_force);
        let damper_force = R::select(lifted2, R::splat(0.0), fd);
        // (f2 − f1) or (−f2 − f1), each rounded once, as one fused op.
        let a1 = p.sgn2.mul_add(f2, -f1) * p.inv_m1;
        let a2 = match force {
            None => f2 * p.neg_inv_m2,
            Some(fm) => (fm - f2) * p.inv_m2,
        };
        dx[Z1] = x[V1];
        dx[V1] = a1;
        dx[Z2] = x[V2];
        dx[V2] = a2;
        Outputs {
            a2,
            f1,
            f2,
            damper_force,
            effective_cmd,
            stiffness,
            lifted: lifted1 | lifted2,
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
