//! [`Real`] for the AVX variants of the lane kernel: 16 lanes in two
//! AVX-512 registers, 8 lanes in two AVX2 registers. Register types (not
//! arrays) keep every intermediate of a stage in registers; an array-backed
//! lane type leaves them on the stack, one store and load per operation.
//!
//! Every operation is the IEEE operation of `f64` lane by lane — comparisons
//! are ordered and quiet like Rust's, `max` follows `f64::max` on NaN, `mul_add`
//! is one fused operation like `f64::mul_add` — so these give the bits of the
//! scalar instance. powf goes through libm lane by lane; tanh is the generic
//! one of rust/tanh.rs, built from these operations.
//!
//! These types may only be used inside functions compiled with the matching
//! target features, on a CPU that has them (rust/lanes.rs checks the CPU and
//! instantiates the kernel with them only inside such functions).

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use crate::real::Real;

macro_rules! via_array {
    ($t:ident, $w:expr) => {
        impl $t {
            #[inline(always)]
            fn to_array(self) -> [f64; $w] {
                // SAFETY: same size, every bit pattern is an f64.
                unsafe { std::mem::transmute::<$t, [f64; $w]>(self) }
            }
            #[inline(always)]
            fn from_array(a: [f64; $w]) -> Self {
                // SAFETY: same size, every bit pattern is valid.
                unsafe { std::mem::transmute::<[f64; $w], $t>(a) }
            }
        }
    };
}

// ------------------------------------------------------------- AVX-512F x 2

/// 16 lanes in two AVX-512 registers.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub struct F64x16([__m512d; 2]);

/// One mask bit per lane.
#[derive(Clone, Copy, Debug)]
pub struct M16([__mmask8; 2]);

via_array!(F64x16, 16);

impl Default for F64x16 {
    fn default() -> Self {
        F64x16::from_array([0.0; 16])
    }
}

macro_rules! z2 {
    ($a:expr, $b:expr, $f:ident) => {
        // SAFETY: only used inside AVX-512F code on a CPU that has it.
        unsafe { F64x16([$f($a.0[0], $b.0[0]), $f($a.0[1], $b.0[1])]) }
    };
}

impl Add for F64x16 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        z2!(self, o, _mm512_add_pd)
    }
}
impl Sub for F64x16 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        z2!(self, o, _mm512_sub_pd)
    }
}
impl Mul for F64x16 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        z2!(self, o, _mm512_mul_pd)
    }
}
impl Div for F64x16 {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        z2!(self, o, _mm512_div_pd)
    }
}
impl Neg for F64x16 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        // SAFETY: AVX-512F code only. Flip the sign bit (0 − x would turn −0 into +0).
        unsafe {
            let s = _mm512_set1_epi64(i64::MIN);
            let f = |a: __m512d| _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(a), s));
            F64x16([f(self.0[0]), f(self.0[1])])
        }
    }
}
impl BitAnd for M16 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        M16([self.0[0] & o.0[0], self.0[1] & o.0[1]])
    }
}
impl BitOr for M16 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        M16([self.0[0] | o.0[0], self.0[1] | o.0[1]])
    }
}
impl Not for M16 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        M16([!self.0[0], !self.0[1]])
    }
}

macro_rules! zcmp {
    ($a:expr, $b:expr, $p:ident) => {
        // SAFETY: AVX-512F code only.
        unsafe {
            M16([
                _mm512_cmp_pd_mask::<$p>($a.0[0], $b.0[0]),
                _mm512_cmp_pd_mask::<$p>($a.0[1], $b.0[1]),
            ])
        }
    };
}

impl Real for F64x16 {
    type Mask = M16;
    const WIDTH: usize = 16;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        // SAFETY: AVX-512F code only.
        unsafe { F64x16([_mm512_set1_pd(v), _mm512_set1_pd(v)]) }
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        // A plain loop: std::array::from_fn is not always inlined, and this
        // gathers per-lane base motion at every stage.
        let mut a = [0.0; Self::WIDTH];
        for (l, v) in a.iter_mut().enumerate() {
            *v = f(l);
        }
        Self::from_array(a)
    }
    #[inline(always)]
    fn lane(&self, l: usize) -> f64 {
        self.to_array()[l]
    }
    #[inline(always)]
    fn set_lane(&mut self, l: usize, v: f64) {
        let mut a = self.to_array();
        a[l] = v;
        *self = Self::from_array(a);
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        // SAFETY: AVX-512F code only (FMA is part of AVX-512F).
        unsafe {
            F64x16([
                _mm512_fmadd_pd(self.0[0], a.0[0], b.0[0]),
                _mm512_fmadd_pd(self.0[1], a.0[1], b.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        // SAFETY: AVX-512F code only.
        unsafe { F64x16([_mm512_abs_pd(self.0[0]), _mm512_abs_pd(self.0[1])]) }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: AVX-512F code only.
        unsafe { F64x16([_mm512_sqrt_pd(self.0[0]), _mm512_sqrt_pd(self.0[1])]) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        // maxpd(a, b) gives b when either is NaN; f64::max gives a when b is.
        let m = z2!(self, o, _mm512_max_pd);
        Self::select(o.eq(o), m, self)
    }
    #[inline(always)]
    fn peak(self, sample: Self) -> Self {
        // maxpd(a, b) = if a > b { a } else { b }: the running maximum's
        // select in one instruction (NaN a or equal values give b).
        z2!(sample, self, _mm512_max_pd)
    }
    #[inline(always)]
    fn lesser(self, cap: Self) -> Self {
        // minpd(a, b) = if a < b { a } else { b } (NaN a gives b).
        z2!(self, cap, _mm512_min_pd)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        // SAFETY: AVX-512F code only. Round to nearest even, no exceptions.
        unsafe {
            F64x16([
                _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                    self.0[0],
                ),
                _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                    self.0[1],
                ),
            ])
        }
    }
    #[inline(always)]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        let (lo, hi) = (Self::splat(lo), Self::splat(hi));
        let x = Self::select(self.lt(lo), lo, self);
        Self::select(x.gt(hi), hi, x)
    }
    #[inline(always)]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        let above = Self::select(self.ge(lo), self, lo);
        Self::select(above.le(hi), above, hi)
    }
    #[inline(always)]
    fn mul_pow2(self, k: Self) -> Self {
        // SAFETY: AVX-512F code only. scalef: self·2^floor(k), exact here.
        unsafe {
            F64x16([
                _mm512_scalef_pd(self.0[0], k.0[0]),
                _mm512_scalef_pd(self.0[1], k.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        let (mut a, e) = (self.to_array(), e.to_array());
        for (x, e) in a.iter_mut().zip(e) {
            *x = x.powf(e);
        }
        Self::from_array(a)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M16 {
        zcmp!(self, o, _CMP_GT_OQ)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M16 {
        zcmp!(self, o, _CMP_LT_OQ)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M16 {
        zcmp!(self, o, _CMP_GE_OQ)
    }
    #[inline(always)]
    fn le(self, o: Self) -> M16 {
        zcmp!(self, o, _CMP_LE_OQ)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M16 {
        zcmp!(self, o, _CMP_EQ_OQ)
    }
    #[inline(always)]
    fn is_finite(self) -> M16 {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
    #[inline(always)]
    fn select(m: M16, a: Self, b: Self) -> Self {
        // SAFETY: AVX-512F code only. blend(k, x, y) takes y where k is set.
        unsafe {
            F64x16([
                _mm512_mask_blend_pd(m.0[0], b.0[0], a.0[0]),
                _mm512_mask_blend_pd(m.0[1], b.0[1], a.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn mask(b: bool) -> M16 {
        let v = if b { 0xff } else { 0 };
        M16([v, v])
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> M16 {
        let mut m = [0u8; 2];
        for l in 0..16 {
            m[l / 8] |= (f(l) as u8) << (l % 8);
        }
        M16(m)
    }
    #[inline(always)]
    fn mask_lane(m: M16, l: usize) -> bool {
        (m.0[l / 8] >> (l % 8)) & 1 == 1
    }
    #[inline(always)]
    fn all(m: M16) -> bool {
        m.0[0] == 0xff && m.0[1] == 0xff
    }
}

// ----------------------------------------------------------------- AVX2 x 2

/// 8 lanes in two AVX2 registers.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub struct F64x8([__m256d; 2]);

/// A full-width bit mask per lane.
#[derive(Clone, Copy, Debug)]
pub struct M8([__m256d; 2]);

via_array!(F64x8, 8);

impl Default for F64x8 {
    fn default() -> Self {
        F64x8::from_array([0.0; 8])
    }
}

macro_rules! y2 {
    ($a:expr, $b:expr, $f:ident) => {
        // SAFETY: only used inside AVX2 + FMA code on a CPU that has them.
        unsafe { F64x8([$f($a.0[0], $b.0[0]), $f($a.0[1], $b.0[1])]) }
    };
}

impl Add for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        y2!(self, o, _mm256_add_pd)
    }
}
impl Sub for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        y2!(self, o, _mm256_sub_pd)
    }
}
impl Mul for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        y2!(self, o, _mm256_mul_pd)
    }
}
impl Div for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        y2!(self, o, _mm256_div_pd)
    }
}
impl Neg for F64x8 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        // SAFETY: AVX2 code only. Flip the sign bit.
        unsafe {
            let s = _mm256_set1_pd(-0.0);
            F64x8([_mm256_xor_pd(self.0[0], s), _mm256_xor_pd(self.0[1], s)])
        }
    }
}
impl BitAnd for M8 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        // SAFETY: AVX2 code only.
        unsafe {
            M8([
                _mm256_and_pd(self.0[0], o.0[0]),
                _mm256_and_pd(self.0[1], o.0[1]),
            ])
        }
    }
}
impl BitOr for M8 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        // SAFETY: AVX2 code only.
        unsafe {
            M8([
                _mm256_or_pd(self.0[0], o.0[0]),
                _mm256_or_pd(self.0[1], o.0[1]),
            ])
        }
    }
}
impl Not for M8 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        // SAFETY: AVX2 code only.
        unsafe {
            let ones = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
            M8([
                _mm256_xor_pd(self.0[0], ones),
                _mm256_xor_pd(self.0[1], ones),
            ])
        }
    }
}

macro_rules! ycmp {
    ($a:expr, $b:expr, $p:ident) => {
        // SAFETY: AVX2 code only.
        unsafe {
            M8([
                _mm256_cmp_pd::<$p>($a.0[0], $b.0[0]),
                _mm256_cmp_pd::<$p>($a.0[1], $b.0[1]),
            ])
        }
    };
}

impl Real for F64x8 {
    type Mask = M8;
    const WIDTH: usize = 8;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        // SAFETY: AVX2 code only.
        unsafe { F64x8([_mm256_set1_pd(v), _mm256_set1_pd(v)]) }
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        // A plain loop: std::array::from_fn is not always inlined, and this
        // gathers per-lane base motion at every stage.
        let mut a = [0.0; Self::WIDTH];
        for (l, v) in a.iter_mut().enumerate() {
            *v = f(l);
        }
        Self::from_array(a)
    }
    #[inline(always)]
    fn lane(&self, l: usize) -> f64 {
        self.to_array()[l]
    }
    #[inline(always)]
    fn set_lane(&mut self, l: usize, v: f64) {
        let mut a = self.to_array();
        a[l] = v;
        *self = Self::from_array(a);
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        // SAFETY: AVX2 + FMA code only.
        unsafe {
            F64x8([
                _mm256_fmadd_pd(self.0[0], a.0[0], b.0[0]),
                _mm256_fmadd_pd(self.0[1], a.0[1], b.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        // SAFETY: AVX2 code only. Clear the sign bit.
        unsafe {
            let m = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
            F64x8([_mm256_and_pd(self.0[0], m), _mm256_and_pd(self.0[1], m)])
        }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: AVX2 code only.
        unsafe { F64x8([_mm256_sqrt_pd(self.0[0]), _mm256_sqrt_pd(self.0[1])]) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        // maxpd(a, b) gives b when either is NaN; f64::max gives a when b is.
        let m = y2!(self, o, _mm256_max_pd);
        Self::select(o.eq(o), m, self)
    }
    #[inline(always)]
    fn peak(self, sample: Self) -> Self {
        // maxpd(a, b) = if a > b { a } else { b }: the running maximum's
        // select in one instruction (NaN a or equal values give b).
        y2!(sample, self, _mm256_max_pd)
    }
    #[inline(always)]
    fn lesser(self, cap: Self) -> Self {
        // minpd(a, b) = if a < b { a } else { b } (NaN a gives b).
        y2!(self, cap, _mm256_min_pd)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        // SAFETY: AVX2 code only (roundpd is SSE4.1/AVX). Nearest even.
        unsafe {
            F64x8([
                _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(self.0[0]),
                _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(self.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        let (lo, hi) = (Self::splat(lo), Self::splat(hi));
        let x = Self::select(self.lt(lo), lo, self);
        Self::select(x.gt(hi), hi, x)
    }
    #[inline(always)]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        let above = Self::select(self.ge(lo), self, lo);
        Self::select(above.le(hi), above, hi)
    }
    #[inline(always)]
    fn mul_pow2(self, k: Self) -> Self {
        // SAFETY: AVX2 code only. k + 2^52 + 1023 holds k + 1023 in its low
        // mantissa bits; shifted into the exponent field that is 2^k.
        // (Written out: a closure would be compiled without AVX2.)
        unsafe {
            let bias = _mm256_set1_pd(4_503_599_627_370_496.0 + 1023.0);
            let b0 = _mm256_castpd_si256(_mm256_add_pd(k.0[0], bias));
            let b1 = _mm256_castpd_si256(_mm256_add_pd(k.0[1], bias));
            F64x8([
                _mm256_mul_pd(self.0[0], _mm256_castsi256_pd(_mm256_slli_epi64::<52>(b0))),
                _mm256_mul_pd(self.0[1], _mm256_castsi256_pd(_mm256_slli_epi64::<52>(b1))),
            ])
        }
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        let (mut a, e) = (self.to_array(), e.to_array());
        for (x, e) in a.iter_mut().zip(e) {
            *x = x.powf(e);
        }
        Self::from_array(a)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M8 {
        ycmp!(self, o, _CMP_GT_OQ)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M8 {
        ycmp!(self, o, _CMP_LT_OQ)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M8 {
        ycmp!(self, o, _CMP_GE_OQ)
    }
    #[inline(always)]
    fn le(self, o: Self) -> M8 {
        ycmp!(self, o, _CMP_LE_OQ)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M8 {
        ycmp!(self, o, _CMP_EQ_OQ)
    }
    #[inline(always)]
    fn is_finite(self) -> M8 {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
    #[inline(always)]
    fn select(m: M8, a: Self, b: Self) -> Self {
        // SAFETY: AVX2 code only. blendv(x, y, m) takes y where m is set.
        unsafe {
            F64x8([
                _mm256_blendv_pd(b.0[0], a.0[0], m.0[0]),
                _mm256_blendv_pd(b.0[1], a.0[1], m.0[1]),
            ])
        }
    }
    #[inline(always)]
    fn mask(b: bool) -> M8 {
        Self::mask_from_fn(|_| b)
    }
    #[inline(always)]
    fn mask_from_fn(mut f: impl FnMut(usize) -> bool) -> M8 {
        let bits: [u64; 8] = std::array::from_fn(|l| (f(l) as u64).wrapping_neg());
        // SAFETY: same size, any bit pattern.
        unsafe { std::mem::transmute::<[u64; 8], M8>(bits) }
    }
    #[inline(always)]
    fn mask_lane(m: M8, l: usize) -> bool {
        // SAFETY: same size, any bit pattern.
        let bits = unsafe { std::mem::transmute::<M8, [u64; 8]>(m) };
        bits[l] != 0
    }
    #[inline(always)]
    fn all(m: M8) -> bool {
        // SAFETY: AVX2 code only.
        unsafe { _mm256_movemask_pd(m.0[0]) == 0xf && _mm256_movemask_pd(m.0[1]) == 0xf }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::select::peak;

    /// Running maxima (current, sample) where maxpd's operand rules matter:
    /// NaN on either side, zeros of both signs, equal values.
    const PAIRS: [(f64, f64); 16] = [
        (1.0, 2.0),
        (2.0, 1.0),
        (0.0, -0.0),
        (-0.0, 0.0),
        (f64::NAN, 1.0),
        (1.0, f64::NAN),
        (f64::NAN, f64::NAN),
        (3.0, 3.0),
        (-1.0, f64::INFINITY),
        (f64::INFINITY, -1.0),
        (f64::NEG_INFINITY, -5.0),
        (-5.0, f64::NEG_INFINITY),
        (1e-300, -1e-300),
        (-2.5, -2.5),
        (7.0, -0.0),
        (-0.0, -0.0),
    ];

    #[target_feature(enable = "avx512f,fma")]
    unsafe fn peaks_avx512() -> [f64; 16] {
        let cur = F64x16::from_fn(|l| PAIRS[l].0);
        let sample = F64x16::from_fn(|l| PAIRS[l].1);
        cur.peak(sample).to_array()
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn peaks_avx2() -> [f64; 16] {
        let mut out = [0.0; 16];
        for half in 0..2 {
            let cur = F64x8::from_fn(|l| PAIRS[8 * half + l].0);
            let sample = F64x8::from_fn(|l| PAIRS[8 * half + l].1);
            out[8 * half..8 * half + 8].copy_from_slice(&cur.peak(sample).to_array());
        }
        out
    }

    #[test]
    fn peak_is_the_scalar_select_bit_for_bit() {
        let want: Vec<u64> = PAIRS.iter().map(|&(c, s)| peak(c, s).to_bits()).collect();
        let check = |got: [f64; 16], isa: &str| {
            for (l, g) in got.iter().enumerate() {
                assert_eq!(g.to_bits(), want[l], "{isa}: {:?}", PAIRS[l]);
            }
        };
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX-512F and FMA.
            check(unsafe { peaks_avx512() }, "avx512");
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA.
            check(unsafe { peaks_avx2() }, "avx2");
        }
    }

    #[target_feature(enable = "avx512f,fma")]
    unsafe fn lesser_round_avx512(a: [f64; 16], b: [f64; 16]) -> ([f64; 16], [f64; 16]) {
        let (a, b) = (F64x16::from_array(a), F64x16::from_array(b));
        (a.lesser(b).to_array(), a.round_ties_even().to_array())
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn lesser_round_avx2(a: [f64; 8], b: [f64; 8]) -> ([f64; 8], [f64; 8]) {
        let (a, b) = (F64x8::from_array(a), F64x8::from_array(b));
        (a.lesser(b).to_array(), a.round_ties_even().to_array())
    }

    /// `lesser` is the select `if a < b { a } else { b }` and
    /// `round_ties_even` is std's, bit for bit, at width 1, in the portable
    /// lanes and in both AVX variants: NaN, zeros of both signs, ties of
    /// both parities, values that round to −0, up to 2^51.
    #[test]
    fn lesser_and_round_ties_even_are_the_same_bits_in_every_variant() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.3,
            -0.3,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            f64::NAN,
        ];
        xs.extend((-400..=400).map(|i| i as f64 * 0.25));
        xs.extend([
            f64::from_bits(1),
            -f64::MIN_POSITIVE,
            2f64.powi(51) - 0.5,
            -(2f64.powi(51) - 1.5),
        ]);
        let mut x = 1e-3;
        while x < 2f64.powi(50) {
            xs.extend([x, -x]);
            x *= 1.013;
        }
        let same = |got: f64, want: f64, what: &str| {
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{what}: {got:e} vs {want:e}"
            );
        };
        let avx512 = is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma");
        let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        let caps = [1.0, -0.0, 0.0, 20.0, f64::NAN, f64::INFINITY, -2.5, 3e-300];
        for (c, chunk) in xs.chunks(16).enumerate() {
            let a: [f64; 16] = std::array::from_fn(|l| chunk[l % chunk.len()]);
            let b: [f64; 16] = std::array::from_fn(|l| caps[(c + l) % caps.len()]);
            let want_min: [f64; 16] =
                std::array::from_fn(|l| if a[l] < b[l] { a[l] } else { b[l] });
            let want_round = a.map(f64::round_ties_even);
            let lanes = crate::real::Lanes::<16>::from_fn(|l| a[l]);
            let caps16 = crate::real::Lanes::<16>::from_fn(|l| b[l]);
            for l in 0..16 {
                same(Real::lesser(a[l], b[l]), want_min[l], "lesser, width 1");
                same(Real::round_ties_even(a[l]), want_round[l], "round, width 1");
                same(lanes.lesser(caps16)[l], want_min[l], "lesser, portable");
                same(lanes.round_ties_even()[l], want_round[l], "round, portable");
            }
            if avx512 {
                // SAFETY: the CPU has AVX-512F and FMA (checked above).
                let (m, r) = unsafe { lesser_round_avx512(a, b) };
                for l in 0..16 {
                    same(m[l], want_min[l], "lesser, avx512");
                    same(r[l], want_round[l], "round, avx512");
                }
            }
            if avx2 {
                for h in 0..2 {
                    let (a8, b8) = (
                        std::array::from_fn(|l| a[8 * h + l]),
                        std::array::from_fn(|l| b[8 * h + l]),
                    );
                    // SAFETY: the CPU has AVX2 and FMA (checked above).
                    let (m, r) = unsafe { lesser_round_avx2(a8, b8) };
                    for l in 0..8 {
                        same(m[l], want_min[8 * h + l], "lesser, avx2");
                        same(r[l], want_round[8 * h + l], "round, avx2");
                    }
                }
            }
        }
    }

    /// Doubles over the whole range of tanh's argument: a geometric sweep
    /// of both signs, ±0, ±inf and NaN.
    fn inputs() -> Vec<f64> {
        let mut xs = vec![0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        let mut x = f64::from_bits(1);
        while x < 1e3 {
            xs.extend([x, -x]);
            x = (x * 1.001).max(f64::from_bits(x.to_bits() + 1));
        }
        xs
    }

    #[target_feature(enable = "avx512f,fma")]
    unsafe fn tanh_avx512(x: [f64; 16], k: [f64; 16]) -> ([f64; 16], [f64; 16], [f64; 16]) {
        let (x, k) = (F64x16::from_array(x), F64x16::from_array(k));
        (
            x.tanh().to_array(),
            x.mul_pow2(k).to_array(),
            x.sqrt().to_array(),
        )
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn tanh_avx2(x: [f64; 8], k: [f64; 8]) -> ([f64; 8], [f64; 8], [f64; 8]) {
        let (x, k) = (F64x8::from_array(x), F64x8::from_array(k));
        (
            x.tanh().to_array(),
            x.mul_pow2(k).to_array(),
            x.sqrt().to_array(),
        )
    }

    /// tanh, mul_pow2 and sqrt of both AVX variants give the width-1 bits.
    #[test]
    fn tanh_of_every_avx_variant_is_the_width_1_tanh() {
        let xs = inputs();
        let k_of = |i: usize| (i % 117) as f64 - 60.0;
        let avx512 = is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma");
        let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        for (c, chunk) in xs.chunks(16).enumerate() {
            let x: [f64; 16] = std::array::from_fn(|l| chunk[l % chunk.len()]);
            let k: [f64; 16] = std::array::from_fn(|l| k_of(c * 16 + l));
            let want_t = x.map(Real::tanh);
            let want_s = x.map(f64::sqrt);
            let want_p: [f64; 16] = std::array::from_fn(|l| Real::mul_pow2(x[l], k[l]));
            let same = |got: &[f64], want: &[f64], off: usize| {
                for l in 0..got.len() {
                    let ok = got[l].to_bits() == want[l].to_bits()
                        || (got[l].is_nan() && want[l].is_nan());
                    assert!(ok, "{:e}: {:e} vs {:e}", x[off + l], got[l], want[l]);
                }
            };
            if avx512 {
                // SAFETY: the CPU has AVX-512F and FMA (checked above).
                let (t, p, r) = unsafe { tanh_avx512(x, k) };
                same(&t, &want_t, 0);
                same(&r, &want_s, 0);
                // mul_pow2 is exact only for normal products.
                for l in 0..16 {
                    if want_p[l].is_normal() {
                        same(&p[l..=l], &want_p[l..=l], l);
                    }
                }
            }
            if avx2 {
                for h in 0..2 {
                    let (x8, k8) = (
                        std::array::from_fn(|l| x[8 * h + l]),
                        std::array::from_fn(|l| k[8 * h + l]),
                    );
                    // SAFETY: the CPU has AVX2 and FMA (checked above).
                    let (t, p, r) = unsafe { tanh_avx2(x8, k8) };
                    same(&t, &want_t[8 * h..8 * h + 8], 8 * h);
                    same(&r, &want_s[8 * h..8 * h + 8], 8 * h);
                    for l in 0..8 {
                        if want_p[8 * h + l].is_normal() {
                            same(&p[l..=l], &want_p[8 * h + l..=8 * h + l], 8 * h + l);
                        }
                    }
                }
            }
        }
    }
}
