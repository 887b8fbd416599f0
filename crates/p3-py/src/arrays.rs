//! numpy <-> slice conversions with shape checks that name the argument.

use std::borrow::Cow;

use numpy::{
    AllowTypeChange, Element, PyArray1, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods,
    PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::{DTypeError, ShapeError};

fn describe(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    }
}

/// The array's data as a row-major slice, copied only when the array is not C-contiguous.
///
/// `as_slice` alone is not enough: it also accepts Fortran-ordered arrays (e.g. from `np.argwhere` or
/// a transpose), whose memory order is column-major.
pub fn contiguous<'a, T: Element + Copy>(a: &'a PyReadonlyArrayDyn<'_, T>) -> Cow<'a, [T]> {
    match a.as_slice() {
        Ok(s) if a.is_c_contiguous() => Cow::Borrowed(s),
        _ => Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

/// Checks that `a` has exactly `expected` shape, where `None` matches any length.
pub fn check_shape<T: Element>(
    a: &PyReadonlyArrayDyn<'_, T>,
    name: &str,
    expected: &[Option<usize>],
) -> PyResult<()> {
    let shape = a.shape();
    let ok = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(s, e)| e.is_none_or(|e| e == *s));
    if ok {
        return Ok(());
    }
    let want: Vec<String> = expected
        .iter()
        .map(|e| e.map_or("N".to_owned(), |d| d.to_string()))
        .collect();
    let want = if want.len() == 1 {
        format!("({},)", want[0])
    } else {
        format!("({})", want.join(", "))
    };
    Err(ShapeError::new_err(format!(
        "{name}: expected shape {want}, got {}",
        describe(shape)
    )))
}

/// Checks an `(N, width)` array and returns its rows as one flat slice.
pub fn rows<'a, T: Element + Copy>(
    a: &'a PyReadonlyArrayDyn<'_, T>,
    name: &str,
    width: usize,
) -> PyResult<Cow<'a, [T]>> {
    check_shape(a, name, &[None, Some(width)])?;
    Ok(contiguous(a))
}

/// A flat vector as a numpy array of the given shape.
pub fn to_numpy<'py, T: Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, data).reshape(shape.to_vec())
}

/// `obj` as a float64 array, converted from any integer or float dtype. Booleans, complex numbers,
/// strings and objects are refused with a `DTypeError` naming the argument (numpy's own cast would
/// drop imaginary parts with only a warning).
pub fn real_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyArrayLikeDyn<'py, f64, AllowTypeChange>> {
    let py = obj.py();
    let a = py
        .import("numpy")?
        .call_method1("asarray", (obj,))
        .map_err(|e| ShapeError::new_err(format!("{name}: could not read an array ({e})")))?;
    let dtype = a.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        return Err(DTypeError::new_err(format!(
            "{name}: expected a real numeric array, got dtype {dtype}"
        )));
    }
    a.extract()
}
