//! Classic fixed-step RK4 (Simulink's ode4) on nalgebra fixed-size vectors.
//! The system writes its derivative into `&mut` output and the stepper keeps
//! its stage buffers, so a step allocates nothing. Updates x + c·k are fused
//! multiply-adds (one rounding; the lane kernel does the same, bit for bit).

use nalgebra::SVector;

/// A first-order system ẋ = f(x, u); `u` carries the inputs held or
/// tabulated at the stage's time (base motion, damper command).
pub trait OdeSystem<const N: usize> {
    type Input: Copy;
    fn rhs(&self, x: &SVector<f64, N>, u: &Self::Input, dx: &mut SVector<f64, N>);
}

#[derive(Debug, Clone)]
pub struct Rk4<const N: usize> {
    k2: SVector<f64, N>,
    k3: SVector<f64, N>,
    k4: SVector<f64, N>,
    tmp: SVector<f64, N>,
}

impl<const N: usize> Default for Rk4<N> {
    fn default() -> Self {
        Self {
            k2: SVector::zeros(),
            k3: SVector::zeros(),
            k4: SVector::zeros(),
            tmp: SVector::zeros(),
        }
    }
}

impl<const N: usize> Rk4<N> {
    pub fn new() -> Self {
        Self::default()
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
        let half = 0.5 * h;
        for i in 0..N {
            self.tmp[i] = half.mul_add(k1[i], x[i]);
        }
        sys.rhs(&self.tmp, um, &mut self.k2);
        for i in 0..N {
            self.tmp[i] = half.mul_add(self.k2[i], x[i]);
        }
        sys.rhs(&self.tmp, um, &mut self.k3);
        for i in 0..N {
            self.tmp[i] = h.mul_add(self.k3[i], x[i]);
        }
        sys.rhs(&self.tmp, u1, &mut self.k4);
        // x += h/6 (k1 + 2 k2 + 2 k3 + k4), summed in that order.
        let h6 = h / 6.0;
        for i in 0..N {
            let sum = ((k1[i] + 2.0 * self.k2[i]) + 2.0 * self.k3[i]) + self.k4[i];
            x[i] = h6.mul_add(sum, x[i]);
        }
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
