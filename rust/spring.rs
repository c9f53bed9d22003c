//! The MR spring: element 2's controllable stiffness (README "The MR spring").
//!
//! `damper.model = "mr-spring"` (the spring with only the passive `beta2`
//! beside it) or `damper.spring = "mr"` (beside any damper model) makes
//! element 2's stiffness follow a command u ∈ [0, 1]:
//!
//! ```text
//! C2(u) = k_min + (k_max − k_min)·u,     u̇_k = (u − u_k)/tau_k  (tau_k = 0: u_k = u)
//! f_el  = C2(u_k)·(s2 − δ_free) + m2·g   (δ_free = m2·g / C2(u_0): the unstretched length)
//! ```
//!
//! The elastic force is measured from the spring's unstretched length, which
//! a change of stiffness does not move: at s2 = 0 (the static equilibrium at
//! the initial command u_0) it carries m2·g, and a stiffness change does work
//! ½·Ċ2·(s2 − δ_free)² on the spring and nothing else. Measured from the
//! static load instead (C2(t)·s2), switching would move the unstretched
//! length with the stiffness and create or destroy energy.
//!
//! The stiffness command comes from `controller.stiffness_law`, sampled with
//! the damper's law (same schedule and delay), so damping and stiffness are
//! commanded at once: `"passive"` holds `stiffness_command`; `"switched"`
//! commands k_max while s2·ṡ2 > 0 (the spring being stretched away from
//! equilibrium) and k_min otherwise; `"frequency-tuned"` commands the
//! stiffest C2 that keeps the mount's lower natural frequency at or below
//! f_exc/√2 (the start of the isolation region), f_exc from
//! `controller.excitation_hz`, the `[force]`'s (instantaneous) frequency, or the
//! disturbance's.

use crate::controller::Measurement;
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
use crate::force::Force;
use crate::model::Plant;
use crate::params::Params;
use crate::real::Real;
use crate::state::K_LAG;

/// How the stiffness command is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StiffnessLaw {
    /// A held command u.
    Passive(f64),
    /// k_max while s2·ṡ2 > 0, else k_min.
    Switched,
    /// The stiffest C2 with the lower natural frequency ≤ f_exc/√2.
    FrequencyTuned,
}

/// Where the frequency-tuned law reads the excitation frequency.
#[derive(Debug, Clone, PartialEq)]
pub enum Excitation {
    Constant(f64),
    /// The disturbance's frequency (harmonic) or instantaneous frequency (chirp).
    Disturbance,
    /// The `[force]`'s frequency: a harmonic force's, or an unbalance's
    /// speed at the moment (the machine's own tachometer).
    Force,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MrSpring {
    pub k_min: f64,
    pub k_max: f64,
    /// First-order lag of the stiffness behind its command (s).
    pub tau_k: f64,
    inv_tau_k: f64,
    /// Static compression at the initial command, m2·g/C2(u_0) (m): the
    /// unstretched length above the origin.
    pub delta_free: f64,
    /// m2·g (N), the force at the unstretched length's offset.
    weight: f64,
    pub law: StiffnessLaw,
    pub excitation: Excitation,
    /// The plant's (m1, m2, c1), for the frequency-tuned law.
    m1: f64,
    m2: f64,
    c1: f64,
}

const SPRING_KEYS: [&str; 3] = ["damper.k_min", "damper.k_max", "damper.tau_k"];
const LAW_KEYS: [&str; 3] = [
    "controller.stiffness_law",
    "controller.stiffness_command",
    "controller.excitation_hz",
];

impl MrSpring {
    /// The MR spring the parameters ask for, or None (element 2's spring is
    /// the plant's fixed c2). `m1, m2, c1, gravity` from the plant.
    pub fn from_params(
        p: &Params,
        plant: &Plant,
        disturbance: &Disturbance,
        force: &Force,
    ) -> Result<Option<Self>> {
        let (m1, m2, c1, gravity) = (plant.m1, plant.m2, plant.c1, plant.gravity);
        let model = p.pick("damper.model")?;
        let on = model == "mr-spring"
            || match p.opt("damper.spring") {
                None | Some("fixed") => false,
                Some("mr") => true,
                Some(other) => {
                    return Err(Error::config(
                        "damper.spring",
                        format!("must be \"fixed\" or \"mr\", got {other:?}"),
                    ))
                }
            };
        if !on {
            if let Some(k) = SPRING_KEYS.iter().chain(LAW_KEYS.iter()).find(|k| p.has(k)) {
                return Err(Error::config(
                    *k,
                    "applies only to an MR spring (damper.model = \"mr-spring\" or damper.spring = \"mr\")",
                ));
            }
            return Ok(None);
        }
        let c2 = p.get("plant.c2")?;
        let k_min = p.get_or("damper.k_min", c2)?;
        let k_max = p.get_or("damper.k_max", c2)?;
        if k_min > k_max {
            return Err(Error::config(
                "damper.k_min",
                format!("must be <= damper.k_max, got {k_min} > {k_max}"),
            ));
        }
        let tau_k = p.get_or("damper.tau_k", 0.0)?;
        let law = match p.opt("controller.stiffness_law").unwrap_or("passive") {
            "passive" => StiffnessLaw::Passive(p.get_or("controller.stiffness_command", 0.0)?),
            "switched" => StiffnessLaw::Switched,
            "frequency-tuned" => StiffnessLaw::FrequencyTuned,
            other => {
                return Err(Error::config(
                    "controller.stiffness_law",
                    format!(
                        "must be \"passive\", \"switched\" or \"frequency-tuned\", got {other:?}"
                    ),
                ))
            }
        };
        if !matches!(law, StiffnessLaw::Passive(_)) && p.has("controller.stiffness_command") {
            return Err(Error::config(
                "controller.stiffness_command",
                "applies only to controller.stiffness_law = \"passive\"",
            ));
        }
        let excitation = match p.get_opt("controller.excitation_hz")? {
            Some(f) => Excitation::Constant(f),
            None if force.frequency_at(0.0).is_some() => Excitation::Force,
            None => Excitation::Disturbance,
        };
        if law == StiffnessLaw::FrequencyTuned
            && excitation == Excitation::Disturbance
            && disturbance.frequency_at(0.0).is_none()
        {
            return Err(Error::config(
                "controller.excitation_hz",
                "required by stiffness_law = \"frequency-tuned\" unless the force is \
                 harmonic or an unbalance, or the disturbance harmonic or a chirp (the kinds \
                 with a frequency to read)",
            ));
        }
        if law != StiffnessLaw::FrequencyTuned && p.has("controller.excitation_hz") {
            return Err(Error::config(
                "controller.excitation_hz",
                "applies only to controller.stiffness_law = \"frequency-tuned\"",
            ));
        }
        let mut spring = MrSpring {
            k_min,
            k_max,
            tau_k,
            inv_tau_k: if tau_k > 0.0 { 1.0 / tau_k } else { 0.0 },
            delta_free: 0.0,
            weight: m2 * gravity,
            law,
            excitation,
            m1,
            m2,
            c1,
        };
        // The origin is the static equilibrium under the law's first
        // command, taken at rest (s2 = ṡ2 = 0) at t = 0, so a run starts
        // at rest there.
        let u0 = SpringConsts::<f64>::gather(|_| &spring).sample(
            &Measurement::default(),
            spring.excitation_hz(disturbance, force, 0.0),
        );
        spring.delta_free = m2 * gravity / (k_max - k_min).mul_add(u0, k_min);
        Ok(Some(spring))
    }

    /// The excitation frequency (Hz) the frequency-tuned law reads at t.
    pub fn excitation_hz(&self, disturbance: &Disturbance, force: &Force, t: f64) -> f64 {
        match &self.excitation {
            Excitation::Constant(f) => *f,
            Excitation::Disturbance => disturbance.frequency_at(t).unwrap_or(f64::NAN),
            Excitation::Force => force.frequency_at(t).unwrap_or(f64::NAN),
        }
    }

    /// Whether the stiffness lags its command (a state component).
    pub fn lagged(&self) -> bool {
        self.tau_k > 0.0
    }
}

/// What a lane block's springs share (rust/lanes.rs groups blocks by it):
/// none, or an MR spring, lagged or not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SpringKind {
    Fixed,
    Mr { lagged: bool },
}

pub fn kind(s: Option<&MrSpring>) -> SpringKind {
    match s {
        None => SpringKind::Fixed,
        Some(s) => SpringKind::Mr { lagged: s.lagged() },
    }
}

/// An MR spring's constants, one per lane.
#[derive(Debug, Clone, Copy)]
pub struct SpringConsts<R: Real> {
    pub lagged: bool,
    k_min: R,
    k_span: R,
    inv_tau_k: R,
    delta_free: R,
    weight: R,
    /// Law masks and the passive command.
    passive: R::Mask,
    switched: R::Mask,
    command: R,
    pub any_tuned: bool,
    /// Frequency-tuned: m1, m2, c1 and 1/(k_max − k_min) (0 if equal).
    m1: R,
    m2: R,
    c1: R,
    inv_span: R,
}

impl<R: Real> SpringConsts<R> {
    /// Lane l's spring; every lane must have one (and one lag kind).
    pub fn gather<'a>(spring: impl Fn(usize) -> &'a MrSpring) -> Self {
        let law = |l: usize| spring(l).law;
        SpringConsts {
            lagged: spring(0).lagged(),
            k_min: R::from_fn(|l| spring(l).k_min),
            k_span: R::from_fn(|l| spring(l).k_max - spring(l).k_min),
            inv_tau_k: R::from_fn(|l| spring(l).inv_tau_k),
            delta_free: R::from_fn(|l| spring(l).delta_free),
            weight: R::from_fn(|l| spring(l).weight),
            passive: R::mask_from_fn(|l| matches!(law(l), StiffnessLaw::Passive(_))),
            switched: R::mask_from_fn(|l| law(l) == StiffnessLaw::Switched),
            command: R::from_fn(|l| match law(l) {
                StiffnessLaw::Passive(u) => u,
                _ => 0.0,
            }),
            any_tuned: (0..R::WIDTH).any(|l| law(l) == StiffnessLaw::FrequencyTuned),
            m1: R::from_fn(|l| spring(l).m1),
            m2: R::from_fn(|l| spring(l).m2),
            c1: R::from_fn(|l| spring(l).c1),
            inv_span: R::from_fn(|l| {
                let span = spring(l).k_max - spring(l).k_min;
                if span > 0.0 {
                    1.0 / span
                } else {
                    0.0
                }
            }),
        }
    }

    /// The stiffness command u ∈ [0, 1] of every lane's law on the (delayed)
    /// measurement `m`; `f_exc`: the excitation frequency (Hz) the
    /// frequency-tuned lanes read.
    #[inline(always)]
    pub fn sample(&self, m: &Measurement<R>, f_exc: R) -> R {
        let zero = R::splat(0.0);
        let one = R::splat(1.0);
        let s2 = m.z2 - m.z1;
        let r2 = m.v2 - m.v1;
        let switched = R::select((s2 * r2).gt(zero), one, zero);
        let tuned = if self.any_tuned {
            // The lower natural frequency of the two-mass mount equals ω
            // where det(K − ω²M) = 0, linear in C2:
            // C2* = ω²·m2·(c1 − ω²·m1) / (c1 − ω²·(m1 + m2)). For
            // ω² ≥ c1/(m1 + m2) every C2 keeps the mode below ω.
            let w = f_exc * R::splat(std::f64::consts::TAU / std::f64::consts::SQRT_2);
            let w2 = w * w;
            let den = self.c1 - w2 * (self.m1 + self.m2);
            let c2 = w2 * self.m2 * (self.c1 - w2 * self.m1) / den;
            let u = ((c2 - self.k_min) * self.inv_span).clamp(0.0, 1.0);
            // NaN (no frequency) commands the softest spring.
            let u = R::select(u.is_finite(), u, zero);
            R::select(den.gt(zero), u, one)
        } else {
            zero
        };
        R::select(
            self.passive,
            self.command,
            R::select(self.switched, switched, tuned),
        )
    }

    /// The stiffness in effect (N/m) and, when lagged, the lag's derivative.
    #[inline(always)]
    pub fn stiffness<const N: usize>(&self, x: &[R; N], kcmd: R, dx: &mut [R; N]) -> R {
        let u = if self.lagged && N > K_LAG {
            dx[K_LAG] = (kcmd - x[K_LAG]) * self.inv_tau_k;
            x[K_LAG]
        } else {
            kcmd
        };
        self.k_span.mul_add(u, self.k_min)
    }

    /// The elastic force from the unstretched length (module doc).
    #[inline(always)]
    pub fn force(&self, c2: R, s2: R) -> R {
        c2.mul_add(s2 - self.delta_free, self.weight)
    }

    /// The stiffness fraction in effect (the lag state or the command).
    #[inline(always)]
    pub fn effective<const N: usize>(&self, x: &[R; N], kcmd: R) -> R {
        if self.lagged && N > K_LAG {
            x[K_LAG]
        } else {
            kcmd
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Mount, StageInput};
    use crate::scenario::Scenario;
    use crate::state::{State, STATE_LEN, V1, V2, Z1, Z2};
    use std::f64::consts::TAU;

    /// The mount's state plus three energy integrals (base work, stiffness
    /// actuator work, dissipation), advanced by one RK4 by hand.
    const AUG: usize = STATE_LEN + 3;

    struct Rig<'a> {
        mount: &'a Mount,
        spring: &'a MrSpring,
        beta2: f64,
        amp: f64,
        w: f64,
    }

    impl Rig<'_> {
        fn base(&self, t: f64) -> (f64, f64) {
            (
                self.amp * (self.w * t).sin(),
                self.amp * self.w * (self.w * t).cos(),
            )
        }

        /// Element 2's stiffness at stiffness fraction u (written here from
        /// the README's C2(u), not taken from the code).
        fn c2(&self, u: f64) -> f64 {
            self.spring.k_min + (self.spring.k_max - self.spring.k_min) * u
        }

        fn rhs(&self, y: &[f64; AUG], t: f64, kcmd: f64, dy: &mut [f64; AUG]) {
            let (z0, v0) = self.base(t);
            let x = State::from_column_slice(&y[..STATE_LEN]);
            let mut dx = State::zeros();
            let u = StageInput {
                z0,
                v0,
                cmd: self.beta2,
                kcmd,
                force: 0.0,
            };
            self.mount.eval(&x, &u, &mut dx);
            dy[..STATE_LEN].copy_from_slice(dx.as_slice());
            let pl = &self.mount.plant;
            let (s1, r1) = (x[Z1] - z0, x[V1] - v0);
            let (s2, r2) = (x[Z2] - x[Z1], x[V2] - x[V1]);
            // Element 1 pushes the foundation with c1·(s1 − δ1) + β1·r1.
            dy[STATE_LEN] = -(pl.c1 * (s1 - pl.delta1) + pl.beta1 * r1) * v0;
            // The stiffness actuator's work ½·Ċ2·ℓ², ℓ from the unstretched length.
            let dc2 = (self.spring.k_max - self.spring.k_min) * (kcmd - x[K_LAG])
                / self.spring.tau_k.max(f64::MIN_POSITIVE);
            let l2 = s2 - self.spring.delta_free;
            dy[STATE_LEN + 1] = if self.spring.tau_k > 0.0 {
                0.5 * dc2 * l2 * l2
            } else {
                0.0
            };
            dy[STATE_LEN + 2] = self.beta2 * r2 * r2 + pl.beta1 * r1 * r1;
        }

        /// Kinetic + elastic (from unstretched lengths) + gravity potential.
        fn energy(&self, y: &[f64; AUG], t: f64, u: f64) -> f64 {
            let pl = &self.mount.plant;
            let (z0, _) = self.base(t);
            let l1 = y[Z1] - z0 - pl.delta1;
            let l2 = y[Z2] - y[Z1] - self.spring.delta_free;
            0.5 * pl.m1 * y[V1] * y[V1]
                + 0.5 * pl.m2 * y[V2] * y[V2]
                + 0.5 * pl.c1 * l1 * l1
                + 0.5 * self.c2(u) * l2 * l2
                + pl.gravity * (pl.m1 * y[Z1] + pl.m2 * y[Z2])
        }
    }

    /// (|imbalance| / energy turnover, switches) of a run of the switched
    /// law until 100 stiffness switches.
    fn balance(tau_k: f64) -> (f64, usize) {
        let p = Params::reference_plant()
            .with("run.t_end", 10.0)
            .with("run.dt", 1e-4)
            .with_opt("plant.contact", "bilateral")
            .with("plant.beta1", 150.0)
            .with_opt("damper.model", "mr-spring")
            .with("damper.beta2", 400.0)
            .with("damper.k_min", 2e4)
            .with("damper.k_max", 8e4)
            .with("damper.tau_k", tau_k)
            .with_opt("controller.stiffness_law", "switched")
            .with("disturbance.amplitude", 2e-3)
            .with("disturbance.freq_hz", 6.0);
        let sc = Scenario::from_params(&p, 0).unwrap();
        let spring = sc.mount.spring.clone().unwrap();
        let law = SpringConsts::<f64>::gather(|_| &spring);
        let rig = Rig {
            mount: &sc.mount,
            spring: &spring,
            beta2: 400.0,
            amp: 2e-3,
            w: TAU * 6.0,
        };
        let h = 1e-4;
        let mut y = [0.0; AUG];
        let (mut kcmd, mut switches, mut t) = (0.0, 0, 0.0);
        let (mut k1, mut k2, mut k3, mut k4) = ([0.0; AUG], [0.0; AUG], [0.0; AUG], [0.0; AUG]);
        let u_of = |y: &[f64; AUG], kcmd: f64| if tau_k > 0.0 { y[K_LAG] } else { kcmd };
        let e0 = rig.energy(&y, 0.0, 0.0);
        let mut jumps = 0.0;
        while switches < 100 {
            let m = Measurement {
                z1: y[Z1],
                v1: y[V1],
                z2: y[Z2],
                v2: y[V2],
                ..Default::default()
            };
            let new = law.sample(&m, 0.0);
            if new != kcmd {
                switches += 1;
                if tau_k == 0.0 {
                    // A jump of C2 at fixed stretch: ½·ΔC2·ℓ² of actuator work.
                    let l2 = y[Z2] - y[Z1] - spring.delta_free;
                    jumps += 0.5 * (rig.c2(new) - rig.c2(kcmd)) * l2 * l2;
                }
                kcmd = new;
            }
            rig.rhs(&y, t, kcmd, &mut k1);
            let mut tmp = y;
            for i in 0..AUG {
                tmp[i] = y[i] + 0.5 * h * k1[i];
            }
            rig.rhs(&tmp, t + 0.5 * h, kcmd, &mut k2);
            for i in 0..AUG {
                tmp[i] = y[i] + 0.5 * h * k2[i];
            }
            rig.rhs(&tmp, t + 0.5 * h, kcmd, &mut k3);
            for i in 0..AUG {
                tmp[i] = y[i] + h * k3[i];
            }
            rig.rhs(&tmp, t + h, kcmd, &mut k4);
            for i in 0..AUG {
                y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            t += h;
            assert!(t < 10.0, "only {switches} switches");
        }
        let de = rig.energy(&y, t, u_of(&y, kcmd)) - e0;
        let (base, actuator, dissipated) =
            (y[STATE_LEN], y[STATE_LEN + 1] + jumps, y[STATE_LEN + 2]);
        let turnover = base.abs() + actuator.abs() + dissipated;
        assert!(
            actuator.abs() > 1e-3 * turnover,
            "the switches must do work: {actuator}"
        );
        (
            (base + actuator - dissipated - de).abs() / turnover,
            switches,
        )
    }

    #[test]
    fn energy_balance_over_100_stiffness_switches() {
        // Input work (base + stiffness actuator) = dissipation + change in
        // stored energy, with the elastic energy from the unstretched length.
        // Measured: 1.14e-9 (tau_k = 0), 7.6e-9 (2 ms): RK4's error at
        // dt = 1e-4 s (the contract asks for 1e-6).
        for (tau_k, tol) in [(0.0, 1.2e-8), (2e-3, 8e-8)] {
            let (err, switches) = balance(tau_k);
            assert!(switches >= 100);
            assert!(err < tol, "tau_k = {tau_k}: relative imbalance {err}");
        }
    }

    #[test]
    fn frequency_tuned_law_puts_the_lower_mode_at_the_excitation_over_sqrt2() {
        let base = Params::reference_plant()
            .with_opt("damper.model", "mr-spring")
            .with("damper.k_min", 1e4)
            .with("damper.k_max", 1e6)
            .with_opt("controller.stiffness_law", "frequency-tuned");
        let sc = Scenario::from_params(&base, 0).unwrap();
        let sp = sc.mount.spring.clone().unwrap();
        let law = SpringConsts::<f64>::gather(|_| &sp);
        let rest = Measurement::default();
        for f in [2.0, 4.0, 8.0] {
            let u = law.sample(&rest, f);
            assert!(u > 0.0 && u < 1.0, "{f} Hz: {u}");
            let c2 = sp.k_min + (sp.k_max - sp.k_min) * u;
            // The plant's own (quadratic-formula) natural frequencies.
            let (lo, _) = sc.mount.plant.with_c2(c2).natural_frequencies();
            let want = TAU * f / std::f64::consts::SQRT_2;
            // Measured: 2e-16.
            assert!((lo / want - 1.0).abs() < 1e-12, "{f} Hz: {lo} vs {want}");
        }
        // Too low an excitation for even k_min: the softest spring; so high
        // that no C2 reaches it (beyond sqrt(c1/(m1+m2))): the stiffest.
        assert_eq!(law.sample(&rest, 0.5), 0.0);
        assert_eq!(law.sample(&rest, 400.0), 1.0);
        // The excitation comes from the disturbance (15 Hz here): the first
        // command's equilibrium is the origin.
        let u0 = law.sample(&rest, 15.0);
        let c0 = sp.k_min + (sp.k_max - sp.k_min) * u0;
        assert!((sp.delta_free - 500.0 * 9.81 / c0).abs() < 1e-15);
    }

    #[test]
    fn switched_law_is_stiff_while_the_stroke_grows() {
        let p = Params::reference_plant()
            .with_opt("damper.spring", "mr")
            .with("damper.k_min", 1e5)
            .with("damper.k_max", 3e5)
            .with_opt("controller.stiffness_law", "switched");
        let sc = Scenario::from_params(&p, 0).unwrap();
        let law = SpringConsts::<f64>::gather(|_| sc.mount.spring.as_ref().unwrap());
        let at = |s2: f64, r2: f64| {
            law.sample(
                &Measurement {
                    z1: 0.1,
                    v1: -0.2,
                    z2: 0.1 + s2,
                    v2: -0.2 + r2,
                    ..Default::default()
                },
                0.0,
            )
        };
        assert_eq!(at(1e-3, 0.1), 1.0);
        assert_eq!(at(-1e-3, -0.1), 1.0);
        assert_eq!(at(1e-3, -0.1), 0.0);
        assert_eq!(at(-1e-3, 0.1), 0.0);
        assert_eq!(at(0.0, 0.1), 0.0);
    }

    #[test]
    fn spring_keys_need_an_mr_spring() {
        let key = |p: Params| Scenario::from_params(&p, 0).unwrap_err().key().to_string();
        let p = Params::reference_plant();
        assert_eq!(key(p.clone().with("damper.k_min", 1e4)), "damper.k_min");
        assert_eq!(
            key(p.clone().with_opt("controller.stiffness_law", "switched")),
            "controller.stiffness_law"
        );
        let mr = p.with_opt("damper.spring", "mr");
        assert_eq!(
            key(mr
                .clone()
                .with("damper.k_min", 3e5)
                .with("damper.k_max", 1e5)),
            "damper.k_min"
        );
        assert_eq!(
            key(mr.clone().with_opt("damper.spring", "soft")),
            "damper.spring"
        );
        let tuned = mr
            .with_opt("controller.stiffness_law", "frequency-tuned")
            .with_opt("disturbance.kind", "shock")
            .with("disturbance.duration", 0.01);
        assert_eq!(key(tuned.clone()), "controller.excitation_hz");
        assert!(Scenario::from_params(&tuned.with("controller.excitation_hz", 20.0), 0).is_ok());
        // A k_max beyond the plant's RK4 limit is refused at its stiffest.
        let stiff = Params::reference_plant()
            .with_opt("damper.model", "mr-spring")
            .with("damper.k_max", 1e11);
        assert_eq!(key(stiff), "run.dt");
    }
}
