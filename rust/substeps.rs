//! The RK4 sub-step rule of the whole mount: how many RK4 sub-steps per
//! integration step the plant with its damper needs to stay stable.
//!
//! [`Mount::substeps`] linearises the mount (its plant's masses, springs and
//! element-1 damping, bilateral, with the plant's equations) with the damper
//! at a grid of states that covers what the model can reach: the command at
//! both ends of its range, the hysteretic variable z over its invariant
//! bound |z| ≤ (A/(β+γ))^(1/n) (0, half and all of it; the model is odd, so
//! negative z mirrors), rates ẋ − ẏ of ±`damper.v_ref` (default 1 m/s) and
//! 0, element 2 in contact and lifted off. It takes the eigenvalues λ of each
//! Jacobian and returns the smallest number of RK4 sub-steps for which every
//! 1.25·h·λ lies in RK4's stability region (|1 + q + q²/2 + q³/6 + q⁴/24| ≤
//! 1); a dt that would need more than 1000 is refused (`run.dt`). The rule
//! needs a rate scale because z's relaxation rate grows with |ẋ − ẏ|
//! (≈ n·(β+γ)·z_b·|ẋ − ẏ|, 9.4e4 1/s at 1 m/s for the Spencer preset). A
//! damper on a test rig (its stroke prescribed, no plant) has
//! [`prescribed_stroke_substeps`]. The last answer is cached per thread
//! (sweeps repeat the same mount).

use std::cell::RefCell;

use nalgebra::{Complex, SMatrix, Schur};

use crate::damper::{Damper, DamperModel, BW_U, BW_Z, MAX_SUBSTEPS, STABILITY_SAFETY};
use crate::error::{Error, Result};
use crate::model::{Equations, Mount, Plant};
use crate::state::{State, LAG, STATE_LEN, V1, V2, Z1, Z2};

impl Mount {
    /// RK4 sub-steps per step `dt` this mount needs (see the module doc).
    pub fn substeps(&self, dt: f64) -> Result<usize> {
        substeps(&self.damper, Some(&self.plant), dt)
    }

    /// Eigenvalues of the linearised mount over the sampled states.
    pub fn stiff_spectrum(&self) -> Vec<Complex<f64>> {
        stiff_spectrum(&self.damper, Some(&self.plant))
    }
}

/// The sub-step count of a damper whose stroke is prescribed (a test rig).
pub fn prescribed_stroke_substeps(damper: &Damper, dt: f64) -> Result<usize> {
    substeps(damper, None, dt)
}

/// Integration sub-steps per step `dt` this model needs to stay stable:
/// the smallest count that puts every sampled eigenvalue of the
/// linearised mount + damper (scaled by [`STABILITY_SAFETY`]) inside RK4's
/// stability region. More than [`MAX_SUBSTEPS`] is a `run.dt` error.
fn substeps(d: &Damper, plant: Option<&Plant>, dt: f64) -> Result<usize> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::config(
            "run.dt",
            format!("must be finite and > 0, got {dt}"),
        ));
    }
    if matches!(d.model, DamperModel::Viscous) {
        return substeps_uncached(d, plant, dt);
    }
    // A sweep builds many scenarios with the same damper and plant (only
    // gains or disturbances vary): the last answer is kept per thread.
    type Key = (Damper, Option<Plant>, u64);
    thread_local! {
        static LAST: RefCell<Option<(Key, Result<usize>)>> = const { RefCell::new(None) };
    }
    LAST.with(|last| {
        if let Some(((dd, pp, bits), res)) = last.borrow().as_ref() {
            if *bits == dt.to_bits() && dd == d && pp.as_ref() == plant {
                return res.clone();
            }
        }
        let res = substeps_uncached(d, plant, dt);
        let key = (d.clone(), plant.cloned(), dt.to_bits());
        *last.borrow_mut() = Some((key, res.clone()));
        res
    })
}

fn substeps_uncached(d: &Damper, plant: Option<&Plant>, dt: f64) -> Result<usize> {
    let eigs = stiff_spectrum(d, plant);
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
    let what = match d.model {
        DamperModel::Viscous => "the viscous damper's lag (damper.tau)".to_string(),
        DamperModel::Bingham { .. } => "the bingham damper".to_string(),
        DamperModel::BoucWen(_) => format!(
            "the bouc-wen damper, covering stroke rates up to damper.v_ref = {} m/s",
            d.v_ref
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
/// (only the lag for the viscous damper, whose damped plant
/// `crate::stability` checks).
fn stiff_spectrum(d: &Damper, plant: Option<&Plant>) -> Vec<Complex<f64>> {
    let mut eigs = Vec::new();
    if matches!(d.model, DamperModel::Viscous) {
        if d.tau > 0.0 {
            eigs.push(Complex::new(-(1.0 / d.tau), 0.0));
        }
        return eigs;
    }
    let w = d.v_ref;
    let zs: Vec<f64> = match &d.model {
        DamperModel::BoucWen(bw) => {
            let zb = bw.z_bound();
            // The model is odd in (x, ẋ, y, z) and the plant linear, so
            // the mirrored states have the same Jacobian: z >= 0 suffices.
            vec![0.0, 0.5 * zb, zb]
        }
        _ => vec![0.0],
    };
    let contacts: &[bool] = if plant.is_some() {
        &[true, false]
    } else {
        &[false]
    };
    for cmd in [d.cmd_min, d.cmd_max] {
        for &z in &zs {
            for rate in [-w, 0.0, w] {
                // Bouc–Wen: the stroke rate that makes ẋ − ẏ = rate
                // (at y = x), the rate its z-dynamics and guard see.
                let r2 = match &d.model {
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
                    if let DamperModel::BoucWen(_) = d.model {
                        x[BW_Z] = z;
                        x[BW_U] = cmd;
                    }
                    let j = jacobian(d, plant, &x, cmd, coupled);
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
fn local_rhs(
    d: &Damper,
    plant: Option<&Plant>,
    x: &State,
    cmd: f64,
    coupled: bool,
    dx: &mut State,
) {
    dx.fill(0.0);
    let s2 = x[Z2] - x[Z1];
    let r2 = x[V2] - x[V1];
    let eff = d.effective_command(x, cmd);
    let fd = d.force_and_deriv(s2, r2, x, cmd, eff, dx);
    if let Some(pl) = plant {
        let f1 = pl.beta1 * x[V1] + pl.c1 * x[Z1];
        let f2 = if coupled { pl.c2 * s2 + fd } else { 0.0 };
        let as_printed = pl.equations == Equations::AsPrinted;
        let a1 = if as_printed { -f2 - f1 } else { f2 - f1 } / pl.m1;
        dx[Z1] = x[V1];
        dx[V1] = a1;
        dx[Z2] = x[V2];
        dx[V2] = -f2 / pl.m2;
    }
}

/// Central-difference Jacobian of [`local_rhs`] at `x`.
fn jacobian(
    d: &Damper,
    plant: Option<&Plant>,
    x: &State,
    cmd: f64,
    coupled: bool,
) -> SMatrix<f64, STATE_LEN, STATE_LEN> {
    let mut scale = [1e-3, d.v_ref, 1e-3, d.v_ref, 1.0, 1e-3, 1.0, 1.0];
    let range = d.cmd_max - d.cmd_min;
    if range.is_finite() && range > 0.0 {
        scale[LAG] = range;
    }
    if let DamperModel::BoucWen(bw) = &d.model {
        scale[BW_Z] = bw.z_bound();
        scale[BW_U] = bw.v_max;
    }
    let mut j = SMatrix::<f64, STATE_LEN, STATE_LEN>::zeros();
    let (mut fp, mut fm) = (State::zeros(), State::zeros());
    for (c, s) in scale.iter().enumerate() {
        let step = 1e-6 * s;
        let mut xp = *x;
        xp[c] += step;
        let mut xm = *x;
        xm[c] -= step;
        local_rhs(d, plant, &xp, cmd, coupled, &mut fp);
        local_rhs(d, plant, &xm, cmd, coupled, &mut fm);
        for r in 0..STATE_LEN {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * step);
        }
    }
    j
}

/// Whether RK4's amplification at q = h·λ stays within the exact one's
/// (|R(q)| ≤ max(1, e^Re q)): the stability test of [`Mount::substeps`].
pub fn rk4_stable(q: Complex<f64>) -> bool {
    let one = Complex::new(1.0, 0.0);
    let r = one + q * (one + q * (0.5 + q * (1.0 / 6.0 + q / 24.0)));
    r.norm() <= q.re.exp().max(1.0) + 1e-12
}

pub(crate) fn push_eigenvalues(
    j: &SMatrix<f64, STATE_LEN, STATE_LEN>,
    out: &mut Vec<Complex<f64>>,
) {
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
