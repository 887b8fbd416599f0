//! Bindings of `p3_core::metrics`: batched errors in mm and degrees.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn};
use p3_core::metrics::{self, Columns, Units};
use pyo3::prelude::*;

use crate::arrays::rows;
use crate::errors::IntoPy;
use crate::oracle::PyScene;
use crate::se2::PySE2;

type Errors<'py> = (
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<bool>>,
);

/// Runs a core metric that writes millimetres and degrees straight into three fresh numpy columns of
/// `n` entries, with the GIL released meanwhile.
fn columns<'py>(
    py: Python<'py>,
    n: usize,
    run: impl Send + FnOnce(Columns<'_>) -> p3_core::Result<()>,
) -> PyResult<Errors<'py>> {
    // numpy's own arrays, written in place: numpy asks the kernel for huge pages for arrays this
    // large, where a fresh Rust vector takes a page fault every 4 KiB while the metric writes it.
    let (t, r, h) = (
        PyArray1::<f64>::zeros(py, n, false),
        PyArray1::<f64>::zeros(py, n, false),
        PyArray1::<bool>::zeros(py, n, false),
    );
    {
        let (mut tw, mut rw, mut hw) = (t.readwrite(), r.readwrite(), h.readwrite());
        let (ts, rs, hs) = (tw.as_slice_mut()?, rw.as_slice_mut()?, hw.as_slice_mut()?);
        py.detach(|| {
            run(Columns {
                translation: ts,
                rotation: rs,
                flag: hs,
            })
        })
        .py_err()?;
    }
    Ok((t.to_dyn().clone(), r.to_dyn().clone(), h.to_dyn().clone()))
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
