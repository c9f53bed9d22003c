//! The fixed-step loop, written once for any [`Real`]: `f64` runs one
//! scenario (`Scenario::run`, with its trace), [`crate::real::Lanes`] runs a
//! lane block of LANES scenarios side by side (rust/lanes.rs forms the blocks
//! and picks the instruction set). Each step: base motion from a table, the
//! (delayed, noisy) measurement, the controller's sample on its own
//! schedule, the metrics at the step's start, then RK4 — sub-stepped when the
//! damper needs it — and the divergence check. A lane computes exactly the
//! operations the width-1 instance computes, so a scenario's result is the
//! same bits whichever lane, block or chunk it ran in.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use rand_chacha::ChaCha8Rng;

use crate::controller::{sensor_noise, LawConsts, Measurement, PidState};
use crate::damper::{DamperKind, BW_PHI, BW_U, BW_Y, BW_Z};
use crate::disturbance::{fill_unit, Disturbance};
use crate::integrator::{rk4_step, Stage};
use crate::metrics::{
    Accumulator, Block, MetricSettings, Needs, Point, StandardsBlock, Status, N_METRICS,
};
use crate::model::{MountConsts, LAG, V1, V2, Z1, Z2};
use crate::real::{all_finite, Real};
use crate::scenario::{Scenario, SimResult, Trace, BLOCK, DIVERGENCE_LIMIT};
use crate::state::K_LAG;
use crate::weighting::{Design, FilterSet, Filters};

/// Live state components of a scenario: 4 (positions and velocities), 5
/// (and the damper's lag) or all (and Bouc–Wen's internal states or the MR
/// spring's lag).
pub fn live_states(s: &Scenario) -> usize {
    let lagged_spring = s.mount.spring.as_ref().is_some_and(|sp| sp.lagged());
    match s.mount.damper.kind() {
        DamperKind::BoucWen(_) => crate::model::STATE_LEN,
        _ if lagged_spring => crate::model::STATE_LEN,
        _ if s.mount.damper.tau > 0.0 => LAG + 1,
        _ => LAG,
    }
}

/// A run's whole base motion, tabulated block by block exactly as the loop
/// fills it (same block starts, same bits), so every lane block of a chunk
/// that sees one disturbance — common random numbers: one replicate — shares
/// one table instead of summing its components again.
pub struct BaseTable {
    z: Vec<f64>,
    v: Vec<f64>,
    stride: usize,
}

/// The table of a loop that reads none (`run`'s `ONE_TABLE` = false).
static EMPTY_TABLE: BaseTable = BaseTable {
    z: Vec::new(),
    v: Vec::new(),
    stride: 0,
};

/// Runs with more half-step samples than this tabulate block by block
/// instead (memory cap: 32 MiB per table).
pub const MAX_TABLE_SAMPLES: usize = 1 << 21;

impl BaseTable {
    /// Samples of `s`'s table (None: too long to tabulate).
    fn len_for(s: &Scenario) -> Option<usize> {
        let stride = 2 * s.substeps * BLOCK + 1;
        let len = s.n_steps.div_ceil(BLOCK).saturating_mul(stride);
        (len <= MAX_TABLE_SAMPLES).then_some(len)
    }

    pub fn new(s: &Scenario) -> Option<Self> {
        let n = s.n_steps;
        let per_step = 2 * s.substeps;
        let stride = per_step * BLOCK + 1;
        let blocks = n.div_ceil(BLOCK);
        let len = Self::len_for(s)?;
        let h = s.dt / s.substeps as f64;
        let mut z = vec![0.0; len];
        let mut v = vec![0.0; len];
        for b in 0..blocks {
            let k = b * BLOCK;
            let m = per_step * BLOCK.min(n - k) + 1;
            let at = b * stride;
            s.disturbance.fill(
                k as f64 * s.dt,
                0.5 * h,
                &mut z[at..at + m],
                &mut v[at..at + m],
            );
        }
        Some(BaseTable { z, v, stride })
    }
}

/// Runs' base-motion tables kept for the process, up to
/// `MRSWEEP_TABLE_CACHE_MB` (default 512 MiB): the cases of a study see the
/// same realisation at one replicate (common random numbers), so one
/// band-limited-noise table serves every case's chunks of that replicate,
/// not only the blocks of one chunk. When full, tables of another time grid
/// are dropped first; tables of the current grid are kept and newcomers are
/// not (a study cycles through its replicates case after case: keeping the
/// first ones serves every later case, where evicting the oldest would serve
/// none). Each table is built once, by the first thread that asks for it:
/// two workers on two cases of one replicate would otherwise both build it
/// (a 256-component table of 5 s at dt = 2e-4 s is ~10 ms of one core). The
/// cache changes only speed: a table is the samples the loop would fill.
struct Slot {
    table: OnceLock<Arc<BaseTable>>,
    /// A thread is building (or has built) the table.
    claimed: AtomicBool,
}

type CachedTable = ((u64, usize, usize), Disturbance, usize, Arc<Slot>);

static TABLES: Mutex<Vec<CachedTable>> = Mutex::new(Vec::new());

fn table_cache_bytes() -> usize {
    static CAP: OnceLock<usize> = OnceLock::new();
    *CAP.get_or_init(|| {
        let mb = std::env::var("MRSWEEP_TABLE_CACHE_MB")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .unwrap_or(512);
        mb << 20
    })
}

fn table_key(s: &Scenario) -> (u64, usize, usize) {
    (s.dt.to_bits(), s.n_steps, s.substeps)
}

/// Tests: marks `s`'s table as being built by another thread (its slot
/// claimed, nothing built), as a worker's first `table_for` does.
#[cfg(test)]
pub(crate) fn claim_table_for_test(s: &Scenario) {
    let bytes = 16 * BaseTable::len_for(s).expect("a table");
    let slot = Arc::new(Slot {
        table: OnceLock::new(),
        claimed: AtomicBool::new(true),
    });
    let mut cache = TABLES.lock().unwrap_or_else(|e| e.into_inner());
    cache.push((table_key(s), s.disturbance.clone(), bytes, slot));
}

/// Whether `s`'s table can be had without waiting: built, or not being
/// built by another thread (batch.rs runs such blocks first).
pub fn table_ready(s: &Scenario) -> bool {
    let key = table_key(s);
    let cache = TABLES.lock().unwrap_or_else(|e| e.into_inner());
    cache
        .iter()
        .find(|(k, d, _, _)| *k == key && *d == s.disturbance)
        .is_none_or(|(_, _, _, slot)| {
            slot.table.get().is_some() || !slot.claimed.load(Ordering::Acquire)
        })
}

/// The whole-run table of `s`'s base motion (built, from the cache, or
/// waited for while another thread builds it); None when the run is too
/// long to tabulate.
pub fn table_for(s: &Scenario) -> Option<Arc<BaseTable>> {
    let key = table_key(s);
    let bytes = 16 * BaseTable::len_for(s)?;
    let slot = {
        let mut cache = TABLES.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, _, _, slot)) = cache
            .iter()
            .find(|(k, d, _, _)| *k == key && *d == s.disturbance)
        {
            Some(slot.clone())
        } else {
            let cap = table_cache_bytes();
            let mut used: usize = cache.iter().map(|e| e.2).sum();
            if used + bytes > cap {
                cache.retain(|(k, _, b, _)| {
                    let keep = *k == key;
                    if !keep {
                        used -= b;
                    }
                    keep
                });
            }
            (used + bytes <= cap).then(|| {
                let slot = Arc::new(Slot {
                    table: OnceLock::new(),
                    claimed: AtomicBool::new(false),
                });
                cache.push((key, s.disturbance.clone(), bytes, slot.clone()));
                slot
            })
        }
    };
    // Built outside the lock; a second thread asking for the same table
    // waits for this one rather than building it again.
    match slot {
        Some(slot) => {
            slot.claimed.store(true, Ordering::Release);
            let table = slot
                .table
                .get_or_init(|| Arc::new(BaseTable::new(s).expect("len_for checked the length")));
            Some(table.clone())
        }
        None => BaseTable::new(s).map(Arc::new),
    }
}

/// Whether every scenario is a harmonic of one frequency (the unit-phasor
/// path: one table for any amplitudes and phases).
pub fn one_frequency(block: &[&Scenario]) -> bool {
    let f0 = block[0].disturbance.harmonic_parts().map(|p| p.0);
    f0.is_some()
        && block
            .iter()
            .all(|s| s.disturbance.harmonic_parts().map(|p| p.0) == f0)
}

/// Where a block's base motion comes from, refilled every BLOCK steps.
enum Base<'a, R: Real> {
    /// One whole-run table for every lane (a loop compiled with
    /// `ONE_TABLE` = false: an MR spring's blocks).
    Table { table: &'a BaseTable, at: usize },
    /// One whole-run table per lane, copied block by block into rows of
    /// `R::WIDTH` values, one row per sample (read as one vector, where
    /// gathering a value from each lane's table at every stage ran at a
    /// third of the one-table speed).
    Gathered {
        tables: &'a [&'a BaseTable],
        z: Vec<f64>,
        v: Vec<f64>,
    },
    /// One realisation for every lane, filled here block by block.
    Shared {
        dist: &'a Disturbance,
        z: Vec<f64>,
        v: Vec<f64>,
    },
    /// Harmonics of one frequency: one unit phasor, each lane its own
    /// amplitude and phase (`HarmonicCoefficients::apply`, lane by lane).
    Phased {
        freq: f64,
        a: R,
        b: R,
        d: R,
        z: Vec<f64>,
        v: Vec<f64>,
    },
    /// Every lane its own realisation, filled here block by block.
    PerLane {
        dists: Vec<&'a Disturbance>,
        z: Vec<R>,
        v: Vec<R>,
        zs: Vec<f64>,
        vs: Vec<f64>,
    },
}

impl<'a, R: Real> Base<'a, R> {
    fn new(
        lane: impl Fn(usize) -> &'a Scenario,
        tables: Option<&'a [&'a BaseTable]>,
        len: usize,
    ) -> Self {
        if let Some(tables) = tables {
            if let [table] = tables {
                return Base::Table { table, at: 0 };
            }
            return Base::Gathered {
                tables,
                z: vec![0.0; len * R::WIDTH],
                v: vec![0.0; len * R::WIDTH],
            };
        }
        let d0 = &lane(0).disturbance;
        if (0..R::WIDTH).all(|l| lane(l).disturbance == *d0) {
            return Base::Shared {
                dist: d0,
                z: vec![0.0; len],
                v: vec![0.0; len],
            };
        }
        if let Some((freq, _)) = d0.harmonic_parts() {
            let parts: Vec<_> = (0..R::WIDTH)
                .map(|l| lane(l).disturbance.harmonic_parts())
                .collect();
            if parts.iter().all(|p| p.is_some_and(|(f, _)| f == freq)) {
                let c = |l: usize| parts[l].expect("checked").1;
                return Base::Phased {
                    freq,
                    a: R::from_fn(|l| c(l).a),
                    b: R::from_fn(|l| c(l).b),
                    d: R::from_fn(|l| c(l).d),
                    z: vec![0.0; len],
                    v: vec![0.0; len],
                };
            }
        }
        Base::PerLane {
            dists: (0..R::WIDTH).map(|l| &lane(l).disturbance).collect(),
            z: vec![R::splat(0.0); len],
            v: vec![R::splat(0.0); len],
            zs: vec![0.0; len],
            vs: vec![0.0; len],
        }
    }

    /// The samples of the BLOCK steps from step k: m half-step samples from t0.
    fn refill(&mut self, k: usize, t0: f64, step: f64, m: usize) {
        match self {
            Base::Table { table, at } => *at = (k / BLOCK) * table.stride,
            Base::Gathered { tables, z, v } => {
                let at = (k / BLOCK) * tables[0].stride;
                let last = tables.len() - 1;
                let lane_z: Vec<&[f64]> = (0..R::WIDTH)
                    .map(|l| &tables[l.min(last)].z[at..at + m])
                    .collect();
                let lane_v: Vec<&[f64]> = (0..R::WIDTH)
                    .map(|l| &tables[l.min(last)].v[at..at + m])
                    .collect();
                interleave::<R>(&lane_z, &mut z[..m * R::WIDTH]);
                interleave::<R>(&lane_v, &mut v[..m * R::WIDTH]);
            }
            Base::Shared { dist, z, v } => dist.fill(t0, step, &mut z[..m], &mut v[..m]),
            Base::Phased { freq, z, v, .. } => fill_unit(*freq, t0, step, &mut z[..m], &mut v[..m]),
            Base::PerLane {
                dists,
                z,
                v,
                zs,
                vs,
            } => {
                for (l, dist) in dists.iter().enumerate() {
                    dist.fill(t0, step, &mut zs[..m], &mut vs[..m]);
                    for j in 0..m {
                        z[j].set_lane(l, zs[j]);
                        v[j].set_lane(l, vs[j]);
                    }
                }
            }
        }
    }

    /// The per-lane tables' rows of the current block (z, ż: a row of
    /// `R::WIDTH` values per sample), for a lean loop's direct reads.
    fn rows(&self) -> (&[f64], &[f64]) {
        match self {
            Base::Gathered { z, v, .. } => (z, v),
            _ => panic!("a lean loop without one table needs one table per lane"),
        }
    }

    /// (z0, ż0) of every lane at half-step sample j of the current block.
    #[inline(always)]
    fn at(&self, j: usize) -> (R, R) {
        match self {
            Base::Table { table, at } => (R::splat(table.z[at + j]), R::splat(table.v[at + j])),
            Base::Shared { z, v, .. } => (R::splat(z[j]), R::splat(v[j])),
            Base::Gathered { z, v, .. } => {
                let (z, v) = (
                    &z[j * R::WIDTH..][..R::WIDTH],
                    &v[j * R::WIDTH..][..R::WIDTH],
                );
                (R::from_fn(|l| z[l]), R::from_fn(|l| v[l]))
            }
            Base::Phased { a, b, d, z, v, .. } => {
                let (u, w) = (R::splat(z[j]), R::splat(v[j]));
                (a.mul_add(u, *b * w), a.mul_add(w, -(*d * u)))
            }
            Base::PerLane { z, v, .. } => (z[j], v[j]),
        }
    }
}

/// `dst[j·W + l] = src[l][j]`: W lanes' samples side by side, a row of W
/// values per sample, written row by row (one lane at a time would store
/// W apart, a cache line per value).
#[inline(always)]
fn interleave<R: Real>(src: &[&[f64]], dst: &mut [f64]) {
    let w = R::WIDTH;
    let src = &src[..w];
    let m = dst.len() / w;
    for l in src {
        assert!(l.len() >= m);
    }
    for (j, row) in dst.chunks_exact_mut(w).enumerate() {
        if j % 8 == 0 {
            // 16 sources at once are more streams than the hardware
            // prefetcher follows: ask for each one's line 512 B ahead.
            #[cfg(target_arch = "x86_64")]
            for s in src {
                if j + PREFETCH_AHEAD < s.len() {
                    // SAFETY: a prefetch of an address inside the slice.
                    unsafe {
                        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                        _mm_prefetch::<_MM_HINT_T0>(s.as_ptr().add(j + PREFETCH_AHEAD) as *const i8);
                    }
                }
            }
        }
        for (d, s) in row.iter_mut().zip(src) {
            // SAFETY: j < m <= every source's length (checked above).
            *d = unsafe { *s.get_unchecked(j) };
        }
    }
}

/// How far ahead [`interleave`] prefetches (samples: 8 cache lines).
const PREFETCH_AHEAD: usize = 64;

/// The mount at an RK4 stage: base motion and the force on m2 at t + h/2
/// and t + h, the held command.
struct MountStage<'a, R: Real, const SPRING: bool> {
    mount: &'a MountConsts<R>,
    mid: (R, R),
    end: (R, R),
    force: Option<(R, R)>,
    cmd: R,
    kcmd: R,
}

impl<R: Real, const N: usize, const SPRING: bool> Stage<R, N> for MountStage<'_, R, SPRING> {
    #[inline(always)]
    fn eval(&self, x: &[R; N], end: bool, dx: &mut [R; N]) {
        let (z0, v0) = if end { self.end } else { self.mid };
        let force = self.force.map(|(m, e)| if end { e } else { m });
        self.mount
            .eval_in::<N, SPRING>(x, z0, v0, self.cmd, self.kcmd, force, dx);
    }
}

/// The force on m2 of every lane at the half-step samples of the current
/// block (F and its quadrature), filled lane by lane from rust/force.rs.
struct ForceSamples<R: Real> {
    f: Vec<R>,
    q: Vec<R>,
    fs: Vec<f64>,
    qs: Vec<f64>,
}

impl<R: Real> ForceSamples<R> {
    fn new(len: usize) -> Self {
        ForceSamples {
            f: vec![R::splat(0.0); len],
            q: vec![R::splat(0.0); len],
            fs: vec![0.0; len],
            qs: vec![0.0; len],
        }
    }

    fn refill<'a>(&mut self, lane: impl Fn(usize) -> &'a Scenario, t0: f64, step: f64, m: usize) {
        for l in 0..R::WIDTH {
            lane(l)
                .force
                .fill(t0, step, &mut self.fs[..m], &mut self.qs[..m]);
            for j in 0..m {
                self.f[j].set_lane(l, self.fs[j]);
                self.q[j].set_lane(l, self.qs[j]);
            }
        }
    }
}

/// Steps of signals [`Deferred`] keeps before its passes run: small enough
/// that the buffers stay in the L1/L2 caches (16 signals × 32 steps × 128 B
/// = 64 KB for 16 lanes).
const DEFER: usize = 32;
// `run` refills the base motion only between its runs of DEFER steps.
const _: () = assert!(BLOCK % DEFER == 0);

/// The per-step signals of every metric over the last few steps, kept so
/// the metrics' sums, and the standards' filters, run as passes of their
/// own after the physics (the step loop's registers stay with the physics:
/// it only stores what the metrics read). Each lane's sums see the same
/// points in the same order with the same operations as point by point, so
/// the bits are those of recording in the step loop.
struct Deferred<R: Real> {
    /// Step index of the first kept point, and how many are kept.
    from: usize,
    len: usize,
    /// What the metrics' columns read (`metrics.columns`): a signal nobody
    /// reads is not stored, a filter nobody reads does not run.
    needs: Needs,
    z0: [R; DEFER],
    z1: [R; DEFER],
    z2: [R; DEFER],
    v2: [R; DEFER],
    a2: [R; DEFER],
    f2: [R; DEFER],
    /// Damper force times stroke rate.
    power: [R; DEFER],
    cmd: [R; DEFER],
    saturated: [R::Mask; DEFER],
    lifted: [R::Mask; DEFER],
    f1: [R; DEFER],
    /// The applied force and its quadrature (zero without a force).
    force: [R; DEFER],
    force_q: [R; DEFER],
    /// The weighted signals (filled by the flush).
    a_wk: [R; DEFER],
    a_wd: [R; DEFER],
    v_band: [R; DEFER],
}

/// One step's signals for [`Deferred::push`].
struct StepSignals<R: Real> {
    z0: R,
    z1: R,
    z2: R,
    v2: R,
    a2: R,
    f2: R,
    power: R,
    cmd: R,
    lifted: R::Mask,
    f1: R,
    force: Option<(R, R)>,
}

impl<R: Real> Deferred<R> {
    fn new(needs: Needs) -> Box<Self> {
        let zero = R::splat(0.0);
        let no = R::mask(false);
        Box::new(Deferred {
            from: 0,
            len: 0,
            needs,
            z0: [zero; DEFER],
            z1: [zero; DEFER],
            z2: [zero; DEFER],
            v2: [zero; DEFER],
            a2: [zero; DEFER],
            f2: [zero; DEFER],
            power: [zero; DEFER],
            cmd: [zero; DEFER],
            saturated: [no; DEFER],
            lifted: [no; DEFER],
            f1: [zero; DEFER],
            force: [zero; DEFER],
            force_q: [zero; DEFER],
            a_wk: [zero; DEFER],
            a_wd: [zero; DEFER],
            v_band: [zero; DEFER],
        })
    }

    /// Keeps one step's signals; true when the buffers are full (flush now).
    #[inline(always)]
    fn push<const SUMS: bool>(&mut self, p: StepSignals<R>) -> bool {
        let i = self.len;
        let needs = &self.needs;
        if SUMS {
            if needs.z2 || needs.stroke {
                self.z2[i] = p.z2;
            }
            if needs.stroke {
                self.z0[i] = p.z0;
                self.z1[i] = p.z1;
            }
            if needs.power {
                self.f2[i] = p.f2;
                self.power[i] = p.power;
                self.cmd[i] = p.cmd;
                self.lifted[i] = p.lifted;
            }
        }
        if (SUMS && needs.motion) || needs.filters() {
            self.v2[i] = p.v2;
            self.a2[i] = p.a2;
        }
        if needs.f1 || needs.demod {
            self.f1[i] = p.f1;
        }
        if let (true, Some((f, q))) = (needs.demod, p.force) {
            self.force[i] = f;
            self.force_q[i] = q;
        }
        self.len = i + 1;
        self.len == DEFER
    }

    /// Runs the kept points through the filters and into `acc` (those in
    /// the metric window, from step `first`) and empties the buffers;
    /// `range`: the command's limits (a point at either is saturated).
    #[inline(always)]
    fn flush<const SUMS: bool>(
        &mut self,
        filters: &mut Filters<R>,
        acc: &mut Accumulator<R>,
        first: usize,
        standards: bool,
        range: (R, R),
    ) {
        let len = self.len.min(DEFER);
        // The filters run from t = 0 (their transient is over when the
        // window opens), the sums from `first`.
        let needs = self.needs;
        if standards && needs.filters() {
            let want = FilterSet {
                wk: needs.wk || needs.mtvv,
                wd: needs.wd,
                v_band: needs.v_band,
            };
            filters.run(
                want,
                &self.a2[..len],
                &self.v2[..len],
                &mut self.a_wk[..len],
                &mut self.a_wd[..len],
                &mut self.v_band[..len],
            );
        }
        let at = first.saturating_sub(self.from).min(len);
        if SUMS {
            if needs.power {
                for i in at..len {
                    self.saturated[i] = self.cmd[i].le(range.0) | self.cmd[i].ge(range.1);
                }
            }
            acc.record_block(&Block {
                z0: &self.z0[at..len],
                z1: &self.z1[at..len],
                z2: &self.z2[at..len],
                v2: &self.v2[at..len],
                a2: &self.a2[at..len],
                f2: &self.f2[at..len],
                damper_power: &self.power[at..len],
                cmd: &self.cmd[at..len],
                saturated: &self.saturated[at..len],
                lifted: &self.lifted[at..len],
            });
        }
        if needs.f1 || needs.demod || needs.filters() {
            acc.record_standards_block(&StandardsBlock {
                f1: &self.f1[at..len],
                force: &self.force[at..len],
                force_q: &self.force_q[at..len],
                a_wk: &self.a_wk[at..len],
                a_wd: &self.a_wd[at..len],
                v_band: &self.v_band[at..len],
                step: (self.from + at) as f64,
            });
        }
        self.from += len;
        self.len = 0;
    }
}

/// The metrics' settings of scenario `s` whose window opens at step
/// `first`: its ISO 10816 zones, and the steps over which the transmitted
/// force is demodulated — the last whole periods of a single-tone force
/// inside the window (after an unbalance's run-up).
pub fn metric_settings(s: &Scenario, first: usize) -> MetricSettings {
    let n = s.n_steps as f64;
    let mut demod_from = f64::INFINITY;
    if let Some((f, from)) = s.force.tone() {
        let t0 = (first as f64 * s.dt).max(from);
        let whole = ((n * s.dt - t0) * f * (1.0 + 1e-12)).floor();
        if whole >= 1.0 {
            demod_from = n - (whole / (f * s.dt)).round();
        }
    }
    MetricSettings {
        zones: s.metrics.zones,
        demod_from,
        demod_to: n,
        mtvv_len: (1.0 / s.dt).round().max(1.0) as usize,
        standards: s.metrics.standards,
        columns: s.metrics.columns,
        gains: Design::new(s.dt, s.metrics.v_lo).gains(),
    }
}

#[cfg(test)]
thread_local! {
    /// Tests: the (`LEAN`, `ONE_TABLE`) of this thread's last [`run`].
    pub(crate) static LAST_LOOP: std::cell::Cell<(u8, bool)> = const { std::cell::Cell::new((0, false)) };
    static MEASURE_ALWAYS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Tests: this thread's loops evaluate the measurement (m2's acceleration
/// and the damper's force) at every step, whether a law reads it or not,
/// and share nothing between it and the step's first stage — the loop as
/// it was before it skipped those evaluations, to show that skipping them
/// changes no bit.
#[cfg(test)]
pub(crate) fn set_measure_always(on: bool) {
    MEASURE_ALWAYS.with(|c| c.set(on));
}

#[inline(always)]
fn measure_always() -> bool {
    #[cfg(test)]
    {
        MEASURE_ALWAYS.with(|c| c.get())
    }
    #[cfg(not(test))]
    {
        false
    }
}

/// [`run`]'s `LEAN`: the full loop.
pub const FULL: u8 = 0;
/// [`run`]'s `LEAN`: a lean block of viscous dampers.
pub const LEAN_VISCOUS: u8 = 1;
/// [`run`]'s `LEAN`: a lean block of Bingham dampers.
pub const LEAN_BINGHAM: u8 = 2;
/// [`run`]'s `LEAN`, added to [`LEAN_VISCOUS`] or [`LEAN_BINGHAM`]: every
/// lane's law is a PID (the law family's dispatch folds away).
pub const LEAN_PID: u8 = 4;
/// [`run`]'s `LEAN`, added to [`LEAN_VISCOUS`] or [`LEAN_BINGHAM`] (and
/// [`LEAN_PID`]): some lane's measurement is delayed, noisy or reads a2 or
/// the damper's force, so the loop keeps that machinery (the delay line,
/// the noise draws, the measurement's own evaluation) as run-time checks,
/// while the rest of the lean loop's constants hold (damper model, one
/// sub-step, no force on m2, no trace).
pub const LEAN_SENSED: u8 = 8;

/// The `LEAN` instance of [`run`] that `block` may run in: [`LEAN_VISCOUS`]
/// or [`LEAN_BINGHAM`] when it needs none of the step's optional machinery
/// but the measurement's (no force on m2, one sub-step) and every damper is
/// of that model, plus [`LEAN_PID`] when every law is a PID, plus
/// [`LEAN_SENSED`] when some lane's measurement is delayed, noisy or reads
/// a2 (or the damper's force); else [`FULL`]. (rust/lanes.rs compiles the
/// kinds it has instances of and runs any other in the full loop.)
pub fn lean_kind(block: &[&Scenario]) -> u8 {
    let kind = match block[0].mount.damper.kind() {
        DamperKind::Viscous => LEAN_VISCOUS,
        DamperKind::Bingham => LEAN_BINGHAM,
        DamperKind::BoucWen(_) => return FULL,
    };
    let lean = block.iter().all(|s| {
        s.mount.damper.kind() == block[0].mount.damper.kind()
            && !s.force.is_some()
            && s.substeps == 1
    });
    let sensed = block.iter().any(|s| {
        s.controller.delay_steps() > 0
            || s.controller.sensor().0 > 0.0
            || s.controller.needs_acceleration()
    });
    let pid = block.iter().all(|s| s.controller.is_pid());
    if !lean {
        return FULL;
    }
    kind | if pid { LEAN_PID } else { 0 } | if sensed { LEAN_SENSED } else { 0 }
}

/// Whether a block of lean kind `block` ([`lean_kind`]) may run in the
/// `LEAN` = `looped` instance of [`run`]: the same damper model, the loop's
/// PID fold only for a block whose every law is a PID, and the loop's
/// measurement machinery ([`LEAN_SENSED`]) wherever the block needs it. (A
/// loop with more run-time checks than a block needs gives its bits: the
/// checks find nothing to do, and the operations done are the same.)
pub fn lean_covers(looped: u8, block: u8) -> bool {
    let model = LEAN_VISCOUS | LEAN_BINGHAM;
    block != FULL
        && looped & model == block & model
        && (looped & LEAN_PID == 0 || block & LEAN_PID != 0)
        && (looped & LEAN_SENSED != 0 || block & LEAN_SENSED == 0)
}

/// The one lean instance per damper model that runs the lean blocks of a
/// table per lane (`ONE_TABLE` = false; their single-point studies are rarer
/// than the shared table's grids, so one instance covers them all, see
/// [`lean_covers`]): `kind`'s damper model with [`LEAN_SENSED`], or
/// [`FULL`].
pub fn lean_rows_kind(kind: u8) -> u8 {
    match kind {
        FULL => FULL,
        k => k & (LEAN_VISCOUS | LEAN_BINGHAM) | LEAN_SENSED,
    }
}

/// Runs `block` (1..=R::WIDTH scenarios of one schedule, damper model and
/// delay, `N` live state components; missing lanes repeat the last
/// scenario, their results dropped); `tables`: whole-run base-motion
/// tables, one for every lane or one per scenario of `block` (None: filled
/// block by block); `trace`: record lane 0 every so many steps. `ONE_TABLE`:
/// `tables` is one table for every lane (the commonest block, common random
/// numbers), compiled apart so its loop reads the table directly; `SPRING`
/// = false: no lane has an MR spring (its code path compiled out). `LEAN`
/// ([`LEAN_VISCOUS`], [`LEAN_BINGHAM`]; [`FULL`]: none of this): the block
/// needs none of the step's optional machinery — no measurement delay,
/// sensor noise, a2 measurement, force on m2, sub-steps or trace
/// ([`lean_kind`]; with [`LEAN_SENSED`] the measurement's delay, noise and
/// evaluation stay, as run-time checks) — and its damper model is the one
/// named, so those checks, and the damper's model dispatch at every stage,
/// are compiled out (the operations that remain are the same, so are the
/// bits). In every instance the measurement's own evaluation of the mount
/// (a2, the damper's force) runs only at steps whose measurement is read,
/// and Bingham's yield shape it computes is reused by the step's first
/// stage (the same state under the new command: the same value).
#[inline(always)]
pub fn run<
    R: Real,
    const N: usize,
    const ONE_TABLE: bool,
    const SPRING: bool,
    const DEFER_SUMS: bool,
    const LEAN: u8,
>(
    block: &[&Scenario],
    tables: Option<&[&BaseTable]>,
    mut trace: Option<(&mut Trace, usize)>,
) -> Vec<SimResult> {
    let used = block.len();
    assert!(used >= 1 && used <= R::WIDTH);
    assert!(
        LEAN == FULL || (trace.is_none() && lean_covers(LEAN, lean_kind(block))),
        "LEAN with a block that is not lean"
    );
    // A lean loop reads one table, or one per lane as rows.
    assert!(
        LEAN == FULL || ONE_TABLE || tables.is_some_and(|t| t.len() > 1),
        "a lean loop without one table needs one table per lane"
    );
    #[cfg(test)]
    LAST_LOOP.with(|c| c.set((LEAN, ONE_TABLE)));
    let lane = |l: usize| block[l.min(used - 1)];
    let s0 = block[0];
    let dt = s0.dt;
    let n = s0.n_steps;
    let lean = LEAN != FULL;
    let subs = if lean { 1 } else { s0.substeps };
    let h = dt / subs as f64;
    let per_step = 2 * subs;
    let period = s0.controller.sample_period();
    let mut mount = MountConsts::<R>::gather(|l| &lane(l).mount);
    // A lean block's damper model as a constant (lean_kind checked it), so
    // every stage's model dispatch folds away.
    match LEAN & !(LEAN_PID | LEAN_SENSED) {
        LEAN_VISCOUS => mount.damper.kind = DamperKind::Viscous,
        LEAN_BINGHAM => mount.damper.kind = DamperKind::Bingham,
        _ => {}
    }
    let mount = mount;
    assert!(
        SPRING || mount.spring.is_none(),
        "SPRING = false with an MR spring"
    );
    let mut law = LawConsts::<R>::gather(|l| &lane(l).controller, period);
    if LEAN & LEAN_PID != 0 {
        law.assume_pid_only();
    }
    let law = law;
    // (Bouc–Wen needs every state component: known at compile time.)
    let bouc_wen =
        N == crate::model::STATE_LEN && matches!(mount.damper.kind, DamperKind::BoucWen(_));
    let first_metric_step = ((s0.t_start_metrics / dt) * (1.0 - 1e-12)).ceil().max(1.0) as usize;
    // A lean block without LEAN_SENSED has no delay, noise or a2 (lean_kind).
    let sensed = !lean || LEAN & LEAN_SENSED != 0;
    // (Tests: evaluate the measurement at every step, as the loop did before
    // it skipped the evaluations nobody reads; no bit may change.)
    let always = sensed && measure_always();
    let needs_a2 = always || (sensed && block.iter().any(|s| s.controller.needs_acceleration()));
    // The delay line: one measurement per step.
    let delay = if sensed {
        s0.controller.delay_steps()
    } else {
        0
    };
    // The delay line holds only what a sample will read: sample i reads the
    // measurement of step max(s_i − delay, 0) (s_i its step), taken and
    // stored at that step and read, in sample order, at s_i. (It stored
    // every step's, and indexed it by two integer divisions per step.)
    // At most delay + 1 are stored and unread at once.
    let mut ring = vec![Measurement::<R>::default(); if delay > 0 { delay + 1 } else { 0 }];
    let (mut ring_head, mut ring_len) = (0usize, 0usize);
    let mut stored = 0u64;
    let mut store_at = if delay > 0 { 0 } else { usize::MAX };
    let mut sensors: Vec<(f64, ChaCha8Rng, bool)> =
        (0..R::WIDTH).map(|l| lane(l).controller.sensor()).collect();
    let noisy = sensed && sensors.iter().any(|s| s.0 > 0.0);
    let mut base = Base::<R>::new(lane, tables, per_step * BLOCK + 1);
    let one: &BaseTable = match tables {
        Some([t]) if ONE_TABLE => t,
        _ => {
            assert!(!ONE_TABLE, "ONE_TABLE needs exactly one table");
            &EMPTY_TABLE
        }
    };
    // The shared table's samples a block reads start at one_at: the m of
    // them from there must be in both columns (base_at! reads unchecked).
    // Checked at each block's refill, and here for a run of no steps, which
    // has none.
    let in_table = |at: usize, m: usize| assert!(at + m <= one.z.len() && at + m <= one.v.len());
    let mut one_at = 0usize;
    if ONE_TABLE {
        in_table(0, per_step * BLOCK.min(n) + 1);
    }
    // A lean loop's per-lane tables, as rows (`Base::Gathered`): the m rows
    // of the block's samples must be there (base_at! reads unchecked).
    let rows_lean = lean && !ONE_TABLE;
    let in_rows = |base: &Base<R>, m: usize| {
        let (z, v) = base.rows();
        assert!(m * R::WIDTH <= z.len() && m * R::WIDTH <= v.len());
    };
    if rows_lean {
        in_rows(&base, per_step * BLOCK.min(n) + 1);
    }
    // (Set for each run of steps, after the block's refill.)
    let mut rows: (&[f64], &[f64]);
    // (z0, ż0) at half-step sample j of the current block.
    macro_rules! base_at {
        ($j:expr) => {
            if ONE_TABLE {
                let i = one_at + $j;
                debug_assert!(i < one.z.len() && i < one.v.len());
                // SAFETY: j < m, the block's sample count, and the block's
                // refill asserted one_at + m is within both of the table's
                // columns (the reads were two bounds checks each, four reads
                // a step).
                unsafe {
                    (
                        R::splat(*one.z.get_unchecked(i)),
                        R::splat(*one.v.get_unchecked(i)),
                    )
                }
            } else if rows_lean {
                let (rz, rv) = rows;
                let i = $j * R::WIDTH;
                debug_assert!(i + R::WIDTH <= rz.len() && i + R::WIDTH <= rv.len());
                // SAFETY: j < m, and the block's refill asserted m rows of
                // R::WIDTH are within both (read without the full loop's
                // dispatch over where the base motion comes from).
                unsafe {
                    (
                        R::from_fn(|l| *rz.get_unchecked(i + l)),
                        R::from_fn(|l| *rv.get_unchecked(i + l)),
                    )
                }
            } else {
                base.at($j)
            }
        };
    }

    let zero = R::splat(0.0);
    let mut x: [R; N] = std::array::from_fn(|i| R::from_fn(|l| lane(l).x0[i]));
    let mut k1 = x;
    let mut scratch = x;
    let mut pid = PidState::<R>::default();
    let mut cmd = zero;
    // The MR spring's stiffness command (0 without one).
    let mut kcmd = zero;
    let mut samples = 0u64;
    let mut next_sample = 0usize;
    let every_step = s0.controller.samples_every_step();
    let mut acc = Accumulator::<R>::new(|l| metric_settings(lane(l), first_metric_step));
    let mut filters = Filters::<R>::new(|l| Design::new(dt, lane(l).metrics.v_lo));
    let has_force = !lean && s0.force.is_some();
    let mut forces = has_force.then(|| ForceSamples::<R>::new(per_step * BLOCK + 1));
    let mut deferred = Deferred::<R>::new(acc.needs());
    let standards = s0.metrics.standards;
    let range = (law.range.lo, law.range.hi);
    // Step at which each lane diverged (0: not yet), as f64 so the check
    // stays a select; a diverged lane computes on, its result dropped.
    let mut diverged_step = zero;
    let mut any_diverged = false;
    let mut block_start = 0usize;

    // Steps in runs of DEFER: the base-motion refill (every BLOCK steps) and
    // the metric passes (when the DEFER buffers are full) run between the
    // runs, so the step loop itself has no branch to them (its registers are
    // allocated for the physics alone).
    let mut k0 = 0usize;
    'steps: while k0 <= n {
        if k0 % BLOCK == 0 && k0 < n {
            let k = k0;
            block_start = k;
            let m = per_step * BLOCK.min(n - k) + 1;
            if ONE_TABLE {
                one_at = (k / BLOCK) * one.stride;
                in_table(one_at, m);
            } else {
                base.refill(k, k as f64 * dt, 0.5 * h, m);
                if rows_lean {
                    in_rows(&base, m);
                }
            }
            if let Some(fs) = forces.as_mut() {
                fs.refill(lane, k as f64 * dt, 0.5 * h, m);
            }
        }
        let k_end = (k0 + DEFER).min(n + 1);
        rows = if rows_lean { base.rows() } else { (&[], &[]) };
        for k in k0..k_end {
            let j = per_step * (k - block_start);
            let (z0, v0) = base_at!(j);
            // (`lean` is a constant, so a lean loop has no run-time test of
            // `forces` at its stages; LLVM did not fold `forces`, always
            // None there, by itself: a test and branch at every stage.)
            let forces_now = if lean { None } else { forces.as_ref() };
            let force_at = |i: usize| forces_now.map(|fs| fs.f[i]);
            // What the sensors see: the state, and m2's acceleration under the
            // command still held when the law reads it.
            // (Only when the law or the delay line will read it: without a
            // delay the measurement is read at sample steps alone.)
            // Bingham's yield shape at this state is kept for the step's
            // first stage (the same state under the new command).
            let measured = if delay > 0 {
                k == store_at
            } else {
                k >= next_sample
            };
            let (a2, f, shape) = if needs_a2 && (measured || always) {
                // (No closure: it would be compiled outside the lanes'
                // target features.)
                let shape = if mount.damper.kind == DamperKind::Bingham && !always {
                    Some(mount.damper.yield_shape(x[V2] - x[V1]))
                } else {
                    None
                };
                let o = mount.eval_in_at::<N, SPRING>(
                    &x,
                    z0,
                    v0,
                    cmd,
                    kcmd,
                    force_at(j),
                    shape,
                    &mut scratch,
                );
                (o.a2, o.damper_force, shape)
            } else {
                (zero, zero, None)
            };
            let now = Measurement {
                z0,
                v0,
                z1: x[Z1],
                v1: x[V1],
                z2: x[Z2],
                v2: x[V2],
                a2,
                f,
                bw: if bouc_wen {
                    [x[BW_Y], x[BW_Z], x[BW_U]]
                } else {
                    [zero; 3]
                },
            };
            // Stored for every sample that reads this step's measurement
            // (several at step 0 when samples come before `delay`).
            while k == store_at {
                debug_assert!(ring_len < ring.len(), "the delay line holds delay + 1");
                let mut slot = ring_head + ring_len;
                if slot >= ring.len() {
                    slot -= ring.len();
                }
                ring[slot] = now;
                ring_len += 1;
                stored += 1;
                store_at = s0.controller.sample_step(stored).saturating_sub(delay);
            }
            if k >= next_sample {
                let seen = if delay == 0 {
                    now
                } else {
                    // `delay` steps ago (the first measurement before then).
                    debug_assert!(ring_len > 0, "a sample's measurement was stored");
                    let m = ring[ring_head];
                    ring_head += 1;
                    if ring_head == ring.len() {
                        ring_head = 0;
                    }
                    ring_len -= 1;
                    m
                };
                let (mut noise, mut noise_v1) = (zero, zero);
                if noisy {
                    for (l, (rms, rng, semi)) in sensors.iter_mut().enumerate() {
                        let (a, b) = sensor_noise(*rms, rng, *semi);
                        noise.set_lane(l, a);
                        noise_v1.set_lane(l, b);
                    }
                }
                cmd = law.sample(&mut pid, &seen, noisy.then_some((noise, noise_v1)));
                if let (true, Some(sp)) = (SPRING, &mount.spring) {
                    // The tachometer: each lane's excitation frequency now.
                    let f_exc = if sp.any_tuned {
                        let t = k as f64 * dt;
                        R::from_fn(|l| {
                            let s = lane(l);
                            let spring = s.mount.spring.as_ref().expect("every lane has one");
                            spring.excitation_hz(&s.disturbance, &s.force, t)
                        })
                    } else {
                        zero
                    };
                    kcmd = sp.sample(&seen, f_exc);
                }
                samples += 1;
                // (sample_step's own every-step test, hoisted out of the loop.)
                next_sample = if every_step {
                    samples as usize
                } else {
                    s0.controller.sample_step(samples)
                };
            }
            if k == 0 {
                // The damper at rest on the first command: the lag there,
                // Bouc–Wen with y = stroke, z = 0, u = command, φ₀ = 0.
                if N > LAG {
                    x[LAG] = cmd;
                }
                if N > K_LAG {
                    x[K_LAG] = kcmd;
                }
                if bouc_wen {
                    x[BW_Y] = x[Z2] - x[Z1];
                    x[BW_Z] = zero;
                    x[BW_U] = cmd;
                    x[BW_PHI] = zero;
                }
            }
            let out =
                mount.eval_in_at::<N, SPRING>(&x, z0, v0, cmd, kcmd, force_at(j), shape, &mut k1);
            if !DEFER_SUMS && k >= first_metric_step {
                acc.record(&Point {
                    z0,
                    z1: x[Z1],
                    z2: x[Z2],
                    v2: x[V2],
                    a2: out.a2,
                    f2: out.f2,
                    damper_power: out.damper_force * (x[V2] - x[V1]),
                    cmd,
                    saturated: cmd.le(law.range.lo) | cmd.ge(law.range.hi),
                    lifted: out.lifted,
                });
            }
            let full = deferred.push::<DEFER_SUMS>(StepSignals {
                z0,
                z1: x[Z1],
                z2: x[Z2],
                v2: x[V2],
                a2: out.a2,
                f2: out.f2,
                power: out.damper_force * (x[V2] - x[V1]),
                cmd,
                lifted: out.lifted,
                f1: out.f1,
                force: forces_now.map(|fs| (fs.f[j], fs.q[j])),
            });
            // Full exactly at a run's last step (k0 and BLOCK are multiples of DEFER).
            debug_assert_eq!(full, k + 1 == k0 + DEFER);
            // (A lean block has no trace: `run` asserted it.)
            if let (false, Some((tr, every))) = (lean, trace.as_mut()) {
                if k % *every == 0 {
                    tr.t.push(k as f64 * dt);
                    tr.z0.push(z0.lane(0));
                    tr.v0.push(v0.lane(0));
                    tr.z1.push(x[Z1].lane(0));
                    tr.v1.push(x[V1].lane(0));
                    tr.z2.push(x[Z2].lane(0));
                    tr.v2.push(x[V2].lane(0));
                    tr.a2.push(out.a2.lane(0));
                    tr.cmd.push(cmd.lane(0));
                    tr.beta2
                        .push(s0.mount.damper.coefficient(out.effective_cmd.lane(0)));
                    tr.damper_force.push(out.damper_force.lane(0));
                    tr.f2.push(out.f2.lane(0));
                }
            }
            if k == n {
                break 'steps;
            }
            for s in 0..subs {
                let jj = j + 2 * s;
                if s > 0 {
                    let (zs, vs) = base_at!(jj);
                    mount.eval_in::<N, SPRING>(&x, zs, vs, cmd, kcmd, force_at(jj), &mut k1);
                }
                let (zm, vm) = base_at!(jj + 1);
                let (ze, ve) = base_at!(jj + 2);
                let k1s = k1;
                let stage = MountStage::<R, SPRING> {
                    mount: &mount,
                    mid: (zm, vm),
                    end: (ze, ve),
                    force: forces_now.map(|fs| (fs.f[jj + 1], fs.f[jj + 2])),
                    cmd,
                    kcmd,
                };
                rk4_step(&mut x, h, &k1s, &stage);
                if bouc_wen {
                    let s2 = x[Z2] - x[Z1];
                    mount.damper.end_substep(&mut x, s2);
                }
            }
            // |z| ≤ limit is false for NaN and ±∞, so z1 and z2 need no
            // separate finiteness test.
            // (x[V2..] is v2 and the lag states: they follow it.)
            const _: () = assert!(V2 + 1 == LAG);
            let limit = R::splat(DIVERGENCE_LIMIT);
            let ok = x[Z1].abs().le(limit) & x[Z2].abs().le(limit) & all_finite(x[V1], &x[V2..]);
            // One test per step while every lane is fine (the common case); the
            // step of the first failure is then recorded lane by lane.
            if !R::all(ok) {
                let first = !ok & diverged_step.eq(zero);
                diverged_step = R::select(first, R::splat((k + 1) as f64), diverged_step);
                if R::WIDTH == 1 {
                    break 'steps;
                }
                any_diverged = true;
            }
            if R::WIDTH > 1
                && any_diverged
                && (k + 1) % BLOCK == 0
                && R::all(diverged_step.gt(zero))
            {
                break 'steps;
            }
        }
        if deferred.len == DEFER {
            deferred.flush::<DEFER_SUMS>(
                &mut filters,
                &mut acc,
                first_metric_step,
                standards,
                range,
            );
        }
        k0 = k_end;
    }

    deferred.flush::<DEFER_SUMS>(&mut filters, &mut acc, first_metric_step, standards, range);

    (0..used)
        .map(|l| {
            let d = diverged_step.lane(l);
            if d > 0.0 {
                SimResult {
                    metrics: [f64::NAN; N_METRICS],
                    status: Status::Diverged,
                    diverged_at: d * dt,
                    steps: d as u64,
                    trace: None,
                }
            } else {
                SimResult {
                    metrics: acc.lane(l).finish(dt),
                    status: Status::Ok,
                    diverged_at: f64::NAN,
                    steps: n as u64,
                    trace: None,
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod lean_tests {
    use super::*;
    use crate::params::Params;
    use crate::physics_tests::reference;
    use crate::scenario::simulate;

    fn pid(kp: f64) -> Params {
        reference()
            .with("run.t_end", 0.25)
            .with_opt("controller.law", "pid")
            .with("controller.bias", 1000.0)
            .with("controller.n", 100.0)
            .with("controller.kp", kp)
            .with("controller.ki", 0.1 * kp)
            .with("controller.kd", 0.01 * kp)
    }

    fn bingham(p: Params) -> Params {
        p.with_opt("damper.model", "bingham")
            .with("damper.c0", 800.0)
            .with("damper.fy0", 40.0)
            .with("damper.fy_gain", 400.0)
            .with("damper.v_eps", 0.02)
    }

    fn kind_of(p: &Params) -> u8 {
        let s = Scenario::from_params(p, 1).unwrap();
        lean_kind(&[&s])
    }

    #[test]
    fn lean_kind_names_the_damper_and_refuses_what_the_lean_loop_omits() {
        let p = pid(1e5);
        assert_eq!(kind_of(&p), LEAN_VISCOUS | LEAN_PID);
        assert_eq!(
            kind_of(&p.clone().with_opt("controller.law", "passive")),
            LEAN_VISCOUS
        );
        assert_eq!(kind_of(&bingham(p.clone())), LEAN_BINGHAM | LEAN_PID);
        // A sample schedule is still followed in the lean loop.
        assert_eq!(
            kind_of(&p.clone().with("controller.rate_hz", 1000.0)),
            LEAN_VISCOUS | LEAN_PID
        );
        // A delayed, noisy or a2 measurement: the lean loop with the
        // measurement's machinery (LEAN_SENSED).
        for (what, q) in [
            ("delay", p.clone().with("controller.delay", 1e-3)),
            ("noise", p.clone().with("controller.sensor_noise_rms", 1e-5)),
            ("a2", p.clone().with_opt("controller.measure", "a2")),
        ] {
            assert_eq!(kind_of(&q), LEAN_VISCOUS | LEAN_PID | LEAN_SENSED, "{what}");
            assert_eq!(
                kind_of(&bingham(q)),
                LEAN_BINGHAM | LEAN_PID | LEAN_SENSED,
                "{what}"
            );
        }
        for (what, q, want) in [
            ("sh-add", "sh-add", LEAN_SENSED),
            ("skyhook", "skyhook", 0),
            ("lqr", "lqr", LEAN_SENSED),
            ("lqr, force tracking", "lqr-ft", 0),
            ("lqg", "lqg", LEAN_SENSED),
            ("modulated friction", "mf", LEAN_SENSED),
            ("modulated friction, force tracking", "mf-ft", 0),
        ] {
            assert_eq!(kind_of(&bingham(law(q))), LEAN_BINGHAM | want, "{what}");
        }
        // On the viscous damper only lqg (and sh-add) measure.
        assert_eq!(kind_of(&law("lqr")), LEAN_VISCOUS);
        assert_eq!(kind_of(&law("mf")), LEAN_VISCOUS);
        assert_eq!(kind_of(&law("lqg")), LEAN_VISCOUS | LEAN_SENSED);
        assert_eq!(kind_of(&law("sh-add")), LEAN_VISCOUS | LEAN_SENSED);
        for (what, q) in [
            ("bouc-wen", p.clone().with_opt("damper.model", "bouc-wen")),
            (
                "force",
                p.clone()
                    .with_opt("force.kind", "harmonic")
                    .with("force.amplitude", 800.0)
                    .with("force.freq_hz", 23.0),
            ),
        ] {
            assert_eq!(kind_of(&q), FULL, "{what}");
        }
        // One lane that is not lean makes the block full; one that is
        // sensed makes it sensed.
        let a = Scenario::from_params(&p, 1).unwrap();
        let b = Scenario::from_params(&p.clone().with("controller.delay", 1e-3), 1).unwrap();
        assert_eq!(lean_kind(&[&a, &a]), LEAN_VISCOUS | LEAN_PID);
        assert_eq!(lean_kind(&[&a, &b]), LEAN_VISCOUS | LEAN_PID | LEAN_SENSED);
    }

    /// The study mix's laws beyond PID (benches/study_mix.rs), on the
    /// reference plant for 0.25 s; native gains for an MR damper.
    fn law(name: &str) -> Params {
        use crate::lane_matrix_tests::optimal;
        let p = reference().with("run.t_end", 0.25);
        let semi = |p: Params, law: &str| {
            p.with_opt("controller.law", law)
                .with("controller.c_sky", 8e3)
                .with("controller.c_ground", 4e3)
        };
        let mf = |p: Params| {
            p.with_opt("controller.law", "modulated-friction")
                .with("controller.g_n", 2e5)
        };
        let ft = |p: Params| p.with_opt("controller.force_tracking", "true");
        match name {
            "skyhook" => semi(p, "skyhook"),
            "sh-add" => p
                .with_opt("controller.law", "sh-add")
                .with("controller.f_cross", 4.5),
            "lqr" => optimal(p, "lqr"),
            "lqr-ft" => ft(optimal(p, "lqr")),
            "lqg" => optimal(p, "lqg").with("controller.rate_hz", 1000.0),
            "lqg-delay" => optimal(p, "lqg")
                .with("controller.rate_hz", 1000.0)
                .with("controller.delay", 5e-4),
            "mf" => mf(p),
            "mf-ft" => ft(mf(p)),
            "mf-ft-rdn" => ft(mf(p))
                .with("controller.rate_hz", 1000.0)
                .with("controller.delay", 1e-3)
                .with("controller.sensor_noise_rms", 1e-5),
            _ => unreachable!("{name}"),
        }
    }

    /// PID on an MR damper's native command (A), as the study mix has it.
    fn native_pid(kp: f64) -> Params {
        pid(kp).with("controller.bias", 1.0)
    }

    /// The blocks of the study mix's Bingham rows that measure (delay,
    /// noise, a2, the damper's force), and the force-tracking laws that no
    /// longer do: 4 lanes of differing Bingham dampers.
    fn sensed_blocks() -> Vec<(&'static str, Vec<Params>)> {
        let rdn = |p: Params| {
            p.with("controller.rate_hz", 1000.0)
                .with("controller.delay", 1e-3)
                .with("controller.sensor_noise_rms", 1e-5)
        };
        let cases: Vec<(&str, Params)> = vec![
            ("pid 1 kHz, delay, noise", rdn(native_pid(500.0))),
            (
                "pid on a2",
                native_pid(0.5).with_opt("controller.measure", "a2"),
            ),
            ("sh-add", law("sh-add")),
            ("lqr", law("lqr")),
            ("lqr, force tracking", law("lqr-ft")),
            ("lqg 1 kHz", law("lqg")),
            ("lqg 1 kHz, delay", law("lqg-delay")),
            ("modulated friction", law("mf")),
            ("modulated friction, force tracking", law("mf-ft")),
            (
                "modulated friction, force tracking, rate, delay, noise",
                law("mf-ft-rdn"),
            ),
        ];
        cases
            .into_iter()
            .map(|(name, p)| {
                let lanes = [400.0, 250.0, 600.0, 900.0]
                    .iter()
                    .map(|&g| bingham(p.clone()).with("damper.fy_gain", g))
                    .collect();
                (name, lanes)
            })
            .collect()
    }

    /// The same measuring laws on viscous MR dampers (4 lanes of differing
    /// gains or dampers), and the paper's delayed PID with the coil's lag
    /// (examples/paper.toml's `pid-mr-gains`: 5 live states).
    fn viscous_sensed_blocks() -> Vec<(&'static str, Vec<Params>)> {
        let rdn = |p: Params| {
            p.with("controller.rate_hz", 1000.0)
                .with("controller.delay", 1e-3)
                .with("controller.sensor_noise_rms", 1e-5)
        };
        let gains = |p: Params| -> Vec<Params> {
            [1.0, 0.5, 2.0, 3.0]
                .iter()
                .map(|&g| {
                    let kp = p.get("controller.kp").unwrap_or(0.0);
                    p.clone()
                        .with("controller.kp", g * kp)
                        .with("damper.beta_max", 2e4 / g)
                })
                .collect()
        };
        vec![
            ("viscous pid 1 kHz, delay, noise", gains(rdn(pid(1e5)))),
            (
                "viscous pid on a2",
                gains(pid(300.0).with_opt("controller.measure", "a2")),
            ),
            (
                "viscous pid 1 kHz, delay, lag (paper)",
                gains(
                    pid(1e5)
                        .with("controller.rate_hz", 1000.0)
                        .with("controller.delay", 1e-3)
                        .with("damper.tau", 0.01),
                ),
            ),
            ("viscous sh-add", gains(law("sh-add"))),
            ("viscous lqr", gains(law("lqr"))),
            ("viscous lqg 1 kHz", gains(law("lqg"))),
            ("viscous lqg 1 kHz, delay", gains(law("lqg-delay"))),
            (
                "viscous modulated friction, force tracking, rate, delay, noise",
                gains(law("mf-ft-rdn")),
            ),
        ]
    }

    fn result_bits(r: &SimResult) -> Vec<u64> {
        let mut v: Vec<u64> = r.metrics.iter().map(|x| x.to_bits()).collect();
        v.extend([r.status as u64, r.diverged_at.to_bits(), r.steps]);
        v
    }

    /// The new lean kinds (LEAN_SENSED, and the force-tracking blocks that
    /// now run lean without it) give the width-1 bits in every ISA variant
    /// and in their portable instance, and the full loop's.
    #[test]
    fn sensed_lean_blocks_equal_width_1_and_the_full_loop() {
        use crate::real::Lanes;
        const BS: u8 = LEAN_BINGHAM | LEAN_SENSED;
        const BPS: u8 = LEAN_BINGHAM | LEAN_PID | LEAN_SENSED;
        const B: u8 = LEAN_BINGHAM;
        const VS: u8 = LEAN_VISCOUS | LEAN_SENSED;
        const VPS: u8 = LEAN_VISCOUS | LEAN_PID | LEAN_SENSED;
        const V: u8 = LEAN_VISCOUS;
        let mut kinds = Vec::new();
        for (name, ps) in sensed_blocks().into_iter().chain(viscous_sensed_blocks()) {
            let scen: Vec<Scenario> = ps
                .iter()
                .map(|p| Scenario::from_params(p, 1).unwrap())
                .collect();
            let block: Vec<&Scenario> = scen.iter().collect();
            let want: Vec<Vec<u64>> = ps
                .iter()
                .map(|p| result_bits(&simulate(p, 1, 0).unwrap()))
                .collect();
            let got_bits =
                |got: Vec<SimResult>| -> Vec<Vec<u64>> { got.iter().map(result_bits).collect() };
            let kind = lean_kind(&block);
            kinds.push(kind);
            let table = BaseTable::new(block[0]).unwrap();
            let tables = [&table];
            for isa in [0, 1, 2] {
                crate::lanes::set_isa_cap(isa);
                let got = crate::lanes::run_block(&block, Some(&tables));
                assert_eq!(got_bits(got), want, "{name}: run_block, isa {isa}");
            }
            crate::lanes::set_isa_cap(u8::MAX);
            if block.iter().any(|s| live_states(s) != 4) {
                continue; // (run_block's width-5 instances: checked above)
            }
            let t = Some(&tables[..]);
            let full = run::<Lanes<8>, 4, true, false, true, { FULL }>(&block, t, None);
            assert_eq!(got_bits(full), want, "{name}: full");
            let lean = match kind {
                BS => run::<Lanes<8>, 4, true, false, true, BS>(&block, t, None),
                BPS => run::<Lanes<8>, 4, true, false, true, BPS>(&block, t, None),
                B => run::<Lanes<8>, 4, true, false, true, B>(&block, t, None),
                VS => run::<Lanes<8>, 4, true, false, true, VS>(&block, t, None),
                VPS => run::<Lanes<8>, 4, true, false, true, VPS>(&block, t, None),
                V => run::<Lanes<8>, 4, true, false, true, V>(&block, t, None),
                _ => unreachable!("{name}: lean kind {kind}"),
            };
            assert_eq!(got_bits(lean), want, "{name}: lean kind {kind}");
        }
        assert_eq!(
            kinds,
            [BPS, BPS, BS, BS, B, BS, BS, BS, B, BS, VPS, VPS, VPS, VS, V, VS, VS, VS],
            "the blocks' lean kinds"
        );
    }

    /// Blocks of a table per lane (a single-point case's replicates: each
    /// lane its own realisation) run in their damper model's lean loop
    /// (`lean_rows_kind`), which reads the rows directly, and give the
    /// width-1 bits in every ISA variant, as do that loop and the full loop
    /// called directly. Every law, measurement and damper of the lean
    /// matrices, a lane that diverges, and both random disturbance kinds.
    #[test]
    fn per_lane_table_blocks_run_lean_with_the_width_1_bits() {
        use crate::lanes::{chosen_isa, run_block, set_isa_cap, ISA_PORTABLE};
        use crate::real::Lanes;
        const RV: u8 = LEAN_VISCOUS | LEAN_SENSED;
        const RB: u8 = LEAN_BINGHAM | LEAN_SENSED;
        let gains = [0.0, 2e5, 5e5, 9e5];
        // (Blocks of at most 4 scenarios: one lane block in every variant.)
        let mut passive: Vec<Params> = gains[..3].iter().map(|&kp| pid(kp)).collect();
        // A passive lane with negative damping: it diverges part-way.
        passive.push(
            pid(0.0)
                .with_opt("controller.law", "passive")
                .with("damper.beta_min", f64::NEG_INFINITY)
                .with("controller.command", -1e6),
        );
        let mut blocks: Vec<(&str, Vec<Params>)> = vec![
            ("viscous pid", gains.iter().map(|&kp| pid(kp)).collect()),
            (
                "bingham pid",
                gains.iter().map(|&kp| bingham(pid(kp))).collect(),
            ),
            ("pid lanes and a diverging passive lane", passive),
        ];
        blocks.extend(sensed_blocks());
        blocks.extend(viscous_sensed_blocks());
        let mut ran_lean = 0;
        for (b, (name, ps)) in blocks.into_iter().enumerate() {
            let ps: Vec<Params> = ps
                .into_iter()
                .map(|p| {
                    if b % 2 == 0 {
                        p.with_opt("disturbance.kind", "band-limited-noise")
                            .with("disturbance.rms", 3e-4)
                            .with("disturbance.f_lo", 0.5)
                            .with("disturbance.f_hi", 40.0)
                    } else {
                        p.with_opt("disturbance.kind", "uniform-random")
                            .with("disturbance.sample_hz", 10.0)
                    }
                })
                .collect();
            let seeds: Vec<u64> = (0..ps.len() as u64).map(|i| 7 + i).collect();
            let scen: Vec<Scenario> = ps
                .iter()
                .zip(&seeds)
                .map(|(p, &seed)| Scenario::from_params(p, seed).unwrap())
                .collect();
            let block: Vec<&Scenario> = scen.iter().collect();
            let want: Vec<Vec<u64>> = ps
                .iter()
                .zip(&seeds)
                .map(|(p, &seed)| result_bits(&simulate(p, seed, 0).unwrap()))
                .collect();
            let got_bits =
                |got: Vec<SimResult>| -> Vec<Vec<u64>> { got.iter().map(result_bits).collect() };
            let owned: Vec<BaseTable> = block.iter().map(|s| BaseTable::new(s).unwrap()).collect();
            let tables: Vec<&BaseTable> = owned.iter().collect();
            assert!(
                tables[0].z != tables[1].z,
                "{name}: each lane its own realisation"
            );
            let kind = lean_kind(&block);
            assert_ne!(kind, FULL, "{name}");
            let rows = lean_rows_kind(kind);
            assert!(lean_covers(rows, kind), "{name}");
            for isa in [0, 1, 2] {
                set_isa_cap(isa);
                let got = run_block(&block, Some(&tables));
                assert_eq!(got_bits(got), want, "{name}: run_block, isa {isa}");
                // The per-lane-table lean loop in the AVX variants (the
                // portable one on x86-64 runs the full loop only).
                let expect = if cfg!(target_arch = "x86_64") && chosen_isa() == ISA_PORTABLE {
                    FULL
                } else {
                    ran_lean += 1;
                    rows
                };
                assert_eq!(
                    LAST_LOOP.with(|c| c.get()),
                    (expect, false),
                    "{name}: isa {isa}"
                );
            }
            set_isa_cap(u8::MAX);
            if block.iter().any(|s| live_states(s) != 4) {
                continue; // (run_block's width-5 instances: checked above)
            }
            let t = Some(&tables[..]);
            let full = run::<Lanes<8>, 4, false, false, true, { FULL }>(&block, t, None);
            assert_eq!(got_bits(full), want, "{name}: full");
            let lean = match rows {
                RV => run::<Lanes<8>, 4, false, false, true, RV>(&block, t, None),
                RB => run::<Lanes<8>, 4, false, false, true, RB>(&block, t, None),
                _ => unreachable!("{name}: lean kind {rows}"),
            };
            assert_eq!(got_bits(lean), want, "{name}: lean kind {rows}");
        }
        assert!(ran_lean > 0, "no variant ran the per-lane-table lean loop");
    }

    /// A lean loop covers the blocks whose machinery it has: its damper
    /// model, PID fold only for PID-only blocks, sensed machinery wherever
    /// needed.
    #[test]
    fn lean_covers_what_its_loop_has() {
        const V: u8 = LEAN_VISCOUS;
        const VP: u8 = LEAN_VISCOUS | LEAN_PID;
        const VS: u8 = LEAN_VISCOUS | LEAN_SENSED;
        const VPS: u8 = LEAN_VISCOUS | LEAN_PID | LEAN_SENSED;
        const BS: u8 = LEAN_BINGHAM | LEAN_SENSED;
        for k in [V, VP, VS, VPS] {
            assert!(lean_covers(VS, k), "{k}");
            assert!(lean_covers(k, k), "{k}");
            assert!(!lean_covers(BS, k), "{k}");
            assert_eq!(lean_rows_kind(k), VS);
            assert_eq!(lean_rows_kind((k & !LEAN_VISCOUS) | LEAN_BINGHAM), BS);
        }
        assert!(
            !lean_covers(VP, V),
            "a PID fold for a block with another law"
        );
        assert!(!lean_covers(V, VS), "no delay line for a delayed block");
        assert!(!lean_covers(VPS, VS));
        assert!(!lean_covers(VS, FULL));
        assert_eq!(lean_rows_kind(FULL), FULL);
    }

    /// The loop evaluates the measurement only where it is read (at sample
    /// steps when there is no delay; never for a force-tracking law on an
    /// MR damper), and shares Bingham's yield shape between it and the
    /// step's first stage: every result is the bits of evaluating it at
    /// every step with nothing shared, at width 1 and in lane blocks, on
    /// every damper model.
    #[test]
    fn skipped_measurements_change_no_bit() {
        let mut blocks = sensed_blocks();
        for (name, p) in [
            ("viscous lqg 1 kHz", law("lqg")),
            ("viscous sh-add", law("sh-add")),
            (
                "viscous pid on a2",
                pid(300.0).with_opt("controller.measure", "a2"),
            ),
            (
                "bouc-wen lqg 1 kHz",
                law("lqg").with_opt("damper.model", "bouc-wen"),
            ),
            (
                "bouc-wen modulated friction, force tracking",
                law("mf-ft").with_opt("damper.model", "bouc-wen"),
            ),
        ] {
            blocks.push((name, vec![p.clone(), p]));
        }
        // (Lane i has seed 3 + i: its own noise and random phases.)
        for (name, ps) in blocks {
            let scen: Vec<Scenario> = ps
                .iter()
                .enumerate()
                .map(|(i, p)| Scenario::from_params(p, 3 + i as u64).unwrap())
                .collect();
            let block: Vec<&Scenario> = scen.iter().collect();
            let run_all = |always: bool| -> (Vec<Vec<u64>>, Vec<Vec<u64>>) {
                set_measure_always(always);
                let one = ps
                    .iter()
                    .enumerate()
                    .map(|(i, p)| result_bits(&simulate(p, 3 + i as u64, 0).unwrap()))
                    .collect();
                let mut lanes: Vec<Vec<u64>> = crate::lanes::run_block(&block, None)
                    .iter()
                    .map(result_bits)
                    .collect();
                // And with one shared table: the lean instances.
                if block.iter().all(|s| s.disturbance == block[0].disturbance) {
                    let table = BaseTable::new(block[0]).unwrap();
                    let shared: Vec<Vec<u64>> = crate::lanes::run_block(&block, Some(&[&table]))
                        .iter()
                        .map(result_bits)
                        .collect();
                    assert_eq!(shared, lanes, "{name}: one table, always = {always}");
                    lanes = shared;
                }
                set_measure_always(false);
                (one, lanes)
            };
            let (want, want_lanes) = run_all(true);
            let (got, got_lanes) = run_all(false);
            assert_eq!(got, want, "{name}: width 1");
            assert_eq!(got_lanes, want, "{name}: lanes");
            assert_eq!(want_lanes, want, "{name}: lanes, measured at every step");
        }
    }

    #[test]
    fn force_tracking_laws_on_an_mr_damper_do_not_measure_the_force() {
        let needs = |p: &Params| {
            Scenario::from_params(p, 1)
                .unwrap()
                .controller
                .needs_acceleration()
        };
        assert!(!needs(&bingham(law("mf-ft"))));
        assert!(!needs(&bingham(law("lqr-ft"))));
        assert!(needs(&bingham(law("mf"))));
        assert!(needs(&bingham(law("lqr"))));
        // lqg's estimator reads a2 and the force, tracking or not.
        assert!(needs(&bingham(law("lqg"))));
        assert!(needs(&bingham(
            law("lqg").with_opt("controller.force_tracking", "true")
        )));
        assert!(needs(&law("lqg")));
        assert!(!needs(&law("lqr")));
    }

    /// Lean blocks (one shared table, every ISA variant, viscous and
    /// Bingham, with a lane that diverges part-way) give the width-1 bits,
    /// and the portable lean instance the full instance's.
    #[test]
    fn lean_blocks_equal_width_1_and_the_full_loop() {
        for (viscous, make) in [
            (true, pid as fn(f64) -> Params),
            (false, |kp| bingham(pid(kp))),
        ] {
            let gains = [0.0, 2e5, 5e5, 9e5];
            let mut ps: Vec<Params> = gains.iter().map(|&kp| make(kp)).collect();
            // A passive lane with negative damping: it diverges part-way.
            ps.push(
                make(0.0)
                    .with_opt("controller.law", "passive")
                    .with("damper.beta_min", f64::NEG_INFINITY)
                    .with("controller.command", if viscous { -1e6 } else { 0.0 }),
            );
            let scen: Vec<Scenario> = ps
                .iter()
                .map(|p| Scenario::from_params(p, 1).unwrap())
                .collect();
            let block: Vec<&Scenario> = scen.iter().collect();
            let want: Vec<SimResult> = ps.iter().map(|p| simulate(p, 1, 0).unwrap()).collect();
            if viscous {
                assert_eq!(want[4].status, Status::Diverged, "a lane must diverge");
                assert!(want[4].steps > 10 && want[4].steps < 2000);
            }
            assert!(want[..4].iter().all(|r| r.status == Status::Ok));
            // The block with its passive lane, and its PID lanes alone.
            for block in [&block[..], &block[..4]] {
                let want = &want[..block.len()];
                let kind = lean_kind(block);
                assert_eq!(kind & LEAN_PID != 0, block.len() == 4);
                let table = BaseTable::new(block[0]).unwrap();
                let tables = [&table];
                let same = |got: &[SimResult], what: &str| {
                    assert_eq!(got.len(), want.len());
                    for (g, w) in got.iter().zip(want) {
                        let bits = |r: &SimResult| {
                            let mut v: Vec<u64> = r.metrics.iter().map(|x| x.to_bits()).collect();
                            v.extend([r.status as u64, r.diverged_at.to_bits(), r.steps]);
                            v
                        };
                        assert_eq!(bits(g), bits(w), "{what}, lean kind {kind}");
                    }
                };
                for isa in [0, 1, 2] {
                    crate::lanes::set_isa_cap(isa);
                    same(&crate::lanes::run_block(block, Some(&tables)), "run_block");
                }
                crate::lanes::set_isa_cap(u8::MAX);
                use crate::real::Lanes;
                let t = Some(&tables[..]);
                let full = run::<Lanes<8>, 4, true, false, true, { FULL }>(block, t, None);
                same(&full, "full");
                const V: u8 = LEAN_VISCOUS;
                const VP: u8 = LEAN_VISCOUS | LEAN_PID;
                const B: u8 = LEAN_BINGHAM;
                const BP: u8 = LEAN_BINGHAM | LEAN_PID;
                let lean = match kind {
                    V => run::<Lanes<8>, 4, true, false, true, V>(block, t, None),
                    VP => run::<Lanes<8>, 4, true, false, true, VP>(block, t, None),
                    B => run::<Lanes<8>, 4, true, false, true, B>(block, t, None),
                    BP => run::<Lanes<8>, 4, true, false, true, BP>(block, t, None),
                    _ => unreachable!("lean kind {kind}"),
                };
                same(&lean, "lean");
            }
        }
    }

    #[test]
    #[should_panic(expected = "not lean")]
    fn a_block_that_is_not_lean_is_refused_by_the_lean_loop() {
        let p = pid(1e5).with("controller.delay", 1e-3);
        let s = Scenario::from_params(&p, 1).unwrap();
        let table = BaseTable::new(&s).unwrap();
        run::<f64, 4, true, false, false, { LEAN_VISCOUS }>(&[&s], Some(&[&table]), None);
    }
}
