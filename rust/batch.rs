//! A chunk of scenarios in one call: the case's base parameters, the swept
//! keys as columns (one value per scenario) and the disturbance seeds.
//! Results come back as columns; no per-scenario objects cross the boundary.
//!
//! Scenarios are sorted by block key (rust/lanes.rs) and seed, so a lane
//! block shares one base-motion table under common random numbers (one per
//! replicate, reused by every block of that replicate), and run a lane block
//! at a time. The lanes and the width-1 path give the same bits, so neither the
//! chunking nor the grouping changes any result.

use crate::error::{Error, Result};
use std::sync::Arc;

use crate::kernel::{one_frequency, table_for, table_ready, BaseTable};
use crate::lanes::{block_key, block_lanes, run_block, same_block};
use crate::metrics::N_METRICS;
use crate::params::Params;
use crate::scenario::{Scenario, SimResult};

#[derive(Debug, Clone, Default)]
pub struct BatchOutput {
    /// One column per metric, in `METRIC_NAMES` order.
    pub metrics: Vec<Vec<f64>>,
    /// `Status` codes (0 ok, 1 diverged).
    pub status: Vec<u8>,
    pub diverged_at: Vec<f64>,
    /// RK4 steps taken in all (for throughput figures).
    pub steps: u64,
}

/// Builds scenario i from `base` overridden by `columns[*][i]`, seed `seeds[i]`.
pub fn build_scenarios(
    base: &Params,
    columns: &[(&str, &[f64])],
    seeds: &[u64],
) -> Result<Vec<Scenario>> {
    let n = seeds.len();
    for (key, col) in columns {
        if col.len() != n {
            return Err(Error::config(
                *key,
                format!("column has {} values for {n} scenarios", col.len()),
            ));
        }
    }
    let mut params = base.clone();
    let mut out = Vec::with_capacity(n);
    for (i, &seed) in seeds.iter().enumerate() {
        for (key, col) in columns {
            params.set(key, col[i]);
        }
        out.push(Scenario::from_params(&params, seed)?);
    }
    Ok(out)
}

/// The order a chunk's scenarios run in: by block key (rust/lanes.rs), then
/// seed (so a lane block's scenarios share replicates, hence tables), then
/// index. Lane blocks are runs of this order.
pub fn lane_order(scenarios: &[Scenario], seeds: &[u64]) -> Vec<usize> {
    let mut ids: Vec<usize> = (0..scenarios.len()).collect();
    ids.sort_by_key(|&i| (block_key(&scenarios[i]), seeds[i], i));
    ids
}

#[cfg(test)]
thread_local! {
    /// Tests: the first scenario of each lane block this thread ran, in order.
    static RUN_ORDER: std::cell::RefCell<Vec<usize>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs the lane block of `scenarios[ids]`, storing its results.
fn run_listed(scenarios: &[Scenario], ids: &[usize], results: &mut [Option<SimResult>]) {
    #[cfg(test)]
    RUN_ORDER.with(|o| o.borrow_mut().push(ids[0]));
    let block: Vec<&Scenario> = ids.iter().map(|&i| &scenarios[i]).collect();
    let first = block[0];
    // Whole-run tables from the process-wide cache: one when the block
    // shares a realisation, else one per lane, which the kernel copies into
    // rows of lanes block by block (harmonics of one frequency share a unit
    // phasor instead).
    let shared = block.iter().all(|s| s.disturbance == first.disturbance);
    let tables: Option<Vec<Arc<BaseTable>>> = if shared {
        table_for(first).map(|t| vec![t])
    } else if one_frequency(&block) {
        None
    } else {
        block.iter().map(|s| table_for(s)).collect()
    };
    let refs: Option<Vec<&BaseTable>> = tables.as_ref().map(|t| t.iter().map(|t| &**t).collect());
    for (&i, r) in ids.iter().zip(run_block(&block, refs.as_deref())) {
        results[i] = Some(r);
    }
}

/// Runs the chunk; `fast` = false forces the scalar path (for tests and
/// benches of the two paths side by side).
pub fn run_batch_with(
    base: &Params,
    columns: &[(&str, &[f64])],
    seeds: &[u64],
    fast: bool,
) -> Result<BatchOutput> {
    let mut scenarios = build_scenarios(base, columns, seeds)?;
    let n = scenarios.len();
    let mut results: Vec<Option<SimResult>> = vec![None; n];
    if !fast {
        for (r, s) in results.iter_mut().zip(scenarios.iter_mut()) {
            *r = Some(s.run(0));
        }
    }
    let lane_ids: Vec<usize> = if fast {
        lane_order(&scenarios, seeds)
    } else {
        Vec::new()
    };
    let lanes = block_lanes();
    // The lane blocks: runs of up to `lanes` scenarios that may run together.
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    while start < lane_ids.len() {
        let first = &scenarios[lane_ids[start]];
        let mut end = start + 1;
        while end < lane_ids.len()
            && end - start < lanes
            && same_block(first, &scenarios[lane_ids[end]])
        {
            end += 1;
        }
        blocks.push((start, end));
        start = end;
    }
    // Blocks with a table another worker is building run after the rest
    // (by then it is built), so two workers on one replicate set — two cases
    // of a study, or two chunks of one, side by side — build different
    // tables instead of one waiting for the other's: a shared table, or any
    // lane's of a block of a table per lane (which two workers on
    // single-point cases would otherwise reach in the same order, so one
    // built the run's tables while the other waited). The order changes no
    // result.
    let mut later = Vec::new();
    for &(start, end) in &blocks {
        let ids = &lane_ids[start..end];
        if !ids.iter().all(|&i| table_ready(&scenarios[i])) {
            later.push((start, end));
            continue;
        }
        run_listed(&scenarios, ids, &mut results);
    }
    for &(start, end) in &later {
        run_listed(&scenarios, &lane_ids[start..end], &mut results);
    }
    let mut out = BatchOutput {
        metrics: vec![Vec::with_capacity(n); N_METRICS],
        status: Vec::with_capacity(n),
        diverged_at: Vec::with_capacity(n),
        steps: 0,
    };
    for r in results.into_iter().map(|r| r.expect("every scenario ran")) {
        for (column, value) in out.metrics.iter_mut().zip(r.metrics) {
            column.push(value);
        }
        out.status.push(r.status as u8);
        out.diverged_at.push(r.diverged_at);
        out.steps += r.steps;
    }
    Ok(out)
}

/// Runs scenario i with `base` overridden by `columns[*][i]` and seed `seeds[i]`.
pub fn run_batch(base: &Params, columns: &[(&str, &[f64])], seeds: &[u64]) -> Result<BatchOutput> {
    run_batch_with(base, columns, seeds, true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics_tests::reference;

    fn bits(out: &BatchOutput) -> Vec<Vec<u64>> {
        let mut v: Vec<Vec<u64>> = out
            .metrics
            .iter()
            .map(|c| c.iter().map(|x| x.to_bits()).collect())
            .collect();
        v.push(out.status.iter().map(|&s| s as u64).collect());
        v.push(out.diverged_at.iter().map(|x| x.to_bits()).collect());
        v
    }

    /// A mixed chunk: PID and passive lanes, contact modes, lag, rates,
    /// as-printed, a diverging lane, several seeds and one scalar-only law.
    fn mixed() -> (Params, Vec<(&'static str, Vec<f64>)>, Vec<u64>) {
        let n = 23;
        let base = reference()
            .with_opt("controller.law", "pid")
            .with("controller.bias", 1000.0)
            .with("controller.n", 100.0)
            .with("run.t_end", 0.3)
            .with_opt("disturbance.phase", "random");
        let kp: Vec<f64> = (0..n).map(|i| 1e5 * (i % 7) as f64).collect();
        let ki: Vec<f64> = (0..n).map(|i| 1e4 * (i % 3) as f64).collect();
        let kd: Vec<f64> = (0..n).map(|i| 1e3 * (i % 5) as f64).collect();
        let amp: Vec<f64> = (0..n)
            .map(|i| if i % 4 == 0 { 0.02 } else { 1e-3 })
            .collect();
        let freq: Vec<f64> = (0..n).map(|i| 3.0 + (i % 6) as f64).collect();
        let seeds: Vec<u64> = (0..n as u64).map(|i| i % 4).collect();
        (
            base,
            vec![
                ("controller.kp", kp),
                ("controller.ki", ki),
                ("controller.kd", kd),
                ("disturbance.amplitude", amp),
                ("disturbance.freq_hz", freq),
            ],
            seeds,
        )
    }

    fn cols<'a>(c: &'a [(&'static str, Vec<f64>)]) -> Vec<(&'a str, &'a [f64])> {
        c.iter().map(|(k, v)| (*k, v.as_slice())).collect()
    }

    #[test]
    fn lane_path_equals_scalar_path_bit_for_bit() {
        let (base, c, seeds) = mixed();
        for variant in [
            base.clone(),
            base.clone().with_opt("plant.contact", "bilateral"),
            base.clone().with("damper.tau", 0.01),
            base.clone().with("controller.rate_hz", 1000.0),
            base.clone().with_opt("plant.equations", "as-printed"),
            base.clone()
                .with_opt("controller.anti_windup", "back-calculation")
                .with("controller.kb", 0.5),
            base.clone().with_opt("controller.measure", "z2-z0"),
            base.clone().with_opt("controller.measure", "v2"),
            base.clone().with_opt("controller.law", "passive"),
            base.clone().with("run.t_start_metrics", 0.1),
            base.clone()
                .with("damper.beta_min", f64::NEG_INFINITY)
                .with("controller.bias", -3e5),
        ] {
            let slow = run_batch_with(&variant, &cols(&c), &seeds, false).unwrap();
            // Portable, AVX2 and AVX-512 builds of the lanes (those the CPU has).
            for isa in [0, 1, 2] {
                crate::lanes::set_isa_cap(isa);
                let fast = run_batch_with(&variant, &cols(&c), &seeds, true).unwrap();
                assert_eq!(bits(&fast), bits(&slow), "isa level {isa}");
            }
            crate::lanes::set_isa_cap(u8::MAX);
        }
    }

    #[test]
    fn every_pid_measure_runs_in_the_lanes_with_the_scalar_bits() {
        // z2, z2-z0, v2 and a2 all run in lane blocks now (a2 with one more
        // derivative evaluation per step); each equals the width-1 path.
        let (base, c, seeds) = mixed();
        for measure in ["z2", "z2-z0", "v2", "a2"] {
            let p = base
                .clone()
                .with_opt("controller.measure", measure)
                .with("run.t_end", 0.05);
            let slow = run_batch_with(&p, &cols(&c), &seeds, false).unwrap();
            let fast = run_batch_with(&p, &cols(&c), &seeds, true).unwrap();
            assert_eq!(bits(&fast), bits(&slow), "{measure}");
        }
    }

    #[test]
    fn harmonics_differing_in_phase_share_a_unit_phasor_bit_for_bit() {
        // One frequency, a random phase per seed and amplitudes that vary:
        // the lanes take the unit-phasor path; the scalar path must agree.
        let n = 37;
        let base = reference()
            .with_opt("controller.law", "pid")
            .with("controller.bias", 1000.0)
            .with("controller.kp", 3e5)
            .with("run.t_end", 0.3)
            .with_opt("disturbance.phase", "random");
        let amp: Vec<f64> = (0..n).map(|i| 1e-3 * (1 + i % 5) as f64).collect();
        let kd: Vec<f64> = (0..n).map(|i| 1e3 * (i % 3) as f64).collect();
        let seeds: Vec<u64> = (0..n as u64).collect();
        let c: Vec<(&str, &[f64])> = vec![("disturbance.amplitude", &amp), ("controller.kd", &kd)];
        let slow = run_batch_with(&base, &c, &seeds, false).unwrap();
        for isa in [0, 1, 2] {
            crate::lanes::set_isa_cap(isa);
            let fast = run_batch_with(&base, &c, &seeds, true).unwrap();
            assert_eq!(bits(&fast), bits(&slow), "isa level {isa}");
        }
        crate::lanes::set_isa_cap(u8::MAX);
        // Different phases really do give different responses.
        assert_ne!(slow.metrics[0][0], slow.metrics[0][5]);
    }

    #[test]
    fn blocks_of_per_lane_tables_equal_the_scalar_path_bit_for_bit() {
        // Every scenario its own replicate (the 300-replicate cases of a
        // study): each lane reads its own table, copied lane-major block by
        // block; 37 scenarios leave a part-empty last block; the gains vary
        // lane by lane, and the second case has lag and a delay line.
        let n = 37;
        let seeds: Vec<u64> = (0..n as u64).map(|i| 1000 + 7 * i).collect();
        let kp: Vec<f64> = (0..n).map(|i| 1e5 * (i % 3) as f64).collect();
        for p in [
            reference()
                .with_opt("disturbance.kind", "uniform-random")
                .with("disturbance.amplitude", 1e-3)
                .with("disturbance.sample_hz", 30.0),
            reference()
                .with_opt("disturbance.kind", "band-limited-noise")
                .with("disturbance.rms", 3e-4)
                .with("disturbance.f_lo", 0.5)
                .with("disturbance.f_hi", 40.0)
                .with_opt("controller.law", "pid")
                .with("controller.ki", -1e6)
                .with("damper.tau", 0.01)
                .with("controller.delay", 1e-3),
        ] {
            let p = p.with("run.t_end", 0.25).with("run.dt", 2e-4);
            let c: Vec<(&str, &[f64])> = vec![("controller.kp", &kp)];
            let slow = run_batch_with(&p, &c, &seeds, false).unwrap();
            for isa in [0, 1, 2] {
                crate::lanes::set_isa_cap(isa);
                let fast = run_batch_with(&p, &c, &seeds, true).unwrap();
                assert_eq!(bits(&fast), bits(&slow), "isa level {isa}");
            }
            crate::lanes::set_isa_cap(u8::MAX);
            // The replicates really differ.
            assert_ne!(slow.metrics[1][0], slow.metrics[1][1]);
        }
    }

    /// A block of a table per lane one of whose tables another worker is
    /// building runs after the blocks whose tables are free, as a block of
    /// a shared table does; both orders give the same bits.
    #[test]
    fn blocks_waiting_for_a_lanes_table_run_last() {
        // (A disturbance no other test uses: the table cache is the process's.)
        let p = reference()
            .with_opt("disturbance.kind", "band-limited-noise")
            .with("disturbance.rms", 3.21e-4)
            .with("disturbance.f_lo", 0.5)
            .with("disturbance.f_hi", 40.0)
            .with("run.t_end", 0.05)
            .with("run.dt", 2e-4);
        let seeds: Vec<u64> = (0..16).map(|i| 5000 + i).collect();
        let none: Vec<(&str, &[f64])> = Vec::new();
        crate::lanes::set_isa_cap(crate::lanes::ISA_AVX2);
        let lanes = block_lanes();
        assert_eq!(lanes, 8, "two blocks of 8");
        let scenarios = build_scenarios(&p, &none, &seeds).unwrap();
        let order = lane_order(&scenarios, &seeds);
        let free = run_batch_with(&p, &none, &seeds, true).unwrap();
        // The same run with one table of the first block claimed by another
        // worker (a fresh disturbance: its tables are not built yet).
        let p2 = p.clone().with("disturbance.rms", 3.22e-4);
        let scenarios2 = build_scenarios(&p2, &none, &seeds).unwrap();
        let first_block = order[0];
        crate::kernel::claim_table_for_test(&scenarios2[order[3]]);
        RUN_ORDER.with(|o| o.borrow_mut().clear());
        let waited = run_batch_with(&p2, &none, &seeds, true).unwrap();
        let ran = RUN_ORDER.with(|o| o.borrow().clone());
        crate::lanes::set_isa_cap(u8::MAX);
        assert_eq!(
            ran,
            [order[lanes], first_block],
            "the waiting block ran last"
        );
        let slow = run_batch_with(&p2, &none, &seeds, false).unwrap();
        assert_eq!(bits(&waited), bits(&slow));
        assert_ne!(bits(&waited), bits(&free), "the two disturbances differ");
    }

    #[test]
    fn diverging_lanes_are_marked_alone() {
        // Odd scenarios get strongly negative damping (an idealised actuator)
        // and blow up; their even neighbours in the same lane block do not.
        let n = 16;
        let p = reference()
            .with("damper.beta_min", f64::NEG_INFINITY)
            .with("run.t_end", 2.0);
        let command: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 1 { -1e5 } else { 2000.0 })
            .collect();
        let seeds = vec![0u64; n];
        let out = run_batch(&p, &[("controller.command", &command)], &seeds).unwrap();
        for i in 0..n {
            assert_eq!(out.status[i], (i % 2) as u8, "scenario {i}");
            assert_eq!(out.metrics[0][i].is_nan(), i % 2 == 1);
        }
    }

    #[test]
    fn chunking_does_not_change_results() {
        let (base, c, seeds) = mixed();
        let whole = run_batch(&base, &cols(&c), &seeds).unwrap();
        for size in [1, 3, 8, 9] {
            let mut pieces: Vec<Vec<u64>> = vec![Vec::new(); N_METRICS + 2];
            for start in (0..seeds.len()).step_by(size) {
                let end = (start + size).min(seeds.len());
                let sub: Vec<(&str, &[f64])> =
                    c.iter().map(|(k, v)| (*k, &v[start..end])).collect();
                let part = run_batch(&base, &sub, &seeds[start..end]).unwrap();
                for (acc, col) in pieces.iter_mut().zip(bits(&part)) {
                    acc.extend(col);
                }
            }
            assert_eq!(pieces, bits(&whole), "chunk size {size}");
        }
    }
}
