//! The study mix: one-core throughput of `run_batch` (the kernel a sweep
//! calls per chunk) for one row per law × damper × disturbance family, each
//! relative to the viscous-PID harmonic lane case, all measured side by side
//! in one process: rounds alternate over the rows, each row's median and
//! per-round range are reported. Every row is one chunk of 256 scenarios
//! (16 kp values × 4 kd values × 4 replicates) of 1 s at dt = 1e-4 on the
//! reference plant; throughput counts RK4 steps of run.dt, per wall second
//! and (on Linux) per CPU second of the measuring thread.
//!
//! Run: cargo bench --bench study_mix [-- ROUNDS [FILTER]] (FILTER: a
//! substring of the row names; the reference row runs whatever it is)
//! (MRSWEEP_ISA=avx2 or portable forces a lower lane variant; see rust/lanes.rs.)

use std::hint::black_box;
use std::time::Instant;

use mrsweep::batch::run_batch;
use mrsweep::params::Params;

const KP: usize = 16;
const KD: usize = 4;
const SEEDS: usize = 4;

fn law(p: Params, name: &str, native: bool) -> Params {
    let (bias, kp) = if native { (1.0, 500.0) } else { (1000.0, 4e5) };
    let pid = |p: Params| {
        p.with_opt("controller.law", "pid")
            .with("controller.bias", bias)
            .with("controller.kp", kp)
            .with("controller.ki", 0.1 * kp)
            .with("controller.kd", 0.01 * kp)
            .with("controller.n", 100.0)
    };
    let semi = |p: Params, law: &str| {
        p.with_opt("controller.law", law)
            .with("controller.c_sky", 8e3)
            .with("controller.c_ground", 4e3)
    };
    match name {
        "passive" => p.with_opt("controller.law", "passive"),
        "pid" => pid(p),
        "pid 1 kHz, 1 ms delay, noise" => pid(p)
            .with("controller.rate_hz", 1000.0)
            .with("controller.delay", 1e-3)
            .with("controller.sensor_noise_rms", 1e-5),
        "pid on a2" => pid(p)
            .with_opt("controller.measure", "a2")
            .with("controller.kp", 0.001 * kp)
            .with("controller.ki", 0.0)
            .with("controller.kd", 0.0),
        "skyhook on-off 1 kHz" => semi(p, "skyhook")
            .with_opt("controller.variant", "on-off")
            .with("controller.rate_hz", 1000.0),
        "hybrid continuous" => semi(p, "hybrid").with("controller.alpha", 0.5),
        "sh-add" => p
            .with_opt("controller.law", "sh-add")
            .with("controller.f_cross", 4.5),
        "clipped-optimal lqr" => optimal(p, "lqr"),
        "clipped-optimal lqg 1 kHz" => optimal(p, "lqg").with("controller.rate_hz", 1000.0),
        "modulated-friction, force tracking" => p
            .with_opt("controller.law", "modulated-friction")
            .with_opt("controller.force_tracking", "true")
            .with("controller.g_n", 2e5),
        _ => unreachable!("{name}"),
    }
}

/// The reference plant's LQR gain and Kalman filter (python/mrsweep/optimal.py
/// at w_z2 = 1, w_force = 1e-9, h = 1e-4 s; rust/lane_matrix_tests.rs).
fn optimal(p: Params, variant: &str) -> Params {
    let k = [-626.14230653, -14.95070194, -2484.56731312, -1633.90084362];
    let phi = [
        3.96751627e-01,
        6.74411795e-05,
        6.03093303e-01,
        3.23982294e-05,
        -2.17071468e+03,
        8.69149625e-01,
        2.16690482e+03,
        1.26845531e-01,
        5.31707552e-02,
        3.10457140e-06,
        9.46824789e-01,
        9.68908564e-05,
        2.57948869e-02,
        1.50614648e-06,
        -2.57970486e-02,
        9.99998492e-01,
    ];
    let gamma = [
        4.15991329e-07,
        2.07958015e-04,
        -5.19895037e-01,
        1.49605145e-03,
        7.47077810e-01,
        -1.86769453e+03,
        -3.66790671e-08,
        -1.83357590e-05,
        4.58393976e-02,
        -1.90203836e-07,
        4.89748743e-06,
        -1.22437186e-02,
    ];
    let mut p = p
        .with_opt("controller.law", "clipped-optimal")
        .with_opt("controller.variant", variant);
    let sets: [(&str, &[f64]); 3] = [
        ("controller.gain_k", &k),
        ("controller.kf_phi", &phi),
        ("controller.kf_gamma", &gamma),
    ];
    for (name, values) in sets {
        for (i, v) in values.iter().enumerate() {
            p.set(&format!("{name}.{i}"), *v);
        }
    }
    p
}

fn damper(p: Params, name: &str) -> Params {
    match name {
        "viscous" => p
            .with("damper.beta_min", 200.0)
            .with("damper.beta_max", 2e4)
            .with("controller.command", 2000.0),
        "bingham" => p
            .with_opt("damper.model", "bingham")
            .with("damper.c0", 800.0)
            .with("damper.fy0", 40.0)
            .with("damper.fy_gain", 400.0)
            .with("controller.command", 1.0),
        "bouc-wen" => p
            .with_opt("damper.model", "bouc-wen")
            .with("controller.command", 1.0),
        _ => unreachable!("{name}"),
    }
}

fn disturbance(p: Params, name: &str) -> Params {
    match name {
        "harmonic 15 Hz" => p.with_opt("disturbance.phase", "random"),
        "band-limited noise 1-40 Hz" => p
            .with_opt("disturbance.kind", "band-limited-noise")
            .with("disturbance.rms", 1e-3)
            .with("disturbance.f_lo", 1.0)
            .with("disturbance.f_hi", 40.0),
        "uniform-random 100 Hz" => p
            .with_opt("disturbance.kind", "uniform-random")
            .with("disturbance.sample_hz", 100.0),
        _ => unreachable!("{name}"),
    }
}

struct Row {
    name: String,
    params: Params,
    /// The swept gain: kp for the PID rows, c_sky (or the command) otherwise.
    swept: &'static str,
}

fn rows() -> Vec<Row> {
    let mut out = Vec::new();
    for d in ["viscous", "bingham", "bouc-wen"] {
        for l in [
            "pid",
            "passive",
            "pid 1 kHz, 1 ms delay, noise",
            "pid on a2",
            "skyhook on-off 1 kHz",
            "hybrid continuous",
            "sh-add",
            "clipped-optimal lqr",
            "clipped-optimal lqg 1 kHz",
            "modulated-friction, force tracking",
        ] {
            for dist in [
                "harmonic 15 Hz",
                "band-limited noise 1-40 Hz",
                "uniform-random 100 Hz",
            ] {
                let base = Params::reference_plant().with("run.t_end", 1.0);
                let p = disturbance(law(damper(base, d), l, d != "viscous"), dist);
                let swept = if l.starts_with("pid") {
                    "controller.kp"
                } else if l == "passive" {
                    "controller.command"
                } else if l.starts_with("clipped") {
                    "controller.gain_k.3"
                } else if l.starts_with("modulated") {
                    "controller.g_n"
                } else if l == "sh-add" {
                    "controller.f_cross"
                } else {
                    "controller.c_sky"
                };
                out.push(Row {
                    name: format!("{l} | {d} | {dist}"),
                    params: p,
                    swept,
                });
            }
        }
    }
    out
}

fn columns(row: &Row) -> (Vec<f64>, Vec<f64>, Vec<u64>) {
    let g0 = row.params.nums.get(row.swept).copied().unwrap_or(1.0);
    let n = KP * KD * SEEDS;
    let gain: Vec<f64> = (0..n)
        .map(|i| g0 * (0.25 + (i % KP) as f64 / KP as f64))
        .collect();
    let kd: Vec<f64> = (0..n).map(|i| 1e2 * ((i / KP) % KD) as f64).collect();
    let seeds: Vec<u64> = (0..n).map(|i| (i / (KP * KD)) as u64).collect();
    (gain, kd, seeds)
}

#[path = "support/cpu_time.rs"]
mod cpu_time;
use cpu_time::thread_cpu_ns;

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let rounds: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(5);
    let filter = args.get(1).cloned().unwrap_or_default();
    // The reference row (the first: viscous PID, harmonic) always runs, so
    // a filtered run's ratios are still side by side with it.
    let rows: Vec<Row> = rows()
        .into_iter()
        .enumerate()
        .filter(|(i, r)| *i == 0 || r.name.contains(&filter))
        .map(|(_, r)| r)
        .collect();
    let inputs: Vec<_> = rows.iter().map(columns).collect();
    let mut rates: Vec<Vec<f64>> = vec![Vec::new(); rows.len()];
    let mut cpu_rates: Vec<Vec<f64>> = vec![Vec::new(); rows.len()];
    for _ in 0..rounds {
        for (i, row) in rows.iter().enumerate() {
            let (gain, kd, seeds) = &inputs[i];
            let mut cols: Vec<(&str, &[f64])> = vec![(row.swept, gain)];
            if row.swept == "controller.kp" {
                cols.push(("controller.kd", kd));
            }
            let cpu0 = thread_cpu_ns();
            let t = Instant::now();
            let out = run_batch(black_box(&row.params), &cols, seeds).unwrap();
            let secs = t.elapsed().as_secs_f64();
            rates[i].push(out.steps as f64 / secs / 1e6);
            if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
                cpu_rates[i].push(out.steps as f64 / ((b - a) as f64 * 1e-9) / 1e6);
            }
        }
    }
    let median = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        s[s.len() / 2]
    };
    let reference = rates.first().map(|r| median(r)).unwrap_or(f64::NAN);
    let cpu_reference = cpu_rates
        .first()
        .filter(|r| !r.is_empty())
        .map(|r| median(r))
        .unwrap_or(f64::NAN);
    println!(
        "study mix: {} rounds, {} scenarios x 10,000 steps per row; CPU {}; lane variant {}",
        rounds,
        KP * KD * SEEDS,
        machine::cpu_model(),
        mrsweep::lanes::isa_in_use()
    );
    println!();
    println!("| law | damper | disturbance | M steps/s (median) | per-round range | vs viscous-PID harmonic | per CPU second: M steps/s | vs viscous-PID harmonic |");
    println!("|---|---|---|---|---|---|---|---|");
    for ((row, r), c) in rows.iter().zip(&rates).zip(&cpu_rates) {
        let m = median(r);
        let cm = if c.is_empty() { f64::NAN } else { median(c) };
        let lo = r.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = r.iter().copied().fold(0.0, f64::max);
        let cells: Vec<&str> = row.name.split(" | ").collect();
        println!(
            "| {} | {} | {} | {:.1} | {:.1}–{:.1} | {:.2} | {:.1} | {:.2} |",
            cells[0],
            cells[1],
            cells[2],
            m,
            lo,
            hi,
            m / reference,
            cm,
            cm / cpu_reference
        );
    }
}

#[path = "support/machine.rs"]
mod machine;
