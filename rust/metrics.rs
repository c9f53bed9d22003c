//! Online metrics of the README's metric table, accumulated point by point over
//! [t_start_metrics, t_end] — no trajectory is stored. The standards'
//! weightings and band filters (rust/weighting.rs) run from t = 0 so their
//! start-up transient is over before the window opens.

use crate::error::Result;
use crate::params::Params;
use crate::real::Real;
use crate::weighting::{
    iso10816_zone, Gains, Weighted, ISO10816_BANDS, ISO10816_BAND_LO, ISO10816_ZONES,
};

/// A scenario's `[metrics]` settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricConfig {
    /// ISO 10816-3 zone boundaries A/B, B/C, C/D (mm/s) of its group and support.
    pub zones: [f64; 3],
    /// Lower edge of the ISO 10816 velocity band (Hz).
    pub v_lo: f64,
    /// Whether the standards' filtered metrics are computed (`metrics.standards`).
    pub standards: bool,
    /// The metric columns computed and written (`metrics.columns`): bit i
    /// for `METRIC_NAMES[i]` ([`ALL_COLUMNS`] when the key is not given).
    pub columns: Columns,
}

/// A set of metric columns: bit i stands for `METRIC_NAMES[i]`.
pub type Columns = u32;

/// Every metric column (`metrics.columns` not given: today's output).
pub const ALL_COLUMNS: Columns = (1 << N_METRICS) - 1;

/// The column set of these metric names (unknown names are left out).
pub fn columns_of(names: &[&str]) -> Columns {
    names
        .iter()
        .filter_map(|n| METRIC_NAMES.iter().position(|m| m == n))
        .fold(0, |set, i| set | 1 << i)
}

impl MetricConfig {
    pub fn from_params(p: &Params) -> Result<Self> {
        let band = p.pick("metrics.iso10816_band")?;
        let b = ISO10816_BANDS.iter().position(|x| *x == band).unwrap_or(0);
        let group = p.get("metrics.iso10816_group")? as usize;
        let rigid = p.pick("metrics.iso10816_support")? == "rigid";
        let standards = p.pick("metrics.standards")? == "on";
        let columns = match p.names("metrics.columns")? {
            None => ALL_COLUMNS,
            Some(names) => {
                // A column the standards' filters make cannot be had without
                // them: say so rather than write a column of NaN.
                if let (false, Some(n)) = (
                    standards,
                    names.iter().find(|n| STANDARDS_METRICS.contains(n)),
                ) {
                    return Err(crate::error::Error::config(
                        "metrics.columns",
                        format!(
                            "lists {n}, a metric of the standards' filters, with \
                             metrics.standards = \"off\" (turn the standards on or drop {n})"
                        ),
                    ));
                }
                columns_of(&names)
            }
        };
        Ok(MetricConfig {
            zones: ISO10816_ZONES[group.clamp(1, 2) - 1][usize::from(!rigid)],
            v_lo: ISO10816_BAND_LO[b],
            standards,
            columns,
        })
    }
}

/// What a set of columns needs computed: one flag per group of running sums
/// (each group one pass over a block of points, its few sums in registers;
/// tested once per block), per standards' filter and per deferred signal.
/// A derived metric needs its inputs' groups (transmissibility: z2 and z0;
/// crest factor: the Wk sums; transmissibility_db: the demodulation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Needs {
    /// z2_peak, z2_sq, z2_abs.
    pub z2: bool,
    /// v2_sq, a2_sq, a2_peak.
    pub motion: bool,
    /// stroke_peak, z0_sq.
    pub stroke: bool,
    /// f2_peak, energy, cmd_sum, saturated, lifted.
    pub power: bool,
    /// f1_sq, f1_peak.
    pub f1: bool,
    /// The force's demodulation (force_transmissibility and its dB).
    pub demod: bool,
    /// The ISO 10816 velocity band and its sum.
    pub v_band: bool,
    /// Wd and its sum.
    pub wd: bool,
    /// Wk and its sums (square, fourth power, peak).
    pub wk: bool,
    /// The MTVV's running window of a_wk².
    pub mtvv: bool,
}

impl Needs {
    /// The needs of `columns`; the standards' filtered metrics only with
    /// `standards` on (off: NaN, as before the key existed).
    pub fn of(columns: Columns, standards: bool) -> Needs {
        let has = |names: &[&str]| columns & columns_of(names) != 0;
        Needs {
            z2: has(&["z2_peak", "z2_rms", "z2_abs_integral", "transmissibility"]),
            motion: has(&["v2_rms", "a2_rms", "a2_peak"]),
            stroke: has(&["stroke2_peak", "z0_rms", "transmissibility"]),
            power: has(&[
                "f2_peak",
                "energy_dissipated",
                "cmd_mean",
                "saturation_fraction",
                "contact_loss_fraction",
            ]),
            f1: has(&["f1_rms", "f1_peak"]),
            demod: has(&["force_transmissibility", "transmissibility_db"]),
            v_band: standards && has(&["v2_rms_iso10816", "iso10816_zone"]),
            wd: standards && has(&["a2_wd_rms"]),
            wk: standards && has(&["a2_wk_rms", "vdv", "crest_factor"]),
            mtvv: standards && has(&["mtvv"]),
        }
    }

    /// Every group of the step loop's sums (one fused pass).
    pub fn all_sums(&self) -> bool {
        self.z2 && self.motion && self.stroke && self.power
    }

    /// Some filter runs (its inputs a2, v2 are kept).
    pub fn filters(&self) -> bool {
        self.v_band || self.wd || self.wk || self.mtvv
    }

    /// The union of two lanes' needs.
    fn or(self, o: Needs) -> Needs {
        Needs {
            z2: self.z2 | o.z2,
            motion: self.motion | o.motion,
            stroke: self.stroke | o.stroke,
            power: self.power | o.power,
            f1: self.f1 | o.f1,
            demod: self.demod | o.demod,
            v_band: self.v_band | o.v_band,
            wd: self.wd | o.wd,
            wk: self.wk | o.wk,
            mtvv: self.mtvv | o.mtvv,
        }
    }
}

/// Metric columns, in output order.
pub const METRIC_NAMES: [&str; 25] = [
    "z2_peak",
    "z2_rms",
    "z2_abs_integral",
    "v2_rms",
    "a2_rms",
    "a2_peak",
    "stroke2_peak",
    "z0_rms",
    "transmissibility",
    "f2_peak",
    "energy_dissipated",
    "cmd_mean",
    "saturation_fraction",
    "contact_loss_fraction",
    "f1_rms",
    "f1_peak",
    "force_transmissibility",
    "transmissibility_db",
    "v2_rms_iso10816",
    "iso10816_zone",
    "a2_wk_rms",
    "a2_wd_rms",
    "vdv",
    "crest_factor",
    "mtvv",
];

/// The metrics of the standards' filters: NaN with `metrics.standards = "off"`.
pub const STANDARDS_METRICS: [&str; 7] = [
    "v2_rms_iso10816",
    "iso10816_zone",
    "a2_wk_rms",
    "a2_wd_rms",
    "vdv",
    "crest_factor",
    "mtvv",
];

/// Units of each metric, for the Arrow field metadata.
pub const METRIC_UNITS: [&str; 25] = [
    "m", "m", "m*s", "m/s", "m/s^2", "m/s^2", "m", "m", "1", "N", "J", "command", "1", "1", "N",
    "N", "1", "dB", "m/s", "zone", "m/s^2", "m/s^2", "m/s^1.75", "1", "m/s^2",
];

/// One-line definition of each metric (the README's metric table; Arrow
/// field metadata `definition`).
pub const METRIC_DEFINITIONS: [&str; 25] = [
    "max |z2|",
    "RMS of z2",
    "sum |z2|*dt (total displacement)",
    "RMS of v2",
    "RMS of a2",
    "max |a2|",
    "max |z2 - z1| (the damper's stroke)",
    "RMS of the base motion z0",
    "z2_rms / z0_rms (NaN when z0_rms = 0)",
    "max |f2|, element 2's dynamic force (spring + damper)",
    "sum f_d*(v2 - v1)*dt, damper force times stroke rate",
    "mean damper command",
    "share of points with the command at either range limit",
    "share of points with either element lifted off",
    "RMS of f1, element 1's dynamic force into the foundation (spring + damper)",
    "max |f1|",
    "steady-state amplitude of f1 / amplitude of the applied [force] (quadrature demodulation over the last whole periods; NaN without a single-tone force)",
    "20*log10(force_transmissibility)",
    "RMS of v2 band-limited to 10-1000 Hz (metrics.iso10816_band: 2-1000 Hz), ISO 10816-3",
    "ISO 10816-3:2009 evaluation zone of v2_rms_iso10816: 1 = A, 2 = B, 3 = C, 4 = D (metrics.iso10816_group, iso10816_support)",
    "RMS of a2 weighted by ISO 2631-1 Wk",
    "RMS of a2 weighted by ISO 2631-1 Wd",
    "vibration dose value (sum a_wk^4*dt)^(1/4) of the Wk-weighted a2",
    "max |a_wk| / a2_wk_rms of the Wk-weighted a2",
    "maximum transient vibration value: max of the 1 s running RMS of the Wk-weighted a2 (NaN for a window under 1 s)",
];

pub const N_METRICS: usize = METRIC_NAMES.len();

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok = 0,
    /// A non-finite state or |z| > 1e3 m: the scenario stopped there.
    Diverged = 1,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Diverged => "diverged",
        }
    }
}

/// Everything the metrics need at one time point (of one scenario or of a
/// lane block).
#[derive(Debug, Clone, Copy)]
pub struct Point<R: Real = f64> {
    pub z0: R,
    pub z1: R,
    pub z2: R,
    pub v2: R,
    pub a2: R,
    pub f2: R,
    /// Damper force times stroke rate (W).
    pub damper_power: R,
    pub cmd: R,
    pub saturated: R::Mask,
    pub lifted: R::Mask,
}

/// What the force and standards' metrics need at one point: recorded block
/// by block after the step loop has run the block (rust/kernel.rs), so the
/// filters run as a loop of their own.
#[derive(Debug, Clone, Copy)]
pub struct StandardsPoint<R: Real = f64> {
    /// Element 1's dynamic force.
    pub f1: R,
    /// The applied force on m2 and its quadrature (rust/force.rs).
    pub force: R,
    pub force_q: R,
    /// The weighted and band-limited signals at this point.
    pub weighted: Weighted<R>,
    /// The step index k.
    pub step: f64,
}

/// Consecutive points' signals, one slice entry per point (every slice of
/// one length), for [`Accumulator::record_block`].
#[derive(Debug, Clone, Copy)]
pub struct Block<'a, R: Real> {
    pub z0: &'a [R],
    pub z1: &'a [R],
    pub z2: &'a [R],
    pub v2: &'a [R],
    pub a2: &'a [R],
    pub f2: &'a [R],
    pub damper_power: &'a [R],
    pub cmd: &'a [R],
    pub saturated: &'a [R::Mask],
    pub lifted: &'a [R::Mask],
}

/// Consecutive points of the force and standards' metrics (as
/// [`StandardsPoint`]); `step`: the first point's step index. The weighted
/// slices are read only with the standards' metrics on.
#[derive(Debug, Clone, Copy)]
pub struct StandardsBlock<'a, R: Real> {
    pub f1: &'a [R],
    pub force: &'a [R],
    pub force_q: &'a [R],
    pub a_wk: &'a [R],
    pub a_wd: &'a [R],
    pub v_band: &'a [R],
    pub step: f64,
}

/// What the metrics need to know of each lane beyond its points.
#[derive(Debug, Clone, Copy)]
pub struct MetricSettings {
    /// ISO 10816-3 zone boundaries (mm/s).
    pub zones: [f64; 3],
    /// Steps [from, to) the transmissibility demodulates over (from = ∞:
    /// never).
    pub demod_from: f64,
    pub demod_to: f64,
    /// Samples in the running RMS of the MTVV (1 s).
    pub mtvv_len: usize,
    /// Whether the standards' filtered metrics are computed (one value per
    /// block: rust/lanes.rs groups by it).
    pub standards: bool,
    /// The metric columns computed (`metrics.columns`); the others are NaN
    /// and their sums skipped.
    pub columns: Columns,
    /// The gains the filters leave out of the weighted signals
    /// (rust/weighting.rs): applied to their metrics once, at the end.
    pub gains: Gains,
}

impl MetricSettings {
    pub fn needs(&self) -> Needs {
        Needs::of(self.columns, self.standards)
    }
}

/// The running sums of every metric, one per lane: the metrics' one copy of
/// their accumulation. Counts are kept as f64 (exact below 2^53) so a lane
/// block's update stays SIMD.
#[derive(Debug, Clone, Default)]
pub struct Accumulator<R: Real> {
    count: u64,
    sums: Sums<R>,
    std: Standards<R>,
    /// What the lanes' columns need (their union).
    needs: Needs,
}

/// The running sums of the step loop's metrics, one Copy struct per group
/// of [`Needs`]: a block's pass copies only its groups' sums into registers
/// (a pass over one group does not load and store the others').
#[derive(Debug, Clone, Copy, Default)]
struct Sums<R: Real> {
    z2: Z2Sums<R>,
    motion: MotionSums<R>,
    stroke: StrokeSums<R>,
    power: PowerSums<R>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Z2Sums<R: Real> {
    peak: R,
    sq: R,
    abs: R,
}

#[derive(Debug, Clone, Copy, Default)]
struct MotionSums<R: Real> {
    v2_sq: R,
    a2_sq: R,
    a2_peak: R,
}

#[derive(Debug, Clone, Copy, Default)]
struct StrokeSums<R: Real> {
    peak: R,
    z0_sq: R,
}

#[derive(Debug, Clone, Copy, Default)]
struct PowerSums<R: Real> {
    f2_peak: R,
    energy: R,
    cmd_sum: R,
    saturated: R,
    lifted: R,
}

/// The sums of the force and standards' metrics.
#[derive(Debug, Clone, Default)]
struct Standards<R: Real> {
    f1_sq: R,
    f1_peak: R,
    /// Σ f1·F, Σ f1·Q, Σ (F² + Q²) over the demodulation window.
    dem_f: R,
    dem_q: R,
    dem_p: R,
    demod_from: R,
    demod_to: R,
    v_band_sq: R,
    wk_sq: R,
    wd_sq: R,
    wk_4: R,
    wk_peak: R,
    /// The last `mtvv_len` values of a_wk², their sum and its maximum.
    ring: Vec<R>,
    ring_at: usize,
    ring_filled: usize,
    ring_sum: R,
    ring_max: R,
    /// Which of these sums run (the lanes' columns).
    needs: Needs,
    /// Some lane demodulates (a single-tone force): without one the sums
    /// stay zero, so the block skips them.
    demod: bool,
    settings: Vec<MetricSettings>,
}

/// Running maximum as a select; a NaN sample is skipped, as f64::max would
/// ([`Real::peak`]: one instruction in the SIMD variants).
#[inline(always)]
fn peak<R: Real>(current: R, sample: R) -> R {
    current.peak(sample)
}

impl<R: Real> Accumulator<R> {
    /// Empty sums for lanes of these settings (one per lane; every lane's
    /// `mtvv_len` is the same: one time grid per block).
    pub fn new(settings: impl Fn(usize) -> MetricSettings) -> Self {
        let all: Vec<MetricSettings> = (0..R::WIDTH).map(&settings).collect();
        let needs = all.iter().fold(Needs::default(), |n, s| n.or(s.needs()));
        let len = if needs.mtvv {
            all[0].mtvv_len.max(1)
        } else {
            1
        };
        Accumulator {
            std: Standards {
                demod_from: R::from_fn(|l| all[l].demod_from),
                demod_to: R::from_fn(|l| all[l].demod_to),
                ring: vec![R::splat(0.0); len],
                needs,
                demod: needs.demod && all.iter().any(|s| s.demod_from < s.demod_to),
                settings: all,
                ..Standards::default()
            },
            needs,
            ..Accumulator::default()
        }
    }

    /// What the lanes' columns need computed.
    pub fn needs(&self) -> Needs {
        self.needs
    }

    /// One point of the metrics of the step loop's state (a one-point [`Block`]).
    #[inline(always)]
    pub fn record(&mut self, p: &Point<R>) {
        use std::slice::from_ref;
        self.record_block(&Block {
            z0: from_ref(&p.z0),
            z1: from_ref(&p.z1),
            z2: from_ref(&p.z2),
            v2: from_ref(&p.v2),
            a2: from_ref(&p.a2),
            f2: from_ref(&p.f2),
            damper_power: from_ref(&p.damper_power),
            cmd: from_ref(&p.cmd),
            saturated: from_ref(&p.saturated),
            lifted: from_ref(&p.lifted),
        });
    }

    /// Consecutive points, in order: the metrics' one copy of their sums.
    /// Every group of sums runs when every column is wanted, in one pass
    /// over the block; otherwise each wanted group runs as a pass of its own
    /// and the others not at all (a slice of an unwanted group is not read).
    /// Every sum sees its points in order with the same operations either
    /// way: the bits of point by point.
    #[inline(always)]
    pub fn record_block(&mut self, b: &Block<R>) {
        let n = b.z2.len();
        self.count += n as u64;
        // Every slice cut to n: the passes index them without bounds checks.
        let b = &Block {
            z0: &b.z0[..n],
            z1: &b.z1[..n],
            z2: &b.z2[..n],
            v2: &b.v2[..n],
            a2: &b.a2[..n],
            f2: &b.f2[..n],
            damper_power: &b.damper_power[..n],
            cmd: &b.cmd[..n],
            saturated: &b.saturated[..n],
            lifted: &b.lifted[..n],
        };
        let needs = self.needs;
        if needs.all_sums() {
            let mut a = self.sums;
            for i in 0..n {
                a.z2.at(b, i);
                a.motion.at(b, i);
                a.stroke.at(b, i);
                a.power.at(b, i);
            }
            self.sums = a;
            return;
        }
        let s = &mut self.sums;
        if needs.z2 {
            pass(&mut s.z2, b);
        }
        if needs.motion {
            pass(&mut s.motion, b);
        }
        if needs.stroke {
            pass(&mut s.stroke, b);
        }
        if needs.power {
            pass(&mut s.power, b);
        }
    }

    /// One point of the force and standards' metrics.
    #[inline(always)]
    pub fn record_standards(&mut self, p: &StandardsPoint<R>) {
        use std::slice::from_ref;
        self.std.record_block(&StandardsBlock {
            f1: from_ref(&p.f1),
            force: from_ref(&p.force),
            force_q: from_ref(&p.force_q),
            a_wk: from_ref(&p.weighted.a_wk),
            a_wd: from_ref(&p.weighted.a_wd),
            v_band: from_ref(&p.weighted.v_band),
            step: p.step,
        });
    }

    /// Consecutive points of the force and standards' metrics, in order.
    #[inline(always)]
    pub fn record_standards_block(&mut self, b: &StandardsBlock<R>) {
        self.std.record_block(b);
    }

    /// Lane l's sums.
    pub fn lane(&self, l: usize) -> Metrics {
        let (st, s) = (&self.std, &self.sums);
        let set = st.settings[l];
        Metrics {
            std: LaneStandards {
                f1_sq: st.f1_sq.lane(l),
                f1_peak: st.f1_peak.lane(l),
                dem_f: st.dem_f.lane(l),
                dem_q: st.dem_q.lane(l),
                dem_p: st.dem_p.lane(l),
                v_band_sq: st.v_band_sq.lane(l),
                wk_sq: st.wk_sq.lane(l),
                wd_sq: st.wd_sq.lane(l),
                wk_4: st.wk_4.lane(l),
                wk_peak: st.wk_peak.lane(l),
                mtvv_sum: if st.ring_filled >= set.mtvv_len {
                    st.ring_max.lane(l)
                } else {
                    f64::NAN
                },
                settings: Some(set),
            },
            count: self.count,
            z2_peak: s.z2.peak.lane(l),
            z2_sq: s.z2.sq.lane(l),
            z2_abs: s.z2.abs.lane(l),
            v2_sq: s.motion.v2_sq.lane(l),
            a2_sq: s.motion.a2_sq.lane(l),
            a2_peak: s.motion.a2_peak.lane(l),
            stroke_peak: s.stroke.peak.lane(l),
            z0_sq: s.stroke.z0_sq.lane(l),
            f2_peak: s.power.f2_peak.lane(l),
            energy: s.power.energy.lane(l),
            cmd_sum: s.power.cmd_sum.lane(l),
            saturated: s.power.saturated.lane(l) as u64,
            lifted: s.power.lifted.lane(l) as u64,
        }
    }
}

/// One group of the step loop's sums: point i of a block into them.
trait Group<R: Real>: Copy {
    fn at(&mut self, b: &Block<R>, i: usize);
}

/// A pass of one group over a block, its sums copied into registers.
#[inline(always)]
fn pass<R: Real, G: Group<R>>(sums: &mut G, b: &Block<R>) {
    let mut g = *sums;
    for i in 0..b.z2.len() {
        g.at(b, i);
    }
    *sums = g;
}

impl<R: Real> Group<R> for Z2Sums<R> {
    /// Point i of z2.
    #[inline(always)]
    fn at(&mut self, b: &Block<R>, i: usize) {
        let z2 = b.z2[i];
        let z2a = z2.abs();
        self.peak = peak(self.peak, z2a);
        self.sq = z2.mul_add(z2, self.sq);
        self.abs = self.abs + z2a;
    }
}

impl<R: Real> Group<R> for MotionSums<R> {
    /// Point i of m2's velocity and acceleration.
    #[inline(always)]
    fn at(&mut self, b: &Block<R>, i: usize) {
        let (v2, a2) = (b.v2[i], b.a2[i]);
        self.v2_sq = v2.mul_add(v2, self.v2_sq);
        self.a2_sq = a2.mul_add(a2, self.a2_sq);
        self.a2_peak = peak(self.a2_peak, a2.abs());
    }
}

impl<R: Real> Group<R> for StrokeSums<R> {
    /// Point i of the stroke and the base motion.
    #[inline(always)]
    fn at(&mut self, b: &Block<R>, i: usize) {
        let z0 = b.z0[i];
        self.peak = peak(self.peak, (b.z2[i] - b.z1[i]).abs());
        self.z0_sq = z0.mul_add(z0, self.z0_sq);
    }
}

impl<R: Real> Group<R> for PowerSums<R> {
    /// Point i of the forces, the command and the contact.
    #[inline(always)]
    fn at(&mut self, b: &Block<R>, i: usize) {
        let (one, zero) = (R::splat(1.0), R::splat(0.0));
        self.f2_peak = peak(self.f2_peak, b.f2[i].abs());
        self.energy = self.energy + b.damper_power[i];
        self.cmd_sum = self.cmd_sum + b.cmd[i];
        self.saturated = self.saturated + R::select(b.saturated[i], one, zero);
        self.lifted = self.lifted + R::select(b.lifted[i], one, zero);
    }
}

impl<R: Real> Standards<R> {
    #[inline(always)]
    fn record_block(&mut self, b: &StandardsBlock<R>) {
        let n = b.f1.len();
        let f1s = &b.f1[..n];
        let needs = self.needs;
        let (mut f1_sq, mut f1_peak) = (self.f1_sq, self.f1_peak);
        if needs.f1 && needs.v_band && needs.wd {
            let (vb, wd) = (&b.v_band[..n], &b.a_wd[..n]);
            let (mut v_band_sq, mut wd_sq) = (self.v_band_sq, self.wd_sq);
            for i in 0..n {
                let f1 = f1s[i];
                f1_sq = f1.mul_add(f1, f1_sq);
                f1_peak = peak(f1_peak, f1.abs());
                v_band_sq = vb[i].mul_add(vb[i], v_band_sq);
                wd_sq = wd[i].mul_add(wd[i], wd_sq);
            }
            (self.v_band_sq, self.wd_sq) = (v_band_sq, wd_sq);
        } else {
            if needs.f1 {
                for &f1 in f1s {
                    f1_sq = f1.mul_add(f1, f1_sq);
                    f1_peak = peak(f1_peak, f1.abs());
                }
            }
            if needs.v_band {
                let mut v_band_sq = self.v_band_sq;
                for &v in &b.v_band[..n] {
                    v_band_sq = v.mul_add(v, v_band_sq);
                }
                self.v_band_sq = v_band_sq;
            }
            if needs.wd {
                let mut wd_sq = self.wd_sq;
                for &w in &b.a_wd[..n] {
                    wd_sq = w.mul_add(w, wd_sq);
                }
                self.wd_sq = wd_sq;
            }
        }
        (self.f1_sq, self.f1_peak) = (f1_sq, f1_peak);
        if self.demod {
            let (fs, qs) = (&b.force[..n], &b.force_q[..n]);
            let (mut dem_f, mut dem_q, mut dem_p) = (self.dem_f, self.dem_q, self.dem_p);
            for i in 0..n {
                let (f1, force, force_q) = (f1s[i], fs[i], qs[i]);
                let k = R::splat(b.step + i as f64);
                let inside = k.ge(self.demod_from) & k.lt(self.demod_to);
                let fq = force.mul_add(force, force_q * force_q);
                dem_f = R::select(inside, f1.mul_add(force, dem_f), dem_f);
                dem_q = R::select(inside, f1.mul_add(force_q, dem_q), dem_q);
                dem_p = R::select(inside, dem_p + fq, dem_p);
            }
            (self.dem_f, self.dem_q, self.dem_p) = (dem_f, dem_q, dem_p);
        }
        if !(needs.wk || needs.mtvv) {
            return;
        }
        let wk = &b.a_wk[..n];
        if !needs.mtvv {
            let (mut wk_sq, mut wk_4, mut wk_peak) = (self.wk_sq, self.wk_4, self.wk_peak);
            for &a_wk in wk {
                let wk2 = a_wk * a_wk;
                wk_sq = wk_sq + wk2;
                wk_4 = wk2.mul_add(wk2, wk_4);
                wk_peak = peak(wk_peak, a_wk.abs());
            }
            (self.wk_sq, self.wk_4, self.wk_peak) = (wk_sq, wk_4, wk_peak);
            return;
        }
        let (mut wk_sq, mut wk_4, mut wk_peak) = (self.wk_sq, self.wk_4, self.wk_peak);
        let (mut ring_sum, mut ring_max) = (self.ring_sum, self.ring_max);
        let len = self.ring.len();
        // The running sum of the last ring.len() squares, through the ring
        // in runs that do not wrap; its maximum from the first full window.
        let mut i = 0;
        while i < n {
            let at = self.ring_at;
            let run = (n - i).min(len - at);
            let ring = &mut self.ring[at..at + run];
            let full = self.ring_filled >= len;
            for (j, &a_wk) in wk[i..i + run].iter().enumerate() {
                let wk2 = a_wk * a_wk;
                wk_sq = wk_sq + wk2;
                wk_4 = wk2.mul_add(wk2, wk_4);
                wk_peak = peak(wk_peak, a_wk.abs());
                let old = ring[j];
                ring[j] = wk2;
                ring_sum = (ring_sum + wk2) - old;
                if full || self.ring_filled + j + 1 >= len {
                    ring_max = peak(ring_max, ring_sum);
                }
            }
            self.ring_filled += run;
            self.ring_at = if at + run == len { 0 } else { at + run };
            i += run;
        }
        (self.wk_sq, self.wk_4, self.wk_peak) = (wk_sq, wk_4, wk_peak);
        (self.ring_sum, self.ring_max) = (ring_sum, ring_max);
    }
}

/// One lane's sums of the force and standards' metrics.
#[derive(Debug, Clone, Default)]
struct LaneStandards {
    f1_sq: f64,
    f1_peak: f64,
    dem_f: f64,
    dem_q: f64,
    dem_p: f64,
    v_band_sq: f64,
    wk_sq: f64,
    wd_sq: f64,
    wk_4: f64,
    wk_peak: f64,
    /// Largest sum of a_wk² over mtvv_len samples (NaN: never that many).
    mtvv_sum: f64,
    settings: Option<MetricSettings>,
}

impl LaneStandards {
    fn finish(&self, n: f64, dt: f64) -> [f64; 11] {
        let Some(set) = self.settings else {
            return [f64::NAN; 11];
        };
        let t = 2.0 * self.dem_f.hypot(self.dem_q) / self.dem_p;
        let t = if self.dem_p > 0.0 { t } else { f64::NAN };
        // The weighted signals' metrics without their gains (positive or
        // not: a root of a square sum scales by |g|), then with them.
        let g = set.gains;
        let v_band = (self.v_band_sq / n).sqrt() * g.v_band.abs();
        let wk = (self.wk_sq / n).sqrt();
        let wk_rms = wk * g.wk.abs();
        if !set.standards {
            let nan = f64::NAN;
            return [
                (self.f1_sq / n).sqrt(),
                self.f1_peak,
                t,
                20.0 * t.log10(),
                nan,
                nan,
                nan,
                nan,
                nan,
                nan,
                nan,
            ];
        }
        [
            (self.f1_sq / n).sqrt(),
            self.f1_peak,
            t,
            20.0 * t.log10(),
            v_band,
            iso10816_zone(v_band, &set.zones),
            wk_rms,
            (self.wd_sq / n).sqrt() * g.wd.abs(),
            (self.wk_4 * dt).sqrt().sqrt() * g.wk.abs(),
            // A ratio of two of a_wk's metrics: the gain cancels.
            if wk > 0.0 {
                self.wk_peak / wk
            } else {
                f64::NAN
            },
            if self.mtvv_sum.is_nan() {
                f64::NAN
            } else {
                (self.mtvv_sum.max(0.0) / set.mtvv_len as f64).sqrt() * g.wk.abs()
            },
        ]
    }
}

#[derive(Debug, Clone, Default)]
pub struct Metrics {
    std: LaneStandards,
    count: u64,
    z2_peak: f64,
    z2_sq: f64,
    z2_abs: f64,
    v2_sq: f64,
    a2_sq: f64,
    a2_peak: f64,
    stroke_peak: f64,
    z0_sq: f64,
    f2_peak: f64,
    energy: f64,
    cmd_sum: f64,
    saturated: u64,
    lifted: u64,
}

impl Metrics {
    pub fn new() -> Self {
        Self::default()
    }

    /// The metric values in `METRIC_NAMES` order; integrals use the step dt
    /// (rectangle rule on the step end points).
    pub fn finish(&self, dt: f64) -> [f64; N_METRICS] {
        if self.count == 0 {
            return [f64::NAN; N_METRICS];
        }
        let n = self.count as f64;
        let z2_rms = (self.z2_sq / n).sqrt();
        let z0_rms = (self.z0_sq / n).sqrt();
        let [f1_rms, f1_peak, ft, ft_db, v_band, zone, wk, wd, vdv, crest, mtvv] =
            self.std.finish(n, dt);
        let columns = self.std.settings.map_or(ALL_COLUMNS, |s| s.columns);
        let mut out = [
            self.z2_peak,
            z2_rms,
            self.z2_abs * dt,
            (self.v2_sq / n).sqrt(),
            (self.a2_sq / n).sqrt(),
            self.a2_peak,
            self.stroke_peak,
            z0_rms,
            if z0_rms > 0.0 {
                z2_rms / z0_rms
            } else {
                f64::NAN
            },
            self.f2_peak,
            self.energy * dt,
            self.cmd_sum / n,
            self.saturated as f64 / n,
            self.lifted as f64 / n,
            f1_rms,
            f1_peak,
            ft,
            ft_db,
            v_band,
            zone,
            wk,
            wd,
            vdv,
            crest,
            mtvv,
        ];
        for (i, v) in out.iter_mut().enumerate() {
            if columns & 1 << i == 0 {
                *v = f64::NAN;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(names: &[&str], standards: bool) -> MetricSettings {
        MetricSettings {
            zones: [1.0, 2.0, 3.0],
            demod_from: 0.0,
            demod_to: 100.0,
            mtvv_len: 10,
            standards,
            columns: columns_of(names),
            gains: Gains::UNIT,
        }
    }

    fn feed(acc: &mut Accumulator<f64>) {
        for k in 0..50 {
            let x = 1e-3 * (k as f64 * 0.3).sin() + 2e-4;
            acc.record(&Point {
                z0: x,
                z1: 0.5 * x,
                z2: 2.0 * x,
                v2: 3.0 * x,
                a2: 4.0 * x,
                f2: 5.0 * x,
                damper_power: 6.0 * x,
                cmd: 7.0 * x,
                saturated: true,
                lifted: true,
            });
            acc.record_standards(&StandardsPoint {
                f1: 8.0 * x,
                force: 9.0 * x,
                force_q: x,
                weighted: Weighted {
                    a_wk: 10.0 * x,
                    a_wd: 11.0 * x,
                    v_band: 12.0 * x,
                },
                step: k as f64,
            });
        }
    }

    #[test]
    fn unselected_groups_are_not_summed() {
        // The C reference's work: the z2 group only; every other sum stays
        // at zero (not computed), and the ring of the MTVV is not allocated.
        let mut acc =
            Accumulator::<f64>::new(|_| settings(&["z2_peak", "z2_rms", "z2_abs_integral"], true));
        feed(&mut acc);
        let s = acc.sums;
        assert!(s.z2.sq > 0.0 && s.z2.peak > 0.0 && s.z2.abs > 0.0);
        let (m, k, p) = (s.motion, s.stroke, s.power);
        for v in [
            m.v2_sq, m.a2_sq, m.a2_peak, k.peak, k.z0_sq, p.f2_peak, p.energy, p.cmd_sum,
        ] {
            assert_eq!(v, 0.0);
        }
        assert_eq!((p.saturated, p.lifted), (0.0, 0.0));
        let st = &acc.std;
        for v in [
            st.f1_sq,
            st.dem_f,
            st.dem_p,
            st.v_band_sq,
            st.wd_sq,
            st.wk_sq,
            st.wk_4,
        ] {
            assert_eq!(v, 0.0);
        }
        assert_eq!(st.ring.len(), 1);
        // A derived metric's inputs are summed: transmissibility = z2_rms / z0_rms.
        let mut acc = Accumulator::<f64>::new(|_| settings(&["transmissibility"], true));
        feed(&mut acc);
        let s = acc.sums;
        assert!(s.z2.sq > 0.0 && s.stroke.z0_sq > 0.0 && s.motion.v2_sq == 0.0);
        let m = acc.lane(0).finish(1e-4);
        let t = METRIC_NAMES.iter().position(|n| *n == "transmissibility");
        for (i, v) in m.iter().enumerate() {
            assert_eq!(v.is_finite(), Some(i) == t, "{}", METRIC_NAMES[i]);
        }
        // crest_factor needs the Wk sums, not the MTVV's ring.
        let mut acc = Accumulator::<f64>::new(|_| settings(&["crest_factor"], true));
        feed(&mut acc);
        assert!(acc.std.wk_sq > 0.0 && acc.std.wk_peak > 0.0);
        assert_eq!(
            (acc.std.ring.len(), acc.std.wd_sq, acc.std.f1_sq),
            (1, 0.0, 0.0)
        );
    }

    #[test]
    fn every_group_and_every_column_alone_give_the_full_sums_bits() {
        let mut full = Accumulator::<f64>::new(|_| settings(&METRIC_NAMES, true));
        feed(&mut full);
        let want = full.lane(0).finish(1e-4);
        for (i, name) in METRIC_NAMES.iter().enumerate() {
            let mut acc = Accumulator::<f64>::new(|_| settings(&[name], true));
            feed(&mut acc);
            let got = acc.lane(0).finish(1e-4);
            assert_eq!(got[i].to_bits(), want[i].to_bits(), "{name}");
        }
    }
}
