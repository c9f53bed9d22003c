//! The core against truths written here, not taken from the code under test:
//! the linear model's steady-state response solved by hand, the PID
//! difference equation stepped by hand from a recorded trace, free fall
//! after lift-off, and every metric recomputed from its definition on a
//! recorded trace. Only stable entry points are used (`Params`,
//! `Scenario::from_params`, `simulate`, the trace, `batch::run_batch`), so
//! these survive rewrites of the evaluation code behind them.
//!
//! Each tolerance sits beside the error it measured (at most 10× it), so a
//! regression of 10× fails.

use crate::batch::run_batch;
use crate::metrics::{Status, METRIC_NAMES, N_METRICS, STANDARDS_METRICS};
use crate::params::Params;
use crate::scenario::{simulate, SimResult, Trace};

const M1: f64 = 50.0;
const M2: f64 = 500.0;
const C1: f64 = 2e6;
const C2: f64 = 2e5;
const B1: f64 = 2e3;
const G: f64 = 9.81;
const BETA_MIN: f64 = 200.0;
const BETA_MAX: f64 = 2e4;

/// The reference plant (values above, restated so the truths below do not
/// read them back from the core) with a viscous damper in [200, 2e4] N·s/m.
fn plant() -> Params {
    Params::reference_plant()
        .with("plant.m1", M1)
        .with("plant.m2", M2)
        .with("plant.c1", C1)
        .with("plant.c2", C2)
        .with("plant.beta1", B1)
        .with("plant.gravity", G)
        .with("damper.beta_min", BETA_MIN)
        .with("damper.beta_max", BETA_MAX)
}

fn metric(values: &[f64; N_METRICS], name: &str) -> f64 {
    values[METRIC_NAMES.iter().position(|n| *n == name).unwrap()]
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

/// Complex numbers as (re, im): just enough for a 2×2 solve.
#[derive(Clone, Copy, Debug)]
struct Cx(f64, f64);

impl Cx {
    fn add(self, o: Cx) -> Cx {
        Cx(self.0 + o.0, self.1 + o.1)
    }
    fn sub(self, o: Cx) -> Cx {
        Cx(self.0 - o.0, self.1 - o.1)
    }
    fn mul(self, o: Cx) -> Cx {
        Cx(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    fn div(self, o: Cx) -> Cx {
        let d = o.0 * o.0 + o.1 * o.1;
        Cx(
            (self.0 * o.0 + self.1 * o.1) / d,
            (self.1 * o.0 - self.0 * o.1) / d,
        )
    }
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
}

/// Complex amplitudes (Z1, Z2) of the bilateral linear mount under the base
/// motion z0 = A·sin(ωt) = Im(A·e^{jωt}): from m1·z̈1 = f2 − f1, m2·z̈2 = −f2,
/// f1 = β1·ṡ1 + C1·s1, f2 = β2·ṡ2 + C2·s2, by Cramer's rule.
fn steady_state(omega: f64, amplitude: f64, beta2: f64) -> (Cx, Cx) {
    let jw = Cx(0.0, omega);
    let k1 = Cx(C1, 0.0).add(jw.mul(Cx(B1, 0.0)));
    let k2 = Cx(C2, 0.0).add(jw.mul(Cx(beta2, 0.0)));
    let w2 = omega * omega;
    let a11 = Cx(-w2 * M1, 0.0).add(k1).add(k2);
    let a12 = Cx(0.0, 0.0).sub(k2);
    let a22 = Cx(-w2 * M2, 0.0).add(k2);
    let rhs1 = k1.mul(Cx(amplitude, 0.0));
    let det = a11.mul(a22).sub(a12.mul(a12));
    let z1 = rhs1.mul(a22).div(det);
    let z2 = Cx(0.0, 0.0).sub(a12.mul(rhs1)).div(det);
    (z1, z2)
}

/// Im(Z·e^{jωt}) and its time derivative.
fn phasor_at(z: Cx, omega: f64, t: f64) -> (f64, f64) {
    let (s, c) = (omega * t).sin_cos();
    (z.0 * s + z.1 * c, omega * (z.0 * c - z.1 * s))
}

fn run(p: &Params, seed: u64) -> (SimResult, Trace) {
    let mut r = simulate(p, seed, 1).unwrap();
    assert_eq!(r.status, Status::Ok);
    let tr = r.trace.take().unwrap();
    (r, tr)
}

#[test]
fn bilateral_response_is_the_analytic_steady_state() {
    // Started on the steady state, the linear mount stays on it: the whole
    // trace and the transmissibility metric (over 4 whole periods) are
    // compared with the hand-solved complex amplitudes. β1 and β2 both
    // enter the truth, so a sign or factor slip in either shows.
    let (f_hz, amplitude, beta2) = (3.2, 1e-3, 2000.0);
    let omega = std::f64::consts::TAU * f_hz;
    let (z1, z2) = steady_state(omega, amplitude, beta2);
    let (z1_0, v1_0) = phasor_at(z1, omega, 0.0);
    let (z2_0, v2_0) = phasor_at(z2, omega, 0.0);
    let p = plant()
        .with_opt("plant.contact", "bilateral")
        .with_opt("controller.law", "passive")
        .with("controller.command", beta2)
        .with("disturbance.amplitude", amplitude)
        .with("disturbance.freq_hz", f_hz)
        .with("run.t_end", 1.25)
        .with("run.initial_state.z1", z1_0)
        .with("run.initial_state.v1", v1_0)
        .with("run.initial_state.z2", z2_0)
        .with("run.initial_state.v2", v2_0);
    let (r, tr) = run(&p, 0);
    let mut worst: f64 = 0.0;
    for i in 0..tr.t.len() {
        let (want2, _) = phasor_at(z2, omega, tr.t[i]);
        let (want1, _) = phasor_at(z1, omega, tr.t[i]);
        worst = worst
            .max((tr.z2[i] - want2).abs() / z2.abs())
            .max((tr.z1[i] - want1).abs() / z1.abs());
    }
    // Measured: 1.8e-11 of the amplitude (RK4 at ω·dt = 2e-3).
    assert!(worst < 1e-10, "trace off the steady state by {worst:e}");
    let t = metric(&r.metrics, "transmissibility");
    let want = z2.abs() / amplitude;
    // Measured: 6.2e-14 relative.
    assert!(
        rel(t, want) < 5e-13,
        "transmissibility {t} vs {want}: {:e}",
        rel(t, want)
    );
    // The point lies near the resonance peak (|H| = 4.80), far from 1.
    assert!(want > 3.0, "{want}");
}

/// The PID of README §Config stepped by hand from the recorded measurement:
/// e = −y, I⁺ = I + h·e, D = N·(e − F), F⁺ = F + h·N·(e − F),
/// u = bias + Kp·e + Ki·I⁺ + Kd·D, cmd = clamp(u), and the anti-windup's
/// integrator update. Returns the commands.
/// Also returns how many samples were above / below the range with the
/// error pulling the output back in (where clamping must integrate).
fn pid_by_hand(
    y: &[f64],
    h: f64,
    kp: f64,
    ki: f64,
    kd: f64,
    bias: f64,
    anti_windup: &str,
) -> (Vec<f64>, [usize; 2]) {
    let (n, kb) = (100.0, 1e-3);
    let (mut integral, mut filter) = (0.0, 0.0);
    let mut out = Vec::with_capacity(y.len());
    let mut unwinding = [0, 0];
    for &yk in y {
        let e = -yk;
        let next_integral = integral + h * e;
        let derivative = n * (e - filter);
        filter += h * n * (e - filter);
        let raw = bias + kp * e + ki * next_integral + kd * derivative;
        let cmd = raw.clamp(BETA_MIN, BETA_MAX);
        unwinding[0] += (raw > BETA_MAX && ki * e < 0.0) as usize;
        unwinding[1] += (raw < BETA_MIN && ki * e > 0.0) as usize;
        integral = match anti_windup {
            // Hold the integrator while saturated and the error pushes further out.
            "clamping" if (raw > BETA_MAX && ki * e > 0.0) || (raw < BETA_MIN && ki * e < 0.0) => {
                integral
            }
            "back-calculation" => next_integral + h * kb * (cmd - raw),
            _ => next_integral,
        };
        out.push(cmd);
    }
    (out, unwinding)
}

#[test]
fn pid_command_is_the_difference_equation_stepped_by_hand() {
    // Gains large enough to saturate at both ends, so the clamp and each
    // anti-windup rule are exercised; every step is a sample (h = dt). The
    // derivative-heavy set is often saturated by its derivative kick while
    // the error already pulls back, where clamping must integrate again.
    for (kp, ki, kd, bias, measure) in [
        (3e7, 1e7, 2e4, 1000.0, "z2"),
        (3e7, 1e7, 2e4, 1000.0, "z2-z0"),
        (3e7, 1e7, 2e4, 1000.0, "v2"),
        (0.0, 1e7, 5e5, 1e4, "z2"),
    ] {
        for anti_windup in ["clamping", "back-calculation", "none"] {
            let p = plant()
                .with_opt("controller.law", "pid")
                .with_opt("controller.measure", measure)
                .with_opt("controller.anti_windup", anti_windup)
                .with("controller.kp", kp)
                .with("controller.ki", ki)
                .with("controller.kd", kd)
                .with("controller.n", 100.0)
                .with("controller.kb", 1e-3)
                .with("controller.bias", bias)
                .with("disturbance.freq_hz", 3.0)
                .with("run.t_end", 0.5);
            let (_, tr) = run(&p, 0);
            let y: Vec<f64> = match measure {
                "z2" => tr.z2.clone(),
                "z2-z0" => tr.z2.iter().zip(&tr.z0).map(|(a, b)| a - b).collect(),
                _ => tr.v2.clone(),
            };
            let (want, unwinding) = pid_by_hand(&y, 1e-4, kp, ki, kd, bias, anti_windup);
            for (k, (&got, &w)) in tr.cmd.iter().zip(&want).enumerate() {
                // Measured: at most 1.4e-14 of the range (rounding of the
                // fused multiply-adds), 0 on most steps.
                let d = (got - w).abs() / BETA_MAX;
                assert!(d < 1e-13, "{measure}/{anti_windup} step {k}: {got} vs {w}");
            }
            let lo = tr.cmd.iter().filter(|&&c| c == BETA_MIN).count();
            let hi = tr.cmd.iter().filter(|&&c| c == BETA_MAX).count();
            let inside = tr.cmd.len() - lo - hi;
            assert!(
                lo > 0 && hi > 0 && inside > 100,
                "{measure}/{anti_windup}: {lo} {hi} {inside}"
            );
            if kp == 0.0 {
                assert!(
                    unwinding[0] > 50 && unwinding[1] > 50,
                    "{anti_windup}: {unwinding:?} un-winding samples"
                );
            }
        }
    }
}

#[test]
fn pid_on_acceleration_reads_newtons_law_under_the_held_command() {
    // measure = "a2": the controller sees a2 = −(C2·s2 + β2·ṡ2)/m2 evaluated
    // with the command held from the previous sample (bilateral: no lift-off).
    let (kp, bias) = (3e2, 1000.0);
    let p = plant()
        .with_opt("plant.contact", "bilateral")
        .with_opt("controller.law", "pid")
        .with_opt("controller.measure", "a2")
        .with("controller.kp", kp)
        .with("controller.bias", bias)
        .with("disturbance.amplitude", 5e-3)
        .with("disturbance.freq_hz", 30.0)
        .with("run.t_end", 0.2);
    let (_, tr) = run(&p, 0);
    let mut held = 0.0; // the controller's command before its first sample
    let mut lo_hi = (0, 0);
    for k in 0..tr.t.len() {
        let s2 = tr.z2[k] - tr.z1[k];
        let r2 = tr.v2[k] - tr.v1[k];
        let a2 = -(C2 * s2 + held * r2) / M2;
        let want = (bias - kp * a2).clamp(BETA_MIN, BETA_MAX);
        // Measured: at most 1.0e-15 relative.
        assert!(
            rel(tr.cmd[k], want) < 1e-14,
            "step {k}: {} vs {want}",
            tr.cmd[k]
        );
        // The trace's a2 is Newton's law under the new command. Measured:
        // at most 1.4e-14 m/s² (|a2| up to 0.2 m/s²).
        let a2_now = -(C2 * s2 + tr.cmd[k] * r2) / M2;
        assert!((tr.a2[k] - a2_now).abs() < 1e-13, "a2 at {k}");
        lo_hi.0 += (tr.cmd[k] == BETA_MIN) as usize;
        lo_hi.1 += (tr.cmd[k] > BETA_MIN && tr.cmd[k] < BETA_MAX) as usize;
        held = tr.cmd[k];
    }
    assert!(
        lo_hi.1 > 100,
        "the command must move inside its range: {lo_hi:?}"
    );
}

#[test]
fn lifted_off_object_falls_freely() {
    // 2 cm at 3 Hz throws m2 off its mount every cycle. While element 2 is
    // extended past its preload δ2 = m2·g/C2 it carries nothing dynamic:
    // z̈2 = −g, the damper force is 0 and f2 is the static C2·δ2 = m2·g.
    let p = plant()
        .with_opt("controller.law", "passive")
        .with("controller.command", 2000.0)
        .with("disturbance.amplitude", 0.02)
        .with("disturbance.freq_hz", 3.0)
        .with("run.t_end", 2.0);
    let (_, tr) = run(&p, 0);
    let dt = 1e-4;
    let delta2 = M2 * G / C2;
    let lifted: Vec<bool> = (0..tr.t.len())
        .map(|k| tr.z2[k] - tr.z1[k] > delta2)
        .collect();
    let mut points = 0;
    let mut steps = 0;
    for k in 0..tr.t.len() {
        if !lifted[k] {
            continue;
        }
        points += 1;
        // Measured: exactly −g and m2·g (0 error).
        assert!(
            rel(tr.a2[k], -G) < 1e-15,
            "a2 {} at t = {}",
            tr.a2[k],
            tr.t[k]
        );
        assert_eq!(tr.damper_force[k], 0.0);
        assert!(rel(tr.f2[k], M2 * G) < 1e-15, "f2 {}", tr.f2[k]);
        // A whole step in flight (with a step of margin each side, so no RK4
        // stage touches the mount): RK4 integrates constant acceleration
        // exactly, v⁺ = v − g·dt and z⁺ = z + v·dt − g·dt²/2.
        if k >= 1 && k + 2 < tr.t.len() && lifted[k - 1] && lifted[k + 1] && lifted[k + 2] {
            steps += 1;
            let dv = tr.v2[k + 1] - tr.v2[k];
            let dz = tr.z2[k + 1] - tr.z2[k];
            // Measured: at most 1.0e-16 m/s and 6.9e-18 m (rounding of v, z).
            assert!((dv + G * dt).abs() < 1e-15, "dv {dv} at t = {}", tr.t[k]);
            let want = tr.v2[k] * dt - 0.5 * G * dt * dt;
            assert!(
                (dz - want).abs() < 5e-17,
                "dz {dz} vs {want} at t = {}",
                tr.t[k]
            );
        }
    }
    assert!(
        points > 1000 && steps > 1000,
        "{points} lifted points, {steps} flight steps"
    );
}

/// Every metric of README §Metrics recomputed from its definition on the
/// recorded trace: the points t_k = k·dt with t_k ≥ t_start_metrics (k ≥ 1).
fn metrics_from_trace(
    tr: &Trace,
    dt: f64,
    t_start: f64,
    lag_free_beta: bool,
) -> Vec<(&'static str, f64)> {
    let first = ((t_start / dt) - 1e-9).ceil().max(1.0) as usize;
    let idx: Vec<usize> = (first..tr.t.len()).collect();
    let n = idx.len() as f64;
    let (delta1, delta2) = ((M1 + M2) * G / C1, M2 * G / C2);
    let mean = |f: &dyn Fn(usize) -> f64| idx.iter().map(|&k| f(k)).sum::<f64>() / n;
    let max = |f: &dyn Fn(usize) -> f64| idx.iter().map(|&k| f(k)).fold(0.0, f64::max);
    let z2_rms = mean(&|k| tr.z2[k] * tr.z2[k]).sqrt();
    let z0_rms = mean(&|k| tr.z0[k] * tr.z0[k]).sqrt();
    // Element 1's force into the foundation; C1·δ1 while lifted off.
    let f1 = |k: usize| {
        let s1 = tr.z1[k] - tr.z0[k];
        if s1 > delta1 {
            C1 * delta1
        } else {
            C1 * s1 + B1 * (tr.v1[k] - tr.v0[k])
        }
    };
    // Dissipated by the damper: the viscous force β2·ṡ2 times ṡ2 while in
    // contact (from the β2 and velocity columns, not the force column).
    let energy: f64 = idx
        .iter()
        .map(|&k| {
            let r2 = tr.v2[k] - tr.v1[k];
            let contact = tr.z2[k] - tr.z1[k] <= delta2;
            let beta = if lag_free_beta {
                tr.cmd[k]
            } else {
                tr.beta2[k]
            };
            if contact {
                beta * r2 * r2
            } else {
                0.0
            }
        })
        .sum::<f64>()
        * dt;
    vec![
        ("z2_peak", max(&|k| tr.z2[k].abs())),
        ("z2_rms", z2_rms),
        (
            "z2_abs_integral",
            idx.iter().map(|&k| tr.z2[k].abs()).sum::<f64>() * dt,
        ),
        ("v2_rms", mean(&|k| tr.v2[k] * tr.v2[k]).sqrt()),
        ("a2_rms", mean(&|k| tr.a2[k] * tr.a2[k]).sqrt()),
        ("a2_peak", max(&|k| tr.a2[k].abs())),
        ("stroke2_peak", max(&|k| (tr.z2[k] - tr.z1[k]).abs())),
        ("z0_rms", z0_rms),
        ("transmissibility", z2_rms / z0_rms),
        ("f2_peak", max(&|k| tr.f2[k].abs())),
        ("energy_dissipated", energy),
        ("cmd_mean", mean(&|k| tr.cmd[k])),
        (
            "saturation_fraction",
            mean(&|k| (tr.cmd[k] <= BETA_MIN || tr.cmd[k] >= BETA_MAX) as u8 as f64),
        ),
        (
            "contact_loss_fraction",
            mean(&|k| {
                let lifted1 = tr.z1[k] - tr.z0[k] > delta1;
                let lifted2 = tr.z2[k] - tr.z1[k] > delta2;
                (lifted1 || lifted2) as u8 as f64
            }),
        ),
        ("f1_rms", mean(&|k| f1(k) * f1(k)).sqrt()),
        ("f1_peak", max(&|k| f1(k).abs())),
    ]
}

/// The metrics of the standards' filters and the force's demodulation:
/// recomputed from the trace in tests/test_physics.py (scipy's filters) and
/// against outside truth in rust/force_tests.rs and rust/weighting.rs.
fn filtered_metrics() -> Vec<&'static str> {
    let demodulated = ["force_transmissibility", "transmissibility_db"];
    demodulated.into_iter().chain(STANDARDS_METRICS).collect()
}

fn check_metrics(r: &SimResult, tr: &Trace, t_start: f64, lag_free_beta: bool, tag: &str) {
    let want = metrics_from_trace(tr, 1e-4, t_start, lag_free_beta);
    assert_eq!(
        want.len() + filtered_metrics().len(),
        N_METRICS,
        "every metric is recomputed"
    );
    for (name, w) in want {
        let got = metric(&r.metrics, name);
        // Measured: at most 2.2e-16 relative (the rms square roots; fma).
        assert!(
            rel(got, w) < 2e-15 || got == w,
            "{tag}: {name} = {got} vs {w} from the trace ({:e})",
            rel(got, w)
        );
    }
}

/// A PID run on the reference plant that saturates at both ends of the
/// range and loses contact: the base case of the metric truths.
fn saturating_lift_off() -> Params {
    plant()
        .with_opt("controller.law", "pid")
        .with("controller.kp", 1e6)
        .with("controller.kd", 1e4)
        .with("controller.bias", 1000.0)
        .with("disturbance.amplitude", 0.02)
        .with("disturbance.freq_hz", 3.0)
        .with("run.t_end", 1.5)
        .with("run.t_start_metrics", 0.3)
}

#[test]
fn every_metric_is_its_definition_on_the_recorded_trace() {
    let p = saturating_lift_off();
    let (r, tr) = run(&p, 0);
    // The case must exercise every branch the definitions have.
    let window = &tr.cmd[3000..];
    assert!(
        window.iter().any(|&c| c == BETA_MIN),
        "never at the lower limit"
    );
    assert!(
        window.iter().any(|&c| c == BETA_MAX),
        "never at the upper limit"
    );
    assert!(
        window.iter().any(|&c| c > BETA_MIN && c < BETA_MAX),
        "never inside"
    );
    let sat = metric(&r.metrics, "saturation_fraction");
    let loss = metric(&r.metrics, "contact_loss_fraction");
    assert!(sat > 0.05 && sat < 0.95, "saturation fraction {sat}");
    assert!(loss > 0.05 && loss < 0.95, "contact loss fraction {loss}");
    check_metrics(&r, &tr, 0.3, true, "pid");
    // The lane kernel (run_batch) reports the same numbers, bit for bit.
    let kp = [1e6, 1e6, 3e5];
    let out = run_batch(&p, &[("controller.kp", &kp)], &[0, 0, 0]).unwrap();
    for (j, column) in out.metrics.iter().enumerate() {
        assert_eq!(
            column[0].to_bits(),
            r.metrics[j].to_bits(),
            "{}",
            METRIC_NAMES[j]
        );
        assert_eq!(
            column[1].to_bits(),
            r.metrics[j].to_bits(),
            "{}",
            METRIC_NAMES[j]
        );
    }
}

#[test]
fn metrics_of_a_lagged_damper_and_of_element_1_lifting_off() {
    // A 10 ms coil lag (β2 follows the command: the energy uses the lagged
    // β2 column) and a light, soft pad that element 1 lifts off.
    let lagged = saturating_lift_off().with("damper.tau", 0.01);
    let (r, tr) = run(&lagged, 0);
    check_metrics(&r, &tr, 0.3, false, "tau");
    assert!(tr.beta2.iter().zip(&tr.cmd).any(|(b, c)| b != c), "no lag");
    let light = plant()
        .with_opt("controller.law", "passive")
        .with("plant.m2", 5.0)
        .with("controller.command", 200.0)
        .with("disturbance.amplitude", 0.01)
        .with("disturbance.freq_hz", 25.0)
        .with("run.t_end", 0.5);
    let mut r = simulate(&light, 0, 1).unwrap();
    assert_eq!(r.status, Status::Ok);
    let tr = r.trace.take().unwrap();
    // check_metrics takes the reference masses; recompute with m2 = 5 here.
    let delta1 = (M1 + 5.0) * G / C1;
    let lifted1 = (1..tr.t.len())
        .filter(|&k| tr.z1[k] - tr.z0[k] > delta1)
        .count();
    let loss = metric(&r.metrics, "contact_loss_fraction");
    let delta2 = 5.0 * G / C2;
    let any = (1..tr.t.len())
        .filter(|&k| tr.z1[k] - tr.z0[k] > delta1 || tr.z2[k] - tr.z1[k] > delta2)
        .count();
    assert!(lifted1 > 0, "element 1 never lifts off");
    assert_eq!(loss, any as f64 / (tr.t.len() - 1) as f64);
}

#[test]
fn damper_energy_closes_the_mechanical_energy_balance() {
    // Bilateral, passive: dE/dt = −f_d·ṡ2 − β1·ṡ1² − f1·v0 with E the kinetic
    // plus elastic energy. The damper's dissipation follows from the other
    // terms integrated over the trace (trapezoid rule), independent of how
    // the core sums it.
    let beta2 = 3000.0;
    let p = plant()
        .with_opt("plant.contact", "bilateral")
        .with_opt("controller.law", "passive")
        .with("controller.command", beta2)
        .with("disturbance.amplitude", 2e-3)
        .with("disturbance.freq_hz", 4.0)
        .with("run.t_end", 1.0)
        .with("run.t_start_metrics", 0.2);
    let (r, tr) = run(&p, 0);
    let dt = 1e-4;
    let first = 2000;
    let last = tr.t.len() - 1;
    let energy = |k: usize| {
        let s1 = tr.z1[k] - tr.z0[k];
        let s2 = tr.z2[k] - tr.z1[k];
        0.5 * (M1 * tr.v1[k] * tr.v1[k] + M2 * tr.v2[k] * tr.v2[k] + C1 * s1 * s1 + C2 * s2 * s2)
    };
    let other = |k: usize| {
        let r1 = tr.v1[k] - tr.v0[k];
        let f1 = B1 * r1 + C1 * (tr.z1[k] - tr.z0[k]);
        B1 * r1 * r1 + f1 * tr.v0[k]
    };
    let damper = |k: usize| tr.damper_force[k] * (tr.v2[k] - tr.v1[k]);
    let trapezoid = |f: &dyn Fn(usize) -> f64, a: usize, b: usize| {
        (a..b).map(|k| 0.5 * (f(k) + f(k + 1))).sum::<f64>() * dt
    };
    // Over [t_{first−1}, t_last], whose right-endpoint rectangle sum is the metric.
    let balance = energy(first - 1) - energy(last) - trapezoid(&other, first - 1, last);
    let by_trapezoid = trapezoid(&damper, first - 1, last);
    // Measured: 8.5e-8 relative (the trapezoid rule's O(dt²) on both sides).
    assert!(
        rel(by_trapezoid, balance) < 5e-7,
        "{by_trapezoid} vs {balance}"
    );
    // The metric is the rectangle rule of the same integral: it differs from
    // the trapezoid by dt/2·(p_last − p_{first−1}).
    let metric_e = metric(&r.metrics, "energy_dissipated");
    let rectangle = by_trapezoid + 0.5 * dt * (damper(last) - damper(first - 1));
    // Measured: 4.9e-15 relative.
    assert!(
        rel(metric_e, rectangle) < 4e-14,
        "{metric_e} vs {rectangle}"
    );
    // Passive viscous: f_d = β2·ṡ2 exactly.
    assert!((first..=last).all(|k| tr.damper_force[k] == beta2 * (tr.v2[k] - tr.v1[k])));
}

// ------------------------------------------------ regression pins

/// REGRESSION PINS, not truths: values recorded from the code (issue 15) so
/// that a change to a stream number, the ChaCha8 seeding or the order of the
/// draws — which would silently alter every published number — fails here.
/// Re-record them only for an announced change. (The Python side, seeds and
/// parameter draws, is pinned in tests/test_pins.py.)
#[test]
fn pinned_random_streams() {
    use crate::rng::{keyed, STREAM_DISTURBANCE, STREAM_SENSOR_NOISE};
    use rand_core::Rng;
    use rand_distr::{Distribution, StandardNormal};
    assert_eq!((STREAM_DISTURBANCE, STREAM_SENSOR_NOISE), (1, 2));
    // The disturbance seed of run.seed 0, replicate 0 (tests/test_pins.py).
    let seed = 0xBB3C_8EED_90DB_034D_u64;
    let mut got = Vec::new();
    for (s, stream) in [
        (0, STREAM_DISTURBANCE),
        (seed, STREAM_DISTURBANCE),
        (seed, STREAM_SENSOR_NOISE),
    ] {
        let mut rng = keyed(s, stream);
        got.push([rng.next_u64(), rng.next_u64()]);
    }
    assert_eq!(
        got,
        [
            [0xc16a_7b0f_c8d4_8f13, 0xbcf5_3862_6f55_9066],
            [0xfe75_aa31_0075_e309, 0x38d2_748b_bdb8_7d08],
            [0xfb5d_af93_3c4d_aca7, 0xbb18_3b0c_2fd5_66da],
        ]
    );
    // First draws of each consumer, through a run: a random harmonic phase,
    // band-limited noise, uniform-random knots, PID sensor noise.
    let harmonic = plant()
        .with_opt("controller.law", "passive")
        .with_opt("disturbance.phase", "random")
        .with("run.t_end", 0.001);
    let (_, tr) = run(&harmonic, seed);
    assert_eq!(tr.z0[0].to_bits(), 0xbf03_d115_05a3_ffcc, "harmonic phase");
    let band = plant()
        .with_opt("controller.law", "passive")
        .with_opt("disturbance.kind", "band-limited-noise")
        .with("disturbance.rms", 1e-3)
        .with("disturbance.f_lo", 1.0)
        .with("disturbance.f_hi", 50.0)
        .with("run.t_end", 0.001);
    let (_, tr) = run(&band, seed);
    // Re-recorded for issue 9's interpolated band-limited-noise tables (the
    // same draws; the sums moved by 3 and 2 ulps: 0x…cb82, 0x…243f before).
    assert_eq!(
        [tr.z0[0].to_bits(), tr.z0[10].to_bits()],
        [0xbf17_a344_a3e8_cb7f, 0xbf1e_065f_8c71_2441],
        "band-limited noise"
    );
    let knots = plant()
        .with_opt("controller.law", "passive")
        .with_opt("disturbance.kind", "uniform-random")
        .with("disturbance.amplitude", 1e-3)
        .with("disturbance.sample_hz", 10.0)
        .with("run.t_end", 0.2);
    let (_, tr) = run(&knots, seed);
    // Knots 0 and 1 (the spline passes through them at t = 0 and 0.1 s).
    assert_eq!(
        [tr.z0[0].to_bits(), tr.z0[1000].to_bits()],
        [0x3f50_2fd4_3f9d_c144, 0xbf42_38b7_2800_9562],
        "uniform-random knots"
    );
    let noisy = plant()
        .with_opt("controller.law", "pid")
        .with("controller.kp", 1e6)
        .with("controller.bias", 1000.0)
        .with("controller.sensor_noise_rms", 1e-4)
        .with("controller.delay", 1e-3)
        .with("run.t_end", 0.001);
    let (_, tr) = run(&noisy, seed);
    // Until the 1 ms delayed measurement arrives the PID sees z2(0) = 0 plus
    // noise: cmd_k = bias − kp·rms·g_k with g_k the stream's standard normals.
    let pins = [
        0x408b_6a53_a79b_a588_u64,
        0x408d_fa02_cbba_59e5,
        0x4089_5568_b457_5246,
    ];
    let mut normals = keyed(seed, STREAM_SENSOR_NOISE);
    for (k, pin) in pins.iter().enumerate() {
        assert_eq!(tr.cmd[k].to_bits(), *pin, "sensor noise sample {k}");
        let g: f64 = StandardNormal.sample(&mut normals);
        assert!(
            (tr.cmd[k] - (1000.0 - 1e6 * 1e-4 * g)).abs() < 1e-9,
            "sample {k}"
        );
    }
}

#[test]
fn bingham_force_is_its_formula_including_the_yield_term() {
    // F = (c0 + β2)·ṡ2 + (fy0 + fy_gain·i)·tanh(ṡ2/v_eps) while in contact,
    // checked on the recorded stroke rate for a current held by the passive
    // law and for one that a PID moves over the whole range.
    let (c0, beta2, fy0, fy_gain, v_eps) = (500.0, 150.0, 20.0, 400.0, 1e-2);
    let delta2 = M2 * G / C2;
    for law in ["passive", "pid"] {
        let p = plant()
            .with_opt("damper.model", "bingham")
            .with("damper.c0", c0)
            .with("damper.beta2", beta2)
            .with("damper.fy0", fy0)
            .with("damper.fy_gain", fy_gain)
            .with("damper.v_eps", v_eps)
            .with("damper.i_max", 2.0)
            .with_opt("controller.law", law)
            .with("controller.command", 1.5)
            .with("controller.kp", 2e3)
            .with("controller.bias", 1.0)
            .with("disturbance.amplitude", 2e-3)
            .with("disturbance.freq_hz", 8.0)
            .with("run.t_end", 0.5);
        let (_, tr) = run(&p, 0);
        let (mut yield_share, mut contact) = (0.0f64, 0);
        for k in 0..tr.t.len() {
            if tr.z2[k] - tr.z1[k] > delta2 {
                assert_eq!(tr.damper_force[k], 0.0);
                continue;
            }
            contact += 1;
            let r2 = tr.v2[k] - tr.v1[k];
            let yield_force = (fy0 + fy_gain * tr.cmd[k]) * (r2 / v_eps).tanh();
            let want = (c0 + beta2) * r2 + yield_force;
            // Measured: 4.9e-16 (the core's tanh, rust/tanh.rs, and r2·(1/v_eps)
            // against libm's tanh of r2/v_eps here); the bound is rounding.
            assert!(
                (tr.damper_force[k] - want).abs() <= 1e-14 * want.abs().max(1.0),
                "{law} at t = {}: {} vs {want}",
                tr.t[k],
                tr.damper_force[k]
            );
            yield_share = yield_share.max(yield_force.abs() / want.abs().max(1e-12));
        }
        assert!(contact > 1000, "{law}");
        // The yield term is a real part of the force, not a rounding.
        assert!(yield_share > 0.5, "{law}: yield share {yield_share}");
        if law == "pid" {
            assert!(tr.cmd.iter().any(|&c| c == 0.0) && tr.cmd.iter().any(|&c| c == 2.0));
        }
    }
}

#[test]
fn transmissibility_without_base_motion_is_undefined() {
    // z0 ≡ 0: the ratio z2_rms/z0_rms has no value (NaN, not ∞ or 0), while
    // the free vibration from an offset still gives z2_rms > 0.
    let p = plant()
        .with_opt("controller.law", "passive")
        .with("controller.command", 2000.0)
        .with("disturbance.amplitude", 0.0)
        .with("run.initial_state.z2", 1e-3)
        .with("run.t_end", 0.1);
    let (r, _) = run(&p, 0);
    assert!(metric(&r.metrics, "z2_rms") > 1e-4);
    assert_eq!(metric(&r.metrics, "z0_rms"), 0.0);
    assert!(metric(&r.metrics, "transmissibility").is_nan());
}

#[test]
fn on_off_semi_active_laws_switch_by_their_documented_conditions() {
    // The first sample of an on-off law reads the initial velocities: skyhook
    // is on iff v2·(v2 − v1) > 0, groundhook iff −v1·(v2 − v1) > 0, hybrid
    // takes α of the way for skyhook and 1 − α for groundhook. "Off" is the
    // range's minimum 200 (no negative coefficient), "on" its maximum 2e4;
    // on a bingham damper 0 and i_max = 2 A. The degenerate points (a
    // velocity 0, or no relative velocity) are off.
    let points = [
        (0.0, 0.0),
        (0.1, 0.1),
        (-0.2, -0.2),
        (0.1, 0.0),
        (0.0, 0.1),
        (0.0, -0.1),
        (-0.1, 0.0),
        (0.1, 0.3),
        (0.3, 0.1),
        (-0.1, 0.2),
        (0.2, -0.1),
        (-0.3, -0.1),
        (-0.1, -0.3),
    ];
    let alpha = 0.3;
    for (law, model) in [
        ("skyhook", "viscous"),
        ("groundhook", "viscous"),
        ("hybrid", "viscous"),
        ("hybrid", "bingham"),
    ] {
        let (off, on) = if model == "viscous" {
            (BETA_MIN, BETA_MAX)
        } else {
            (0.0, 2.0)
        };
        for &(v1, v2) in &points {
            let p = plant()
                .with_opt("damper.model", model)
                .with_opt("controller.law", law)
                .with_opt("controller.variant", "on-off")
                .with("controller.alpha", alpha)
                .with("run.initial_state.v1", v1)
                .with("run.initial_state.v2", v2)
                .with("run.t_end", 0.001);
            let (_, tr) = run(&p, 0);
            let sky = v2 * (v2 - v1) > 0.0;
            let ground = -v1 * (v2 - v1) > 0.0;
            let share = match law {
                "skyhook" => sky as u8 as f64,
                "groundhook" => ground as u8 as f64,
                _ => alpha * sky as u8 as f64 + (1.0 - alpha) * ground as u8 as f64,
            };
            let want = off + (on - off) * share;
            // Measured: 0 (the same operations); the bound is one rounding.
            assert!(
                (tr.cmd[0] - want).abs() <= 4e-16 * on,
                "{law}/{model} at v1 = {v1}, v2 = {v2}: {} vs {want}",
                tr.cmd[0]
            );
        }
    }
}

#[test]
fn continuous_semi_active_commands_are_their_documented_formulas() {
    // First sample from the initial velocities. Desired coefficient
    // c = α·c_sky·v2·ṡ / max(ṡ², ε²)·[sky on] + (1 − α)·(−c_ground·v1·ṡ) / max(ṡ², ε²)·[ground on],
    // ṡ = v2 − v1, ε = 1e-6 m/s. Viscous: cmd = clamp(c); bingham (A):
    // cmd = i_max·clamp(c / c_ref, 0, 1) with c_ref = α·c_sky + (1 − α)·c_ground.
    let points = [
        (0.1, 0.3),
        (0.3, 0.1),
        (-0.1, 0.2),
        (0.2, -0.1),
        (-0.01, -0.0095), // |ṡ| = 5e-4: the guard must not bite yet
        (0.02, 0.0201),
        (0.5, 0.5 + 1e-9), // |ṡ| < ε: guarded
        (-0.3, -0.1),
    ];
    let (c_sky, c_ground, alpha, eps) = (3000.0, 1000.0, 0.3, 1e-6);
    for law in ["skyhook", "groundhook", "hybrid"] {
        let a = match law {
            "skyhook" => 1.0,
            "groundhook" => 0.0,
            _ => alpha,
        };
        for model in ["viscous", "bingham"] {
            for &(v1, v2) in &points {
                let p = plant()
                    .with_opt("damper.model", model)
                    .with("damper.fy0", 20.0)
                    .with("damper.fy_gain", 400.0)
                    .with("damper.c0", 500.0)
                    .with_opt("controller.law", law)
                    .with("controller.c_sky", c_sky)
                    .with("controller.c_ground", c_ground)
                    .with("controller.alpha", alpha)
                    .with("run.initial_state.v1", v1)
                    .with("run.initial_state.v2", v2)
                    .with("run.t_end", 0.001);
                let (_, tr) = run(&p, 0);
                let ds = v2 - v1;
                let guard = (ds * ds).max(eps * eps);
                let sky = if v2 * ds > 0.0 {
                    c_sky * v2 * ds / guard
                } else {
                    0.0
                };
                let ground = if -v1 * ds > 0.0 {
                    -c_ground * v1 * ds / guard
                } else {
                    0.0
                };
                let c = a * sky + (1.0 - a) * ground;
                let want = if model == "viscous" {
                    c.clamp(BETA_MIN, BETA_MAX)
                } else {
                    2.0 * (c / (a * c_sky + (1.0 - a) * c_ground)).clamp(0.0, 1.0)
                };
                // Measured: 0 (the same operations); the bound is one rounding.
                assert!(
                    (tr.cmd[0] - want).abs() <= 4e-16 * want.abs().max(1.0),
                    "{law}/{model} at v1 = {v1}, v2 = {v2}: {} vs {want}",
                    tr.cmd[0]
                );
            }
        }
    }
}

#[test]
fn sampled_and_delayed_pid_reads_the_right_measurement() {
    // A proportional PID (cmd = clamp(bias − kp·z2_seen)) sampled at
    // rate_hz and held, reading the measurement `delay` seconds old (the
    // initial one before t = delay). Sample steps: the first step at or
    // after each sample time j/rate, i.e. ceil(j·T/dt), in exact integers.
    let (kp, bias, dt) = (3e6, 1000.0, 1e-4);
    // (rate_hz or 0 for every step, T/dt as a fraction num/den, delay in steps)
    for (rate, num, den, delay) in [
        (0.0, 1, 1, 0),
        (0.0, 1, 1, 3),
        (1000.0, 10, 1, 0),
        (1000.0, 10, 1, 4),
        (3000.0, 10, 3, 0),
        (3000.0, 10, 3, 7),
    ] {
        let mut p = plant()
            .with_opt("controller.law", "pid")
            .with("controller.kp", kp)
            .with("controller.bias", bias)
            .with("controller.delay", delay as f64 * dt)
            .with("disturbance.freq_hz", 3.0)
            .with("run.t_end", 0.2);
        if rate > 0.0 {
            p = p.with("controller.rate_hz", rate);
        }
        let (_, tr) = run(&p, 0);
        let n = tr.t.len();
        let mut is_sample = vec![false; n];
        for j in 0.. {
            let k = (j * num + den - 1) / den; // ceil(j·num/den)
            if k >= n {
                break;
            }
            is_sample[k] = true;
        }
        let mut held = f64::NAN;
        for k in 0..n {
            if is_sample[k] {
                let seen = tr.z2[k.saturating_sub(delay)];
                held = (bias - kp * seen).clamp(BETA_MIN, BETA_MAX);
            }
            assert_eq!(
                tr.cmd[k], held,
                "rate {rate}, delay {delay} steps: step {k}"
            );
        }
        assert!(tr
            .cmd
            .iter()
            .any(|&c| c > BETA_MIN && c < BETA_MAX && c != bias));
    }
}

#[test]
fn bouc_wen_starts_at_rest_with_the_papers_force() {
    // Spencer et al. (1997) at rest at t = 0 (y = x, z = 0, u = the command v):
    // ẏ = c0·ẋ/(c0 + c1), F = c1·ẏ + k1·x (+ β2·ẋ), with c0 = c0a + c0b·v,
    // c1 = c1a + c1b·v (preset values in SI, restated here).
    let (c0a, c0b, c1a, c1b, k1) = (2100.0, 350.0, 28300.0, 295.0, 500.0);
    // (z1, z2, ẋ = v2, command v, β2): the stroke is x = z2 − z1.
    for (z1, z2, xd, v, beta2) in [
        (0.0, 1e-3, 0.0, 1.0, 0.0),
        (1e-3, -1e-3, 0.01, 2.0, 0.0),
        (-2e-3, -1.5e-3, -0.02, 0.5, 300.0),
    ] {
        let x = z2 - z1;
        let p = plant()
            .with_opt("damper.model", "bouc-wen")
            .with("damper.beta2", beta2)
            .with_opt("controller.law", "passive")
            .with("controller.command", v)
            .with("run.initial_state.z1", z1)
            .with("run.initial_state.z2", z2)
            .with("run.initial_state.v2", xd)
            .with("run.t_end", 0.001);
        let (_, tr) = run(&p, 0);
        let (c0, c1) = (c0a + c0b * v, c1a + c1b * v);
        let want = c1 * c0 * xd / (c0 + c1) + k1 * x + beta2 * xd;
        // Measured: at most 1.4e-16 relative.
        assert!(
            (tr.damper_force[0] - want).abs() <= 1.4e-15 * want.abs(),
            "x {x}, ẋ {xd}, v {v}: {} vs {want}",
            tr.damper_force[0]
        );
    }
}

#[test]
fn bouc_wen_runs_at_any_stroke_rate() {
    // rust/damper.rs: z is advanced by its own steps in φ, as many as each
    // stage's Δφ needs, so no stroke rate stops a run and `damper.v_ref`
    // (the linearisation's rate scale) sets no limit. A 1 cm, 8 Hz base
    // gives stroke rates of ~0.6 m/s; 10 cm ~6 m/s, six times the old
    // guard's 1.25 m/s.
    let base = plant()
        .with_opt("damper.model", "bouc-wen")
        .with_opt("controller.law", "passive")
        .with("controller.command", 0.5)
        .with("disturbance.amplitude", 1e-2)
        .with("disturbance.freq_hz", 8.0)
        .with("run.dt", 5e-4)
        .with("run.t_end", 0.5);
    let ok = simulate(&base, 0, 0).unwrap();
    assert_eq!(ok.status, Status::Ok);
    let at = METRIC_NAMES.iter().position(|n| *n == "z2_rms").unwrap();
    let z2 = |r: &SimResult| r.metrics[at];
    for v_ref in [0.2, 0.3] {
        let r = simulate(&base.clone().with("damper.v_ref", v_ref), 0, 0).unwrap();
        assert_eq!(r.status, Status::Ok, "v_ref {v_ref}");
        assert_eq!(z2(&r).to_bits(), z2(&ok).to_bits(), "v_ref {v_ref}");
    }
    let fast = base.clone().with("disturbance.amplitude", 0.1);
    let mut sc = crate::scenario::Scenario::from_params(&fast, 0).unwrap();
    let r = sc.run(1);
    assert_eq!(r.status, Status::Ok);
    let tr = r.trace.unwrap();
    let rate = tr
        .v2
        .iter()
        .zip(&tr.v1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(rate > 4.0, "peak stroke rate {rate} m/s");
}

#[test]
fn semi_active_sensor_noise_adds_the_streams_draws_v2_first() {
    // rust/controller.rs: each velocity gets its own draw of the sensor-noise
    // stream, v2's first: the first sample sees v2 + rms·g1 and v1 + rms·g2.
    use crate::rng::{keyed, STREAM_SENSOR_NOISE};
    use rand_distr::{Distribution, StandardNormal};
    let (rms, c_sky, seed) = (0.05, 500.0, 0xBB3C_8EED_90DB_034D_u64);
    let mut inside = 0;
    for (v1, v2) in [
        (0.1, 0.3),
        (-0.2, -0.25),
        (0.05, -0.1),
        (-0.5, 0.5),
        (0.2, 1.0),
    ] {
        let p = plant()
            .with_opt("controller.law", "skyhook")
            .with("controller.c_sky", c_sky)
            .with("controller.sensor_noise_rms", rms)
            .with("run.initial_state.v1", v1)
            .with("run.initial_state.v2", v2)
            .with("run.t_end", 0.001);
        let (_, tr) = run(&p, seed);
        let mut g = keyed(seed, STREAM_SENSOR_NOISE);
        let n2: f64 = StandardNormal.sample(&mut g);
        let n1: f64 = StandardNormal.sample(&mut g);
        let (s1, s2) = (v1 + rms * n1, v2 + rms * n2);
        let ds = s2 - s1;
        let c = if s2 * ds > 0.0 {
            c_sky * s2 * ds / (ds * ds).max(1e-12)
        } else {
            0.0
        };
        let want = c.clamp(BETA_MIN, BETA_MAX);
        // Measured: 0 (the same operations).
        assert!(
            (tr.cmd[0] - want).abs() <= 4e-16 * want,
            "{} vs {want}",
            tr.cmd[0]
        );
        inside += (want > BETA_MIN && want < BETA_MAX) as usize;
    }
    assert!(inside >= 2, "{inside} commands inside the range");
}

/// A viscous mount shaken at 9 Hz (near its upper mode's range), every
/// step recorded, the switching law `law` sampled every step.
fn switching_run(law: &str) -> Params {
    plant()
        .with_opt("controller.law", law)
        .with_opt("plant.contact", "bilateral")
        .with_opt("disturbance.kind", "multi-harmonic")
        .with("disturbance.harmonics.0.amplitude", 2e-3)
        .with("disturbance.harmonics.0.freq_hz", 9.0)
        .with("disturbance.harmonics.1.amplitude", 5e-4)
        .with("disturbance.harmonics.1.freq_hz", 41.0)
        .with("run.t_end", 0.3)
}

#[test]
fn add_switches_by_a2_times_stroke_rate_on_the_recorded_trace() {
    // ADD: cmd = beta_max when a2·ṡ > 0, else the off command 200, with a2
    // the object's acceleration under the command held when the law reads
    // it. Bilateral, lag-free viscous mount (coordinates from equilibrium,
    // so gravity and preload cancel): M2·a2 = −C2·s − β_held·ṡ, by hand.
    let (_, tr) = run(&switching_run("add"), 0);
    let mut held = 0.0; // the command before the first sample
    let (mut on, mut off) = (0, 0);
    for k in 0..tr.t.len() {
        let s = tr.z2[k] - tr.z1[k];
        let ds = tr.v2[k] - tr.v1[k];
        // The hand formula against the recorded a2 under cmd[k]. Measured:
        // 0 (856 steps on, 2144 off); the bound is one rounding of the scale.
        let a2_now = (-C2 * s - tr.cmd[k] * ds) / M2;
        let scale = (C2 * s.abs() + BETA_MAX * ds.abs()) / M2;
        assert!((tr.a2[k] - a2_now).abs() <= 4e-16 * scale, "k = {k}");
        let a2 = (-C2 * s - held * ds) / M2;
        let p = a2 * ds;
        // Skip the sign's rounding band.
        if p.abs() > 1e-9 * scale * ds.abs() {
            let want = if p > 0.0 { BETA_MAX } else { BETA_MIN };
            assert_eq!(tr.cmd[k], want, "k = {k}: a2·ṡ = {p}");
            if p > 0.0 {
                on += 1
            } else {
                off += 1
            }
        }
        held = tr.cmd[k];
    }
    // Both branches are exercised.
    assert!(on > 100 && off > 100, "on {on}, off {off}");
}

#[test]
fn pdd_is_its_clipped_formula_on_the_recorded_trace() {
    // PDD: beta2 = clip(−k·s·ṡ / max(ṡ², ε²), 200, 2e4), never negative,
    // k = C2 (the default) or the given k_pdd, ε = 1e-6 m/s, on the state
    // the law reads (every step, no delay: the trace's own row).
    let eps = 1e-6;
    for k_pdd in [None, Some(5e4)] {
        let p = switching_run("pdd");
        let p = match k_pdd {
            Some(k) => p.with("controller.k_pdd", k),
            None => p,
        };
        let kk = k_pdd.unwrap_or(C2);
        let (_, tr) = run(&p, 0);
        let mut inside = 0;
        for k in 0..tr.t.len() {
            let s = tr.z2[k] - tr.z1[k];
            let ds = tr.v2[k] - tr.v1[k];
            let c = (-kk * s * ds / (ds * ds).max(eps * eps)).max(0.0);
            let want = c.clamp(BETA_MIN, BETA_MAX);
            if want > BETA_MIN && want < BETA_MAX {
                inside += 1;
            }
            // Measured: 0 (the same operations); the bound is one rounding.
            assert!(
                (tr.cmd[k] - want).abs() <= 4e-16 * want,
                "k_pdd {kk}, k = {k}: {} vs {want}",
                tr.cmd[k]
            );
        }
        assert!(inside > 50, "the unclipped branch is exercised: {inside}");
    }
}

#[test]
fn max_energy_on_bouc_wen_switches_by_force_times_stroke_rate() {
    // v = v_max·H(f·ṡ) with H(0) = 1 and "off" 0 V. The Bouc–Wen force
    // depends on its state only (the command drives u̇), so the recorded
    // force is the one the law read. Step 0 is skipped: the damper's state
    // is set at rest after the first sample.
    let p = switching_run("max-energy").with_opt("damper.model", "bouc-wen");
    let (_, tr) = run(&p, 0);
    let v_max = 2.25; // the spencer1997 preset's
    let (mut on, mut off) = (0, 0);
    for k in 1..tr.t.len() {
        let ds = tr.v2[k] - tr.v1[k];
        let want = if tr.damper_force[k] * ds >= 0.0 {
            on += 1;
            v_max
        } else {
            off += 1;
            0.0
        };
        assert_eq!(tr.cmd[k], want, "k = {k}");
    }
    // The hysteresis and stiffness make the force active part of the time.
    assert!(on > 100 && off > 10, "on {on}, off {off}");
}

#[test]
fn max_energy_on_a_viscous_damper_is_passive_at_beta_max_bit_for_bit() {
    // f·ṡ = β·ṡ² ≥ 0 always: the law holds beta_max. Whatever the lag,
    // noise, rate and contact, through simulate and through the lanes.
    for (tau, noise, contact) in [(0.0, 0.0, "bilateral"), (0.004, 1e-3, "unilateral")] {
        let me = switching_run("max-energy")
            .with("damper.tau", tau)
            .with("controller.sensor_noise_rms", noise)
            .with("controller.rate_hz", 2000.0)
            .with_opt("plant.contact", contact)
            .with("plant.gravity", 0.5);
        let passive = me
            .clone()
            .with_opt("controller.law", "passive")
            .with("controller.command", BETA_MAX);
        let a = simulate(&me, 3, 1).unwrap();
        let b = simulate(&passive, 3, 1).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.metrics), bits(&b.metrics), "tau {tau}");
        let (ta, tb) = (a.trace.unwrap(), b.trace.unwrap());
        assert_eq!(bits(&ta.z2), bits(&tb.z2));
        assert_eq!(bits(&ta.cmd), bits(&tb.cmd));
        let seeds = [3, 4, 5];
        let la = run_batch(&me, &[], &seeds).unwrap();
        let lb = run_batch(&passive, &[], &seeds).unwrap();
        for c in 0..N_METRICS {
            assert_eq!(bits(&la.metrics[c]), bits(&lb.metrics[c]), "metric {c}");
        }
    }
}
