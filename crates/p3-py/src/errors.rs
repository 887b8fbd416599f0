//! The `p3.P3Error` hierarchy and the mapping from the core's error enum.

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

create_exception!(
    _core,
    P3Error,
    PyValueError,
    "Base class of every error p3 raises for bad input."
);
create_exception!(_core, ShapeError, P3Error, "An array has the wrong shape.");
create_exception!(_core, DTypeError, P3Error, "An array has the wrong dtype.");
create_exception!(
    _core,
    NonFiniteError,
    P3Error,
    "A value that must be finite is NaN or infinite."
);
create_exception!(
    _core,
    UnknownNameError,
    P3Error,
    "A shape, task or other name that is not registered; the message lists the known ones."
);
create_exception!(
    _core,
    InvalidParameterError,
    P3Error,
    "A parameter is out of range or inconsistent."
);

pub fn to_pyerr(e: p3_core::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        p3_core::Error::Shape { .. } => ShapeError::new_err(msg),
        p3_core::Error::NonFinite { .. } => NonFiniteError::new_err(msg),
        p3_core::Error::InvalidParameter { .. } => InvalidParameterError::new_err(msg),
        p3_core::Error::UnknownName { .. } => UnknownNameError::new_err(msg),
    }
}

/// `Result` of the core into `PyResult`.
pub trait IntoPy<T> {
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for p3_core::Result<T> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_pyerr)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("P3Error", py.get_type::<P3Error>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("DTypeError", py.get_type::<DTypeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add(
        "InvalidParameterError",
        py.get_type::<InvalidParameterError>(),
    )?;
    m.add("UnknownNameError", py.get_type::<UnknownNameError>())?;
    Ok(())
}
