//! The standards' filters, as online IIR sections over [`Real`]:
//!
//! - ISO 2631-1:1997 Annex A frequency weightings Wk (vertical) and Wd
//!   (horizontal): band limiting (2nd-order Butterworth high-pass at
//!   f1 = 0.4 Hz, low-pass at f2 = 100 Hz), the acceleration–velocity
//!   transition H_t = (1 + s/ω3)/(1 + s/(Q4·ω4) + s²/ω4²), and for Wk the
//!   upward step H_s = (1 + s/(Q5·ω5) + s²/ω5²)/(1 + s/(Q6·ω6) + s²/ω6²)·(ω5/ω6)²,
//!   with the standard's Table A.2 constants (below).
//! - ISO 10816-3:2009 broadband velocity: 2nd-order Butterworth high-pass at
//!   10 Hz (or 2 Hz, `metrics.iso10816_band`) and low-pass at 1000 Hz, and
//!   the evaluation zones A–D of its Annex A (Tables A.1, A.2).
//!
//! Each analog section is discretised by the bilinear transform
//! s = k·(1 − z⁻¹)/(1 + z⁻¹), stable at any dt, and run in transposed direct
//! form II with its numerator scaled to a leading 1 (the gains are applied
//! by the metrics, once: README §Metrics): the ISO 2631-1 sections with
//! k = 2/dt (scipy.signal.bilinear's), the ISO 10816 band edges prewarped at
//! their frequency, k = ω/tan(ω·dt/2) (scipy.signal.butter's with fs), so the
//! band is 10–1000 Hz at any dt; an edge at or beyond the Nyquist frequency
//! is left out (the sampling already removes what it would).

use crate::real::Real;

/// Values of `metrics.iso10816_band`, and their lower band edges (Hz).
pub const ISO10816_BANDS: [&str; 2] = ["10-1000", "2-1000"];
pub const ISO10816_BAND_LO: [f64; 2] = [10.0, 2.0];
/// Upper band edge of ISO 10816 (Hz).
pub const ISO10816_BAND_HI: f64 = 1000.0;
/// Values of `metrics.iso10816_support`.
pub const ISO10816_SUPPORTS: [&str; 2] = ["rigid", "flexible"];

/// Zone boundaries A/B, B/C, C/D of r.m.s. velocity (mm/s), ISO 10816-3:2009
/// Annex A: Table A.1 (group 1, large machines 300 kW – 50 MW) and Table A.2
/// (group 2, medium machines 15 kW – 300 kW), rigid and flexible support.
pub const ISO10816_ZONES: [[[f64; 3]; 2]; 2] = [
    // group 1: rigid, flexible
    [[2.3, 4.5, 7.1], [3.5, 7.1, 11.0]],
    // group 2: rigid, flexible
    [[1.4, 2.8, 4.5], [2.3, 4.5, 7.1]],
];

/// The zone (1 = A … 4 = D) of an r.m.s. velocity v (m/s): the lowest zone
/// whose upper boundary v stays below; NaN for NaN.
pub fn iso10816_zone(v: f64, bounds: &[f64; 3]) -> f64 {
    if v.is_nan() {
        return f64::NAN;
    }
    let mm_s = v * 1e3;
    1.0 + bounds.iter().filter(|b| mm_s >= **b).count() as f64
}

/// ISO 2631-1 Table A.2 constants of one weighting (Hz; ∞: stage absent).
#[derive(Debug, Clone, Copy)]
pub struct Weighting {
    pub f1: f64,
    pub f2: f64,
    pub f3: f64,
    pub f4: f64,
    pub q4: f64,
    pub f5: f64,
    pub q5: f64,
    pub f6: f64,
    pub q6: f64,
}

/// Wk: vertical whole-body vibration (z axis, seated/standing/recumbent).
pub const WK: Weighting = Weighting {
    f1: 0.4,
    f2: 100.0,
    f3: 12.5,
    f4: 12.5,
    q4: 0.63,
    f5: 2.37,
    q5: 0.91,
    f6: 3.35,
    q6: 0.91,
};

/// Wd: horizontal whole-body vibration (x, y axes); no upward step.
pub const WD: Weighting = Weighting {
    f1: 0.4,
    f2: 100.0,
    f3: 2.0,
    f4: 2.0,
    q4: 0.63,
    f5: f64::INFINITY,
    q5: 0.0,
    f6: f64::INFINITY,
    q6: 0.0,
};

/// An analog second-order section (b2·s² + b1·s + b0)/(a2·s² + a1·s + a0).
#[derive(Debug, Clone, Copy)]
pub struct Analog {
    pub b: [f64; 3],
    pub a: [f64; 3],
}

fn w(f: f64) -> f64 {
    std::f64::consts::TAU * f
}

impl Analog {
    pub fn highpass(f: f64) -> Self {
        let w = w(f);
        Analog {
            b: [0.0, 0.0, 1.0],
            a: [w * w, std::f64::consts::SQRT_2 * w, 1.0],
        }
    }
    pub fn lowpass(f: f64) -> Self {
        let w = w(f);
        Analog {
            b: [w * w, 0.0, 0.0],
            a: [w * w, std::f64::consts::SQRT_2 * w, 1.0],
        }
    }
    /// ISO 2631-1's acceleration–velocity transition.
    pub fn transition(f3: f64, f4: f64, q4: f64) -> Self {
        let (w3, w4) = (w(f3), w(f4));
        Analog {
            b: [1.0, 1.0 / w3, 0.0],
            a: [1.0, 1.0 / (q4 * w4), 1.0 / (w4 * w4)],
        }
    }
    /// ISO 2631-1's upward step.
    pub fn step(f5: f64, q5: f64, f6: f64, q6: f64) -> Self {
        let (w5, w6) = (w(f5), w(f6));
        let g = (w5 / w6) * (w5 / w6);
        Analog {
            b: [g, g / (q5 * w5), g / (w5 * w5)],
            a: [1.0, 1.0 / (q6 * w6), 1.0 / (w6 * w6)],
        }
    }

    /// |H(j·2πf)|.
    pub fn magnitude(&self, f: f64) -> f64 {
        let x = w(f);
        let (nr, ni) = (self.b[0] - self.b[2] * x * x, self.b[1] * x);
        let (dr, di) = (self.a[0] - self.a[2] * x * x, self.a[1] * x);
        ((nr * nr + ni * ni) / (dr * dr + di * di)).sqrt()
    }

    /// The bilinear transform at step dt.
    pub fn discretise(&self, dt: f64) -> Biquad {
        self.bilinear(2.0 / dt)
    }

    /// The bilinear transform prewarped at f (the digital response equals
    /// the analog one there: scipy.signal.butter(..., fs) for a Butterworth
    /// edge); None when f is at or beyond the Nyquist frequency.
    pub fn discretise_at(&self, dt: f64, f: f64) -> Option<Biquad> {
        let half = std::f64::consts::PI * f * dt;
        (half < 0.5 * std::f64::consts::PI).then(|| self.bilinear(w(f) / half.tan()))
    }

    /// s = k·(1 − z⁻¹)/(1 + z⁻¹).
    fn bilinear(&self, k: f64) -> Biquad {
        let k2 = k * k;
        let [b0, b1, b2] = self.b;
        let [a0, a1, a2] = self.a;
        let n0 = b2 * k2 + b1 * k + b0;
        let n1 = 2.0 * (b0 - b2 * k2);
        let n2 = b2 * k2 - b1 * k + b0;
        let d0 = a2 * k2 + a1 * k + a0;
        let d1 = 2.0 * (a0 - a2 * k2);
        let d2 = a2 * k2 - a1 * k + a0;
        Biquad {
            gain: n0 / d0,
            b: [n1 / n0, n2 / n0],
            a: [d1 / d0, d2 / d0],
        }
    }
}

/// A digital second-order section
/// y = gain·(1 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²) x: its numerator
/// normalised to a leading 1, so the filters run without the gain (one
/// multiplication fewer per section and sample) and the metrics apply the
/// product of a cascade's gains once, at the end ([`Design::gains`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    pub gain: f64,
    pub b: [f64; 2],
    pub a: [f64; 2],
}

impl Biquad {
    /// The response to x, gain included, one sample at a time (direct
    /// form; for tests and the design's checks, not the metrics' path).
    pub fn response(&self, x: &[f64]) -> Vec<f64> {
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        x.iter()
            .map(|&x0| {
                let u = x0 + self.b[0] * x1 + self.b[1] * x2 - self.a[0] * y1 - self.a[1] * y2;
                (x2, x1, y2, y1) = (x1, x0, y1, u);
                self.gain * u
            })
            .collect()
    }
}

/// y = x: a band edge the sampling cannot represent (at or above Nyquist).
pub const IDENTITY: Biquad = Biquad {
    gain: 1.0,
    b: [0.0, 0.0],
    a: [0.0, 0.0],
};

/// The discrete sections of every filter at step dt, for one lane (its
/// ISO 10816 lower band edge `v_lo`): what [`Filters`] runs and what
/// [`Design::gains`] gives the metrics, from one place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    pub band_hp: Biquad,
    pub band_lp: Biquad,
    pub wk_t: Biquad,
    pub wk_s: Biquad,
    pub wd_t: Biquad,
    pub v_hp: Biquad,
    pub v_lp: Biquad,
}

/// The gains the filters leave out, one per output: a_wk, a_wd and v_band
/// are these times what [`Filters::run`] writes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub wk: f64,
    pub wd: f64,
    pub v_band: f64,
}

impl Gains {
    /// Outputs that are the signals themselves (tests that feed the
    /// metrics weighted values directly).
    pub const UNIT: Gains = Gains {
        wk: 1.0,
        wd: 1.0,
        v_band: 1.0,
    };
}

impl Design {
    pub fn new(dt: f64, v_lo: f64) -> Self {
        Design {
            band_hp: Analog::highpass(WK.f1).discretise(dt),
            band_lp: Analog::lowpass(WK.f2).discretise(dt),
            wk_t: Analog::transition(WK.f3, WK.f4, WK.q4).discretise(dt),
            wk_s: Analog::step(WK.f5, WK.q5, WK.f6, WK.q6).discretise(dt),
            wd_t: Analog::transition(WD.f3, WD.f4, WD.q4).discretise(dt),
            // The ISO 10816 edges prewarped: the band is 10 (2) to 1000 Hz at any dt.
            v_hp: Analog::highpass(v_lo)
                .discretise_at(dt, v_lo)
                .unwrap_or(IDENTITY),
            v_lp: Analog::lowpass(ISO10816_BAND_HI)
                .discretise_at(dt, ISO10816_BAND_HI)
                .unwrap_or(IDENTITY),
        }
    }

    pub fn gains(&self) -> Gains {
        let band = self.band_hp.gain * self.band_lp.gain;
        Gains {
            wk: band * self.wk_t.gain * self.wk_s.gain,
            wd: band * self.wd_t.gain,
            v_band: self.v_hp.gain * self.v_lp.gain,
        }
    }
}

/// What every section shares: its poles, stored negated so each feedback
/// term is one fused multiply-add, and its two delay states (transposed
/// direct form II).
#[derive(Debug, Clone, Copy)]
struct Poles<R: Real> {
    na1: R,
    na2: R,
    s1: R,
    s2: R,
}

impl<R: Real> Poles<R> {
    fn gather(c: &impl Fn(usize) -> Biquad) -> Self {
        Poles {
            na1: R::from_fn(|l| -c(l).a[0]),
            na2: R::from_fn(|l| -c(l).a[1]),
            s1: R::splat(0.0),
            s2: R::splat(0.0),
        }
    }

    /// One sample: y = x + s1 (the numerator's leading 1), then the states
    /// from `t1` (s2 plus the numerator's z⁻¹ term) and `n2` (its z⁻² term).
    #[inline(always)]
    fn step(&mut self, x: R, t1: R, n2: R) -> R {
        let y = x + self.s1;
        self.s1 = self.na1.mul_add(y, t1);
        self.s2 = self.na2.mul_add(y, n2);
        y
    }
}

/// A 2nd-order Butterworth edge, (1 ∓ 2z⁻¹ + z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)
/// (high-pass: −2): two multiplications per sample, the numerator's ±2
/// and 1 as additions.
#[derive(Debug, Clone, Copy)]
pub struct Edge<R: Real, const HIGH: bool> {
    poles: Poles<R>,
}

impl<R: Real, const HIGH: bool> Edge<R, HIGH> {
    /// The edge of lane l's design `c(l)`; None unless every lane's is one
    /// (a numerator of exactly 1, ∓2, 1: a band edge below Nyquist).
    pub fn gather(c: impl Fn(usize) -> Biquad) -> Option<Self> {
        let b1 = if HIGH { -2.0 } else { 2.0 };
        (0..R::WIDTH).all(|l| c(l).b == [b1, 1.0]).then(|| Edge {
            poles: Poles::gather(&c),
        })
    }

    #[inline(always)]
    pub fn step(&mut self, x: R) -> R {
        let (x2, s2) = (x + x, self.poles.s2);
        let t1 = if HIGH { s2 - x2 } else { s2 + x2 };
        self.poles.step(x, t1, x)
    }
}

/// ISO 2631-1's transition, whose bilinear numerator factors as
/// (1 + z⁻¹)(1 + r z⁻¹) (its analog numerator has no s² term): three
/// multiplications per sample, r·x shared by both delay states.
#[derive(Debug, Clone, Copy)]
pub struct Transition<R: Real> {
    r: R,
    poles: Poles<R>,
}

impl<R: Real> Transition<R> {
    pub fn gather(c: impl Fn(usize) -> Biquad) -> Self {
        Transition {
            r: R::from_fn(|l| c(l).b[1]),
            poles: Poles::gather(&c),
        }
    }

    #[inline(always)]
    pub fn step(&mut self, x: R) -> R {
        let rx = self.r * x;
        self.poles.step(x, (self.poles.s2 + x) + rx, rx)
    }
}

/// Any normalised section (1 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²):
/// four multiplications per sample.
#[derive(Debug, Clone, Copy)]
pub struct Section<R: Real> {
    b1: R,
    b2: R,
    poles: Poles<R>,
}

impl<R: Real> Section<R> {
    pub fn gather(c: impl Fn(usize) -> Biquad) -> Self {
        Section {
            b1: R::from_fn(|l| c(l).b[0]),
            b2: R::from_fn(|l| c(l).b[1]),
            poles: Poles::gather(&c),
        }
    }

    #[inline(always)]
    pub fn step(&mut self, x: R) -> R {
        let t1 = self.b1.mul_add(x, self.poles.s2);
        self.poles.step(x, t1, self.b2 * x)
    }
}

/// The ISO 10816 velocity band: two Butterworth edges, or (an edge at or
/// beyond Nyquist in some lane: the identity there) two general sections.
#[derive(Debug, Clone, Copy)]
enum VBand<R: Real> {
    Edges(Edge<R, true>, Edge<R, false>),
    General(Section<R>, Section<R>),
}

/// The weightings and band filters the metrics run: band limiting shared by
/// Wk and Wd, their own transition (and step) sections, and the ISO 10816
/// velocity band; each output without its gain ([`Design::gains`]).
#[derive(Debug, Clone, Copy)]
pub struct Filters<R: Real> {
    band_hp: Edge<R, true>,
    band_lp: Edge<R, false>,
    wk_t: Transition<R>,
    wk_s: Section<R>,
    wd_t: Transition<R>,
    v: VBand<R>,
}

/// One point's weighted signals (as [`Filters::run`] writes them).
#[derive(Debug, Clone, Copy)]
pub struct Weighted<R: Real> {
    pub a_wk: R,
    pub a_wd: R,
    pub v_band: R,
}

impl<R: Real> Filters<R> {
    /// The filters of lane l's design `design(l)`.
    pub fn new(design: impl Fn(usize) -> Design) -> Self {
        let d: Vec<Design> = (0..R::WIDTH).map(design).collect();
        let edge_hp = |f: fn(&Design) -> Biquad| Edge::<R, true>::gather(|l| f(&d[l]));
        let edge_lp = |f: fn(&Design) -> Biquad| Edge::<R, false>::gather(|l| f(&d[l]));
        let band = "the 0.4 Hz and 100 Hz band edges are bilinear at k = 2/dt";
        let v = match (edge_hp(|d| d.v_hp), edge_lp(|d| d.v_lp)) {
            (Some(hp), Some(lp)) => VBand::Edges(hp, lp),
            _ => VBand::General(
                Section::gather(|l| d[l].v_hp),
                Section::gather(|l| d[l].v_lp),
            ),
        };
        Filters {
            band_hp: edge_hp(|d| d.band_hp).expect(band),
            band_lp: edge_lp(|d| d.band_lp).expect(band),
            wk_t: Transition::gather(|l| d[l].wk_t),
            wk_s: Section::gather(|l| d[l].wk_s),
            wd_t: Transition::gather(|l| d[l].wd_t),
            v,
        }
    }

    /// Consecutive samples a2[i], v2[i] through the filters into a_wk[i],
    /// a_wd[i], v_band[i] (each without its gain), as three passes (band
    /// limiting; the weightings; the velocity band) so each keeps its few
    /// sections' states in registers. Only the outputs in `want` are made
    /// (the others' sections do not run, their slices are left as they
    /// were); each output's bits do not depend on the others.
    #[inline(always)]
    pub fn run(
        &mut self,
        want: FilterSet,
        a2: &[R],
        v2: &[R],
        a_wk: &mut [R],
        a_wd: &mut [R],
        v_band: &mut [R],
    ) {
        let n = a2.len();
        let (a2, v2) = (&a2[..n], &v2[..n]);
        let (a_wk, a_wd, v_band) = (&mut a_wk[..n], &mut a_wd[..n], &mut v_band[..n]);
        if want.wk || want.wd {
            let (mut hp, mut lp) = (self.band_hp, self.band_lp);
            for i in 0..n {
                a_wk[i] = lp.step(hp.step(a2[i]));
            }
            (self.band_hp, self.band_lp) = (hp, lp);
        }
        match (want.wk, want.wd) {
            (true, true) => {
                let (mut wk_t, mut wk_s, mut wd_t) = (self.wk_t, self.wk_s, self.wd_t);
                for i in 0..n {
                    let band = a_wk[i];
                    a_wk[i] = wk_s.step(wk_t.step(band));
                    a_wd[i] = wd_t.step(band);
                }
                (self.wk_t, self.wk_s, self.wd_t) = (wk_t, wk_s, wd_t);
            }
            (true, false) => {
                let (mut wk_t, mut wk_s) = (self.wk_t, self.wk_s);
                for x in a_wk.iter_mut() {
                    *x = wk_s.step(wk_t.step(*x));
                }
                (self.wk_t, self.wk_s) = (wk_t, wk_s);
            }
            (false, true) => {
                let mut wd_t = self.wd_t;
                for i in 0..n {
                    a_wd[i] = wd_t.step(a_wk[i]);
                }
                self.wd_t = wd_t;
            }
            (false, false) => {}
        }
        if want.v_band {
            match &mut self.v {
                VBand::Edges(hp, lp) => {
                    let (mut hp2, mut lp2) = (*hp, *lp);
                    for i in 0..n {
                        v_band[i] = lp2.step(hp2.step(v2[i]));
                    }
                    (*hp, *lp) = (hp2, lp2);
                }
                VBand::General(hp, lp) => {
                    let (mut hp2, mut lp2) = (*hp, *lp);
                    for i in 0..n {
                        v_band[i] = lp2.step(hp2.step(v2[i]));
                    }
                    (*hp, *lp) = (hp2, lp2);
                }
            }
        }
    }
}

/// Which outputs of [`Filters::run`] are wanted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FilterSet {
    /// a_wk (ISO 2631-1 Wk).
    pub wk: bool,
    /// a_wd (ISO 2631-1 Wd).
    pub wd: bool,
    /// v_band (ISO 10816).
    pub v_band: bool,
}

impl FilterSet {
    pub const ALL: FilterSet = FilterSet {
        wk: true,
        wd: true,
        v_band: true,
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// a_wk, a_wd and v_band of a2 and v2 with their gains: the filters'
    /// run (in two calls: the states carry over) times [`Design::gains`].
    fn weighted(dt: f64, v_lo: f64, a2: &[f64], v2: &[f64]) -> [Vec<f64>; 3] {
        let design = Design::new(dt, v_lo);
        let mut f = Filters::<f64>::new(|_| design);
        let n = a2.len();
        let (mut wk, mut wd, mut vb) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let h = n / 2;
        for (lo, hi) in [(0, h), (h, n)] {
            f.run(
                FilterSet::ALL,
                &a2[lo..hi],
                &v2[lo..hi],
                &mut wk[lo..hi],
                &mut wd[lo..hi],
                &mut vb[lo..hi],
            );
        }
        let g = design.gains();
        for (out, g) in [(&mut wk, g.wk), (&mut wd, g.wd), (&mut vb, g.v_band)] {
            out.iter_mut().for_each(|y| *y *= g);
        }
        [wk, wd, vb]
    }

    /// Steady-state gain at f of output `which` (0 a_wk, 1 a_wd: of a2; 2
    /// v_band: of v2), measured by running a unit sine through the filters
    /// and comparing RMS over whole periods after the transient.
    fn measured_gain(which: usize, f: f64, dt: f64, v_lo: f64, settle_s: f64) -> f64 {
        let settle = (settle_s / dt) as usize;
        let periods = (10.0 * f).ceil().max(100.0);
        let n = (periods / (f * dt)).round() as usize;
        let x: Vec<f64> = (0..settle + n)
            .map(|k| (std::f64::consts::TAU * f * k as f64 * dt).sin())
            .collect();
        let y = &weighted(dt, v_lo, &x, &x)[which];
        let (sy, sx) = (y[settle..].iter(), x[settle..].iter());
        (sy.map(|y| y * y).sum::<f64>() / sx.map(|x| x * x).sum::<f64>()).sqrt()
    }

    #[test]
    fn wk_and_wd_match_the_tables_of_iso_2631_1() {
        // ISO 2631-1:1997 Table 3 (weighting factors x 1000):
        // Wk 1 Hz 482, 4 Hz 967, 8 Hz 1036, 16 Hz 768.6 ≈ 769;
        // Wd 1 Hz 1011, 2 Hz 890, 8 Hz 253.
        let dt = 1e-4;
        let cases = [
            (0, 1.0, 0.482),
            (0, 4.0, 0.967),
            (0, 8.0, 1.036),
            (0, 16.0, 0.769),
            (1, 1.0, 1.011),
            (1, 2.0, 0.890),
            (1, 8.0, 0.253),
        ];
        for (which, f, want) in cases {
            // 30 s of transient (the 0.4 Hz corner).
            let got = measured_gain(which, f, dt, 10.0, 30.0);
            let err = (got - want).abs() / want;
            // Measured: at most 9.8e-4 (Wk at 1 Hz; the tables round to three digits).
            assert!(err < 2e-3, "{f} Hz: {got} vs {want} ({err:e})");
        }
    }

    #[test]
    fn the_iso_10816_band_edges_are_at_3_db_at_any_step() {
        // A 2nd-order Butterworth edge passes 1/√2 at its frequency; the other
        // edge is two decades away.
        for dt in [1e-4, 2.5e-4] {
            for (lo, f) in [(10.0, 10.0), (2.0, 2.0), (10.0, 1000.0)] {
                let gain = measured_gain(2, f, dt, lo, 20.0);
                let err = (gain * std::f64::consts::SQRT_2 - 1.0).abs();
                // Measured: at most 4.4e-9, the other edge's own
                // 1/sqrt(1 + (10/1000)^4) (prewarping puts each edge exactly).
                assert!(err < 4.4e-8, "dt {dt}, {f} Hz: {gain}");
            }
        }
    }

    #[test]
    fn the_normalised_sections_equal_the_cascade_of_the_design() {
        // Each output against the design's sections run one after another
        // in direct form with their gains (Biquad::response: another
        // arrangement of the same difference equations), on a broadband
        // signal; v2 at a step where the ISO 10816 edges are Butterworth
        // sections, and at one where the high-pass edge (10 Hz) is beyond
        // Nyquist in one lane and the low-pass edge in all: the general
        // sections, the identity there.
        let signal = |n: usize, dt: f64| -> Vec<f64> {
            (0..n)
                .map(|k| {
                    let t = k as f64 * dt;
                    (7.0 * t).sin() + 0.3 * (230.0 * t).cos() + 0.05 * (2900.0 * t).sin()
                })
                .collect()
        };
        for (dt, v_lo, edges) in [(1e-4, 10.0, true), (1e-4, 2.0, true), (0.06, 10.0, false)] {
            let n = if edges { 40_000 } else { 400 };
            let x = signal(n, dt);
            let d = Design::new(dt, v_lo);
            let lanes = Filters::<f64>::new(|_| d);
            assert_eq!(matches!(lanes.v, VBand::Edges(..)), edges, "dt {dt}");
            let cascade = |secs: &[Biquad]| secs.iter().fold(x.clone(), |y, s| s.response(&y));
            let want = [
                cascade(&[d.band_hp, d.band_lp, d.wk_t, d.wk_s]),
                cascade(&[d.band_hp, d.band_lp, d.wd_t]),
                cascade(&[d.v_hp, d.v_lp]),
            ];
            let got = weighted(dt, v_lo, &x, &x);
            for (which, (g, w)) in got.iter().zip(&want).enumerate() {
                let scale = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                assert!(scale > 0.0);
                let err = g
                    .iter()
                    .zip(w)
                    .fold(0.0f64, |m, (g, w)| m.max((g - w).abs()));
                // Measured: at most 2.7e-11 of the output's peak (a_wd;
                // the 0.4 Hz poles near z = 1 amplify the roundoff).
                assert!(
                    err <= 1e-10 * scale,
                    "dt {dt}, output {which}: {err:e} of {scale:e}"
                );
            }
            if !edges {
                // 0.06 s: Nyquist 8.3 Hz, both v edges beyond it: v_band = v2.
                assert_eq!(got[2], x);
            }
        }
        // One lane's v edge beyond Nyquist, another's not: the general path.
        let dt = 0.1;
        let designs = [Design::new(dt, 10.0), Design::new(dt, 2.0)];
        let f = Filters::<crate::real::Lanes<2>>::new(|l| designs[l % 2]);
        assert!(matches!(f.v, VBand::General(..)));
        assert_eq!(designs[0].v_hp, IDENTITY);
        assert_ne!(designs[1].v_hp, IDENTITY);
    }

    #[test]
    fn run_makes_only_the_wanted_outputs_with_the_bits_of_all() {
        let dt = 1e-4;
        let a2: Vec<f64> = (0..64).map(|k| (0.01 * k as f64).sin()).collect();
        let v2: Vec<f64> = (0..64).map(|k| (0.02 * k as f64).cos()).collect();
        let outputs = |want: FilterSet| {
            let d = Design::new(dt, 10.0);
            let mut f = Filters::<f64>::new(|_| d);
            let (mut wk, mut wd, mut vb) = (vec![-7.0; 64], vec![-7.0; 64], vec![-7.0; 64]);
            // Two calls: the sections' states carry over.
            f.run(
                want,
                &a2[..40],
                &v2[..40],
                &mut wk[..40],
                &mut wd[..40],
                &mut vb[..40],
            );
            f.run(
                want,
                &a2[40..],
                &v2[40..],
                &mut wk[40..],
                &mut wd[40..],
                &mut vb[40..],
            );
            (wk, wd, vb)
        };
        let all = outputs(FilterSet::ALL);
        let none = FilterSet {
            wk: false,
            wd: false,
            v_band: false,
        };
        for (want, wk, wd, vb) in [
            (FilterSet { wk: true, ..none }, true, false, false),
            (FilterSet { wd: true, ..none }, false, true, false),
            (
                FilterSet {
                    v_band: true,
                    ..none
                },
                false,
                false,
                true,
            ),
        ] {
            let got = outputs(want);
            // A wanted output has the bits of all; an unwanted one is untouched.
            assert_eq!(got.1 == all.1, wd);
            assert_eq!(got.2 == all.2, vb);
            if wk {
                assert_eq!(got.0, all.0);
            }
            if !wd {
                assert!(got.1.iter().all(|x| *x == -7.0));
            }
            if !vb {
                assert!(got.2.iter().all(|x| *x == -7.0));
            }
        }
        let got = outputs(none);
        assert!(got.0.iter().chain(&got.1).chain(&got.2).all(|x| *x == -7.0));
    }

    #[test]
    fn zones_follow_the_boundaries() {
        let b = &ISO10816_ZONES[1][1];
        assert_eq!(iso10816_zone(2.2e-3, b), 1.0);
        assert_eq!(iso10816_zone(2.3e-3, b), 2.0);
        assert_eq!(iso10816_zone(5.0e-3, b), 3.0);
        assert_eq!(iso10816_zone(7.1e-3, b), 4.0);
        assert!(iso10816_zone(f64::NAN, b).is_nan());
    }
}
