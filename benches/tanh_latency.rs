//! tanh on the lane types: its latency (one dependent chain per lane
//! value, as a Bingham damper's force waits on it at every RK4 stage) and
//! its throughput (eight independent values), in ns per lane-tanh, medians
//! of alternated rounds. A latency well above the throughput says the
//! Bingham rows of the study mix are bound by tanh's dependency chain
//! (benches/README.md, "Latest: tanh on a shorter dependency chain").
//!
//! Run: cargo bench --bench tanh_latency [-- ROUNDS]
//! (MRSWEEP_ISA=avx2 measures the AVX2 lane type on an AVX-512 machine.)

use std::hint::black_box;
use std::time::Instant;

use mrsweep::real::Real;
use mrsweep::simd::{F64x16, F64x8};

/// `N` dependent chains x ← 1.5 − 0.5·tanh(x), one per value: every lane
/// stays on tanh's exp branch (|x| ≥ 0.625), as a Bingham damper's rates.
#[inline(always)]
fn chains<R: Real, const N: usize>(steps: usize) -> R {
    let mut x: [R; N] = std::array::from_fn(|i| R::from_fn(|l| 1.0 + 0.01 * (i * 16 + l) as f64));
    let (a, b) = (R::splat(1.5), R::splat(-0.5));
    for _ in 0..steps {
        for v in x.iter_mut() {
            *v = v.tanh().mul_add(b, a);
        }
    }
    x.iter().fold(R::splat(0.0), |s, v| s + *v)
}

#[target_feature(enable = "avx512f,fma")]
fn run_avx512(n: usize, steps: usize) -> f64 {
    match n {
        1 => chains::<F64x16, 1>(steps).lane(0),
        _ => chains::<F64x16, 8>(steps).lane(0),
    }
}

#[target_feature(enable = "avx2,fma")]
fn run_avx2(n: usize, steps: usize) -> f64 {
    match n {
        1 => chains::<F64x8, 1>(steps).lane(0),
        _ => chains::<F64x8, 8>(steps).lane(0),
    }
}

fn main() {
    let rounds: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(9);
    let avx512 = is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma");
    let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    let forced = std::env::var("MRSWEEP_ISA").unwrap_or_default();
    let (isa, lanes) = if avx512 && forced != "avx2" {
        ("avx512", 16)
    } else if avx2 {
        ("avx2", 8)
    } else {
        println!("tanh_latency: needs AVX2 and FMA");
        return;
    };
    let steps = 200_000;
    let mut t = [vec![], vec![]];
    for _ in 0..rounds {
        for (i, n) in [1usize, 8].into_iter().enumerate() {
            let start = Instant::now();
            // SAFETY: the CPU has the variant's features (checked above).
            let r = unsafe {
                if isa == "avx512" {
                    run_avx512(n, black_box(steps))
                } else {
                    run_avx2(n, black_box(steps))
                }
            };
            black_box(r);
            t[i].push(start.elapsed().as_secs_f64() * 1e9 / (steps * n * lanes) as f64);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[0], v[v.len() - 1])
    };
    let (lat, lat_lo, lat_hi) = median(&mut t[0]);
    let (thr, thr_lo, thr_hi) = median(&mut t[1]);
    println!(
        "tanh_latency: {rounds} rounds; CPU {}; lane variant {isa} ({lanes} lanes)",
        machine::cpu_model()
    );
    println!("| chains | ns per lane-tanh (median) | range |");
    println!("|---|---|---|");
    println!("| 1 value (latency) | {lat:.3} | {lat_lo:.3}–{lat_hi:.3} |");
    println!("| 8 values (throughput) | {thr:.3} | {thr_lo:.3}–{thr_hi:.3} |");
    println!("latency / throughput: {:.2}", lat / thr);
}

#[path = "support/machine.rs"]
mod machine;
