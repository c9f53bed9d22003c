//! `metrics.columns`: a run that computes only some metric columns gives
//! those columns the full run's bits — width 1 and lanes, every ISA variant
//! — and NaN for the others; the key's rules are config errors. (The ISA
//! variants take turns: each (case, subset) pair is checked in one
//! variant, each subset in every variant over the cases. That every
//! variant gives every case's bits with every column is lane_matrix_tests'.)

use crate::batch::run_batch;
use crate::error::Error;
use crate::lane_matrix_tests::{batch_bits, batch_case, cases, force, force_cases, simulate_case};
use crate::metrics::{columns_of, MetricConfig, Needs, METRIC_NAMES, N_METRICS, STANDARDS_METRICS};
use crate::params::Params;
use crate::physics_tests::reference;

/// The C reference's work (benches/README.md: the bench case).
const REFERENCE_WORK: &[&str] = &["z2_peak", "z2_rms", "z2_abs_integral"];

/// The baseline's metric columns: the first 14 (commit 04a7ed2's
/// METRIC_NAMES; issue 12 appended the others).
const BASELINE_COLUMNS: usize = 14;

/// Column sets that split every group of sums, filters and derived metrics
/// from the others.
fn subsets() -> Vec<&'static [&'static str]> {
    vec![
        REFERENCE_WORK,
        &METRIC_NAMES[..BASELINE_COLUMNS],
        &["transmissibility"],
        &["stroke2_peak", "cmd_mean"],
        &["a2_peak", "saturation_fraction", "contact_loss_fraction"],
        &["energy_dissipated", "v2_rms"],
        &["f1_peak", "force_transmissibility"],
        &["transmissibility_db"],
        &["mtvv"],
        &["a2_wd_rms", "iso10816_zone"],
        &["crest_factor", "vdv"],
        &["v2_rms_iso10816", "f1_rms", "a2_wk_rms"],
        // Out of table order: the output order is METRIC_NAMES' still.
        &["mtvv", "z2_rms", "a2_wd_rms", "force_transmissibility"],
    ]
}

fn with_columns(p: &Params, names: &[&str]) -> Params {
    p.clone().with_opt("metrics.columns", &names.join(","))
}

fn standards_off(p: &Params) -> bool {
    p.opt("metrics.standards") == Some("off")
}

/// The ISA cap (lanes::set_isa_cap) of check number `turn`: portable,
/// AVX2, the best (AVX-512 where the CPU has it), in turn.
fn isa_of_turn(turn: usize) -> u8 {
    (turn % 3) as u8
}

/// The subset's rows: the selected columns bit for bit the full rows',
/// the others NaN; and the lane rows of ISA cap `isa` equal them.
fn check_subset(name: &str, p: &Params, full: &[Vec<u64>], names: &[&str], isa: u8) {
    let q = with_columns(p, names);
    let set = columns_of(names);
    let rows = simulate_case(&q);
    for (row, want) in rows.iter().zip(full) {
        for j in 0..N_METRICS {
            let v = f64::from_bits(row[j]);
            if set & 1 << j != 0 {
                assert_eq!(
                    row[j], want[j],
                    "{name} {names:?}: {} differs from the full run's",
                    METRIC_NAMES[j]
                );
            } else {
                assert!(v.is_nan(), "{name} {names:?}: {} = {v}", METRIC_NAMES[j]);
            }
        }
        // Status and divergence time.
        assert_eq!(row[N_METRICS..], want[N_METRICS..], "{name} {names:?}");
    }
    crate::lanes::set_isa_cap(isa);
    let got = batch_bits(&batch_case(&q, true));
    crate::lanes::set_isa_cap(u8::MAX);
    assert_eq!(got, rows, "{name} {names:?}, isa level {isa}");
}

fn check_cases(cases: &[(String, Params)], subsets: &[&[&str]]) {
    // Every (subset, ISA) pair is checked, on several cases.
    assert!(cases.len() >= 6, "{}", cases.len());
    for (c, (name, p)) in cases.iter().enumerate() {
        let full = simulate_case(p);
        for (s, names) in subsets.iter().enumerate() {
            let needs_standards = names.iter().any(|n| STANDARDS_METRICS.contains(n));
            if standards_off(p) && needs_standards {
                continue;
            }
            check_subset(name, p, &full, names, isa_of_turn(c + s));
        }
    }
}

#[test]
fn selected_columns_equal_the_full_runs_bits_on_the_force_cases_and_every_isa() {
    // Every damper, both contacts, three forces, the standards on, off and
    // in the other band.
    let cases: Vec<_> = force_cases()
        .into_iter()
        .filter(|(n, _)| n.contains("/harmonic/") || n.contains("/bilateral/"))
        .collect();
    assert!(cases.len() >= 48, "{}", cases.len());
    check_cases(&cases, &subsets());
}

#[test]
fn selected_columns_equal_the_full_runs_bits_on_the_law_matrix() {
    // Every law, damper and disturbance family, a sample of the matrix.
    let cases: Vec<_> = cases().into_iter().step_by(5).collect();
    check_cases(&cases, &subsets()[..6]);
}

#[test]
fn every_single_column_equals_the_full_runs_bits_over_a_long_window() {
    // Over 1 s of window: the MTVV and the transmissibility are numbers.
    let p = force(reference(), "harmonic")
        .with("run.t_end", 1.2)
        .with("run.t_start_metrics", 0.15)
        .with_opt("controller.law", "skyhook")
        .with("controller.c_sky", 8e3);
    let full = simulate_case(&p);
    for row in &full {
        assert!(row[..N_METRICS]
            .iter()
            .all(|b| f64::from_bits(*b).is_finite()));
    }
    for (j, name) in METRIC_NAMES.iter().enumerate() {
        check_subset("long", &p, &full, &[name], isa_of_turn(j));
    }
    for isa in 0..3 {
        check_subset("long", &p, &full, subsets()[1], isa);
    }
}

#[test]
fn run_batch_of_a_subset_equals_the_full_batch_on_its_columns() {
    let p = reference()
        .with_opt("controller.law", "skyhook")
        .with("controller.c_sky", 8e3)
        .with("run.t_end", 0.1);
    let kp: Vec<f64> = (0..40).map(|i| 4e3 + 200.0 * i as f64).collect();
    let seeds: Vec<u64> = (0..40).map(|i| i % 3).collect();
    let cols = [("controller.c_sky", kp.as_slice())];
    let full = run_batch(&p, &cols, &seeds).unwrap();
    let sub = run_batch(&with_columns(&p, REFERENCE_WORK), &cols, &seeds).unwrap();
    for (j, name) in METRIC_NAMES.iter().enumerate() {
        let (a, b) = (&full.metrics[j], &sub.metrics[j]);
        if REFERENCE_WORK.contains(name) {
            let bits = |c: &[f64]| c.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a), bits(b), "{name}");
        } else {
            assert!(b.iter().all(|x| x.is_nan()), "{name}");
        }
    }
}

fn config_error(p: &Params) -> (String, String) {
    match MetricConfig::from_params(p) {
        Err(Error::Config { key, rule }) => (key, rule),
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn the_keys_rules_are_config_errors_naming_it() {
    let p = reference();
    let (key, rule) = config_error(&p.clone().with_opt("metrics.columns", "z2_rms,z2_rmss"));
    assert_eq!(key, "metrics.columns");
    assert!(rule.starts_with("unknown name \"z2_rmss\""), "{rule}");
    let (key, rule) = config_error(&p.clone().with_opt("metrics.columns", ""));
    assert_eq!(key, "metrics.columns");
    assert_eq!(rule, "must be a non-empty list of names, got []");
    let (_, rule) = config_error(&p.clone().with_opt("metrics.columns", "z2_rms,vdv,z2_rms"));
    assert_eq!(rule, "must not list \"z2_rms\" twice");
    let off = p.clone().with_opt("metrics.standards", "off");
    let (key, rule) = config_error(&off.clone().with_opt("metrics.columns", "z2_rms,mtvv"));
    assert_eq!(key, "metrics.columns");
    assert!(
        rule.contains("mtvv") && rule.contains("metrics.standards"),
        "{rule}"
    );
    // The force's metrics need no filter: fine with the standards off.
    let ok = off.with_opt("metrics.columns", "f1_rms,force_transmissibility");
    let m = MetricConfig::from_params(&ok).unwrap();
    assert_eq!(m.columns, columns_of(&["f1_rms", "force_transmissibility"]));
    // A scenario refuses the same (what `_core.check` runs).
    let bad = p.with_opt("metrics.columns", "z2_rms,z2_rms");
    assert!(crate::Scenario::from_params(&bad, 0).is_err());
}

#[test]
fn needs_follow_the_derived_metrics() {
    let n = Needs::of(columns_of(REFERENCE_WORK), true);
    assert_eq!(
        n,
        Needs {
            z2: true,
            ..Needs::default()
        }
    );
    let n = Needs::of(columns_of(&["transmissibility"]), true);
    assert!(n.z2 && n.stroke && !n.motion && !n.power && !n.filters());
    let n = Needs::of(columns_of(&["crest_factor"]), true);
    assert!(n.wk && !n.mtvv && !n.wd && !n.v_band && !n.f1);
    let n = Needs::of(columns_of(&["transmissibility_db"]), true);
    assert!(n.demod && !n.f1 && !n.filters());
    // The standards off: their metrics need nothing (NaN, as before).
    let n = Needs::of(crate::metrics::ALL_COLUMNS, false);
    assert!(n.all_sums() && n.f1 && n.demod && !n.filters());
}
