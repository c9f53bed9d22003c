//! Lane blocks: which scenarios may run side by side, and the instruction
//! set a block runs in. The physics is rust/kernel.rs's, instantiated for
//! three lane types — 16 lanes in AVX-512F registers, 8 in AVX2 + FMA
//! registers (rust/simd.rs), 8 in a portable array ([`Lanes`]) — so every
//! phase of the RK4 step is SIMD; contact, clamps, law choices and the Bouc–Wen guard are
//! selects, not branches. Every lane performs exactly the width-1 path's
//! floating-point operations in the same order (fused multiply-adds exactly
//! where it has them), so a scenario's result is bit-identical whichever
//! path, lane, block or ISA variant ran it.
//!
//! Every scenario is lane-eligible. A block must share what the loop does
//! once for all lanes: the time grid and metric window, the controller's
//! sample schedule and measurement delay, the damper model (and Bouc–Wen's
//! exponent class, and the sub-step count); [`block_key`] sorts a chunk so
//! such scenarios are adjacent. Laws, measures, anti-windup, noise, contact
//! mode, equations and lag may differ lane by lane (masks).
//!
//! # Choosing the instruction set
//!
//! The best the CPU has is used (`is_x86_feature_detected!`). To force a
//! lower variant — for benchmarks against an AVX2 reference, or to check that
//! every variant gives the same bits — set `MRSWEEP_ISA` to `avx2` or
//! `portable` (`avx512`, the default, means "the best available") before the
//! first run in the process, or call [`set_isa_cap`] (per thread; the tests
//! do).

use crate::damper::DamperKind;
use crate::kernel::{self, live_states, BaseTable};
use crate::real::Lanes;
pub use crate::real::LANES;
use crate::scenario::{Scenario, SimResult};
#[cfg(target_arch = "x86_64")]
use crate::simd::{F64x16, F64x8};
use crate::spring::{self, SpringKind};

/// What a lane block must share, as a sort key: the time grid, metric
/// window, sample schedule, delay, sub-steps, damper model and spring kind,
/// whether a force acts on m2 and the standards' metrics are on; then the live
/// state width and whether some law reads a2 (so similar lanes cluster).
pub type BlockKey = (
    u64,
    usize,
    u64,
    u64,
    usize,
    usize,
    (DamperKind, SpringKind),
    (bool, bool),
    usize,
    bool,
);

pub fn block_key(s: &Scenario) -> BlockKey {
    (
        s.dt.to_bits(),
        s.n_steps,
        s.t_start_metrics.to_bits(),
        s.controller.sample_period().to_bits(),
        s.controller.delay_steps(),
        s.substeps,
        (s.mount.damper.kind(), spring::kind(s.mount.spring.as_ref())),
        (s.force.is_some(), s.metrics.standards),
        live_states(s),
        s.controller.needs_acceleration(),
    )
}

/// Whether two scenarios may share one lane block (the first eight fields
/// of the key; the last two only order blocks).
pub fn same_block(a: &Scenario, b: &Scenario) -> bool {
    let (ka, kb) = (block_key(a), block_key(b));
    (ka.0, ka.1, ka.2, ka.3, ka.4, ka.5, ka.6, ka.7)
        == (kb.0, kb.1, kb.2, kb.3, kb.4, kb.5, kb.6, kb.7)
}

/// ISA levels: 0 portable, 1 AVX2 + FMA, 2 AVX-512F.
pub const ISA_PORTABLE: u8 = 0;
pub const ISA_AVX2: u8 = 1;
pub const ISA_AVX512: u8 = 2;

thread_local! {
    /// Highest instruction set this thread may use; tests lower it to check
    /// every variant gives the same bits.
    static ISA_CAP: std::cell::Cell<u8> = std::cell::Cell::new(env_isa_cap());
}

/// `MRSWEEP_ISA` (avx512 | avx2 | portable), read once per process.
fn env_isa_cap() -> u8 {
    static CAP: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *CAP.get_or_init(|| match std::env::var("MRSWEEP_ISA").as_deref() {
        Ok("portable") => ISA_PORTABLE,
        Ok("avx2") => ISA_AVX2,
        _ => u8::MAX,
    })
}

/// Limit this thread's lane kernel to an instruction set (see `ISA_CAP`).
pub fn set_isa_cap(level: u8) {
    ISA_CAP.with(|c| c.set(level));
}

/// The variant this thread's blocks run in.
pub fn isa_in_use() -> &'static str {
    match chosen_isa() {
        ISA_AVX512 => "avx512",
        ISA_AVX2 => "avx2",
        _ => "portable",
    }
}

/// The best variant the CPU has within this thread's cap.
pub(crate) fn chosen_isa() -> u8 {
    let cap = ISA_CAP.with(|c| c.get());
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::is_x86_feature_detected!("fma");
        if cap >= ISA_AVX512 && fma && std::is_x86_feature_detected!("avx512f") {
            return ISA_AVX512;
        }
        if cap >= ISA_AVX2 && fma && std::is_x86_feature_detected!("avx2") {
            return ISA_AVX2;
        }
    }
    let _ = cap;
    ISA_PORTABLE
}

/// Scenarios per lane block in this thread's variant: 16 (two AVX-512
/// registers), 8 (two AVX2 registers, as the C reference) or 8 (portable).
/// Every width gives the same bits.
pub fn block_lanes() -> usize {
    match chosen_isa() {
        ISA_AVX512 => 16,
        _ => 8,
    }
}

/// Runs up to [`block_lanes`] scenarios of one block (see [`same_block`]);
/// `tables`: their whole-run base motion, one table for all or one per
/// scenario.
pub fn run_block(scenarios: &[&Scenario], tables: Option<&[&BaseTable]>) -> Vec<SimResult> {
    let lanes = block_lanes();
    assert!(!scenarios.is_empty() && scenarios.len() <= lanes);
    let width = scenarios.iter().map(|s| live_states(s)).max().unwrap_or(4);
    // One table for every lane and no MR spring, the commonest block: a
    // loop of its own (see kernel::run).
    let one = matches!(tables, Some([_]));
    let spring = scenarios.iter().any(|s| s.mount.spring.is_some());
    // Of the blocks with tables (one, or one per lane) and without an MR
    // spring, those that need none of the step's optional machinery
    // (kernel::lean_kind): a loop without those checks, per damper model
    // and for PID-only blocks with one table; with a table per lane (the
    // replicates of a single-point case), one loop per damper model
    // (kernel::lean_rows_kind).
    let lean = match tables {
        Some(t) if !spring && width < crate::model::STATE_LEN => {
            let kind = kernel::lean_kind(scenarios);
            if t.len() == 1 {
                kind
            } else {
                kernel::lean_rows_kind(kind)
            }
        }
        _ => kernel::FULL,
    };
    const V: u8 = kernel::LEAN_VISCOUS;
    const B: u8 = kernel::LEAN_BINGHAM;
    const VP: u8 = kernel::LEAN_VISCOUS | kernel::LEAN_PID;
    const BP: u8 = kernel::LEAN_BINGHAM | kernel::LEAN_PID;
    // Blocks whose measurement is delayed, noisy or reads a2 (or the
    // damper's force): the lean loop with that machinery kept. (A delayed
    // PID on a viscous MR damper is most of `examples/paper.toml`.)
    const VS: u8 = kernel::LEAN_VISCOUS | kernel::LEAN_SENSED;
    const VPS: u8 = kernel::LEAN_VISCOUS | kernel::LEAN_PID | kernel::LEAN_SENSED;
    const BS: u8 = kernel::LEAN_BINGHAM | kernel::LEAN_SENSED;
    const BPS: u8 = kernel::LEAN_BINGHAM | kernel::LEAN_PID | kernel::LEAN_SENSED;
    const FULL: u8 = kernel::FULL;
    // `$f`'s instances: per live width, the one-table lean kinds listed,
    // the full loop for every other one-table block, the per-lane-table
    // lean kinds listed (kernel::lean_rows_kind: VS and BS, one per damper
    // model), the full loop for other blocks without a spring,
    // and the MR spring.
    macro_rules! widths {
        ($f:ident, [$($k:ident),*], [$($r:ident),*]) => {
            match (width, one, spring, lean) {
                $((4, true, false, $k) => $f::<4, true, false, $k>(scenarios, tables),)*
                (4, true, false, _) => $f::<4, true, false, FULL>(scenarios, tables),
                $((4, false, false, $r) => $f::<4, false, false, $r>(scenarios, tables),)*
                (4, false, false, _) => $f::<4, false, false, FULL>(scenarios, tables),
                (4, _, true, _) => $f::<4, false, true, FULL>(scenarios, tables),
                $((5, true, false, $k) => $f::<5, true, false, $k>(scenarios, tables),)*
                (5, true, false, _) => $f::<5, true, false, FULL>(scenarios, tables),
                $((5, false, false, $r) => $f::<5, false, false, $r>(scenarios, tables),)*
                (5, false, false, _) => $f::<5, false, false, FULL>(scenarios, tables),
                (5, _, true, _) => $f::<5, false, true, FULL>(scenarios, tables),
                (_, true, false, _) => {
                    $f::<{ crate::model::STATE_LEN }, true, false, FULL>(scenarios, tables)
                }
                (_, false, false, _) => {
                    $f::<{ crate::model::STATE_LEN }, false, false, FULL>(scenarios, tables)
                }
                (_, _, true, _) => {
                    $f::<{ crate::model::STATE_LEN }, false, true, FULL>(scenarios, tables)
                }
            }
        };
    }
    match chosen_isa() {
        // SAFETY: chosen_isa checked the CPU supports AVX-512F and FMA.
        #[cfg(target_arch = "x86_64")]
        ISA_AVX512 => unsafe { widths!(run_avx512, [V, B, VP, BP, VS, VPS, BS, BPS], [VS, BS]) },
        // SAFETY: chosen_isa checked the CPU supports AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        ISA_AVX2 => unsafe { widths!(run_avx2, [V, B, VP, BP, VS, VPS, BS, BPS], [VS, BS]) },
        // On x86_64 the portable variant is the fallback of a CPU without
        // AVX2 and FMA (and the tests' third variant): its blocks run in the
        // full loop, whose bits are the lean loops' (kernel::lean_tests),
        // so the release build compiles 9 of its instances, not 25.
        // Elsewhere it is the lane kernel, with every lean instance.
        #[cfg(target_arch = "x86_64")]
        _ => widths!(run_portable, [], []),
        #[cfg(not(target_arch = "x86_64"))]
        _ => widths!(run_portable, [V, B, VP, BP, VS, VPS, BS, BPS], [VS, BS]),
    }
}

// The same code compiled for wider registers. Every variant performs the
// same IEEE operations — fused multiply-adds are written out as mul_add in
// all of them (hardware FMA here, the exactly rounded libm fma in the
// portable build) — so every variant gives the same bits.
//
// One module per variant: rustc places a generic function's instances in
// its module's codegen unit, so the three variants' step loops (most of the
// crate's optimisation time) are optimised in parallel, not in one unit.
#[cfg(target_arch = "x86_64")]
use variant_avx2::run_avx2;
#[cfg(target_arch = "x86_64")]
use variant_avx512::run_avx512;
use variant_portable::run_portable;

// One variant: `kernel::run` at lane type `$lanes`, compiled with
// `$feature` (safe to call only on a CPU that has it: the callers check).
macro_rules! variant {
    ($(#[$cfg:meta])* $module:ident, $name:ident, $lanes:ty $(, $feature:literal)?) => {
        $(#[$cfg])*
        mod $module {
            use super::*;

            $(#[target_feature(enable = $feature)])?
            pub(super) fn $name<const N: usize, const ONE: bool, const SPRING: bool, const LEAN: u8>(
                block: &[&Scenario],
                tables: Option<&[&BaseTable]>,
            ) -> Vec<SimResult> {
                kernel::run::<$lanes, N, ONE, SPRING, true, LEAN>(block, tables, None)
            }
        }
    };
}

variant!(
    #[cfg(target_arch = "x86_64")]
    variant_avx512,
    run_avx512,
    F64x16,
    "avx512f,fma"
);
variant!(
    #[cfg(target_arch = "x86_64")]
    variant_avx2,
    run_avx2,
    F64x8,
    "avx2,fma"
);
variant!(variant_portable, run_portable, Lanes<8>);
