//! Physics checks against truths that do not come from the code under test:
//! energy with no damping, the preload argument, RK4's order, controller
//! invariants.

use crate::controller::{Controller, Measurement};
use crate::damper::Damper;
use crate::metrics::Status;
use crate::model::{Contact, Equations, Plant, State, V1, V2, Z1, Z2};
use crate::params::Params;
use crate::scenario::{simulate, Scenario};

/// The reference plant of the bench case, passive viscous damper, harmonic base.
pub fn reference() -> Params {
    Params::reference_plant()
        .with("damper.beta_min", 200.0)
        .with("damper.beta_max", 2e4)
        .with("controller.command", 2000.0)
        .with_opt("controller.law", "passive")
}

fn energy(plant: &Plant, x: &State) -> f64 {
    plant.energy(x, 0.0)
}

fn free_vibration(equations: &str) -> (f64, f64) {
    let p = reference()
        .with("run.t_end", 5.0)
        .with("run.dt", 5e-5)
        .with("plant.beta1", 0.0)
        .with("damper.beta_min", 0.0)
        .with("controller.command", 0.0)
        .with("disturbance.amplitude", 0.0)
        .with("run.initial_state.z1", 1e-3)
        .with("run.initial_state.z2", -2e-3)
        .with("run.initial_state.v2", 0.05)
        .with_opt("plant.contact", "bilateral")
        .with_opt("plant.equations", equations);
    let mut sc = Scenario::from_params(&p, 0).unwrap();
    let plant = sc.mount.plant.clone();
    let e0 = energy(&plant, &sc.x0);
    let r = sc.run(1);
    let tr = r.trace.unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..tr.t.len() {
        let mut x = State::zeros();
        x[Z1] = tr.z1[i];
        x[V1] = tr.v1[i];
        x[Z2] = tr.z2[i];
        x[V2] = tr.v2[i];
        worst = worst.max((energy(&plant, &x) - e0).abs() / e0);
    }
    (e0, worst)
}

#[test]
fn undamped_free_vibration_conserves_energy() {
    let (_, drift) = free_vibration("newton");
    // Measured: 1.1e-9.
    assert!(drift < 1e-8, "relative energy drift {drift:e}");
}

#[test]
fn as_printed_equations_are_not_conservative() {
    let (_, drift) = free_vibration("as-printed");
    assert!(drift > 1e-2, "as-printed drift only {drift:e}");
}

#[test]
fn heavy_preload_unilateral_equals_bilateral_exactly() {
    // With a huge static compression no element can lift off, so the
    // unilateral rule never switches and the runs agree to the bit.
    let base = reference().with("plant.gravity", 1e4);
    let uni = simulate(&base.clone().with_opt("plant.contact", "unilateral"), 3, 1).unwrap();
    let bil = simulate(&base.with_opt("plant.contact", "bilateral"), 3, 1).unwrap();
    assert_eq!(uni.metrics.map(f64::to_bits), bil.metrics.map(f64::to_bits));
    assert_eq!(uni.trace.unwrap().z2, bil.trace.unwrap().z2);
    assert_eq!(uni.metrics[13], 0.0, "no contact loss expected");
}

#[test]
fn contact_loss_is_detected_and_changes_the_response() {
    // 2 cm at the object's resonance throws m2 off its mount.
    let base = reference()
        .with("disturbance.amplitude", 0.02)
        .with("disturbance.freq_hz", 3.0)
        .with("run.t_end", 2.0);
    let uni = simulate(&base.clone().with_opt("plant.contact", "unilateral"), 0, 0).unwrap();
    let bil = simulate(&base.with_opt("plant.contact", "bilateral"), 0, 0).unwrap();
    assert!(
        uni.metrics[13] > 0.01,
        "contact loss fraction {}",
        uni.metrics[13]
    );
    assert_eq!(bil.metrics[13], 0.0);
    assert!((uni.metrics[0] - bil.metrics[0]).abs() > 1e-4);
}

fn final_z2(dt: f64) -> f64 {
    let p = reference()
        .with("run.dt", dt)
        .with("run.t_end", 0.4)
        .with_opt("plant.contact", "bilateral");
    let r = simulate(&p, 0, 1).unwrap();
    *r.trace.unwrap().z2.last().unwrap()
}

#[test]
fn rk4_observed_order_is_four_on_the_mount() {
    let (a, b, c) = (final_z2(8e-4), final_z2(4e-4), final_z2(2e-4));
    let order = ((a - b) / (b - c)).abs().log2();
    // Measured: 3.92.
    assert!((order - 4.0).abs() < 0.3, "observed order {order}");
}

#[test]
fn natural_frequencies_solve_the_characteristic_equation() {
    let plant = Plant::new(
        50.0,
        500.0,
        2e6,
        2e5,
        0.0,
        9.81,
        Contact::Bilateral,
        Equations::Newton,
    );
    let (lo, hi) = plant.natural_frequencies();
    for w in [lo, hi] {
        let w2 = w * w;
        let det = (2.2e6 - 50.0 * w2) * (2e5 - 500.0 * w2) - 2e5 * 2e5;
        // Measured: 5.2e-15 of the scale.
        assert!(det.abs() < 5e-14 * 2.2e6 * 2e5, "det {det}");
    }
}

#[test]
fn dt_beyond_rk4_stability_is_refused() {
    let err = Scenario::from_params(&reference().with("run.dt", 2e-2), 0).unwrap_err();
    assert_eq!(err.key(), "run.dt");
}

#[test]
fn negative_damping_diverges_cleanly() {
    let p = reference()
        .with("damper.beta_min", f64::NEG_INFINITY)
        .with("controller.command", -1e5)
        .with("run.t_end", 5.0);
    let r = simulate(&p, 0, 0).unwrap();
    assert_eq!(r.status, Status::Diverged);
    assert!(r.diverged_at > 0.0 && r.diverged_at < 5.0);
    assert!(r.metrics.iter().all(|m| m.is_nan()));
}

fn pid_params(anti_windup: &str) -> Params {
    reference()
        .with_opt("controller.law", "pid")
        .with_opt("controller.anti_windup", anti_windup)
        .with("controller.kp", 0.0)
        .with("controller.ki", 1e4)
        .with("controller.kd", 0.0)
        .with("controller.bias", 1000.0)
        // Back-calculation is stable for h·kb·ki < 2 (here 0.1 at h = 1 ms).
        .with("controller.kb", 0.01)
}

/// Steps until the command leaves the upper limit after the error flips sign.
fn recovery_steps(anti_windup: &str) -> usize {
    let p = pid_params(anti_windup);
    let damper = Damper::from_params(&p).unwrap();
    let mut c = Controller::from_params(&p, &damper, 1e-3, 0).unwrap();
    // z2 = −1 (e = +1) for 5 s saturates the command high; then z2 = +1.
    let down = Measurement {
        z2: -1.0,
        ..Default::default()
    };
    let up = Measurement {
        z2: 1.0,
        ..Default::default()
    };
    for k in 0..5000 {
        let cmd = c.update(k, &down);
        assert!((200.0..=2e4).contains(&cmd));
    }
    assert_eq!(c.command(), 2e4, "not saturated");
    for k in 0..100_000 {
        let cmd = c.update(5000 + k, &up);
        assert!((200.0..=2e4).contains(&cmd));
        if cmd < 2e4 {
            return k;
        }
    }
    usize::MAX
}

#[test]
fn unstable_back_calculation_is_refused() {
    // h·kb·ki = 1e-4 · 3 · 1e4 = 3 ≥ 2.
    let p = pid_params("back-calculation").with("controller.kb", 3.0);
    let err = Scenario::from_params(&p, 0).unwrap_err();
    assert_eq!(err.key(), "controller.kb");
    assert!(Scenario::from_params(&pid_params("clamping").with("controller.kb", 3.0), 0).is_ok());
}

#[test]
fn anti_windup_none_recovers_later_than_clamping() {
    let clamping = recovery_steps("clamping");
    let back = recovery_steps("back-calculation");
    let none = recovery_steps("none");
    assert!(clamping < 5, "clamping took {clamping} steps");
    assert!(
        none > 10 * clamping.max(1),
        "none {none} vs clamping {clamping}"
    );
    assert!(back < none, "back-calculation {back} vs none {none}");
}

#[test]
fn pid_command_stays_in_range_in_closed_loop() {
    let p = pid_params("clamping")
        .with("controller.kp", 5e7)
        .with("controller.kd", 1e6)
        .with("disturbance.amplitude", 5e-3)
        .with("disturbance.freq_hz", 3.0);
    let r = simulate(&p, 0, 1).unwrap();
    let tr = r.trace.unwrap();
    assert!(tr.cmd.iter().all(|c| (200.0..=2e4).contains(c)));
    assert!(r.metrics[12] > 0.0, "expected some saturation");
}

#[test]
fn zero_order_hold_holds_between_samples() {
    let p = pid_params("clamping")
        .with("controller.kp", 1e6)
        .with("controller.rate_hz", 1000.0);
    let r = simulate(&p, 0, 1).unwrap();
    let tr = r.trace.unwrap();
    // dt = 1e-4, 1 kHz: the command changes only on every 10th step.
    for k in 1..tr.cmd.len() {
        if k % 10 != 0 {
            assert_eq!(tr.cmd[k], tr.cmd[k - 1], "changed at step {k}");
        }
    }
}

#[test]
fn measurement_delay_shifts_the_command() {
    let base = pid_params("clamping").with("controller.kp", 1e6);
    let r0 = simulate(&base, 0, 1).unwrap().trace.unwrap();
    let r1 = simulate(&base.clone().with("controller.delay", 1e-3), 0, 1)
        .unwrap()
        .trace
        .unwrap();
    // Before the delayed measurement arrives the delayed loop sees z2(0) = 0.
    assert!(r1.cmd[..10].iter().all(|&c| c == 1000.0));
    assert_ne!(r0.cmd[5], r1.cmd[5]);
}

#[test]
fn sensor_noise_is_keyed_by_seed() {
    let p = pid_params("clamping")
        .with("controller.kp", 1e6)
        .with("controller.sensor_noise_rms", 1e-5);
    let a = simulate(&p, 7, 0).unwrap().metrics;
    let b = simulate(&p, 7, 0).unwrap().metrics;
    let c = simulate(&p, 8, 0).unwrap().metrics;
    assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    assert_ne!(a[1], c[1]);
}

#[test]
fn bad_user_input_is_an_error_not_a_panic() {
    for (key, value) in [
        ("plant.m1", -1.0),
        ("plant.c2", 0.0),
        ("run.dt", f64::NAN),
        ("run.dt", 2.0),
        ("damper.beta_min", 3e4),
        ("controller.rate_hz", 1e6),
        ("controller.delay", 1e3),
    ] {
        let p = reference()
            .with(key, value)
            .with_opt("controller.law", "pid");
        let err = Scenario::from_params(&p, 0).unwrap_err();
        assert!(
            err.key() == key || key == "run.dt" || key == "controller.rate_hz",
            "{key}: {err}"
        );
    }
}
