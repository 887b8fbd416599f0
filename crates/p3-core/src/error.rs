//! The one error type of the core. Every variant carries the offending values so that the message
//! alone tells the caller what was expected and what came; the Python binding maps each variant to
//! an exception class of the `p3.P3Error` hierarchy.

use thiserror::Error;

/// Errors of `p3-core`. Nothing in the core panics on bad input: it returns one of these.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// An array or buffer has the wrong shape or length.
    #[error("{name}: expected shape {expected}, got {got}")]
    Shape {
        name: String,
        expected: String,
        got: String,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{name} must be finite, got {value}")]
    NonFinite { name: String, value: String },
    /// A parameter is out of its valid range or inconsistent with others.
    #[error("invalid {name}: {reason}")]
    InvalidParameter { name: String, reason: String },
    /// A name (of a shape, a task, ...) that is not registered.
    #[error("unknown {kind} {name:?}; known: {known}")]
    UnknownName {
        kind: &'static str,
        name: String,
        known: String,
    },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn shape(name: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::Shape {
            name: name.to_owned(),
            expected: expected.into(),
            got: got.into(),
        }
    }

    pub fn invalid(name: &str, reason: impl Into<String>) -> Self {
        Error::InvalidParameter {
            name: name.to_owned(),
            reason: reason.into(),
        }
    }
}

/// Fails with [`Error::NonFinite`] naming `name` unless every value is finite.
pub fn ensure_finite(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().find(|v| !v.is_finite()) {
        None => Ok(()),
        Some(v) => Err(Error::NonFinite {
            name: name.to_owned(),
            value: v.to_string(),
        }),
    }
}

/// Fails with [`Error::Shape`] unless `len` is a multiple of `width` (rows of a flat `(N, width)` buffer).
pub fn ensure_rows(name: &str, len: usize, width: usize) -> Result<usize> {
    if len.is_multiple_of(width) {
        Ok(len / width)
    } else {
        Err(Error::shape(
            name,
            format!("(N, {width})"),
            format!("a buffer of {len} values"),
        ))
    }
}
