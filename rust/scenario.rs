//! One scenario from its parameters to its metrics (and optionally a trace):
//! the fixed-step loop that ties plant, damper, controller, disturbance and
//! metrics together.

use crate::controller::{Controller, Law};
use crate::damper::{Damper, DamperModel};
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
use crate::force::Force;
use crate::kernel;
use crate::metrics::{MetricConfig, Status, N_METRICS};
use crate::model::{Mount, Plant, State, STATE_LEN, V1, V2, Z1, Z2};
use crate::params::Params;
use crate::spring::MrSpring;
use crate::stability::check_damped_step;

/// |z| beyond this (m) counts as divergence.
pub const DIVERGENCE_LIMIT: f64 = 1e3;
/// Steps tabulated per block of base motion.
pub(crate) const BLOCK: usize = 1024;

/// Recorded signals, decimated by `every` (the trace columns of README.md).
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
    pub force: Force,
    pub metrics: MetricConfig,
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
        let disturbance = Disturbance::from_params(p, seed)?;
        let force = Force::from_params(p, seed)?;
        let spring = MrSpring::from_params(p, &plant, &disturbance, &force)?;
        // The step checks see the stiffest element 2 the spring can reach.
        let stiffest = match &spring {
            Some(sp) if sp.k_max > plant.c2 => plant.with_c2(sp.k_max),
            _ => plant.clone(),
        };
        stiffest.check_step(dt)?;
        let damper = Damper::from_params(p)?;
        let substeps = Mount {
            plant: stiffest.clone(),
            damper: damper.clone(),
            spring: None,
        }
        .substeps(dt)?;
        let mount = Mount {
            plant,
            damper,
            spring,
        };
        let damper = &mount.damper;
        let controller = Controller::from_params(p, damper, dt, seed)?;
        if matches!(damper.model, DamperModel::Viscous) {
            // A passive damper only ever holds its command; a controlled one
            // reaches both ends of its range.
            let held = match &controller.law {
                Law::Passive { command } => vec![*command],
                _ => vec![damper.cmd_min, damper.cmd_max],
            };
            check_damped_step(&stiffest, &held, dt)?;
        }
        let metrics = MetricConfig::from_params(p)?;
        let mut x0 = State::zeros();
        for (i, key) in ["z1", "v1", "z2", "v2"].iter().enumerate() {
            x0[[Z1, V1, Z2, V2][i]] = p.get(&format!("run.initial_state.{key}"))?;
        }
        Ok(Scenario {
            mount,
            controller,
            disturbance,
            force,
            metrics,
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

    /// The width-1 instance of the kernel (rust/kernel.rs).
    #[inline(always)]
    fn run_impl(&mut self, trace_every: usize, mut trace: Option<Trace>) -> SimResult {
        let tr = trace.as_mut().map(|t| (t, trace_every));
        let block = [&*self];
        let mut r = match kernel::live_states(self) {
            4 => kernel::run::<f64, 4, false, true, false, { kernel::FULL }>(&block, None, tr),
            5 => kernel::run::<f64, 5, false, true, false, { kernel::FULL }>(&block, None, tr),
            _ => kernel::run::<f64, STATE_LEN, false, true, false, { kernel::FULL }>(
                &block, None, tr,
            ),
        };
        let mut r = r.pop().expect("one result");
        r.trace = trace;
        r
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
