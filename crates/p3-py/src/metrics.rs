//! Bindings of `p3_core::metrics`: batched errors in mm and degrees.

use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use p3_core::metrics::{self, Columns, Units};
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

/// Runs a core metric that writes millimetres and degrees straight into three fresh columns of `n`
/// entries, which become the numpy arrays (moved, not copied), with the GIL released meanwhile.
fn columns<'py>(
    py: Python<'py>,
    n: usize,
    run: impl Send + FnOnce(Columns<'_>) -> p3_core::Result<()>,
) -> PyResult<Errors<'py>> {
    // Zeroed allocations of this size are fresh pages from the OS: nothing is written twice.
    let (mut t, mut r, mut h) = (vec![0.0; n], vec![0.0; n], vec![false; n]);
    py.detach(|| {
        run(Columns {
            translation: &mut t,
            rotation: &mut r,
            flag: &mut h,
        })
    })
    .py_err()?;
    Ok((
        to_numpy(py, t, &[n])?,
        to_numpy(py, r, &[n])?,
        to_numpy(py, h, &[n])?,
    ))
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
    columns(py, p.len() / 3, |out| {
        metrics::attention_errors_into(s, &p, Units::MM_DEG, out)
    })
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
    columns(py, p.len() / 3, |out| {
        metrics::transport_errors_into(s, object_index, &true_pick.0, &p, Units::MM_DEG, out)
    })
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
    columns(py, p.len() / 3, |out| {
        metrics::execution_errors_into(s, object_index, &p, Units::MM_DEG, out)
    })
}
