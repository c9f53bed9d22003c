//! The pyo3 binding, `mrsweep._core`: converts at the boundary, releases the
//! GIL around the physics (one helper), maps each core error kind to its
//! `mrsweep.errors` class (one `From`; all are ConfigError, a ValueError,
//! with `.key`, `.rule`, `.case`) and exports the config schema. Python's
//! `mrsweep` wraps these into its public API.

use std::collections::HashMap;

use numpy::{IntoPyArray, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::batch::{build_scenarios, lane_order, run_batch};
use crate::damper::{Damper, BOUC_WEN_PRESETS};
use crate::error::Error;
use crate::metrics::{Columns, MetricConfig, METRIC_DEFINITIONS, METRIC_NAMES, METRIC_UNITS};
use crate::model::{Plant, RK4_STABILITY_LIMIT};
use crate::params::Params;
use crate::scenario::{simulate, Scenario};
use crate::schema::{self, Default, Role, Type, SECTIONS};

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        Python::attach(|py| config_error(py, &e).unwrap_or_else(|err| err))
    }
}

/// The error as an instance of its class in `mrsweep.errors` (one class per
/// error kind, every one a ConfigError): structured, never a string to split.
fn config_error(py: Python<'_>, e: &Error) -> PyResult<PyErr> {
    let errors = py.import("mrsweep.errors")?;
    let (class, extra) = match e {
        Error::Config { .. } => ("ConfigError", None),
        Error::Missing(_) => ("MissingKeyError", None),
        Error::Unknown { suggestion, .. } => ("UnknownKeyError", suggestion.clone()),
    };
    let kwargs = PyDict::new(py);
    if let Some(s) = extra {
        kwargs.set_item("suggestion", s)?;
    }
    let exc = errors
        .getattr(class)?
        .call((e.key(), e.rule()), Some(&kwargs))?;
    Ok(PyErr::from_value(exc))
}

/// Runs `f` with the GIL released and maps its error.
fn detached<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: Send + FnOnce() -> crate::Result<T>,
{
    py.detach(f).map_err(PyErr::from)
}

fn to_params(
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    arrays: Option<HashMap<String, PyReadonlyArray1<'_, f64>>>,
) -> PyResult<Params> {
    let mut p = Params {
        nums: params.into_iter().collect(),
        opts: options.into_iter().collect(),
        arrays: std::default::Default::default(),
    };
    for (key, a) in arrays.unwrap_or_default() {
        p.arrays.insert(key, a.as_array().to_vec());
    }
    Ok(p)
}

/// The metric columns these params select (`metrics.columns`): the only
/// ones handed back.
fn selected(p: &Params) -> PyResult<Columns> {
    Ok(MetricConfig::from_params(p)?.columns)
}

/// The computed metrics of a result, by name: the selected columns only.
fn computed<T>(
    p: &Params,
    metrics: impl IntoIterator<Item = T>,
) -> PyResult<Vec<(&'static str, T)>> {
    let columns = selected(p)?;
    Ok(METRIC_NAMES
        .iter()
        .zip(metrics)
        .enumerate()
        .filter(|(i, _)| columns & 1 << i != 0)
        .map(|(_, (name, value))| (*name, value))
        .collect())
}

/// Builds (but does not run) a scenario: the core's own validation, so a
/// config error is caught before anything is written.
#[pyfunction(name = "check")]
#[pyo3(signature = (options, params, arrays = None))]
fn check_py<'py>(
    py: Python<'py>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    arrays: Option<HashMap<String, PyReadonlyArray1<'py, f64>>>,
) -> PyResult<()> {
    let p = to_params(options, params, arrays)?;
    detached(py, || Scenario::from_params(&p, 0).map(|_| ()))
}

/// One scenario: returns (metrics dict, trace dict of arrays or None).
#[pyfunction(name = "simulate")]
#[pyo3(signature = (options, params, seed, every = 1, arrays = None))]
fn simulate_py<'py>(
    py: Python<'py>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    seed: u64,
    every: usize,
    arrays: Option<HashMap<String, PyReadonlyArray1<'py, f64>>>,
) -> PyResult<(Bound<'py, PyDict>, Option<Bound<'py, PyDict>>)> {
    let p = to_params(options, params, arrays)?;
    let result = detached(py, || simulate(&p, seed, every))?;
    let metrics = PyDict::new(py);
    for (name, value) in computed(&p, result.metrics)? {
        metrics.set_item(name, value)?;
    }
    metrics.set_item("status", result.status.as_str())?;
    metrics.set_item("diverged_at", result.diverged_at)?;
    metrics.set_item("steps", result.steps)?;
    let trace = match result.trace {
        None => None,
        Some(tr) => {
            let d = PyDict::new(py);
            for (name, col) in tr.columns() {
                d.set_item(name, col.clone().into_pyarray(py))?;
            }
            Some(d)
        }
    };
    Ok((metrics, trace))
}

/// A chunk's swept columns as the core takes them (key, values).
fn column_slices<'a>(
    columns: &'a HashMap<String, PyReadonlyArray1<'_, f64>>,
) -> PyResult<Vec<(&'a str, &'a [f64])>> {
    columns
        .iter()
        .map(|(k, v)| Ok((k.as_str(), v.as_slice()?)))
        .collect()
}

/// A chunk: base params, swept columns and seeds in; metric columns out.
#[pyfunction(name = "run_batch")]
#[pyo3(signature = (options, params, columns, seeds, arrays = None))]
fn run_batch_py<'py>(
    py: Python<'py>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    columns: HashMap<String, PyReadonlyArray1<'py, f64>>,
    seeds: PyReadonlyArray1<'py, u64>,
    arrays: Option<HashMap<String, PyReadonlyArray1<'py, f64>>>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = to_params(options, params, arrays)?;
    let cols = column_slices(&columns)?;
    let seeds = seeds.as_slice()?;
    let out = detached(py, || run_batch(&p, &cols, seeds))?;
    let d = PyDict::new(py);
    for (name, col) in computed(&p, out.metrics)? {
        d.set_item(name, col.into_pyarray(py))?;
    }
    d.set_item("status", out.status.into_pyarray(py))?;
    d.set_item("diverged_at", out.diverged_at.into_pyarray(py))?;
    d.set_item("steps", out.steps)?;
    Ok(d)
}

/// The order `run_batch` runs a chunk's scenarios in (block key, seed,
/// index; lane blocks are runs of it): `validate` times one block from it.
#[pyfunction(name = "lane_order")]
#[pyo3(signature = (options, params, columns, seeds, arrays = None))]
fn lane_order_py<'py>(
    py: Python<'py>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    columns: HashMap<String, PyReadonlyArray1<'py, f64>>,
    seeds: PyReadonlyArray1<'py, u64>,
    arrays: Option<HashMap<String, PyReadonlyArray1<'py, f64>>>,
) -> PyResult<Bound<'py, numpy::PyArray1<u64>>> {
    let p = to_params(options, params, arrays)?;
    let cols = column_slices(&columns)?;
    let seeds = seeds.as_slice()?;
    let scenarios = build_scenarios(&p, &cols, seeds)?;
    let order: Vec<u64> = lane_order(&scenarios, seeds)
        .into_iter()
        .map(|i| i as u64)
        .collect();
    Ok(order.into_pyarray(py))
}

/// Default of a key as a Python value (None when unset or required).
fn default_value<'py>(py: Python<'py>, k: &schema::Key) -> PyResult<Bound<'py, PyAny>> {
    Ok(match k.default {
        Default::Number(v) if matches!(k.ty, Type::Integer) => {
            (v as i64).into_pyobject(py)?.into_any()
        }
        Default::Number(v) => v.into_pyobject(py)?.into_any(),
        Default::Text(t) => t.into_pyobject(py)?.into_any(),
        Default::Required | Default::Unset(_) => py.None().into_bound(py),
    })
}

/// A bound of an integer rule as a Python int (u64::MAX for the seed's).
fn int_bound<'py>(py: Python<'py>, v: f64) -> PyResult<Bound<'py, PyAny>> {
    Ok(if !v.is_finite() {
        py.None().into_bound(py)
    } else if v >= u64::MAX as f64 {
        u64::MAX.into_pyobject(py)?.into_any()
    } else {
        (v as i64).into_pyobject(py)?.into_any()
    })
}

/// The config schema (see `rust/schema.rs`): sections, each with its keys,
/// and the Bouc–Wen presets.
#[pyfunction(name = "schema")]
fn schema_py(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let sections = PyList::empty(py);
    for s in SECTIONS {
        let keys = PyList::empty(py);
        for k in s.keys {
            let d = PyDict::new(py);
            d.set_item("name", k.name)?;
            d.set_item("type", k.ty.name())?;
            if let Type::Choice(c) | Type::Names(c) = k.ty {
                d.set_item("choices", c.to_vec())?;
            } else {
                d.set_item("choices", py.None())?;
            }
            let r = PyDict::new(py);
            if matches!(k.ty, Type::Integer | Type::Integers) {
                r.set_item("lo", int_bound(py, k.rule.lo)?)?;
                r.set_item("hi", int_bound(py, k.rule.hi)?)?;
            } else {
                r.set_item("lo", k.rule.lo)?;
                r.set_item("hi", k.rule.hi)?;
            }
            r.set_item("lo_open", k.rule.lo_open)?;
            r.set_item("hi_open", k.rule.hi_open)?;
            r.set_item("inf_ok", k.rule.inf_ok)?;
            r.set_item("random_ok", k.rule.random_ok)?;
            r.set_item("text", k.rule.text())?;
            d.set_item("rule", r)?;
            d.set_item("required", matches!(k.default, Default::Required))?;
            d.set_item("default", default_value(py, k)?)?;
            let note = match k.default {
                Default::Unset(n) => Some(n),
                _ => None,
            };
            d.set_item("default_note", note)?;
            d.set_item("unit", k.unit)?;
            d.set_item("only", k.only.to_vec())?;
            d.set_item("core", k.core)?;
            let role = match k.role {
                Role::Plain => None,
                Role::CommandMin => Some("command_min"),
                Role::CommandMax => Some("command_max"),
            };
            d.set_item("role", role)?;
            d.set_item("doc", k.doc)?;
            keys.append(d)?;
        }
        let sd = PyDict::new(py);
        sd.set_item("name", s.name)?;
        sd.set_item("selector", s.selector)?;
        sd.set_item("in_case", s.in_case)?;
        sd.set_item("optional", s.optional)?;
        sd.set_item("doc", s.doc)?;
        sd.set_item("keys", keys)?;
        sections.append(sd)?;
    }
    let presets = PyDict::new(py);
    for (name, values) in BOUC_WEN_PRESETS {
        let d = PyDict::new(py);
        for (k, v) in values.iter() {
            d.set_item(*k, *v)?;
        }
        presets.set_item(*name, d)?;
    }
    let out = PyDict::new(py);
    out.set_item("sections", sections)?;
    out.set_item("presets", presets)?;
    out.set_item("recorded_columns", schema::RECORDED_COLUMNS.to_vec())?;
    out.set_item("force_columns", crate::force::FORCE_COLUMNS.to_vec())?;
    let measure = PyDict::new(py);
    for (k, u) in schema::MEASURE_UNITS {
        measure.set_item(*k, *u)?;
    }
    out.set_item("measure_units", measure)?;
    let derived = PyDict::new(py);
    for (name, count) in schema::DERIVED {
        derived.set_item(*name, *count)?;
    }
    out.set_item("derived", derived)?;
    Ok(out)
}

/// What the core's damper is for these keys: its command range and unit,
/// and the viscous coefficient its linear part gives at `command` (default:
/// the lowest command) — for the tuner's ranges and the FRF's settling bound.
#[pyfunction(name = "damper_properties")]
#[pyo3(signature = (options, params, command = None))]
fn damper_properties_py(
    py: Python<'_>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
    command: Option<f64>,
) -> PyResult<Bound<'_, PyDict>> {
    let p = to_params(options, params, None)?;
    let d = Damper::from_params(&p)?;
    let cmd = command.unwrap_or(d.cmd_min);
    let out = PyDict::new(py);
    out.set_item("command_min", d.cmd_min)?;
    out.set_item("command_max", d.cmd_max)?;
    out.set_item("command_unit", d.command_unit())?;
    out.set_item("linear_damping", d.linear_damping(cmd))?;
    Ok(out)
}

/// The plant of these keys: its undamped natural frequencies (rad/s,
/// ascending) and RK4's step limit for the highest.
#[pyfunction(name = "plant_properties")]
fn plant_properties_py(
    py: Python<'_>,
    options: HashMap<String, String>,
    params: HashMap<String, f64>,
) -> PyResult<Bound<'_, PyDict>> {
    let p = to_params(options, params, None)?;
    let plant = Plant::from_params(&p)?;
    let (lo, hi) = plant.natural_frequencies();
    let out = PyDict::new(py);
    out.set_item("natural_frequencies", (lo, hi))?;
    out.set_item("rk4_dt_limit", RK4_STABILITY_LIMIT / hi)?;
    Ok(out)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("METRIC_NAMES", METRIC_NAMES.to_vec())?;
    m.add("METRIC_UNITS", METRIC_UNITS.to_vec())?;
    m.add("METRIC_DEFINITIONS", METRIC_DEFINITIONS.to_vec())?;
    // ISO 10816-3:2009 zone boundaries (mm/s) by [group - 1][support], the
    // supports in ISO10816_SUPPORTS order (rust/weighting.rs).
    let zones: Vec<Vec<Vec<f64>>> = crate::weighting::ISO10816_ZONES
        .iter()
        .map(|g| g.iter().map(|s| s.to_vec()).collect())
        .collect();
    m.add("ISO10816_ZONES", zones)?;
    m.add(
        "ISO10816_SUPPORTS",
        crate::weighting::ISO10816_SUPPORTS.to_vec(),
    )?;
    m.add_function(wrap_pyfunction!(check_py, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_py, m)?)?;
    m.add_function(wrap_pyfunction!(run_batch_py, m)?)?;
    m.add_function(wrap_pyfunction!(lane_order_py, m)?)?;
    m.add_function(wrap_pyfunction!(schema_py, m)?)?;
    m.add_function(wrap_pyfunction!(damper_properties_py, m)?)?;
    m.add_function(wrap_pyfunction!(plant_properties_py, m)?)?;
    Ok(())
}
