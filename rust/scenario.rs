//! One scenario from its parameters to its metrics (and optionally a trace):
//! the fixed-step loop that ties plant, damper, controller, disturbance and
//! metrics together.

use crate::controller::{Controller, Law, Measurement};
use crate::damper::{Damper, DamperModel};
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
use crate::integrator::Rk4;
use crate::metrics::{Metrics, Point, Status, N_METRICS};
use crate::model::{Mount, Outputs, Plant, StageInput, State, V1, V2, Z1, Z2};
use crate::params::Params;
use crate::stability::check_damped_step;

/// |z| beyond this (m) counts as divergence.
pub const DIVERGENCE_LIMIT: f64 = 1e3;
/// Steps tabulated per block of base motion.
pub(crate) const BLOCK: usize = 1024;

/// Recorded signals, decimated by `every` (SPEC §5 trace columns).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    pub t: Vec<f64>,
    pub z0: Vec<f64>,
    pub v0: Vec<f64>,
    pub z1: Vec<f64>,
    pub v1: Vec<f64>,
    pub z2: Vec<f64>,
    pub v2: Vec<f64>,
    pub a2: Vec<f64>,
    pub cmd: Vec<f64>,
    pub beta2: Vec<f64>,
    pub damper_force: Vec<f64>,
    pub f2: Vec<f64>,
}

impl Trace {
    pub fn columns(&self) -> [(&'static str, &Vec<f64>); 12] {
        [
            ("t", &self.t),
            ("z0", &self.z0),
            ("v0", &self.v0),
            ("z1", &self.z1),
            ("v1", &self.v1),
            ("z2", &self.z2),
            ("v2", &self.v2),
            ("a2", &self.a2),
            ("cmd", &self.cmd),
            ("beta2", &self.beta2),
            ("damper_force", &self.damper_force),
            ("f2", &self.f2),
        ]
    }
}

#[derive(Debug, Clone)]
pub struct SimResult {
    pub metrics: [f64; N_METRICS],
    pub status: Status,
    /// Time the scenario stopped at when it diverged (NaN otherwise).
    pub diverged_at: f64,
    pub steps: u64,
    pub trace: Option<Trace>,
}

#[derive(Debug, Clone)]
pub struct Scenario {
    pub mount: Mount,
    pub controller: Controller,
    pub disturbance: Disturbance,
    pub dt: f64,
    pub n_steps: usize,
    pub substeps: usize,
    pub t_start_metrics: f64,
    pub x0: State,
}

impl Scenario {
    pub fn from_params(p: &Params, seed: u64) -> Result<Self> {
        p.check_known()?;
        let t_end = p.get("run.t_end")?;
        let dt = p.get("run.dt")?;
        if dt >= t_end {
            return Err(Error::config(
                "run.dt",
                format!("must be < run.t_end, got {dt} >= {t_end}"),
            ));
        }
        let n = (t_end / dt).round();
        if n > 1e12 {
            return Err(Error::config(
                "run.dt",
                "t_end/dt must be at most 1e12 steps",
            ));
        }
        let t_start_metrics = p.get("run.t_start_metrics")?;
        if t_start_metrics >= t_end {
            return Err(Error::config("run.t_start_metrics", "must be < run.t_end"));
        }
        let plant = Plant::from_params(p)?;
        plant.check_step(dt)?;
        let mount = Mount {
            plant,
            damper: Damper::from_params(p)?,
        };
        let substeps = mount.substeps(dt)?;
        let (plant, damper) = (&mount.plant, &mount.damper);
        let controller = Controller::from_params(p, damper, dt, seed)?;
        if matches!(damper.model, DamperModel::Viscous) {
            // A passive damper only ever holds its command; a controlled one
            // reaches both ends of its range.
            let held = match &controller.law {
                Law::Passive { command } => vec![*command],
                _ => vec![damper.cmd_min, damper.cmd_max],
            };
            check_damped_step(plant, &held, dt)?;
        }
        let disturbance = Disturbance::from_params(p, seed)?;
        let mut x0 = State::zeros();
        for (i, key) in ["z1", "v1", "z2", "v2"].iter().enumerate() {
            x0[[Z1, V1, Z2, V2][i]] = p.get(&format!("run.initial_state.{key}"))?;
        }
        Ok(Scenario {
            mount,
            controller,
            disturbance,
            dt,
            n_steps: n as usize,
            substeps,
            t_start_metrics,
            x0,
        })
    }

    /// Runs the scenario; `trace_every` = 0 records no trace.
    pub fn run(&mut self, trace_every: usize) -> SimResult {
        let trace = (trace_every > 0).then(Trace::default);
        self.run_with(trace_every, trace)
    }

    /// Runs the scenario, recording into `trace` (allocated by the caller).
    pub fn run_into(&mut self, trace_every: usize, trace: Trace) -> SimResult {
        self.run_with(trace_every.max(1), Some(trace))
    }

    fn run_with(&mut self, trace_every: usize, trace: Option<Trace>) -> SimResult {
        // Hardware FMA where the CPU has it; elsewhere mul_add is libm's
        // exactly rounded fma: slower, the same bits.
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports FMA, checked just above.
                return unsafe { self.run_fma(trace_every, trace) };
            }
        }
        self.run_impl(trace_every, trace)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma")]
    unsafe fn run_fma(&mut self, trace_every: usize, trace: Option<Trace>) -> SimResult {
        self.run_impl(trace_every, trace)
    }

    #[inline(always)]
    fn run_impl(&mut self, trace_every: usize, mut trace: Option<Trace>) -> SimResult {
        let dt = self.dt;
        let n = self.n_steps;
        let subs = self.substeps;
        let h = dt / subs as f64;
        let per_step = 2 * subs;
        let mut zb = vec![0.0; per_step * BLOCK + 1];
        let mut vb = vec![0.0; per_step * BLOCK + 1];
        let mut block_start = 0usize;
        let mut x = self.x0;
        let mut k1 = State::zeros();
        let mut scratch = State::zeros();
        let mut rk = Rk4::new();
        let mut metrics = Metrics::new();
        let needs_a2 = self.controller.needs_acceleration();
        let first_metric_step = ((self.t_start_metrics / dt) * (1.0 - 1e-12))
            .ceil()
            .max(1.0) as usize;
        let damper = &self.mount.damper;
        let mut status = Status::Ok;
        let mut diverged_at = f64::NAN;
        let mut steps_done = 0u64;

        for k in 0..=n {
            if k % BLOCK == 0 && k < n {
                block_start = k;
                let count = BLOCK.min(n - k);
                let len = per_step * count + 1;
                self.disturbance
                    .fill(k as f64 * dt, 0.5 * h, &mut zb[..len], &mut vb[..len]);
            }
            let j = per_step * (k - block_start);
            let (z0, v0) = (zb[j], vb[j]);
            let mut meas = Measurement {
                z0,
                v0,
                z1: x[Z1],
                v1: x[V1],
                z2: x[Z2],
                v2: x[V2],
                a2: 0.0,
            };
            if needs_a2 {
                let u = StageInput {
                    z0,
                    v0,
                    cmd: self.controller.command(),
                };
                meas.a2 = self.mount.eval(&x, &u, &mut scratch).a2;
            }
            let cmd = self.controller.update(k, &meas);
            if k == 0 {
                damper.init_state(&mut x, cmd);
            }
            let u0 = StageInput { z0, v0, cmd };
            let out: Outputs = self.mount.eval(&x, &u0, &mut k1);
            if k >= first_metric_step {
                metrics.record(&Point {
                    z0,
                    z1: x[Z1],
                    z2: x[Z2],
                    v2: x[V2],
                    a2: out.a2,
                    f2: out.f2,
                    damper_power: out.damper_force * (x[V2] - x[V1]),
                    cmd,
                    saturated: cmd <= damper.cmd_min || cmd >= damper.cmd_max,
                    lifted: out.lifted,
                });
            }
            if let Some(tr) = trace.as_mut() {
                if k % trace_every == 0 {
                    tr.t.push(k as f64 * dt);
                    tr.z0.push(z0);
                    tr.v0.push(v0);
                    tr.z1.push(x[Z1]);
                    tr.v1.push(x[V1]);
                    tr.z2.push(x[Z2]);
                    tr.v2.push(x[V2]);
                    tr.a2.push(out.a2);
                    tr.cmd.push(cmd);
                    tr.beta2.push(damper.coefficient(out.effective_cmd));
                    tr.damper_force.push(out.damper_force);
                    tr.f2.push(out.f2);
                }
            }
            if k == n {
                break;
            }
            for s in 0..subs {
                let jj = j + 2 * s;
                if s > 0 {
                    let u = StageInput {
                        z0: zb[jj],
                        v0: vb[jj],
                        cmd,
                    };
                    self.mount.eval(&x, &u, &mut k1);
                }
                let um = StageInput {
                    z0: zb[jj + 1],
                    v0: vb[jj + 1],
                    cmd,
                };
                let u1 = StageInput {
                    z0: zb[jj + 2],
                    v0: vb[jj + 2],
                    cmd,
                };
                rk.step_with_k1(&self.mount, &mut x, h, &k1, &um, &u1);
            }
            steps_done += 1;
            let finite = x.iter().all(|v| v.is_finite());
            if !finite || x[Z1].abs() > DIVERGENCE_LIMIT || x[Z2].abs() > DIVERGENCE_LIMIT {
                status = Status::Diverged;
                diverged_at = (k + 1) as f64 * dt;
                break;
            }
        }
        let values = match status {
            Status::Ok => metrics.finish(dt),
            Status::Diverged => [f64::NAN; N_METRICS],
        };
        SimResult {
            metrics: values,
            status,
            diverged_at,
            steps: steps_done,
            trace,
        }
    }
}

/// Largest trace `simulate` allocates (bytes): 12 float64 columns. A longer
/// trace is a config error that suggests a decimation (README "simulate").
pub const MAX_TRACE_BYTES: u64 = 2 << 30;

impl Trace {
    /// Rows of a trace of `n_steps` steps kept every `every` (t = 0 included).
    pub fn rows(n_steps: usize, every: usize) -> u64 {
        n_steps as u64 / every.max(1) as u64 + 1
    }

    /// An empty trace with room for `rows` rows, or a config error (never an
    /// allocation abort) when they exceed `MAX_TRACE_BYTES` or the memory.
    pub fn with_rows(rows: u64, n_steps: usize, every: usize) -> Result<Trace> {
        let bytes = rows.saturating_mul(8 * Trace::default().columns().len() as u64);
        let advice = |what: &str| {
            // rows scale as 1/every: this many times fewer fit under the limit
            let k = (every as u64).saturating_mul(bytes / MAX_TRACE_BYTES + 1);
            Error::config(
                "every",
                format!(
                    "the trace of {} steps kept every {every} would take {:.3} GB ({rows} rows \
                     x 12 float64 columns), {what}; keep one step in {k} (--every {k}) \
                     or shorten run.t_end",
                    n_steps,
                    bytes as f64 / 1e9
                ),
            )
        };
        if bytes > MAX_TRACE_BYTES {
            return Err(advice(&format!(
                "more than the limit of {:.3} GB",
                MAX_TRACE_BYTES as f64 / 1e9
            )));
        }
        let mut tr = Trace::default();
        let n = rows as usize;
        for col in [
            &mut tr.t,
            &mut tr.z0,
            &mut tr.v0,
            &mut tr.z1,
            &mut tr.v1,
            &mut tr.z2,
            &mut tr.v2,
            &mut tr.a2,
            &mut tr.cmd,
            &mut tr.beta2,
            &mut tr.damper_force,
            &mut tr.f2,
        ] {
            col.try_reserve_exact(n)
                .map_err(|_| advice("more memory than is available"))?;
        }
        Ok(tr)
    }
}

/// Builds and runs one scenario. The trace is allocated up front (its size is
/// known), so a trace too large for the memory is an error, not an abort.
pub fn simulate(p: &Params, seed: u64, trace_every: usize) -> Result<SimResult> {
    let mut s = Scenario::from_params(p, seed)?;
    if trace_every == 0 {
        return Ok(s.run(0));
    }
    let rows = Trace::rows(s.n_steps, trace_every);
    let trace = Trace::with_rows(rows, s.n_steps, trace_every)?;
    Ok(s.run_into(trace_every, trace))
}

#[cfg(test)]
mod trace_limit_tests {
    use super::*;

    #[test]
    fn a_trace_past_the_limit_is_a_config_error_naming_every() {
        let rows = Trace::rows(1_000_000_000, 1);
        assert_eq!(rows, 1_000_000_001);
        let e = Trace::with_rows(rows, 1_000_000_000, 1).unwrap_err();
        assert_eq!(e.key(), "every");
        let text = e.to_string();
        // 96 GB over a 2.147 GB limit: the advice is every 45th step at least.
        assert!(text.contains("--every 45"), "{text}");
    }

    #[test]
    fn a_trace_under_the_limit_is_reserved_whole() {
        let tr = Trace::with_rows(Trace::rows(999, 10), 999, 10).unwrap();
        assert_eq!(Trace::rows(999, 10), 100);
        assert!(tr.f2.capacity() >= 100 && tr.t.is_empty());
    }
}
