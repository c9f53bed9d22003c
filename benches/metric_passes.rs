//! The bench case's kernel (benches/bench.toml: viscous PID, harmonic base,
//! one lane block after another through `run_batch`) with every metric
//! column, with the baseline's 14 columns and with the standards off, side
//! by side in one process (rounds alternate over the rows): what the
//! every-column metric passes (the standards' filters, the f1 and Wk/MTVV
//! sums; `Deferred` in rust/kernel.rs) cost on top of the physics.
//! Throughput is RK4 steps per CPU second of the measuring thread.
//!
//! Run: cargo bench --bench metric_passes [-- ROUNDS [SCENARIOS [STEPS [ROW]]]]
//! (defaults 5 rounds, 256 scenarios, 50,000 steps, every row; ROW: a
//! substring of the row names). `MRSWEEP_ISA=avx2` forces the AVX2 variant.
//! Under callgrind, one round of one row counts the instructions of that
//! row's passes (benches/README.md, "The every-column metric passes").

use std::hint::black_box;

use mrsweep::batch::run_batch;
use mrsweep::params::Params;

/// benches/bench.toml's scenario (its kp, ki, kd swept below).
fn bench_case(steps: usize) -> Params {
    // The reference plant (1 mm at 15 Hz, unilateral contact), then the
    // bench case's own keys.
    Params::reference_plant()
        .with("run.t_end", steps as f64 * 1e-4)
        .with("plant.gravity", 9.81)
        .with_opt("plant.equations", "newton")
        .with_opt("damper.model", "viscous")
        .with("damper.beta_min", 200.0)
        .with("damper.beta_max", 2e4)
        .with_opt("controller.law", "pid")
        .with_opt("controller.measure", "z2")
        .with("controller.bias", 1000.0)
        .with("controller.n", 100.0)
        .with_opt("controller.anti_windup", "clamping")
        .with("disturbance.phase", 0.0)
}

/// The baseline's (04a7ed2's) 14 metric columns.
const BASE14: &str = "z2_peak,z2_rms,z2_abs_integral,v2_rms,a2_rms,a2_peak,stroke2_peak,\
z0_rms,transmissibility,f2_peak,energy_dissipated,cmd_mean,saturation_fraction,\
contact_loss_fraction";

#[path = "support/cpu_time.rs"]
mod cpu_time;

fn thread_cpu_ns() -> u64 {
    cpu_time::thread_cpu_ns().expect("thread CPU time (Linux)")
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let arg = |i: usize, d: usize| args.get(i).and_then(|a| a.parse().ok()).unwrap_or(d);
    let (rounds, n, steps) = (arg(0, 5), arg(1, 256), arg(2, 50_000));
    let filter = args.get(3).cloned().unwrap_or_default();
    let base = bench_case(steps);
    let rows: Vec<(&str, Params)> = vec![
        ("every column", base.clone()),
        (
            "baseline's 14, standards off",
            base.clone()
                .with_opt("metrics.standards", "off")
                .with_opt("metrics.columns", BASE14),
        ),
        (
            "standards off",
            base.clone().with_opt("metrics.standards", "off"),
        ),
    ]
    .into_iter()
    .filter(|(name, _)| name.contains(&filter))
    .collect();
    // bench.toml's grid (10 kp × 10 ki × 20 kd), cycled over n scenarios.
    let kp: Vec<f64> = (0..n).map(|i| 1e5 * (i % 10) as f64).collect();
    let ki: Vec<f64> = (0..n).map(|i| 1e4 * ((i / 10) % 10) as f64).collect();
    let kd: Vec<f64> = (0..n).map(|i| 500.0 * ((i / 100) % 20) as f64).collect();
    let seeds = vec![0u64; n];
    let cols: Vec<(&str, &[f64])> = vec![
        ("controller.kp", &kp),
        ("controller.ki", &ki),
        ("controller.kd", &kd),
    ];
    let mut rates: Vec<Vec<f64>> = vec![Vec::new(); rows.len()];
    for _ in 0..rounds {
        for (i, (_, p)) in rows.iter().enumerate() {
            let c0 = thread_cpu_ns();
            let out = run_batch(black_box(p), &cols, &seeds).unwrap();
            let secs = (thread_cpu_ns() - c0) as f64 * 1e-9;
            rates[i].push(out.steps as f64 / secs / 1e6);
        }
    }
    let median = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        s[s.len() / 2]
    };
    println!(
        "metric passes: {rounds} rounds, {n} scenarios x {steps} steps; lane variant {}",
        mrsweep::lanes::isa_in_use()
    );
    println!("| row | M steps per CPU s (median) | per-round range | time vs the first row |");
    println!("|---|---:|---|---:|");
    let first = rates.first().map(|r| median(r)).unwrap_or(f64::NAN);
    for ((name, _), r) in rows.iter().zip(&rates) {
        let lo = r.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = r.iter().copied().fold(0.0, f64::max);
        let m = median(r);
        println!("| {name} | {m:.1} | {lo:.1}–{hi:.1} | {:.3} |", first / m);
    }
}
