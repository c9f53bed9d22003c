//! The number type the physics is written in: `f64` for one scenario, or
//! [`Lanes`], LANES scenarios side by side (structure of arrays). Every
//! operation of `Lanes` is the `f64` operation applied lane by lane, so a lane
//! computes exactly the bits the scalar instance computes; written as plain
//! loops over a cache-line-aligned array, each compiles to SIMD in whichever
//! instruction set the caller was compiled for (rust/lanes.rs instantiates
//! the kernel for AVX-512, AVX2 + FMA and portable code).
//!
//! Selects are bit blends that always write (`select`), comparisons give
//! masks, and there is no branching on a value: a condition that differs
//! between lanes is a mask, one that is uniform over a lane block is a plain
//! `bool` of the block (see rust/lanes.rs for how blocks are formed).

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use crate::select::clamp_to;

/// The most scenarios a lane block holds (the widest [`Lanes`] in use).
pub const LANES: usize = 16;

/// The arithmetic the physics needs, for one value or a block of lanes.
pub trait Real:
    Copy
    + Default
    + std::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: Copy
        + std::fmt::Debug
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// Scenarios in one value.
    const WIDTH: usize;

    fn splat(v: f64) -> Self;
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    fn lane(&self, l: usize) -> f64;
    fn set_lane(&mut self, l: usize, v: f64);

    /// self·a + b with one rounding.
    fn mul_add(self, a: Self, b: Self) -> Self;
    fn abs(self) -> Self;
    /// The correctly rounded square root, lane by lane (IEEE: the same bits
    /// in every ISA).
    fn sqrt(self) -> Self;
    /// `f64::max` lane by lane (a NaN operand yields the other).
    fn max(self, o: Self) -> Self;
    /// A running maximum's update: `sample` if `sample > self`, else `self`
    /// (a NaN sample is skipped). One `maxpd(sample, self)` in the SIMD
    /// variants, which is exactly this select.
    fn peak(self, sample: Self) -> Self;
    /// `self` if `self < cap`, else `cap` (NaN gives `cap`): the select
    /// `select(self.lt(cap), self, cap)` as one `minpd(self, cap)` in the
    /// SIMD variants (no mask on a dependency chain).
    fn lesser(self, cap: Self) -> Self;
    /// The nearest integer, ties to even, for |self| < 2^51, with the sign
    /// of `self` (−0.3 gives −0): one rounding instruction in the SIMD
    /// variants (shorter on a dependency chain than two additions),
    /// [`round_ties_even`] in the others; the same bits.
    fn round_ties_even(self) -> Self;
    /// `f64::clamp` lane by lane (NaN stays NaN).
    fn clamp(self, lo: f64, hi: f64) -> Self;
    /// [`clamp_to`] lane by lane: two selects, NaN maps to `lo`.
    fn clamp_to(self, lo: Self, hi: Self) -> Self;
    /// self·2^k for integral k with a normal result: exact, so every
    /// instance gives the same bits (used by [`crate::tanh::tanh`]).
    fn mul_pow2(self, k: Self) -> Self;
    /// [`crate::tanh::tanh`]: one copy for every instance, the same bits
    /// at every width (not libm's bits).
    #[inline(always)]
    fn tanh(self) -> Self {
        crate::tanh::tanh(self)
    }
    fn powf(self, e: Self) -> Self;

    fn gt(self, o: Self) -> Self::Mask;
    fn lt(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn eq(self, o: Self) -> Self::Mask;
    fn is_finite(self) -> Self::Mask;
    /// `if m { a } else { b }`, lane by lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    fn mask(b: bool) -> Self::Mask;
    fn mask_from_fn(f: impl FnMut(usize) -> bool) -> Self::Mask;
    fn mask_lane(m: Self::Mask, l: usize) -> bool;
    fn all(m: Self::Mask) -> bool;
}

impl Real for f64 {
    type Mask = bool;
    const WIDTH: usize = 1;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(&self, _: usize) -> f64 {
        *self
    }
    #[inline(always)]
    fn set_lane(&mut self, _: usize, v: f64) {
        *self = v;
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[inline(always)]
    fn peak(self, sample: Self) -> Self {
        crate::select::peak(self, sample)
    }
    #[inline(always)]
    fn lesser(self, cap: Self) -> Self {
        crate::select::lesser(self, cap)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        round_ties_even(self)
    }
    #[inline(always)]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        f64::clamp(self, lo, hi)
    }
    #[inline(always)]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        clamp_to(self, lo, hi)
    }
    #[inline(always)]
    fn mul_pow2(self, k: Self) -> Self {
        self * pow2(k)
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        f64::powf(self, e)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn eq(self, o: Self) -> bool {
        self == o
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn mask(b: bool) -> bool {
        b
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> bool {
        f(0)
    }
    #[inline(always)]
    fn mask_lane(m: bool, _: usize) -> bool {
        m
    }
    #[inline(always)]
    fn all(m: bool) -> bool {
        m
    }
}

/// One value per lane, aligned to a cache line so every SIMD load and store
/// of a lane array is whole (an unaligned [f64; 16] on the stack splits
/// AVX-512 accesses across lines: seen as ±25 % from process to process).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// One condition per lane, as a full-width bit mask (all ones: true), so
/// masks combine and blend as plain vector bit operations.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct LaneMask<const W: usize>(pub [u64; W]);

/// [`Real::round_ties_even`] for one double, |v| < 2^51: (v + 1.5·2^52) −
/// 1.5·2^52 rounds to the nearest integer, ties to even, in the default
/// rounding mode (no libm call: `f64::round_ties_even` is one on x86-64's
/// baseline, which has no `roundsd`); v's sign is put back, as `roundsd`
/// keeps it (−0.3 → −0, not +0).
#[inline(always)]
pub fn round_ties_even(v: f64) -> f64 {
    const ROUND: f64 = 6_755_399_441_055_744.0;
    ((v + ROUND) - ROUND).copysign(v)
}

/// 2^k for integral k in [−1022, 1023], built from its exponent field.
#[inline(always)]
fn pow2(k: f64) -> f64 {
    f64::from_bits(((k as i64 + 1023) as u64) << 52)
}

#[inline(always)]
fn bits(b: bool) -> u64 {
    (b as u64).wrapping_neg()
}

impl<const W: usize> Default for Lanes<W> {
    fn default() -> Self {
        Lanes([0.0; W])
    }
}

impl<const W: usize> std::ops::Index<usize> for Lanes<W> {
    type Output = f64;
    #[inline(always)]
    fn index(&self, l: usize) -> &f64 {
        &self.0[l]
    }
}

impl<const W: usize> std::ops::IndexMut<usize> for Lanes<W> {
    #[inline(always)]
    fn index_mut(&mut self, l: usize) -> &mut f64 {
        &mut self.0[l]
    }
}

macro_rules! lanewise_binary {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $tr for Lanes<W> {
            type Output = Lanes<W>;
            #[inline(always)]
            fn $f(self, o: Lanes<W>) -> Lanes<W> {
                let mut r = self;
                for l in 0..W {
                    r.0[l] = self.0[l] $op o.0[l];
                }
                r
            }
        }
    };
}
lanewise_binary!(Add, add, +);
lanewise_binary!(Sub, sub, -);
lanewise_binary!(Mul, mul, *);
lanewise_binary!(Div, div, /);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Lanes<W>;
    #[inline(always)]
    fn neg(self) -> Lanes<W> {
        let mut r = self;
        for l in 0..W {
            r.0[l] = -self.0[l];
        }
        r
    }
}

macro_rules! maskwise_binary {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $tr for LaneMask<W> {
            type Output = LaneMask<W>;
            #[inline(always)]
            fn $f(self, o: LaneMask<W>) -> LaneMask<W> {
                let mut r = self;
                for l in 0..W {
                    r.0[l] = self.0[l] $op o.0[l];
                }
                r
            }
        }
    };
}
maskwise_binary!(BitAnd, bitand, &);
maskwise_binary!(BitOr, bitor, |);

impl<const W: usize> Not for LaneMask<W> {
    type Output = LaneMask<W>;
    #[inline(always)]
    fn not(self) -> LaneMask<W> {
        let mut r = self;
        for l in 0..W {
            r.0[l] = !self.0[l];
        }
        r
    }
}

macro_rules! lanewise_map {
    ($self:ident, $l:ident, $e:expr) => {{
        let mut r = $self;
        for $l in 0..W {
            r.0[$l] = $e;
        }
        r
    }};
}

macro_rules! lanewise_cmp {
    ($a:ident, $b:ident, $op:tt) => {{
        let mut m = LaneMask([0; W]);
        for l in 0..W {
            m.0[l] = bits($a.0[l] $op $b.0[l]);
        }
        m
    }};
}

impl<const W: usize> Real for Lanes<W> {
    type Mask = LaneMask<W>;
    const WIDTH: usize = W;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Lanes([v; W])
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut r = Lanes([0.0; W]);
        for l in 0..W {
            r.0[l] = f(l);
        }
        r
    }
    #[inline(always)]
    fn lane(&self, l: usize) -> f64 {
        self.0[l]
    }
    #[inline(always)]
    fn set_lane(&mut self, l: usize, v: f64) {
        self.0[l] = v;
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        lanewise_map!(self, l, self.0[l].mul_add(a.0[l], b.0[l]))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        lanewise_map!(self, l, self.0[l].abs())
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        lanewise_map!(self, l, self.0[l].sqrt())
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        lanewise_map!(self, l, self.0[l].max(o.0[l]))
    }
    #[inline(always)]
    fn peak(self, sample: Self) -> Self {
        lanewise_map!(self, l, crate::select::peak(self.0[l], sample.0[l]))
    }
    #[inline(always)]
    fn lesser(self, cap: Self) -> Self {
        lanewise_map!(self, l, crate::select::lesser(self.0[l], cap.0[l]))
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        lanewise_map!(self, l, round_ties_even(self.0[l]))
    }
    #[inline(always)]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        lanewise_map!(self, l, self.0[l].clamp(lo, hi))
    }
    #[inline(always)]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        lanewise_map!(self, l, clamp_to(self.0[l], lo.0[l], hi.0[l]))
    }
    #[inline(always)]
    fn mul_pow2(self, k: Self) -> Self {
        lanewise_map!(self, l, self.0[l] * pow2(k.0[l]))
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        lanewise_map!(self, l, self.0[l].powf(e.0[l]))
    }
    #[inline(always)]
    fn gt(self, o: Self) -> LaneMask<W> {
        lanewise_cmp!(self, o, >)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> LaneMask<W> {
        lanewise_cmp!(self, o, <)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> LaneMask<W> {
        lanewise_cmp!(self, o, >=)
    }
    #[inline(always)]
    fn le(self, o: Self) -> LaneMask<W> {
        lanewise_cmp!(self, o, <=)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> LaneMask<W> {
        lanewise_cmp!(self, o, ==)
    }
    #[inline(always)]
    fn is_finite(self) -> LaneMask<W> {
        let mut m = LaneMask([0; W]);
        for l in 0..W {
            m.0[l] = bits(self.0[l].is_finite());
        }
        m
    }
    #[inline(always)]
    fn select(m: LaneMask<W>, a: Self, b: Self) -> Self {
        // A bit blend that always writes: a select that may keep the old
        // value compiles to a masked store (vmaskmovpd, slow).
        lanewise_map!(
            a,
            l,
            f64::from_bits((a.0[l].to_bits() & m.0[l]) | (b.0[l].to_bits() & !m.0[l]))
        )
    }
    #[inline(always)]
    fn mask(b: bool) -> LaneMask<W> {
        LaneMask([bits(b); W])
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> LaneMask<W> {
        let mut m = LaneMask([0; W]);
        for l in 0..W {
            m.0[l] = bits(f(l));
        }
        m
    }
    #[inline(always)]
    fn mask_lane(m: LaneMask<W>, l: usize) -> bool {
        m.0[l] != 0
    }
    #[inline(always)]
    fn all(m: LaneMask<W>) -> bool {
        m.0.iter().all(|&b| b != 0)
    }
}

/// Whether every value of `xs` is finite, lane by lane, in one operation
/// per value and a comparison: x·0 is ±0 for a finite x and NaN for ±∞ and
/// NaN, so the sum of the products is 0 exactly when every x is finite
/// (`is_finite` per value costs an absolute value, a comparison and a mask
/// AND; the step loop's divergence test runs at every step).
///
/// `first`, then the slice `rest`, in a plain loop: no iterator adapter, whose
/// `fold` (`#[inline]`, not always) LLVM may leave out of line when the
/// step loop around it grows, and out of line it is compiled without the
/// lane kernel's target features, every fused multiply-add a call (seen: a
/// step loop at half speed).
#[inline(always)]
pub fn all_finite<R: Real>(first: R, rest: &[R]) -> R::Mask {
    let zero = R::splat(0.0);
    let mut probe = first.mul_add(zero, zero);
    for &x in rest {
        probe = x.mul_add(zero, probe);
    }
    probe.eq(zero)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_compute_the_scalar_bits() {
        let xs = [
            -1.5,
            0.0,
            -0.0,
            1e-300,
            3.25,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            7e10,
            -2.0,
            0.5,
            1.0,
            -3e-5,
            2.0,
            9.0,
            -9.0,
        ];
        let a = Lanes::<LANES>(xs);
        let b = Lanes(std::array::from_fn(|l| xs[(l * 7 + 3) % LANES]));
        let c = Lanes(std::array::from_fn(|l| xs[(l * 5 + 1) % LANES]));
        let same = |v: Lanes<LANES>, f: &dyn Fn(usize) -> f64| {
            for l in 0..LANES {
                assert_eq!(v[l].to_bits(), f(l).to_bits(), "lane {l}");
            }
        };
        same(a + b, &|l| xs[l] + b[l]);
        same(a - b, &|l| xs[l] - b[l]);
        same(a * b, &|l| xs[l] * b[l]);
        same(a / b, &|l| xs[l] / b[l]);
        same(-a, &|l| -xs[l]);
        same(a.mul_add(b, c), &|l| xs[l].mul_add(b[l], c[l]));
        same(a.max(b), &|l| xs[l].max(b[l]));
        same(a.peak(b), &|l| crate::select::peak(xs[l], b[l]));
        same(a.clamp(-1.0, 2.0), &|l| xs[l].clamp(-1.0, 2.0));
        same(a.clamp_to(b, c), &|l| clamp_to(xs[l], b[l], c[l]));
        same(a.tanh(), &|l| Real::tanh(xs[l]));
        same(a.mul_pow2(Lanes([-3.0; LANES])), &|l| xs[l] / 8.0);
        same(a.abs(), &|l| xs[l].abs());
        same(Lanes::<LANES>::select(a.gt(b), a, c), &|l| {
            if xs[l] > b[l] {
                xs[l]
            } else {
                c[l]
            }
        });
        same(Lanes::<LANES>::select(!a.le(b), a, c), &|l| {
            if !(xs[l] <= b[l]) {
                xs[l]
            } else {
                c[l]
            }
        });
    }

    #[test]
    fn all_finite_is_every_is_finite() {
        let specials = [
            0.0,
            -0.0,
            1.0,
            -2.5,
            5e-324,
            -5e-324,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        // Every pair and triple of them, at width 1 and in lanes.
        for &a in &specials {
            for &b in &specials {
                assert_eq!(
                    all_finite(a, &[b]),
                    a.is_finite() && b.is_finite(),
                    "{a} {b}"
                );
                for &c in &specials {
                    let want = a.is_finite() && b.is_finite() && c.is_finite();
                    assert_eq!(all_finite(a, &[b, c]), want, "{a} {b} {c}");
                }
            }
        }
        let lane = |k: usize| specials[k % specials.len()];
        let a = Lanes::<LANES>(std::array::from_fn(lane));
        let b = Lanes::<LANES>(std::array::from_fn(|l| lane(l * 5 + 3)));
        let m = all_finite(a, &[b]);
        for l in 0..LANES {
            assert_eq!(
                Lanes::<LANES>::mask_lane(m, l),
                a[l].is_finite() && b[l].is_finite()
            );
        }
    }
}
