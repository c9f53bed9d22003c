//! Online metrics of the README's metric table, accumulated point by point over
//! [t_start_metrics, t_end] — no trajectory is stored.

use crate::real::Real;

/// Metric columns, in output order.
pub const METRIC_NAMES: [&str; 14] = [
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
];

/// Units of each metric, for the Arrow field metadata.
pub const METRIC_UNITS: [&str; 14] = [
    "m", "m", "m*s", "m/s", "m/s^2", "m/s^2", "m", "m", "1", "N", "J", "command", "1", "1",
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

/// The running sums of every metric, one per lane: the metrics' one copy of
/// their accumulation. Counts are kept as f64 (exact below 2^53) so a lane
/// block's update stays SIMD.
#[derive(Debug, Clone, Copy, Default)]
pub struct Accumulator<R: Real> {
    count: u64,
    z2_peak: R,
    z2_sq: R,
    z2_abs: R,
    v2_sq: R,
    a2_sq: R,
    a2_peak: R,
    stroke_peak: R,
    z0_sq: R,
    f2_peak: R,
    energy: R,
    cmd_sum: R,
    saturated: R,
    lifted: R,
}

/// Running maximum as a select; a NaN sample is skipped, as f64::max would.
#[inline(always)]
fn peak<R: Real>(current: R, sample: R) -> R {
    R::select(sample.gt(current), sample, current)
}

impl<R: Real> Accumulator<R> {
    #[inline(always)]
    pub fn record(&mut self, p: &Point<R>) {
        self.count += 1;
        let z2 = p.z2.abs();
        self.z2_peak = peak(self.z2_peak, z2);
        self.z2_sq = p.z2.mul_add(p.z2, self.z2_sq);
        self.z2_abs = self.z2_abs + z2;
        self.v2_sq = p.v2.mul_add(p.v2, self.v2_sq);
        self.a2_sq = p.a2.mul_add(p.a2, self.a2_sq);
        self.a2_peak = peak(self.a2_peak, p.a2.abs());
        self.stroke_peak = peak(self.stroke_peak, (p.z2 - p.z1).abs());
        self.z0_sq = p.z0.mul_add(p.z0, self.z0_sq);
        self.f2_peak = peak(self.f2_peak, p.f2.abs());
        self.energy = self.energy + p.damper_power;
        self.cmd_sum = self.cmd_sum + p.cmd;
        let (one, zero) = (R::splat(1.0), R::splat(0.0));
        self.saturated = self.saturated + R::select(p.saturated, one, zero);
        self.lifted = self.lifted + R::select(p.lifted, one, zero);
    }

    /// Lane l's sums.
    pub fn lane(&self, l: usize) -> Metrics {
        Metrics {
            count: self.count,
            z2_peak: self.z2_peak.lane(l),
            z2_sq: self.z2_sq.lane(l),
            z2_abs: self.z2_abs.lane(l),
            v2_sq: self.v2_sq.lane(l),
            a2_sq: self.a2_sq.lane(l),
            a2_peak: self.a2_peak.lane(l),
            stroke_peak: self.stroke_peak.lane(l),
            z0_sq: self.z0_sq.lane(l),
            f2_peak: self.f2_peak.lane(l),
            energy: self.energy.lane(l),
            cmd_sum: self.cmd_sum.lane(l),
            saturated: self.saturated.lane(l) as u64,
            lifted: self.lifted.lane(l) as u64,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct Metrics {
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
        [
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
        ]
    }
}
