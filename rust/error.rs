//! The one error type of the core. User input never panics: every bad value
//! becomes an `Error` naming the dotted config key it came from.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A parameter value breaks a rule; `key` is the dotted config path.
    #[error("{key}: {rule}")]
    Config { key: String, rule: String },
    /// A required parameter was not supplied.
    #[error("{0}: missing")]
    Missing(String),
    /// A key the schema does not know (with the nearest known key).
    #[error("{key}: {}", unknown_rule(.suggestion))]
    Unknown {
        key: String,
        suggestion: Option<String>,
    },
}

fn unknown_rule(suggestion: &Option<String>) -> String {
    match suggestion {
        Some(s) => format!("unknown key (did you mean {s}?)"),
        None => "unknown key".to_string(),
    }
}

impl Error {
    pub fn config(key: impl Into<String>, rule: impl Into<String>) -> Self {
        Error::Config {
            key: key.into(),
            rule: rule.into(),
        }
    }
    /// The dotted key the error is about.
    pub fn key(&self) -> &str {
        match self {
            Error::Config { key, .. } => key,
            Error::Missing(key) => key,
            Error::Unknown { key, .. } => key,
        }
    }

    /// What is wrong, without the key.
    pub fn rule(&self) -> String {
        match self {
            Error::Config { rule, .. } => rule.clone(),
            Error::Missing(_) => "missing".to_string(),
            Error::Unknown { suggestion, .. } => unknown_rule(suggestion),
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
