//! The force on m2 and the standards' metrics against truths written here:
//! the bilateral linear plant's force transmissibility solved by hand in the
//! frequency domain, the unbalance force's closed form, and a sine's VDV,
//! crest factor and MTVV. Tolerances sit beside the error they measured.

use std::f64::consts::{PI, SQRT_2, TAU};

use crate::force::Force;
use crate::metrics::{
    Accumulator, MetricSettings, Point, StandardsPoint, METRIC_NAMES, N_METRICS, STANDARDS_METRICS,
};
use crate::params::Params;
use crate::scenario::simulate;
use crate::weighting::Weighted;

const M1: f64 = 50.0;
const M2: f64 = 500.0;
const C1: f64 = 2e6;
const C2: f64 = 2e5;
const B1: f64 = 2e3;
const B2: f64 = 5e3;

fn metric(values: &[f64; N_METRICS], name: &str) -> f64 {
    values[METRIC_NAMES.iter().position(|n| *n == name).unwrap()]
}

/// The bilateral plant at rest on a still foundation, a passive viscous
/// damper of B2, shaken by a harmonic force of 100 N at f on m2.
fn shaken(f: f64) -> Params {
    Params::reference_plant()
        .with("plant.m1", M1)
        .with("plant.m2", M2)
        .with("plant.c1", C1)
        .with("plant.c2", C2)
        .with("plant.beta1", B1)
        .with_opt("plant.contact", "bilateral")
        .with("disturbance.amplitude", 0.0)
        .with_opt("controller.law", "passive")
        .with("controller.command", B2)
        .with_opt("force.kind", "harmonic")
        .with("force.amplitude", 100.0)
        .with("force.freq_hz", f)
        .with("run.t_end", 4.0)
        .with("run.t_start_metrics", 3.0)
}

/// |F1/F| of the linear plant: with s = jω, D1 = m1 s² + (β1+β2) s + c1 + c2,
/// Z1 = (β2 s + c2) Z2 / D1, Z2·(m2 s² + β2 s + c2 − (β2 s + c2)²/D1) = F and
/// F1 = (c1 + β1 s) Z1.
fn analytic_transmissibility(f: f64) -> f64 {
    use num_complex_free::C;
    let s = C(0.0, TAU * f);
    let d1 = s
        .mul(s)
        .scale(M1)
        .add(s.scale(B1 + B2))
        .add(C(C1 + C2, 0.0));
    let k2 = s.scale(B2).add(C(C2, 0.0));
    let d2 = s.mul(s).scale(M2).add(k2).sub(k2.mul(k2).div(d1));
    let z2 = C(1.0, 0.0).div(d2);
    let z1 = k2.mul(z2).div(d1);
    C(C1, 0.0).add(s.scale(B1)).mul(z1).abs()
}

/// Complex arithmetic, just enough for the solve above.
mod num_complex_free {
    #[derive(Clone, Copy)]
    pub struct C(pub f64, pub f64);
    impl C {
        pub fn add(self, o: C) -> C {
            C(self.0 + o.0, self.1 + o.1)
        }
        pub fn sub(self, o: C) -> C {
            C(self.0 - o.0, self.1 - o.1)
        }
        pub fn mul(self, o: C) -> C {
            C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
        }
        pub fn scale(self, k: f64) -> C {
            C(self.0 * k, self.1 * k)
        }
        pub fn div(self, o: C) -> C {
            let d = o.0 * o.0 + o.1 * o.1;
            C(
                (self.0 * o.0 + self.1 * o.1) / d,
                (self.1 * o.0 - self.0 * o.1) / d,
            )
        }
        pub fn abs(self) -> f64 {
            self.0.hypot(self.1)
        }
    }
}

#[test]
fn force_transmissibility_is_the_linear_plants_frequency_response() {
    // Below, at and between the two modes (3.0 and 33.8 Hz) and above both.
    for f in [1.0, 3.1, 10.0, 33.0, 60.0] {
        let r = simulate(&shaken(f), 0, 0).unwrap();
        let got = metric(&r.metrics, "force_transmissibility");
        let want = analytic_transmissibility(f);
        let err = (got - want).abs() / want;
        // Measured: 3.6e-5 at 3.1 Hz (the lower mode's transient, e^-14
        // after 3 s), about 2e-8 elsewhere (RK4 at dt = 1e-4).
        assert!(err < 3.6e-4, "{f} Hz: {got} vs {want} ({err:e})");
        let db = metric(&r.metrics, "transmissibility_db");
        assert!((db - 20.0 * got.log10()).abs() < 1e-12, "{f} Hz: {db} dB");
    }
}

#[test]
fn f1_is_element_1s_force_and_without_a_tone_there_is_no_transmissibility() {
    // A linear plant: the RMS of a sinusoidal f1 is its amplitude / √2.
    let f = 10.0;
    let r = simulate(&shaken(f), 0, 0).unwrap();
    let want = 100.0 * analytic_transmissibility(f);
    let rms = metric(&r.metrics, "f1_rms");
    let peak = metric(&r.metrics, "f1_peak");
    // Measured: 2.0e-5 (rms: the window is not whole samples of a period),
    // 2.0e-6 (peak: the samples miss the crest by < dt).
    assert!((rms * SQRT_2 - want).abs() / want < 2e-4, "{rms} vs {want}");
    assert!((peak - want).abs() / want < 2e-5, "{peak} vs {want}");
    // Base motion only: no force, no transmissibility.
    let p = shaken(f).with_opt("force.kind", "none");
    let r = simulate(&p, 0, 0).unwrap();
    assert!(metric(&r.metrics, "force_transmissibility").is_nan());
    assert_eq!(metric(&r.metrics, "f1_peak"), 0.0);
}

#[test]
fn the_unbalance_force_is_me_omega_squared_at_the_integrated_phase() {
    let (me, fa, fb, ramp, ph) = (0.02, 5.0, 25.0, 2.0, 0.3);
    let force = Force::Unbalance {
        me,
        f_start: fa,
        f_end: fb,
        ramp,
        phase: ph,
    };
    for t in [0.0, 0.37, 1.0, 1.999, 2.0, 2.5, 7.3] {
        let (f_hz, revs) = if t < ramp {
            (
                fa + (fb - fa) * t / ramp,
                fa * t + (fb - fa) * t * t / (2.0 * ramp),
            )
        } else {
            (fb, (fa + fb) * ramp / 2.0 + fb * (t - ramp))
        };
        let w = 2.0 * PI * f_hz;
        let want = me * w * w * (2.0 * PI * revs + ph).sin();
        let (got, q) = force.eval(t);
        assert!(
            (got - want).abs() < 1e-9 * me * w * w,
            "t = {t}: {got} vs {want}"
        );
        // The quadrature has the same amplitude.
        assert!((got.hypot(q) - me * w * w).abs() < 1e-9 * me * w * w);
    }
    // A random phase comes from the keyed stream: per seed, repeatable.
    let p = Params::reference_plant()
        .with_opt("force.kind", "unbalance")
        .with("force.me", me)
        .with("force.f_start", fa)
        .with("force.f_end", fb)
        .with_opt("force.phase", "random");
    let a = Force::from_params(&p, 7).unwrap();
    assert_eq!(a, Force::from_params(&p, 7).unwrap());
    assert_ne!(a, Force::from_params(&p, 8).unwrap());
}

#[test]
fn a_recorded_force_is_its_samples_between_them_interpolated() {
    let t: Vec<f64> = (0..=100).map(|i| i as f64 * 0.01).collect();
    let f: Vec<f64> = t.iter().map(|&t| 50.0 * (TAU * 2.0 * t).sin()).collect();
    let p = shaken(2.0)
        .with_opt("force.kind", "recorded")
        .with_array("force.t", t.clone())
        .with_array("force.f", f.clone());
    let rec = Force::from_params(&p, 0).unwrap();
    for (ti, fi) in t.iter().zip(&f) {
        assert!((rec.eval(*ti).0 - fi).abs() < 1e-12, "{ti}");
    }
    // Between samples: a cubic Hermite spline of the sine.
    let x = 0.123;
    let want = 50.0 * (TAU * 2.0 * x).sin();
    // Measured: 2.4e-4 N of 50 N.
    assert!((rec.eval(x).0 - want).abs() < 2.4e-3, "{}", rec.eval(x).0);
    // A missing column is a config error naming force.path.
    let bad = shaken(2.0)
        .with_opt("force.kind", "recorded")
        .with_array("force.t", t);
    let e = simulate(&bad, 0, 0).unwrap_err();
    assert_eq!(e.key(), "force.path");
}

/// Records a point whose only signal is a_wk = a (everything else zero).
fn record(acc: &mut Accumulator<f64>, a: f64, k: usize) {
    acc.record(&Point {
        z0: 0.0,
        z1: 0.0,
        z2: 0.0,
        v2: 0.0,
        a2: 0.0,
        f2: 0.0,
        damper_power: 0.0,
        cmd: 0.0,
        saturated: false,
        lifted: false,
    });
    acc.record_standards(&StandardsPoint {
        f1: 0.0,
        force: 0.0,
        force_q: 0.0,
        weighted: Weighted {
            a_wk: a,
            a_wd: 0.0,
            v_band: 0.0,
        },
        step: k as f64,
    });
}

#[test]
fn a_sines_vdv_crest_factor_and_mtvv() {
    // ISO 2631-1: VDV = (∫a⁴ dt)^¼; for A·sin over T = whole periods,
    // ∫ = A⁴·3T/8. The crest factor of a sine is √2, its running RMS A/√2.
    let (amp, f, dt, t_end) = (1.7, 4.0, 1e-4, 5.0);
    let n = (t_end / dt) as usize;
    let settings = MetricSettings {
        zones: [1.0, 2.0, 3.0],
        demod_from: f64::INFINITY,
        demod_to: n as f64,
        mtvv_len: (1.0 / dt) as usize,
        standards: true,
        columns: crate::metrics::ALL_COLUMNS,
        gains: crate::weighting::Gains::UNIT,
    };
    let mut acc = Accumulator::<f64>::new(|_| settings);
    for k in 0..n {
        record(&mut acc, amp * (TAU * f * k as f64 * dt).sin(), k);
    }
    let m = acc.lane(0).finish(dt);
    let get = |name: &str| metric(&m, name);
    let vdv = amp * (3.0 * t_end / 8.0f64).powf(0.25);
    // Measured: 3.9e-15 (vdv), 1.1e-14 (crest), 9.1e-16 (mtvv), 5.6e-15
    // (rms) relative: whole periods of 2500 samples each, summation order.
    assert!(
        (get("vdv") - vdv).abs() / vdv < 4e-14,
        "{} vs {vdv}",
        get("vdv")
    );
    assert!((get("crest_factor") - SQRT_2).abs() < 1.1e-13);
    assert!((get("mtvv") - amp / SQRT_2).abs() / amp < 1e-14);
    assert!((get("a2_wk_rms") - amp / SQRT_2).abs() / amp < 5.6e-14);
    // A 0.5 s burst in quiet: the 1 s running RMS peaks at A/√2·√0.5.
    let mut acc = Accumulator::<f64>::new(|_| settings);
    for k in 0..n {
        let t = k as f64 * dt;
        let a = if (2.0..2.5).contains(&t) {
            amp * (TAU * f * t).sin()
        } else {
            0.0
        };
        record(&mut acc, a, k);
    }
    let m = acc.lane(0).finish(dt);
    let want = amp / SQRT_2 * 0.5f64.sqrt();
    // Measured: 1.3e-15 relative (the burst is whole periods).
    assert!((metric(&m, "mtvv") - want).abs() / want < 1.3e-14);
    // Under 1 s of window: no MTVV.
    let mut acc = Accumulator::<f64>::new(|_| settings);
    for k in 0..100 {
        record(&mut acc, 1.0, k);
    }
    assert!(metric(&acc.lane(0).finish(dt), "mtvv").is_nan());
}

#[test]
fn standards_off_leaves_the_other_metrics_bit_for_bit() {
    let on = simulate(&shaken(10.0), 0, 0).unwrap();
    let off = simulate(&shaken(10.0).with_opt("metrics.standards", "off"), 0, 0).unwrap();
    for (j, name) in METRIC_NAMES.iter().enumerate() {
        if STANDARDS_METRICS.contains(name) {
            assert!(
                on.metrics[j].is_finite() && off.metrics[j].is_nan(),
                "{name}"
            );
        } else {
            assert_eq!(on.metrics[j].to_bits(), off.metrics[j].to_bits(), "{name}");
        }
    }
}

#[test]
fn the_frequency_tuned_spring_reads_the_unbalance_speed() {
    use crate::scenario::Scenario;
    use crate::spring::Excitation;
    // A pump running up 2 -> 20 Hz over 1 s on an MR spring, tuned by its
    // own speed (no controller.excitation_hz, a still foundation).
    let p = shaken(5.0)
        .with_opt("force.kind", "unbalance")
        .with("force.me", 0.01)
        .with("force.f_start", 2.0)
        .with("force.f_end", 20.0)
        .with("force.ramp", 1.0)
        .with_opt("damper.spring", "mr")
        .with("damper.k_min", 2e4)
        .with("damper.k_max", 4e5)
        .with_opt("controller.stiffness_law", "frequency-tuned");
    let s = Scenario::from_params(&p, 0).unwrap();
    let sp = s.mount.spring.as_ref().unwrap();
    assert_eq!(sp.excitation, Excitation::Force);
    for (t, f) in [(0.0, 2.0), (0.25, 6.5), (0.5, 11.0), (3.0, 20.0)] {
        let got = sp.excitation_hz(&s.disturbance, &s.force, t);
        assert!((got - f).abs() < 1e-12, "t = {t}: {got} Hz vs {f} Hz");
    }
    // A constant excitation_hz still wins.
    let s = Scenario::from_params(&p.with("controller.excitation_hz", 9.0), 0).unwrap();
    assert_eq!(
        s.mount.spring.as_ref().unwrap().excitation,
        Excitation::Constant(9.0)
    );
}
