//! Forces on the machine itself (the optional `[force]` section of
//! README.md "Forces on the machine"): a force F(t) on m2, up positive,
//! acting alongside whatever `[disturbance]` moves the foundation.
//!
//! - `"none"` (the default, and what a config without `[force]` gets).
//! - `"unbalance"`: a rotor of unbalance `me` (kg·m) whose speed ramps
//!   linearly from `f_start` to `f_end` (Hz) over `ramp` (s) and is then held:
//!   Ω(t) = 2π·f(t), φ(t) = ∫Ω dt + `phase`, F = me·Ω(t)²·sin φ(t).
//! - `"harmonic"`: F = `amplitude`·sin(2π·`freq_hz`·t + `phase`).
//! - `"recorded"`: columns t, f of a CSV/Parquet file (`path`), interpolated
//!   as a recorded disturbance is (cubic Hermite, end values held).
//!
//! A phase may be "random": uniform in [0, 2π) from the keyed stream
//! `STREAM_FORCE`, so it is the same draw whatever the chunking.
//!
//! Besides F the force gives its quadrature Q (the same amplitude, a quarter
//! period ahead: me·Ω²·cos φ, A·cos θ) so the metrics can demodulate the
//! transmitted force against it (rust/metrics.rs).

use std::f64::consts::TAU;

use rand::RngExt;

use crate::disturbance::Recorded;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::rng::{keyed, STREAM_FORCE};

/// Values of `force.kind`.
pub const FORCE_KINDS: [&str; 4] = ["none", "unbalance", "harmonic", "recorded"];

/// Sampled columns of a recorded force (the driver reads `force.path`).
pub const FORCE_COLUMNS: &[&str] = &["t", "f"];

#[derive(Debug, Clone, PartialEq)]
pub enum Force {
    None,
    Unbalance {
        me: f64,
        f_start: f64,
        f_end: f64,
        ramp: f64,
        phase: f64,
    },
    Harmonic {
        amplitude: f64,
        freq_hz: f64,
        phase: f64,
    },
    Recorded(Recorded),
}

fn key(name: &str) -> String {
    format!("force.{name}")
}

/// A phase: a number (rad, default 0) or "random" (the draw u in [0, 1)).
fn phase_param(p: &Params, name: &str, u: f64) -> Result<f64> {
    let k = key(name);
    match p.opt(&k) {
        Some("random") => Ok(TAU * u),
        Some(other) => Err(Error::config(
            &k,
            format!("must be a number (rad) or \"random\", got {other:?}"),
        )),
        None => p.get(&k),
    }
}

impl Force {
    pub fn from_params(p: &Params, seed: u64) -> Result<Self> {
        let mut rng = keyed(seed, STREAM_FORCE);
        let u: f64 = rng.random::<f64>();
        Ok(match p.pick("force.kind")? {
            "unbalance" => Force::Unbalance {
                me: p.get("force.me")?,
                f_start: p.get("force.f_start")?,
                f_end: p.get("force.f_end")?,
                ramp: p.get("force.ramp")?,
                phase: phase_param(p, "phase", u)?,
            },
            "harmonic" => Force::Harmonic {
                amplitude: p.get("force.amplitude")?,
                freq_hz: p.get("force.freq_hz")?,
                phase: phase_param(p, "phase", u)?,
            },
            "recorded" => Force::Recorded(Recorded::from_columns(p, "force", "f")?),
            _ => Force::None,
        })
    }

    pub fn is_some(&self) -> bool {
        !matches!(self, Force::None)
    }

    /// (F, Q) at time t (N).
    pub fn eval(&self, t: f64) -> (f64, f64) {
        match self {
            Force::None => (0.0, 0.0),
            Force::Harmonic {
                amplitude,
                freq_hz,
                phase,
            } => {
                let (s, c) = (TAU * (freq_hz * t).fract() + phase).sin_cos();
                (amplitude * s, amplitude * c)
            }
            Force::Unbalance {
                me,
                f_start,
                f_end,
                ramp,
                phase,
            } => {
                // Speed (Hz) and revolutions so far; whole revolutions are
                // dropped before the angle is formed (no digits lost as t grows).
                let (f, revs) = if t < *ramp {
                    let slope = (f_end - f_start) / ramp;
                    (f_start + slope * t, t * (f_start + 0.5 * slope * t))
                } else {
                    let at_ramp = 0.5 * (f_start + f_end) * ramp;
                    (*f_end, at_ramp + f_end * (t - ramp))
                };
                let w = TAU * f;
                let amp = me * w * w;
                let (s, c) = (TAU * revs.fract() + phase).sin_cos();
                (amp * s, amp * c)
            }
            Force::Recorded(rec) => (rec.eval(t).0, f64::NAN),
        }
    }

    /// F and Q at t0, t0 + step, ... (one per slot of `f`).
    pub fn fill(&self, t0: f64, step: f64, f: &mut [f64], q: &mut [f64]) {
        for (k, (fk, qk)) in f.iter_mut().zip(q.iter_mut()).enumerate() {
            (*fk, *qk) = self.eval(t0 + k as f64 * step);
        }
    }

    /// The frequency (Hz) at t: a harmonic force's, an unbalance's speed;
    /// None for a record or no force (nothing to read).
    pub fn frequency_at(&self, t: f64) -> Option<f64> {
        match self {
            Force::Harmonic { freq_hz, .. } => Some(*freq_hz),
            Force::Unbalance {
                f_start,
                f_end,
                ramp,
                ..
            } => Some(if t < *ramp {
                f_start + (f_end - f_start) / ramp * t
            } else {
                *f_end
            }),
            _ => None,
        }
    }

    /// The force as one tone from some time on: (frequency Hz, from when s),
    /// for the transmissibility's demodulation; None for a record, or for
    /// an unbalance whose speed never settles.
    pub fn tone(&self) -> Option<(f64, f64)> {
        match self {
            Force::Harmonic { freq_hz, .. } => Some((*freq_hz, 0.0)),
            Force::Unbalance { f_end, ramp, .. } if *f_end > 0.0 => Some((*f_end, *ramp)),
            _ => None,
        }
    }
}
