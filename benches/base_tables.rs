//! Cost of the base-motion tables (benches/README.md, "Base-motion tables"):
//! one kernel block's fill (1,024 steps of dt = 2e-4 s, 2,049 half-step
//! samples) of examples/paper.toml's two random disturbances, band-limited
//! noise (256 components, 0.5–40 Hz: nodes every 16 samples) and
//! uniform-random (10 Hz knots). A `-j 2` run of the paper builds 300 tables
//! of each, 25 blocks a table. Run: cargo bench --bench base_tables
//! (MRSWEEP_ISA=avx2 forces the AVX2 variant the fill is compiled for).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mrsweep::disturbance::Disturbance;
use mrsweep::params::Params;

const SAMPLES: usize = 2049;

fn rows() -> Vec<(&'static str, Params)> {
    vec![
        (
            "band-limited-noise",
            Params::new()
                .with_opt("disturbance.kind", "band-limited-noise")
                .with("disturbance.rms", 3e-4)
                .with("disturbance.f_lo", 0.5)
                .with("disturbance.f_hi", 40.0)
                .with("disturbance.n_components", 256.0),
        ),
        (
            "uniform-random",
            Params::new()
                .with_opt("disturbance.kind", "uniform-random")
                .with("disturbance.amplitude", 1e-3)
                .with("disturbance.sample_hz", 10.0)
                .with("run.t_end", 5.0),
        ),
    ]
}

fn fills(c: &mut Criterion) {
    let mut g = c.benchmark_group("base-table-block");
    g.throughput(Throughput::Elements(SAMPLES as u64));
    g.measurement_time(Duration::from_secs(3));
    g.sample_size(30);
    eprintln!("lane variant: {}", mrsweep::lanes::isa_in_use());
    for (name, p) in rows() {
        let d = Disturbance::from_params(&p, 7).expect("valid disturbance");
        let (mut z, mut v) = (vec![0.0; SAMPLES], vec![0.0; SAMPLES]);
        g.bench_function(name, |b| {
            b.iter(|| d.fill(black_box(1024.0 * 2e-4), 1e-4, &mut z, &mut v))
        });
    }
    g.finish();
}

criterion_group!(benches, fills);
criterion_main!(benches);
