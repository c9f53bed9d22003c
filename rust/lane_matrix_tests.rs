//! The bit-identity matrix: law × damper × disturbance family × contact
//! (× equations on a subset), every case a few scenarios that differ in gains
//! and seed. Three checks:
//! - `simulate` (the width-1 instance) reproduces the bits recorded in
//!   rust/testdata/lane_matrix.golden, captured from the scalar path of
//!   commit 04a7ed2, before the physics was made generic (regenerate only on
//!   a deliberate numerical change: MRSWEEP_WRITE_GOLDEN=1 cargo test --lib
//!   golden);
//! - `run_batch` on each case's chunk, under every ISA variant the CPU has,
//!   equals `simulate` scenario by scenario;
//! - splitting a chunk of mixed gains and seeds into smaller ones, and so
//!   into other lane blocks, changes nothing.

use crate::batch::{run_batch, run_batch_with, BatchOutput};
use crate::metrics::N_METRICS;
use crate::params::Params;
use crate::physics_tests::reference;
use crate::scenario::simulate;

const LAWS: [&str; 12] = [
    "passive",
    "pid-z2",
    "pid-rel",
    "pid-v2",
    "pid-a2",
    "pid-rate-delay-noise",
    "skyhook",
    "skyhook-on-off",
    "groundhook",
    "hybrid-on-off",
    "hybrid-rate-delay-noise",
    "groundhook-on-off-noise",
];
const DAMPERS: [&str; 4] = ["viscous", "viscous-lag", "bingham", "bouc-wen"];
const DISTURBANCES: [&str; 8] = [
    "harmonic",
    "multi-harmonic",
    "band-limited-noise",
    "uniform-random",
    "chirp",
    "bump",
    "shock",
    "recorded",
];
const CONTACTS: [&str; 2] = ["unilateral", "bilateral"];
/// Scenarios per case (gains and seeds vary).
const PER_CASE: usize = 3;

fn law(p: Params, name: &str, native: bool) -> Params {
    // Native-unit dampers (A, V) command in [0, 2.x]; the viscous one in N·s/m.
    let (bias, kp) = if native { (1.0, 500.0) } else { (1000.0, 3e5) };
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
    let rdn = |p: Params| {
        p.with("controller.rate_hz", 1000.0)
            .with("controller.delay", 1e-3)
            .with("controller.sensor_noise_rms", 1e-4)
    };
    match name {
        "passive" => p.with_opt("controller.law", "passive"),
        "pid-z2" => pid(p),
        "pid-rel" => pid(p).with_opt("controller.measure", "z2-z0"),
        "pid-v2" => pid(p)
            .with_opt("controller.measure", "v2")
            .with_opt("controller.anti_windup", "none"),
        "pid-a2" => pid(p)
            .with_opt("controller.measure", "a2")
            .with("controller.kp", 0.001 * kp),
        "pid-rate-delay-noise" => rdn(pid(p))
            .with_opt("controller.anti_windup", "back-calculation")
            .with("controller.kb", 0.01),
        "skyhook" => semi(p, "skyhook"),
        "skyhook-on-off" => semi(p, "skyhook").with_opt("controller.variant", "on-off"),
        "groundhook" => semi(p, "groundhook"),
        "hybrid-on-off" => semi(p, "hybrid")
            .with_opt("controller.variant", "on-off")
            .with("controller.alpha", 0.3),
        "hybrid-rate-delay-noise" => rdn(semi(p, "hybrid")).with("controller.alpha", 0.7),
        "groundhook-on-off-noise" => semi(p, "groundhook")
            .with_opt("controller.variant", "on-off")
            .with("controller.sensor_noise_rms", 1e-3),
        "max-energy" => p.with_opt("controller.law", "max-energy"),
        "add" => p.with_opt("controller.law", "add"),
        "add-rate-delay-noise" => rdn(p.with_opt("controller.law", "add")),
        "pdd" => p.with_opt("controller.law", "pdd"),
        "pdd-rate-delay-noise" => rdn(p.with_opt("controller.law", "pdd")),
        "pdd-k" => p
            .with_opt("controller.law", "pdd")
            .with("controller.k_pdd", 3e4),
        "sh-add" => p.with_opt("controller.law", "sh-add"),
        "sh-add-rate-delay-noise" => {
            rdn(p.with_opt("controller.law", "sh-add")).with("controller.f_cross", 8.0)
        }
        "clipped-optimal" => optimal(p, "lqr"),
        "clipped-optimal-lqg-rate-delay-noise" => rdn(optimal(p, "lqg")),
        "lyapunov" => lyapunov(p),
        "clipped-optimal-force-tracking" => {
            optimal(p, "lqr").with_opt("controller.force_tracking", "true")
        }
        "modulated-friction-force-tracking-rate-delay-noise" => rdn(p
            .with_opt("controller.law", "modulated-friction")
            .with_opt("controller.force_tracking", "true")),
        "modulated-friction-rate-delay-noise" => {
            rdn(p.with_opt("controller.law", "modulated-friction")).with("controller.g_n", 5e4)
        }
        _ => unreachable!("{name}"),
    }
}

/// The reference plant's designs (python/mrsweep/optimal.py, w_z2 = 1,
/// w_force = 1e-9; the Kalman filter at h = 1e-4 s with its default noise).
const GAIN_K: [f64; 4] = [-626.14230653, -14.95070194, -2484.56731312, -1633.90084362];
const KF_PHI: [f64; 16] = [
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
const KF_GAMMA: [f64; 12] = [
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
const LYAP_PB: [f64; 4] = [-1.00275e-02, 1.81875e-06, -2.5e-06, -2.73374687e-02];

pub(crate) fn with_derived(mut p: Params, name: &str, values: &[f64]) -> Params {
    for (i, v) in values.iter().enumerate() {
        p.set(&format!("{name}.{i}"), *v);
    }
    p
}

pub(crate) fn lyapunov(p: Params) -> Params {
    with_derived(
        p.with_opt("controller.law", "lyapunov"),
        "controller.lyap_pb",
        &LYAP_PB,
    )
}

pub(crate) fn optimal(p: Params, variant: &str) -> Params {
    let p = with_derived(
        p.with_opt("controller.law", "clipped-optimal")
            .with_opt("controller.variant", variant),
        "controller.gain_k",
        &GAIN_K,
    );
    if variant == "lqg" {
        let p = with_derived(p, "controller.kf_phi", &KF_PHI);
        with_derived(p, "controller.kf_gamma", &KF_GAMMA)
    } else {
        p
    }
}

fn damper(p: Params, name: &str) -> Params {
    match name {
        "viscous" => p,
        "viscous-lag" => p.with("damper.tau", 0.004),
        "bingham" => p
            .with_opt("damper.model", "bingham")
            .with("damper.c0", 800.0)
            .with("damper.fy0", 40.0)
            .with("damper.fy_gain", 400.0)
            .with("damper.v_eps", 0.02)
            .with("damper.tau", 0.002),
        "bouc-wen" => p.with_opt("damper.model", "bouc-wen"),
        _ => unreachable!("{name}"),
    }
}

fn disturbance(p: Params, name: &str) -> Params {
    let p = p.with_opt("disturbance.kind", name);
    match name {
        "harmonic" => p.with_opt("disturbance.phase", "random"),
        "multi-harmonic" => p
            .with("disturbance.harmonics.0.amplitude", 1e-3)
            .with("disturbance.harmonics.0.freq_hz", 12.0)
            .with("disturbance.harmonics.1.amplitude", 4e-4)
            .with("disturbance.harmonics.1.freq_hz", 37.0)
            .with_opt("disturbance.harmonics.1.phase", "random"),
        "band-limited-noise" => p
            .with("disturbance.rms", 1e-3)
            .with("disturbance.f_lo", 1.0)
            .with("disturbance.f_hi", 40.0),
        "uniform-random" => p.with("disturbance.sample_hz", 300.0),
        "chirp" => p
            .with("disturbance.f_start", 2.0)
            .with("disturbance.f_end", 60.0)
            .with_opt("disturbance.phase", "random"),
        "bump" => p
            .with("disturbance.height", 8e-3)
            .with("disturbance.length", 0.3)
            .with("disturbance.speed", 20.0)
            .with("disturbance.start", 0.004),
        "shock" => p
            .with("disturbance.duration", 0.01)
            .with("disturbance.start", 0.002)
            .with("disturbance.amplitude", 1e-2),
        "recorded" => {
            let t: Vec<f64> = (0..40).map(|i| i as f64 * 1.3e-3).collect();
            let z: Vec<f64> = t
                .iter()
                .map(|t| 2e-3 * (90.0 * t).sin() * (1.0 - 9.0 * t))
                .collect();
            p.with_array("disturbance.t", t)
                .with_array("disturbance.z0", z)
        }
        _ => unreachable!("{name}"),
    }
}

/// The switching laws, added after the golden file was recorded: checked
/// lane against width 1 only (so the golden entries stay byte-identical).
const SWITCHING_LAWS: [&str; 6] = [
    "max-energy",
    "add",
    "add-rate-delay-noise",
    "pdd",
    "pdd-rate-delay-noise",
    "pdd-k",
];

/// The laws of rust/model_laws.rs and SH-ADD, added after the golden file
/// too.
const MODEL_LAWS: [&str; 8] = [
    "sh-add",
    "sh-add-rate-delay-noise",
    "clipped-optimal",
    "clipped-optimal-lqg-rate-delay-noise",
    "lyapunov",
    "modulated-friction-rate-delay-noise",
    "clipped-optimal-force-tracking",
    "modulated-friction-force-tracking-rate-delay-noise",
];

/// Forces on m2, added after the golden file was recorded: checked lane
/// against width 1 only.
const FORCES: [&str; 3] = ["harmonic", "unbalance", "recorded"];

pub(crate) fn force(p: Params, name: &str) -> Params {
    let p = p.with_opt("force.kind", name);
    match name {
        "harmonic" => p
            .with("force.amplitude", 800.0)
            .with("force.freq_hz", 23.0)
            .with_opt("force.phase", "random"),
        "unbalance" => p
            .with("force.me", 0.05)
            .with("force.f_start", 5.0)
            .with("force.f_end", 40.0)
            .with("force.ramp", 0.02)
            .with_opt("force.phase", "random"),
        "recorded" => {
            let t: Vec<f64> = (0..50).map(|i| i as f64 * 1.1e-3).collect();
            let f: Vec<f64> = t.iter().map(|t| 600.0 * (150.0 * t).cos()).collect();
            p.with_array("force.t", t).with_array("force.f", f)
        }
        _ => unreachable!("{name}"),
    }
}

/// The force cases: each force under a passive and a sampled, delayed,
/// noisy law, every damper and contact,
/// on a harmonic and a random foundation; the 2-1000 Hz ISO 10816 band and
/// rigid group-1 zones on some, the standards' metrics off on others.
pub(crate) fn force_cases() -> Vec<(String, Params)> {
    let laws = ["passive", "hybrid-rate-delay-noise"];
    let mut out = Vec::new();
    for (i, (name, p)) in cases_of(&laws)
        .into_iter()
        .filter(|(n, _)| n.contains("/harmonic/") || n.contains("/band-limited-noise/"))
        .enumerate()
    {
        for f in FORCES {
            let mut q = force(p.clone(), f);
            if (i + f.len()) % 3 == 0 {
                q = q
                    .with_opt("metrics.iso10816_band", "2-1000")
                    .with_opt("metrics.iso10816_support", "rigid")
                    .with("metrics.iso10816_group", 1.0);
            } else if (i + f.len()) % 3 == 1 {
                q = q.with_opt("metrics.standards", "off");
            }
            out.push((format!("{name}/force-{f}"), q));
        }
    }
    out
}

#[test]
fn force_cases_batch_equals_simulate_on_every_case_and_isa() {
    let cases = force_cases();
    // Two laws on four dampers, two disturbances, two contacts, three forces.
    assert_eq!(cases.len(), 2 * 4 * 2 * 2 * 3);
    assert_batch_equals_simulate(&cases);
}

#[test]
fn a_long_force_case_batch_equals_simulate_with_every_metric_finite() {
    // Over 1 s of window, so the MTVV and the transmissibility are numbers.
    let p = force(reference(), "harmonic")
        .with("run.t_end", 1.3)
        .with("run.t_start_metrics", 0.2)
        .with_opt("controller.law", "skyhook")
        .with("controller.c_sky", 8e3);
    let rows = simulate_case(&p);
    for row in &rows {
        for (j, bits) in row[..N_METRICS].iter().enumerate() {
            let v = f64::from_bits(*bits);
            // z0 moves: every metric is defined.
            assert!(v.is_finite(), "{} = {v}", crate::metrics::METRIC_NAMES[j]);
        }
    }
    assert_batch_equals_simulate(&[("long".into(), p)]);
}

/// Every case's name and base parameters.
pub(crate) fn cases() -> Vec<(String, Params)> {
    cases_of(&LAWS)
}

fn cases_of(laws: &[&str]) -> Vec<(String, Params)> {
    let mut out = Vec::new();
    for &l in laws {
        for d in DAMPERS {
            // PDD commands a coefficient: viscous dampers only.
            if l.starts_with("pdd") && !d.starts_with("viscous") {
                continue;
            }
            for dist in DISTURBANCES {
                for c in CONTACTS {
                    let native = !d.starts_with("viscous");
                    let base = reference()
                        .with("run.t_end", 0.04)
                        .with("run.t_start_metrics", 0.005)
                        // Little preload, so unilateral elements lift off.
                        .with("plant.gravity", 0.3)
                        .with_opt("plant.contact", c);
                    let p = disturbance(law(damper(base, d), l, native), dist);
                    // The as-printed equations on a diagonal of the matrix.
                    let printed = (l.len() + dist.len()) % 5 == 0;
                    let p = if printed {
                        p.with_opt("plant.equations", "as-printed")
                    } else {
                        p
                    };
                    let eq = if printed { "as-printed" } else { "newton" };
                    out.push((format!("{l}/{d}/{dist}/{c}/{eq}"), p));
                }
            }
        }
    }
    out
}

/// Scenario i of a case: the gain scale and seed that vary.
fn variation(i: usize) -> (f64, u64) {
    ([1.0, 0.5, 2.0][i % 3], (i % 2) as u64 + 3)
}

fn scenario_params(p: &Params, i: usize) -> Params {
    let (scale, _) = variation(i);
    let mut q = p.clone();
    for key in [
        "controller.kp",
        "controller.c_sky",
        "controller.command",
        "force.amplitude",
        "force.me",
    ] {
        if let Some(v) = p.nums.get(key) {
            q.set(key, v * scale);
        }
    }
    q
}

fn result_bits(metrics: &[f64], status: u8, diverged_at: f64) -> Vec<u64> {
    let mut v: Vec<u64> = metrics.iter().map(|x| x.to_bits()).collect();
    v.push(status as u64);
    v.push(diverged_at.to_bits());
    v
}

/// FNV-1a over the result bits of one case.
fn digest(rows: &[Vec<u64>]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for row in rows {
        for w in row {
            for b in w.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

pub(crate) fn simulate_case(p: &Params) -> Vec<Vec<u64>> {
    (0..PER_CASE)
        .map(|i| {
            let r = simulate(&scenario_params(p, i), variation(i).1, 0).unwrap();
            result_bits(&r.metrics, r.status as u8, r.diverged_at)
        })
        .collect()
}

const GOLDEN: &str = include_str!("testdata/lane_matrix.golden");
/// The golden file pins the metric columns that existed when it was
/// captured (the first 14); later columns are pinned by the lane checks.
const GOLDEN_METRICS: usize = 14;

/// A case's result rows as the golden digest saw them: its first
/// `GOLDEN_METRICS` metrics, the status and the divergence time.
fn golden_rows(rows: Vec<Vec<u64>>) -> Vec<Vec<u64>> {
    rows.into_iter()
        .map(|r| [&r[..GOLDEN_METRICS], &r[N_METRICS..]].concat())
        .collect()
}

#[test]
fn golden_bits_of_the_scalar_path() {
    let lines: Vec<String> = cases()
        .iter()
        .map(|(name, p)| format!("{name} {:016x}", digest(&golden_rows(simulate_case(p)))))
        .collect();
    if std::env::var("MRSWEEP_WRITE_GOLDEN").as_deref() == Ok("1") {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/rust/testdata/lane_matrix.golden"
        );
        std::fs::write(path, lines.join("\n") + "\n").unwrap();
        return;
    }
    let want: Vec<&str> = GOLDEN.lines().collect();
    assert_eq!(want.len(), lines.len(), "case count");
    let bad: Vec<String> = lines
        .iter()
        .zip(&want)
        .filter(|(got, want)| got != want)
        .map(|(got, want)| format!("got {got}, want {want}"))
        .collect();
    assert!(
        bad.is_empty(),
        "{} cases differ:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

/// One case's scenarios as one chunk (its gains and the command as swept
/// columns, its seeds); `fast` = false forces the scalar path.
pub(crate) fn batch_case(p: &Params, fast: bool) -> BatchOutput {
    let kp: Vec<f64> = (0..PER_CASE)
        .map(|i| {
            scenario_params(p, i)
                .nums
                .get("controller.kp")
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    let sky: Vec<f64> = (0..PER_CASE)
        .map(|i| {
            scenario_params(p, i)
                .nums
                .get("controller.c_sky")
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    let cmd: Vec<f64> = (0..PER_CASE)
        .map(|i| scenario_params(p, i).nums["controller.command"])
        .collect();
    let seeds: Vec<u64> = (0..PER_CASE).map(|i| variation(i).1).collect();
    let column = |key: &str| -> Vec<f64> {
        (0..PER_CASE)
            .map(|i| scenario_params(p, i).nums.get(key).copied().unwrap_or(0.0))
            .collect()
    };
    let (amp, me) = (column("force.amplitude"), column("force.me"));
    let mut cols: Vec<(&str, &[f64])> = vec![("controller.command", &cmd)];
    if p.nums.contains_key("force.amplitude") {
        cols.push(("force.amplitude", &amp));
    }
    if p.nums.contains_key("force.me") {
        cols.push(("force.me", &me));
    }
    if p.nums.contains_key("controller.kp") {
        cols.push(("controller.kp", &kp));
    }
    if p.nums.contains_key("controller.c_sky") {
        cols.push(("controller.c_sky", &sky));
    }
    run_batch_with(p, &cols, &seeds, fast).unwrap()
}

pub(crate) fn batch_bits(out: &BatchOutput) -> Vec<Vec<u64>> {
    (0..out.status.len())
        .map(|i| {
            let m: Vec<f64> = (0..N_METRICS).map(|c| out.metrics[c][i]).collect();
            result_bits(&m, out.status[i], out.diverged_at[i])
        })
        .collect()
}

/// Every case's lane results equal its width-1 results, under each ISA variant.
fn assert_batch_equals_simulate(cases: &[(String, Params)]) {
    for (name, p) in cases {
        let want = simulate_case(p);
        for isa in [0, 1, 2] {
            crate::lanes::set_isa_cap(isa);
            let got = batch_bits(&batch_case(p, true));
            assert_eq!(got, want, "{name}, isa level {isa}");
        }
        crate::lanes::set_isa_cap(u8::MAX);
    }
}

#[test]
fn batch_equals_simulate_on_every_case_and_isa() {
    assert_batch_equals_simulate(&cases());
}

#[test]
fn switching_laws_batch_equals_simulate_on_every_case_and_isa() {
    let cases = cases_of(&SWITCHING_LAWS);
    // Three laws on four dampers, three PDD cases on the two viscous ones.
    assert_eq!(cases.len(), (3 * 4 + 3 * 2) * 16);
    assert_batch_equals_simulate(&cases);
}

#[test]
fn model_laws_batch_equals_simulate_on_every_case_and_isa() {
    let cases = cases_of(&MODEL_LAWS);
    assert_eq!(cases.len(), 8 * 4 * 16);
    // Not a comparison of NaNs: the laws keep the mount bounded.
    let rows: Vec<Vec<u64>> = cases.iter().flat_map(|(_, p)| simulate_case(p)).collect();
    let ok = rows.iter().filter(|r| r[r.len() - 2] == 0).count();
    // (A few diverge: Bouc–Wen under the shock and the bump, past its
    // damper.v_ref stroke rate, as the older laws do there.)
    assert!(
        ok >= rows.len() * 95 / 100,
        "{} of {} diverged",
        rows.len() - ok,
        rows.len()
    );
    assert_batch_equals_simulate(&cases);
}

#[test]
fn block_split_does_not_change_results() {
    // 40 scenarios of mixed gains and seeds in one chunk, then in pieces.
    for (name, p) in cases().iter().step_by(37) {
        let n = 40;
        let kp: Vec<f64> = (0..n).map(|i| 1e3 * (i % 7) as f64).collect();
        let cmd: Vec<f64> = (0..n).map(|i| 500.0 + 100.0 * (i % 5) as f64).collect();
        let seeds: Vec<u64> = (0..n as u64).map(|i| i % 3).collect();
        let cols: Vec<(&str, &[f64])> = vec![("controller.kp", &kp), ("controller.command", &cmd)];
        let whole = batch_bits(&run_batch(p, &cols, &seeds).unwrap());
        for size in [1, 5, 16, 17] {
            let mut pieces = Vec::new();
            for start in (0..n).step_by(size) {
                let end = (start + size).min(n);
                let sub: Vec<(&str, &[f64])> =
                    cols.iter().map(|(k, v)| (*k, &v[start..end])).collect();
                pieces.extend(batch_bits(&run_batch(p, &sub, &seeds[start..end]).unwrap()));
            }
            assert_eq!(pieces, whole, "{name}: chunk size {size}");
        }
    }
}

#[test]
fn workers_share_each_table_and_results_do_not_depend_on_them() {
    // Two workers on one replicate's band-limited noise (a run length no
    // other test uses, so the tables are new): each table is built once and
    // handed to both, and a chunk's bits do not depend on which worker
    // built its tables or on the order its blocks ran in.
    let p = disturbance(reference(), "band-limited-noise").with("run.t_end", 0.0377);
    let s = crate::scenario::Scenario::from_params(&p, 7).unwrap();
    let barrier = std::sync::Barrier::new(2);
    let (a, b) = std::thread::scope(|sc| {
        let get = || {
            barrier.wait();
            crate::kernel::table_for(&s).expect("short enough to tabulate")
        };
        let a = sc.spawn(get);
        let b = sc.spawn(get);
        (a.join().unwrap(), b.join().unwrap())
    });
    assert!(std::sync::Arc::ptr_eq(&a, &b), "the table was built twice");

    let p = p.with("run.t_end", 0.0411);
    let n = 48;
    let cmd: Vec<f64> = (0..n).map(|i| 500.0 + 50.0 * (i % 9) as f64).collect();
    let seeds: Vec<u64> = (0..n as u64).map(|i| i % 6).collect();
    let cols: Vec<(&str, &[f64])> = vec![("controller.command", &cmd)];
    let run = || batch_bits(&run_batch(&p, &cols, &seeds).unwrap());
    let together = std::thread::scope(|sc| {
        let a = sc.spawn(|| {
            barrier.wait();
            run()
        });
        let b = sc.spawn(|| {
            barrier.wait();
            run()
        });
        [a.join().unwrap(), b.join().unwrap()]
    });
    let alone = run();
    assert_eq!(together[0], alone);
    assert_eq!(together[1], alone);
}

/// The MR spring (rust/spring.rs), added after the golden file was
/// recorded: each spring on a few laws, every disturbance and contact,
/// checked lane against width 1 under every ISA variant.
const SPRINGS: [&str; 4] = [
    "mr-spring-passive",
    "mr-spring-switched-lag",
    "viscous-tuned",
    "bouc-wen-switched",
];

fn spring(p: Params, name: &str) -> Params {
    let c2 = p.nums["plant.c2"];
    let p = p
        .with("damper.k_min", 0.5 * c2)
        .with("damper.k_max", 2.0 * c2);
    match name {
        "mr-spring-passive" => p
            .with_opt("damper.model", "mr-spring")
            .with("damper.beta2", 300.0)
            .with("controller.stiffness_command", 0.4),
        "mr-spring-switched-lag" => p
            .with_opt("damper.model", "mr-spring")
            .with("damper.beta2", 300.0)
            .with("damper.tau_k", 0.003)
            .with_opt("controller.stiffness_law", "switched"),
        "viscous-tuned" => p
            .with_opt("damper.spring", "mr")
            .with_opt("controller.stiffness_law", "frequency-tuned")
            .with("controller.excitation_hz", 9.0),
        "bouc-wen-switched" => p
            .with_opt("damper.model", "bouc-wen")
            .with_opt("damper.spring", "mr")
            .with("damper.tau_k", 0.002)
            .with_opt("controller.stiffness_law", "switched"),
        _ => unreachable!("{name}"),
    }
}

#[test]
fn mr_spring_batch_equals_simulate_on_every_case_and_isa() {
    let mut cases = Vec::new();
    for s in SPRINGS {
        for l in ["passive", "skyhook-on-off", "pid-rate-delay-noise"] {
            for dist in DISTURBANCES {
                for c in CONTACTS {
                    let base = reference()
                        .with("run.t_end", 0.04)
                        .with("run.t_start_metrics", 0.005)
                        .with("plant.gravity", 0.3)
                        .with_opt("plant.contact", c);
                    let native = s.starts_with("bouc-wen");
                    let p = disturbance(law(spring(base, s), l, native), dist);
                    cases.push((format!("{l}/{s}/{dist}/{c}"), p));
                }
            }
        }
    }
    assert_eq!(cases.len(), 4 * 3 * 16);
    assert_batch_equals_simulate(&cases);
}

#[test]
fn bouc_wen_lanes_of_different_stroke_rates_equal_width_1() {
    // The z update takes each lane's own number of steps in φ (rust/damper.rs):
    // lanes of 0.1 mm to 30 mm strokes (rates ~0.01 to ~3 m/s) share blocks,
    // the slow ones held while the fast ones step on, and each lane's bits
    // are its width-1 bits under every ISA.
    let base = reference()
        .with("run.t_end", 0.05)
        .with_opt("damper.model", "bouc-wen")
        .with_opt("plant.contact", "bilateral")
        .with_opt("controller.law", "passive")
        .with("controller.command", 1.0);
    let amps: Vec<f64> = (0..20).map(|i| 1e-4 * 1.35f64.powi(i)).collect();
    let seeds = vec![0u64; amps.len()];
    let cols: Vec<(&str, &[f64])> = vec![("disturbance.amplitude", &amps)];
    let want: Vec<Vec<u64>> = amps
        .iter()
        .map(|a| {
            let r = simulate(&base.clone().with("disturbance.amplitude", *a), 0, 0).unwrap();
            assert_eq!(r.status, crate::metrics::Status::Ok, "{a}");
            result_bits(&r.metrics, r.status as u8, r.diverged_at)
        })
        .collect();
    for isa in [0, 1, 2] {
        crate::lanes::set_isa_cap(isa);
        let got = batch_bits(&run_batch(&base, &cols, &seeds).unwrap());
        assert_eq!(got, want, "isa level {isa}");
    }
    crate::lanes::set_isa_cap(u8::MAX);
}
