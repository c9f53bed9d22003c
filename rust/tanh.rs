//! tanh written once over [`Real`]: the one copy the scalar instance and
//! every lane type run, so width 1 and every lane width and ISA variant give
//! the same bits by construction (libm's tanh, called lane by lane, cost
//! ≈ 15–20 ns a call, four per RK4 step of a Bingham damper).
//!
//! Both branches are computed and blended by masks (no branching on a value):
//! - |x| < 0.625: x + x·z·P(z)/Q(z), z = x², Cephes' rational (Moshier,
//!   Cephes Math Library, tanh.c; its approximation error is 0.04 ulp here);
//! - |x| ≥ 0.625: 1 − 2e/(1 + e), e = exp(−2|x|), |x| held at 20 (where tanh
//!   is 1 in f64); exp by Cody–Waite reduction to r in [−ln2/2, ln2/2], its
//!   Taylor polynomial of degree 13 (truncation 4e-18) by Estrin's scheme,
//!   and 2^k exactly ([`Real::mul_pow2`]).
//!
//! A Bingham damper's force waits on one tanh per RK4 stage, so the lanes
//! run at tanh's latency, not its throughput (benches/README.md, "Latest: tanh on a
//! shorter dependency chain"): every step below that shortens the chain
//! keeps the bits.
//! k is rounded from |x|·(−2·log2 e) in one instruction
//! ([`Real::round_ties_even`]), |x| is held by one `minpd`
//! ([`Real::lesser`]), 2e/(1 + e) is taken as 2p/(2^−k + p) for e = p·2^k
//! (2^−k waits only for k, not for the polynomial; IEEE rounding commutes
//! with the exact scaling by 2^k), and x's sign is folded into the
//! numerator (s·t − s, s = ∓1, is then one addition after the division).
//!
//! The two quotients share one division. Measured against correctly rounded
//! values (mpmath): at most 2 ulp, 1 ulp or more at 9 % of 300,000 points
//! over the domain (libm's tanh: at most 2 ulp too); within 2 ulp of libm
//! over a dense sweep. A compensated form (1 + e as a double-double, the
//! division's remainder, 1 − q with its rounding error carried) cut the
//! 1-ulp share to 6 % but not the maximum, for 12 more operations a call.
//! |x| ≤ 2^-28, ±0 and NaN return x (tanh(x) rounds to x there; a
//! signalling NaN may come back quieted).

use crate::real::Real;

/// Cephes' tanh numerator P(z) and denominator Q(z) (leading 1 omitted), the
/// doubles nearest its 21-digit constants (a test checks them).
const P: [f64; 3] = [
    -9.643_991_794_250_523e-1,
    -9.928_772_310_019_185e1,
    -1.614_687_684_417_084_5e3,
];
const Q: [f64; 3] = [
    1.128_116_784_916_329_3e2,
    2.235_488_390_601_004_5e3,
    4.844_063_053_251_255e3,
];
/// |x| below which the rational branch runs (Cephes' split).
const SPLIT: f64 = 0.625;
/// |x| held here in the exp branch: tanh(20) is 1 in f64 (from 19.06 on).
const SATURATE: f64 = 20.0;
/// 2^-28: below it tanh(x) = x·(1 − x²/3 + …) rounds to x.
const TINY: f64 = 3.725_290_298_461_914e-9;
/// ln 2 split for Cody–Waite: LN2_HI has 32 significant bits, so k·LN2_HI
/// is exact for the |k| ≤ 58 used here (fdlibm's constants).
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// 1/n!, n = 0..=13.
const EXP_TAYLOR: [f64; 14] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362880.0,
    1.0 / 3628800.0,
    1.0 / 39916800.0,
    1.0 / 479001600.0,
    1.0 / 6227020800.0,
];

/// Cephes' P(z) and Q(z) (Horner, the FMAs of both tanh forms).
#[inline(always)]
fn cephes_pq<R: Real>(z: R) -> (R, R) {
    let p = z
        .mul_add(R::splat(P[0]), R::splat(P[1]))
        .mul_add(z, R::splat(P[2]));
    let q = (z + R::splat(Q[0]))
        .mul_add(z, R::splat(Q[1]))
        .mul_add(z, R::splat(Q[2]));
    (p, q)
}

/// exp(−2·h) = p·2^k for h in [0, SATURATE] as (p, k), p in about
/// [2^-1/2, 2^1/2] and k an integer in [−58, 0], to about 1 ulp. k is
/// rounded from h·(−2·log2 e), not from y = −2h: the same product (doubling
/// is exact), one multiplication shorter on the RK4 chain.
#[inline(always)]
fn exp_minus_twice_parts<R: Real>(h: R) -> (R, R) {
    let y = h * R::splat(-2.0);
    let k = (h * R::splat(-2.0 * LOG2E)).round_ties_even();
    let r = k.mul_add(R::splat(-LN2_HI), y);
    let r = k.mul_add(R::splat(-LN2_LO), r);
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = r.mul_add(R::splat(EXP_TAYLOR[1]), R::splat(EXP_TAYLOR[0]));
    let p23 = r.mul_add(R::splat(EXP_TAYLOR[3]), R::splat(EXP_TAYLOR[2]));
    let p45 = r.mul_add(R::splat(EXP_TAYLOR[5]), R::splat(EXP_TAYLOR[4]));
    let p67 = r.mul_add(R::splat(EXP_TAYLOR[7]), R::splat(EXP_TAYLOR[6]));
    let p89 = r.mul_add(R::splat(EXP_TAYLOR[9]), R::splat(EXP_TAYLOR[8]));
    let p1011 = r.mul_add(R::splat(EXP_TAYLOR[11]), R::splat(EXP_TAYLOR[10]));
    let p1213 = r.mul_add(R::splat(EXP_TAYLOR[13]), R::splat(EXP_TAYLOR[12]));
    let q0 = r2.mul_add(p23, p01);
    let q1 = r2.mul_add(p67, p45);
    let q2 = r2.mul_add(p1011, p89);
    let s0 = r4.mul_add(q1, q0);
    let s1 = r4.mul_add(p1213, q2);
    (r8.mul_add(s1, s0), k)
}

/// exp(−2·h) for h in [0, SATURATE], to about 1 ulp.
#[inline(always)]
fn exp_minus_twice<R: Real>(h: R) -> R {
    let (p, k) = exp_minus_twice_parts(h);
    p.mul_pow2(k)
}

/// 2e/(1 + e) for e = exp(−2h) = p·2^k is 2p/(2^−k + p), with the same bits
/// (both sums and the quotient are 2^−k times the unscaled ones, exact for
/// these normal k and p, and IEEE rounding commutes with it), and the
/// scaling is off the RK4 chain (2^−k waits only for k): (p, 2^−k + p).
#[inline(always)]
fn exp_ratio_parts<R: Real>(h: R) -> (R, R) {
    let (p, k) = exp_minus_twice_parts(h);
    (p, R::splat(1.0).mul_pow2(-k) + p)
}

/// tanh(x), the same bits for every [`Real`] (module documentation).
///
/// Inlined in optimised builds (it must be compiled with the lane kernel's
/// target features); out of line in debug builds, where every temporary of
/// an inlined function takes its own slot in the kernel's frame (already
/// ≈ 2 MB there, the size of a test thread's stack). The same IEEE
/// operations either way, so the same bits.
#[cfg_attr(not(debug_assertions), inline(always))]
#[cfg_attr(debug_assertions, inline(never))]
pub fn tanh<R: Real>(x: R) -> R {
    let one = R::splat(1.0);
    let a = x.abs();
    let small = a.lt(R::splat(SPLIT));
    let held = a.lesser(R::splat(SATURATE));
    // The exp branch gives 1 − t on |x|, t = 2p/(2^−k + p), and x's sign:
    // s·t − s, s = −1 for x ≥ 0 and +1 below (t − 1 = −(1 − t) exactly).
    // s·t is exact, so that is one addition after the division, with s in
    // its numerator (p·2s, exact): no operation for the sign on the chain.
    let neg = x.lt(R::splat(0.0));
    let two_s = R::select(neg, R::splat(2.0), R::splat(-2.0));
    let minus_s = R::select(neg, -one, one);
    if R::all(!small) {
        // No lane on the rational branch (a Bingham damper's stroke rates
        // mostly well beyond v_eps): the exp branch alone, the same bits.
        // Every lane is at least SPLIT or NaN, so no TINY select: a NaN
        // lane adds x itself, and the sum is x (quieted, as arithmetic on x
        // would; the selects return a signalling NaN unchanged).
        let (p, den) = exp_ratio_parts(held);
        return (p * two_s) / den + R::select(x.eq(x), minus_s, x);
    }
    // The rational branch's correction x·z·P(z) / Q(z).
    let z = x * x;
    let (p, q) = cephes_pq(z);
    // The exp branch's 2e/(1 + e), e = exp(−2|x|) (NaN becomes SATURATE
    // here; the last select returns it). One division for both branches.
    let (p_e, den_e) = exp_ratio_parts(held);
    let num = R::select(small, x * z * p, p_e * two_s);
    let den = R::select(small, q, den_e);
    // x + t, or s·t − s.
    let th = num / den + R::select(small, x, minus_s);
    R::select(a.gt(R::splat(TINY)), th, x)
}

/// tanh(x) = n/d for x ≥ 0 as a fraction, not divided (for a caller that
/// folds it into a division of its own: Bouc–Wen's closed-form z update and
/// the Bingham inverse, rust/damper.rs): the same two branches as [`tanh`], n = x·(Q(z) +
/// z·P(z)) over d = Q(z) below [`SPLIT`] (z = x²), n = 1 − e over
/// d = 1 + e at and above it (e = exp(−2x), x held at `SATURATE`; NaN gives
/// the exp branch at `SATURATE`). `EXP = false` computes the rational branch
/// only, for a block whose every lane is below [`SPLIT`] (the caller tests
/// [`all_rational`]): the bits of those lanes are the same either way.
#[cfg_attr(not(debug_assertions), inline(always))]
#[cfg_attr(debug_assertions, inline(never))]
pub fn tanh_fraction<R: Real, const EXP: bool>(x: R) -> (R, R) {
    let one = R::splat(1.0);
    let small = x.lt(R::splat(SPLIT));
    let held = R::select(x.lt(R::splat(SATURATE)), x, R::splat(SATURATE));
    if EXP && R::all(!small) {
        // No lane on the rational branch: the exp branch alone, the same bits.
        let e = exp_minus_twice(held);
        return (one - e, one + e);
    }
    let z = x * x;
    let (p, q) = cephes_pq(z);
    let n_r = x * z.mul_add(p, q);
    if !EXP {
        return (n_r, q);
    }
    let e = exp_minus_twice(held);
    (R::select(small, n_r, one - e), R::select(small, q, one + e))
}

/// Every lane of `x` is below the rational branch's split (false for NaN):
/// [`tanh_fraction`] needs no exp.
#[inline(always)]
pub fn all_rational<R: Real>(x: R) -> bool {
    R::all(x.lt(R::splat(SPLIT)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::real::{Lanes, LANES};

    /// |a − b| in ulps of b (b finite).
    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        let b = b.abs();
        let ulp = f64::from_bits(b.to_bits() + 1) - b;
        (a.abs() - b).abs() / ulp
    }

    /// A geometric sweep of |x| from the smallest subnormal to 40 (ratio
    /// 1 + 1e-4: 7.5e6 points, every subnormal step of one bit up to
    /// 1e4 bits) with both signs, plus 4e4 consecutive doubles around the
    /// branch split, 0.55, the saturation and the tiny cut.
    fn sweep(mut f: impl FnMut(f64)) {
        let mut x = f64::from_bits(1);
        while x < 40.0 {
            f(x);
            f(-x);
            x = (x * (1.0 + 1e-4)).max(f64::from_bits(x.to_bits() + 1));
        }
        for centre in [SPLIT, 0.55, 19.06, SATURATE, TINY] {
            let mut v = centre;
            let mut w = centre;
            for _ in 0..20_000 {
                f(v);
                f(-v);
                f(w);
                f(-w);
                v = f64::from_bits(v.to_bits() + 1);
                w = f64::from_bits(w.to_bits() - 1);
            }
        }
    }

    #[test]
    fn tanh_is_within_2_ulp_of_libm_and_exactly_odd() {
        let mut worst = (0.0, 0.0);
        sweep(|x| {
            let t = tanh(x);
            let e = ulps(t, x.tanh());
            if e > worst.0 {
                worst = (e, x);
            }
            assert_eq!(tanh(-x).to_bits(), (-t).to_bits(), "odd at {x:e}");
            assert!(t.abs() <= 1.0);
        });
        // Measured: 2 ulp (at x ≈ 0.0586; over 1.4e10 points of this sweep
        // at ratio 1 + 1e-7, 2 ulp at 1.7e-5 of them, never 3).
        assert!(worst.0 <= 2.0, "{} ulp at {:e}", worst.0, worst.1);
    }

    /// Correctly rounded tanh at 4,002 points over the whole domain, from
    /// mpmath at 160 bits (rust/testdata/tanh_truth.py writes the file).
    #[test]
    fn tanh_is_within_2_ulp_of_the_correctly_rounded_value() {
        let text = include_str!("testdata/tanh_truth.txt");
        let (mut worst, mut worst_libm, mut n) = (0.0f64, 0.0f64, 0);
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let mut it = line.split_whitespace();
            let mut next = || f64::from_bits(u64::from_str_radix(it.next().unwrap(), 16).unwrap());
            let (x, want) = (next(), next());
            worst = worst.max(ulps(tanh(x), want));
            worst_libm = worst_libm.max(ulps(x.tanh(), want));
            n += 1;
        }
        assert!(n >= 4000, "{n} points");
        // Measured: 2 ulp (libm's tanh on the same points: 2).
        assert!(worst <= 2.0, "{worst} ulp (libm {worst_libm})");
    }

    #[test]
    fn the_constants_are_cephes_and_fdlibm_to_the_nearest_double() {
        // Cephes tanh.c, fdlibm e_exp.c, as printed there.
        let p: [f64; 3] = [
            "-9.64399179425052238628E-1".parse().unwrap(),
            "-9.92877231001918586564E1".parse().unwrap(),
            "-1.61468768441708447952E3".parse().unwrap(),
        ];
        let q: [f64; 3] = [
            "1.12811678491632931402E2".parse().unwrap(),
            "2.23548839060100448583E3".parse().unwrap(),
            "4.84406305325125486048E3".parse().unwrap(),
        ];
        assert_eq!(p.map(f64::to_bits), P.map(f64::to_bits));
        assert_eq!(q.map(f64::to_bits), Q.map(f64::to_bits));
        let hi: f64 = "6.93147180369123816490e-01".parse().unwrap();
        let lo: f64 = "1.90821492927058770002e-10".parse().unwrap();
        assert_eq!(
            (hi.to_bits(), lo.to_bits()),
            (LN2_HI.to_bits(), LN2_LO.to_bits())
        );
        // LN2_HI's low 21 bits are zero: k·LN2_HI is exact for |k| < 2^21.
        assert_eq!(LN2_HI.to_bits() & ((1 << 21) - 1), 0);
        assert_eq!(hi + lo, std::f64::consts::LN_2);
    }

    #[test]
    fn tanh_special_values() {
        let cases = [
            (0.0, 0.0),
            (-0.0, -0.0),
            (f64::INFINITY, 1.0),
            (f64::NEG_INFINITY, -1.0),
            (f64::MAX, 1.0),
            (-f64::MAX, -1.0),
            (19.1, 1.0),
            (700.0, 1.0),
            (f64::from_bits(1), f64::from_bits(1)),
            (-f64::MIN_POSITIVE, -f64::MIN_POSITIVE),
            (1e-300, 1e-300),
            (TINY, TINY),
        ];
        for (x, want) in cases {
            assert_eq!(tanh(x).to_bits(), want.to_bits(), "tanh({x:e})");
        }
        assert!(tanh(f64::NAN).is_nan());
        assert_eq!(tanh(-f64::NAN).to_bits(), (-f64::NAN).to_bits());
        // tanh(19) = 1 − 6.3e-17 rounds below 1; from 19.06 on it is 1.
        assert!(tanh(19.0) < 1.0 && tanh(19.1) == 1.0);
    }

    #[test]
    fn tanh_of_a_lane_block_is_the_width_1_tanh_lane_by_lane() {
        let mut xs = Vec::new();
        sweep(|x| {
            if xs.len() < 400_000 {
                xs.push(x);
            }
        });
        xs.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 0.0]);
        for chunk in xs.chunks(LANES) {
            let v = Lanes::<LANES>::from_fn(|l| chunk[l % chunk.len()]);
            let t = tanh(v);
            for l in 0..LANES {
                assert_eq!(t[l].to_bits(), tanh(v[l]).to_bits(), "{:e}", v[l]);
            }
        }
    }
}
