//! Branch-free numeric helpers shared by the scalar path and the lane
//! kernel, so both perform the same operations (same bits) and the lanes
//! vectorise: f64::max/min's NaN rules would cost extra blends.

/// Clamp to [lo, hi] as two selects; NaN maps to lo.
#[inline(always)]
pub fn clamp_to(raw: f64, lo: f64, hi: f64) -> f64 {
    let above = if raw >= lo { raw } else { lo };
    if above <= hi {
        above
    } else {
        hi
    }
}

/// Running maximum as a select; a NaN sample is skipped, as f64::max would.
#[inline(always)]
pub fn peak(current: f64, sample: f64) -> f64 {
    if sample > current {
        sample
    } else {
        current
    }
}

/// `if c { a } else { b }` as bit operations. In the lane kernel a select
/// that may keep the old value compiles to a masked store (vmaskmovpd, slow);
/// this always writes, so the loop stays plain SIMD.
#[inline(always)]
pub fn blend(c: bool, a: f64, b: f64) -> f64 {
    let m = (c as u64).wrapping_neg();
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// `current` if it is below `cap`, else `cap` (a NaN `current` gives `cap`):
/// x86's `minpd(current, cap)`, exactly, as a select.
#[inline(always)]
pub fn lesser(current: f64, cap: f64) -> f64 {
    if current < cap {
        current
    } else {
        cap
    }
}

/// `peak` through `blend`, for the lanes.
#[inline(always)]
pub fn peak_blend(current: f64, sample: f64) -> f64 {
    blend(sample > current, sample, current)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_and_peak_match_the_std_versions_on_ordinary_numbers() {
        for raw in [
            -1e9,
            -1.0,
            0.5,
            200.0,
            1e3,
            2e4,
            3e4,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(clamp_to(raw, 200.0, 2e4), raw.max(200.0).min(2e4));
            assert_eq!(peak(1.0, raw), raw.max(1.0));
        }
        assert_eq!(clamp_to(f64::NAN, 200.0, 2e4), 200.0);
        assert_eq!(peak(1.0, f64::NAN), 1.0);
        assert_eq!(clamp_to(5.0, f64::NEG_INFINITY, f64::INFINITY), 5.0);
        for (a, b) in [(1.0, 2.0), (-0.0, 0.0), (f64::NAN, 3.0)] {
            assert_eq!(blend(true, a, b).to_bits(), a.to_bits());
            assert_eq!(blend(false, a, b).to_bits(), b.to_bits());
            assert_eq!(peak_blend(a, b).to_bits(), peak(a, b).to_bits());
        }
    }
}
