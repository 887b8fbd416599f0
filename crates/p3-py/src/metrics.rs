//! Bindings of `p3_core::metrics`: batched errors in mm and degrees.

use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use p3_core::metrics::{self, PoseError};
use pyo3::prelude::*;

use crate::arrays::{rows, to_numpy};
use crate::errors::IntoPy;
use crate::oracle::PyScene;
use crate::se2::PySE2;

type Errors<'py> = (
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<bool>>,
);

fn to_arrays<'py, T>(
    py: Python<'py>,
    errors: &[T],
    f: impl Fn(&T) -> (f64, f64, bool),
) -> PyResult<Errors<'py>> {
    let n = errors.len();
    let (mut t, mut r, mut h) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for e in errors {
        let (a, b, c) = f(e);
        t.push(a * 1e3);
        r.push(b.to_degrees());
        h.push(c);
    }
    Ok((
        to_numpy(py, t, &[n])?,
        to_numpy(py, r, &[n])?,
        to_numpy(py, h, &[n])?,
    ))
}

fn pose_errors<'py>(py: Python<'py>, errors: &[PoseError]) -> PyResult<Errors<'py>> {
    to_arrays(py, errors, |e| (e.translation, e.rotation, e.hit))
}

/// `(translation_mm, rotation_deg, hit)` of `(N, 3)` predicted picks.
#[pyfunction]
pub fn attention_error<'py>(
    py: Python<'py>,
    scene: &PyScene,
    picks: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Errors<'py>> {
    let p = rows(&picks, "picks", 3)?;
    let s = &scene.0;
    let errors = py.detach(|| metrics::attention_errors(s, &p)).py_err()?;
    pose_errors(py, &errors)
}

/// `(translation_mm, rotation_deg, hit)` of `(N, 3)` predicted places of one object.
#[pyfunction]
pub fn transport_error<'py>(
    py: Python<'py>,
    scene: &PyScene,
    object_index: usize,
    true_pick: PySE2,
    places: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Errors<'py>> {
    let p = rows(&places, "places", 3)?;
    let s = &scene.0;
    let errors = py
        .detach(|| metrics::transport_errors(s, object_index, &true_pick.0, &p))
        .py_err()?;
    pose_errors(py, &errors)
}

/// `(translation_mm, rotation_deg, inside)` of `(N, 3)` final poses of one object.
#[pyfunction]
pub fn execution_error<'py>(
    py: Python<'py>,
    scene: &PyScene,
    object_index: usize,
    final_poses: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Errors<'py>> {
    let p = rows(&final_poses, "final_poses", 3)?;
    let s = &scene.0;
    let errors = py
        .detach(|| metrics::execution_errors(s, object_index, &p))
        .py_err()?;
    to_arrays(py, &errors, |e| (e.translation, e.rotation, e.inside))
}
