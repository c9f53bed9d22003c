//! RK4 stability of the whole mount, checked before a scenario runs: the
//! damped linear (bilateral, Newton) two-mass model at each damping
//! coefficient the viscous damper can hold must keep every |R(λ·dt)| ≤ 1,
//! R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 (RK4's amplification factor). The
//! undamped limit dt·ω_max ≤ 2.785 is [`crate::model::Plant::check_step`];
//! the MR models' stiff internals are sub-stepped instead
//! ([`crate::model::Mount::substeps`], `rust/substeps.rs`).

use std::cell::RefCell;

use nalgebra::{Complex, SMatrix};

use crate::error::{Error, Result};
use crate::model::{Plant, STATE_LEN};
use crate::substeps::push_eigenvalues;

/// |R(z)| of RK4 at z = λ·h.
fn rk4_gain(z: Complex<f64>) -> f64 {
    let one = Complex::new(1.0, 0.0);
    (one + z * (one + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))).norm()
}

/// Eigenvalues of the damped bilateral plant with element-2 damping `beta2`
/// (state z1, z2, v1, v2, embedded in the mount's state size).
fn eigenvalues(p: &Plant, beta2: f64) -> Vec<Complex<f64>> {
    let (m1, m2, c1, c2, b1, b2) = (p.m1, p.m2, p.c1, p.c2, p.beta1, beta2);
    let mut a = SMatrix::<f64, STATE_LEN, STATE_LEN>::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a[(2, 0)] = -(c1 + c2) / m1;
    a[(2, 1)] = c2 / m1;
    a[(2, 2)] = -(b1 + b2) / m1;
    a[(2, 3)] = b2 / m1;
    a[(3, 0)] = c2 / m2;
    a[(3, 1)] = -c2 / m2;
    a[(3, 2)] = b2 / m2;
    a[(3, 3)] = -b2 / m2;
    let mut out = Vec::with_capacity(STATE_LEN);
    push_eigenvalues(&a, &mut out);
    out
}

fn stable(eigs: &[Complex<f64>], h: f64) -> bool {
    // NaN (overflow) counts as unstable.
    eigs.iter().all(|l| rk4_gain(*l * h) <= 1.0 + 1e-9)
}

/// Refuse a dt at which RK4 is unstable for the plant damped by any of
/// `beta2s` (N·s/m; non-finite or negative values are skipped: an
/// idealised actuator's unbounded range has no linear bound to check).
pub fn check_damped_step(plant: &Plant, beta2s: &[f64], dt: f64) -> Result<()> {
    // A sweep builds many scenarios on one plant and damper range (only gains
    // or disturbances vary): the last answer is kept per thread, as the
    // sub-step rule's is.
    type Key = (Plant, Vec<u64>, u64);
    thread_local! {
        static LAST: RefCell<Option<(Key, Result<()>)>> = const { RefCell::new(None) };
    }
    let bits: Vec<u64> = beta2s.iter().map(|b| b.to_bits()).collect();
    LAST.with(|last| {
        if let Some(((p, b, d), res)) = last.borrow().as_ref() {
            if *d == dt.to_bits() && *b == bits && p == plant {
                return res.clone();
            }
        }
        let res = check_damped_step_uncached(plant, beta2s, dt);
        *last.borrow_mut() = Some(((plant.clone(), bits, dt.to_bits()), res.clone()));
        res
    })
}

fn check_damped_step_uncached(plant: &Plant, beta2s: &[f64], dt: f64) -> Result<()> {
    for &b2 in beta2s.iter().filter(|b| b.is_finite() && **b >= 0.0) {
        let eigs = eigenvalues(plant, b2);
        if stable(&eigs, dt) {
            continue;
        }
        let worst = eigs
            .iter()
            .copied()
            .max_by(|a, b| rk4_gain(*a * dt).total_cmp(&rk4_gain(*b * dt)))
            .unwrap_or_default();
        // The largest stable step, by bisection below dt.
        let (mut lo, mut hi) = (0.0, dt);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if stable(&eigs, mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        return Err(Error::config(
            "run.dt",
            format!(
                "RK4 is unstable at dt = {dt} s for the damped plant (beta2 = {b2} N*s/m, \
                 beta1 = {}, m1 = {}, m2 = {}): eigenvalue {:.6}{:+.6}i gives |R(lambda*dt)| = \
                 {:.6} > 1; the rule is |1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 with z = \
                 lambda*dt, met for dt <= about {lo:.3e} s",
                plant.beta1,
                plant.m1,
                plant.m2,
                worst.re,
                worst.im,
                rk4_gain(worst * dt),
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Contact, Equations};

    fn plant() -> Plant {
        Plant::new(
            10.0,
            2.0,
            1e4,
            2e3,
            5.0,
            9.81,
            Contact::Bilateral,
            Equations::Newton,
        )
    }

    #[test]
    fn a_single_damped_mass_has_the_analytic_limit() {
        // m2 on c2 + b2 with m1 pinned by a huge c1: its eigenvalue tends to
        // −b2/m2 for b2² ≫ 4·c2·m2 (overdamped), and RK4's real-axis limit is
        // h·|λ| ≤ 2.785: the bisected step must land there.
        let p = Plant::new(
            1.0,
            1.0,
            1e12,
            1.0,
            0.0,
            0.0,
            Contact::Bilateral,
            Equations::Newton,
        );
        let b2 = 1e4;
        let lam = b2 / 1.0; // the fast root of s² + b2·s + c2 (≈ b2 for b2 ≫ 1)
        let dt_ok = 2.78 / lam;
        let dt_bad = 2.79 / lam;
        // c1 = 1e12 is itself stiff: check only the damped mode's share.
        let eigs = eigenvalues(&p, b2);
        let fast = eigs
            .iter()
            .find(|l| (l.re + b2).abs() < 1.0)
            .expect("mode at -b2");
        assert!(rk4_gain(*fast * dt_ok) <= 1.0 && rk4_gain(*fast * dt_bad) > 1.0);
    }

    #[test]
    fn refuses_only_beyond_the_limit_and_skips_unbounded_ends() {
        let p = plant();
        assert!(check_damped_step(&p, &[0.0, 500.0, f64::INFINITY], 1e-3).is_ok());
        let e = check_damped_step(&p, &[1e6], 1e-3).unwrap_err();
        assert_eq!(e.key(), "run.dt");
        assert!(e.to_string().contains("|R(lambda*dt)|"), "{e}");
    }
}
