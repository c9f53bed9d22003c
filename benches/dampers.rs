//! Cost of each damper model (issue 6): RK4 integration steps per second of
//! one scenario on the bench plant of issue 5 under the same 15 Hz harmonic
//! base motion, passive law, for the viscous, bingham and bouc-wen dampers.
//! A step is as many RK4 sub-steps as `Mount::substeps` chooses (printed
//! below; 1 for the bouc-wen preset since issue 12, whose z update takes
//! steps in φ in proportion to the stroke: bouc-wen-fast-stroke is its cost
//! at ~2 m/s); throughput counts integration steps of `run.dt`.
//! Run: cargo bench --bench dampers (ratios in docs/dampers.md)

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mrsweep::params::Params;
use mrsweep::scenario::{simulate, Scenario};

const STEPS: u64 = 20_000;

/// Reference plant, 1 mm at 15 Hz, passive law; the damper's keys added per row.
fn plant() -> Params {
    Params::reference_plant()
        .with("run.t_end", STEPS as f64 * 1e-4)
        .with_opt("controller.law", "passive")
}

fn rows() -> Vec<(&'static str, Params)> {
    vec![
        (
            "viscous",
            plant()
                .with_opt("damper.model", "viscous")
                .with("damper.beta_min", 200.0)
                .with("damper.beta_max", 2e4)
                .with("controller.command", 2000.0),
        ),
        (
            "bingham",
            plant()
                .with_opt("damper.model", "bingham")
                .with("damper.c0", 500.0)
                .with("damper.fy0", 20.0)
                .with("damper.fy_gain", 400.0)
                .with("damper.v_eps", 1e-2)
                .with("controller.command", 1.0),
        ),
        (
            "bouc-wen",
            plant()
                .with_opt("damper.model", "bouc-wen")
                .with("controller.command", 1.0),
        ),
        (
            // The z update's steps in φ grow with the stroke rate: 20 mm
            // at 15 Hz, stroke rates up to ~2 m/s (beyond the old guard).
            "bouc-wen-fast-stroke",
            plant()
                .with_opt("damper.model", "bouc-wen")
                .with("disturbance.amplitude", 2e-2)
                .with("controller.command", 1.0),
        ),
    ]
}

fn dampers(c: &mut Criterion) {
    let mut g = c.benchmark_group("dampers");
    g.throughput(Throughput::Elements(STEPS));
    g.measurement_time(Duration::from_secs(3));
    g.sample_size(20);
    for (name, p) in rows() {
        let subs = Scenario::from_params(&p, 1).unwrap().substeps;
        eprintln!("dampers/{name}: {subs} RK4 sub-step(s) per step of run.dt = 1e-4 s");
        g.bench_function(name, |b| b.iter(|| simulate(black_box(&p), 1, 0).unwrap()));
    }
    g.finish();
}

/// Per-scenario set-up, where the sub-step rule runs (once per scenario).
fn setup(c: &mut Criterion) {
    let mut g = c.benchmark_group("dampers-setup");
    g.measurement_time(Duration::from_secs(2));
    g.sample_size(20);
    for (name, p) in rows()
        .into_iter()
        .filter(|(n, _)| *n != "bouc-wen-fast-stroke")
    {
        g.bench_function(name, |b| {
            b.iter(|| Scenario::from_params(black_box(&p), 1).unwrap())
        });
    }
    // A different damper every scenario: the rule's linearisations run each
    // time (the per-thread cache of the last answer never hits).
    let bw = rows().swap_remove(2).1;
    let pair = [bw.clone(), bw.with("damper.v_ref", 0.25)];
    g.bench_function("bouc-wen-uncached", |b| {
        let mut i = 0usize;
        b.iter(|| {
            i += 1;
            Scenario::from_params(black_box(&pair[i % 2]), 1).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, dampers, setup);
criterion_main!(benches);
