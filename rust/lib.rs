//! mrsweep's numerical core: a two-mass vibration mount with an MR damper,
//! its controllers and disturbances, integrated by fixed-step RK4 with
//! online metrics, and a batch runner for chunks of a sweep. The physics is
//! plain Rust; the pyo3 binding (`python` feature) is a thin layer apart.

pub mod batch;
pub mod controller;
pub mod damper;
pub mod disturbance;
pub mod error;
pub mod force;
pub mod integrator;
pub mod kernel;
pub mod lanes;
pub mod metrics;
pub mod model;
pub mod model_laws;
pub mod params;
pub mod real;
pub mod rng;
pub mod scenario;
pub mod schema;
pub mod select;
pub mod simd;
pub mod spring;
pub mod stability;
pub mod state;
pub mod substeps;
pub mod tanh;
pub mod weighting;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
pub use params::Params;
pub use scenario::{simulate, Scenario, SimResult};

#[cfg(test)]
mod columns_tests;
#[cfg(test)]
mod force_tests;
#[cfg(test)]
pub(crate) mod lane_matrix_tests;
#[cfg(test)]
pub(crate) mod physics_tests;
#[cfg(test)]
mod truth_tests;
