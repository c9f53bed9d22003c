//! Flat, dotted-key parameters of one scenario, as Python's resolved config
//! hands them over: numbers (`plant.m1`), options (`controller.law`) and
//! sampled arrays (`disturbance.t` of a recorded file). Every getter returns a
//! keyed `Error` instead of panicking. The schema getters (`get`, `get_or`,
//! `get_opt`, `pick`) take the key's rule and default from
//! [`crate::schema`], and [`Params::check_known`] refuses a key the schema
//! does not know.

use rustc_hash::FxHashMap as HashMap;

use crate::error::{Error, Result};
use crate::schema::{self, Default, Key, Type};

#[derive(Debug, Clone, Default)]
pub struct Params {
    pub nums: HashMap<String, f64>,
    pub opts: HashMap<String, String>,
    pub arrays: HashMap<String, Vec<f64>>,
}

impl Params {
    pub fn new() -> Self {
        Self::default()
    }

    /// The reference plant — m1 = 50 kg, m2 = 500 kg, C1 = 2e6 N/m,
    /// C2 = 2e5 N/m, β1 = 2e3 N·s/m, unilateral contact with gravity — under a
    /// 1 mm, 15 Hz harmonic base motion for 1 s at dt = 1e-4 s: where tests
    /// and benches start before adding their damper and controller keys.
    pub fn reference_plant() -> Self {
        Params::new()
            .with("run.t_end", 1.0)
            .with("run.dt", 1e-4)
            .with("plant.m1", 50.0)
            .with("plant.m2", 500.0)
            .with("plant.c1", 2e6)
            .with("plant.c2", 2e5)
            .with("plant.beta1", 2e3)
            .with("disturbance.amplitude", 1e-3)
            .with("disturbance.freq_hz", 15.0)
            .with_opt("disturbance.kind", "harmonic")
            .with_opt("plant.contact", "unilateral")
    }

    /// Builder used by tests and benches.
    pub fn with(mut self, key: &str, value: f64) -> Self {
        self.nums.insert(key.to_string(), value);
        self
    }

    pub fn with_opt(mut self, key: &str, value: &str) -> Self {
        self.opts.insert(key.to_string(), value.to_string());
        self
    }

    pub fn with_array(mut self, key: &str, value: Vec<f64>) -> Self {
        self.arrays.insert(key.to_string(), value);
        self
    }

    pub fn set(&mut self, key: &str, value: f64) {
        self.nums.insert(key.to_string(), value);
    }

    pub fn has(&self, key: &str) -> bool {
        self.nums.contains_key(key) || self.opts.contains_key(key) || self.arrays.contains_key(key)
    }

    pub fn opt(&self, key: &str) -> Option<&str> {
        self.opts.get(key).map(String::as_str)
    }
}

/// Reading through the schema: the key's rule and default come from its row.
impl Params {
    /// The schema row of `key` (a key the core reads but the schema lacks is
    /// a core bug; reported as a config error, never a panic).
    fn spec(key: &str) -> Result<&'static Key> {
        schema::lookup(key)
            .ok_or_else(|| Error::config(key, "is read by the core but missing from its schema"))
    }

    /// Refuse a key the schema does not know, suggesting the nearest one.
    pub fn check_known(&self) -> Result<()> {
        let mut keys: Vec<&String> = self
            .nums
            .keys()
            .chain(self.opts.keys())
            .chain(self.arrays.keys())
            .filter(|k| !schema::is_known(k))
            .collect();
        keys.sort();
        match keys.first() {
            None => Ok(()),
            Some(k) => Err(Error::Unknown {
                key: k.to_string(),
                suggestion: schema::suggest(k),
            }),
        }
    }

    /// Checks `v` against the key's rule.
    fn obey(key: &str, spec: &Key, v: f64) -> Result<f64> {
        if v.is_nan() {
            return Err(Error::config(key, "must be a number, got NaN"));
        }
        if v.is_infinite() && !spec.rule.inf_ok {
            return Err(Error::config(key, format!("must be finite, got {v}")));
        }
        if spec.ty == Type::Integer && (v.fract() != 0.0 || !spec.rule.holds(v)) {
            return Err(Error::config(
                key,
                format!("must be an integer {}, got {v}", spec.rule.text()),
            ));
        }
        if !spec.rule.holds(v) {
            return Err(Error::config(
                key,
                format!("must be {}, got {v}", spec.rule.text()),
            ));
        }
        Ok(v)
    }

    /// A number, its schema default when absent (a key without one is missing).
    pub fn get(&self, key: &str) -> Result<f64> {
        let spec = Self::spec(key)?;
        match (self.nums.get(key), spec.default) {
            (Some(v), _) => Self::obey(key, spec, *v),
            (None, Default::Number(d)) => Ok(d),
            (None, _) => Err(Error::Missing(key.to_string())),
        }
    }

    /// A number under the schema's rule, `default` when absent (a default
    /// that depends on other keys: a preset, the damper's range).
    pub fn get_or(&self, key: &str, default: f64) -> Result<f64> {
        let spec = Self::spec(key)?;
        match self.nums.get(key) {
            Some(v) => Self::obey(key, spec, *v),
            None => Ok(default),
        }
    }

    /// A number under the schema's rule, None when absent.
    pub fn get_opt(&self, key: &str) -> Result<Option<f64>> {
        let spec = Self::spec(key)?;
        self.nums
            .get(key)
            .map(|v| Self::obey(key, spec, *v))
            .transpose()
    }

    /// A choice key's value, its schema default when absent.
    pub fn pick(&self, key: &str) -> Result<&str> {
        let spec = Self::spec(key)?;
        let Type::Choice(choices) = spec.ty else {
            return Err(Error::config(key, "is not a choice in the core's schema"));
        };
        let v = match (self.opt(key), spec.default) {
            (Some(v), _) => v,
            (None, Default::Text(d)) => d,
            (None, _) => return Err(Error::Missing(key.to_string())),
        };
        match choices.iter().find(|c| **c == v) {
            Some(c) => Ok(c),
            None => Err(Error::config(
                key,
                format!("must be one of {}, got {v:?}", choices.join(", ")),
            )),
        }
    }

    /// A names key's list (`Type::Names`: names of its set, none twice, at
    /// least one), given as one option of comma-separated names; None when
    /// absent (the key's "unset" default).
    pub fn names(&self, key: &str) -> Result<Option<Vec<&'static str>>> {
        let spec = Self::spec(key)?;
        let Type::Names(allowed) = spec.ty else {
            return Err(Error::config(
                key,
                "is not a list of names in the core's schema",
            ));
        };
        let Some(v) = self.opt(key) else {
            return Ok(None);
        };
        let given: Vec<&str> = if v.is_empty() {
            Vec::new()
        } else {
            v.split(',').collect()
        };
        check_names(key, allowed, &given).map(Some)
    }
}

/// The rule of a `Type::Names` key: a non-empty list of distinct names of
/// `allowed` (the messages Python's loader gives too).
pub fn check_names(
    key: &str,
    allowed: &[&'static str],
    given: &[&str],
) -> Result<Vec<&'static str>> {
    if given.is_empty() {
        return Err(Error::config(
            key,
            "must be a non-empty list of names, got []",
        ));
    }
    let mut out: Vec<&'static str> = Vec::with_capacity(given.len());
    for g in given {
        let Some(name) = allowed.iter().find(|a| **a == *g) else {
            return Err(Error::config(
                key,
                format!("unknown name {g:?} (must be one of {})", allowed.join(", ")),
            ));
        };
        if out.contains(name) {
            return Err(Error::config(key, format!("must not list {g:?} twice")));
        }
        out.push(name);
    }
    Ok(out)
}
