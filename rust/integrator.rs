//! Classic fixed-step RK4 (Simulink's ode4) on nalgebra fixed-size vectors.
//! The system writes its derivative into `&mut` output and the stepper keeps
//! its stage buffers, so a step allocates nothing. Updates x + c·k are fused
//! multiply-adds (one rounding; the lane kernel does the same, bit for bit).

use nalgebra::SVector;

use crate::real::Real;

/// A first-order system ẋ = f(x, u); `u` carries the inputs held or
/// tabulated at the stage's time (base motion, damper command).
pub trait OdeSystem<const N: usize> {
    type Input: Copy;
    fn rhs(&self, x: &SVector<f64, N>, u: &Self::Input, dx: &mut SVector<f64, N>);
}

/// RK4 on nalgebra vectors: the width-1 face of [`rk4_step`].
#[derive(Debug, Clone, Default)]
pub struct Rk4<const N: usize>;

impl<const N: usize> Rk4<N> {
    pub fn new() -> Self {
        Rk4
    }

    /// One step of size `h` from `x`, given k1 = f(x, u0) already evaluated
    /// (the caller needs it anyway for outputs at the step's start).
    /// `um` holds the inputs at t + h/2, `u1` at t + h.
    #[inline(always)]
    pub fn step_with_k1<S: OdeSystem<N>>(
        &mut self,
        sys: &S,
        x: &mut SVector<f64, N>,
        h: f64,
        k1: &SVector<f64, N>,
        um: &S::Input,
        u1: &S::Input,
    ) {
        let mut xs: [f64; N] = (*x).into();
        let k1s: [f64; N] = (*k1).into();
        rk4_step(&mut xs, h, &k1s, &SystemStage { sys, um, u1 });
        *x = SVector::from(xs);
    }

    /// One full step, evaluating k1 itself.
    #[inline]
    pub fn step<S: OdeSystem<N>>(
        &mut self,
        sys: &S,
        x: &mut SVector<f64, N>,
        h: f64,
        u0: &S::Input,
        um: &S::Input,
        u1: &S::Input,
    ) {
        let mut k1 = SVector::<f64, N>::zeros();
        sys.rhs(x, u0, &mut k1);
        self.step_with_k1(sys, x, h, &k1, um, u1);
    }
}

/// The system at an RK4 stage: `eval(x, end, dx)` writes ẋ at stage state
/// x with the inputs of t + h/2 (`end` = false) or t + h. A trait rather than
/// a closure so the lane kernel's stages inline into its SIMD variants (a
/// closure body would be compiled apart, without their instruction set).
pub trait Stage<R: Real, const N: usize> {
    fn eval(&self, x: &[R; N], end: bool, dx: &mut [R; N]);
}

/// The RK4 combination, the integrator's one copy, for one scenario or a
/// lane block (`R`): advances `x` by `h` given k1. Updates x + c·k are fused
/// multiply-adds; the final sum is ((k1 + 2 k2) + 2 k3) + k4 in that order.
#[inline(always)]
pub fn rk4_step<R: Real, const N: usize, S: Stage<R, N>>(
    x: &mut [R; N],
    h: f64,
    k1: &[R; N],
    f: &S,
) {
    let half = R::splat(0.5 * h);
    let full = R::splat(h);
    let two = R::splat(2.0);
    let mut tmp = *x;
    let mut k = *x;
    // The weighted sum ((k1 + 2 k2) + 2 k3) + k4 is built as the stages
    // come (the same operations in the same order), so only it and the
    // latest stage are live, not k1..k3 (registers for the lane blocks).
    // Each `+ 2 k` is one fused multiply-add: 2 k is exact, so the fused
    // and the separate forms round alike (one operation instead of two:
    // the compiler writes 2 k as k + k, then adds).
    for i in 0..N {
        tmp[i] = half.mul_add(k1[i], x[i]);
    }
    f.eval(&tmp, false, &mut k);
    let mut sum = *k1;
    for i in 0..N {
        sum[i] = two.mul_add(k[i], k1[i]);
        tmp[i] = half.mul_add(k[i], x[i]);
    }
    f.eval(&tmp, false, &mut k);
    for i in 0..N {
        sum[i] = two.mul_add(k[i], sum[i]);
        tmp[i] = full.mul_add(k[i], x[i]);
    }
    f.eval(&tmp, true, &mut k);
    let h6 = R::splat(h / 6.0);
    for i in 0..N {
        x[i] = h6.mul_add(sum[i] + k[i], x[i]);
    }
}

/// An [`OdeSystem`] with its two stage inputs, as a [`Stage`].
struct SystemStage<'a, S: OdeSystem<N>, const N: usize> {
    sys: &'a S,
    um: &'a S::Input,
    u1: &'a S::Input,
}

impl<S: OdeSystem<N>, const N: usize> Stage<f64, N> for SystemStage<'_, S, N> {
    #[inline(always)]
    fn eval(&self, x: &[f64; N], end: bool, dx: &mut [f64; N]) {
        let xs = SVector::from(*x);
        let mut d = SVector::zeros();
        self.sys
            .rhs(&xs, if end { self.u1 } else { self.um }, &mut d);
        *dx = d.into();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẍ = −ω² x as a first-order system; exact solution cos(ωt).
    struct Oscillator {
        omega2: f64,
    }

    impl OdeSystem<2> for Oscillator {
        type Input = ();
        fn rhs(&self, x: &SVector<f64, 2>, _: &(), dx: &mut SVector<f64, 2>) {
            dx[0] = x[1];
            dx[1] = -self.omega2 * x[0];
        }
    }

    fn error_at(dt: f64) -> f64 {
        let sys = Oscillator { omega2: 4.0 };
        let mut x = SVector::<f64, 2>::new(1.0, 0.0);
        let mut rk = Rk4::new();
        let n = (2.0 / dt).round() as usize;
        for _ in 0..n {
            rk.step(&sys, &mut x, dt, &(), &(), &());
        }
        (x[0] - (2.0 * 2.0f64).cos()).abs()
    }

    #[test]
    fn rk4_is_fourth_order() {
        let e1 = error_at(0.02);
        let e2 = error_at(0.01);
        let order = (e1 / e2).log2();
        // Measured: 3.978.
        assert!((order - 4.0).abs() < 0.2, "observed order {order}");
    }
}
