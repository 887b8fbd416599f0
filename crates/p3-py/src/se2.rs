//! Bindings of `p3_core::se2`: the `SE2` class and the batched functions behind `p3.se2`.

use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use p3_core::se2::{self, Pose2};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::arrays::{check_shape, contiguous, real_array, rows, to_numpy};
use crate::errors::IntoPy;

/// A planar pose or rigid motion (x, y in metres, theta in radians, wrapped to (-pi, pi]).
#[pyclass(name = "SE2", module = "p3", frozen, from_py_object)]
#[derive(Clone, Copy)]
pub struct PySE2(pub Pose2);

#[pymethods]
impl PySE2 {
    #[new]
    #[pyo3(signature = (x = 0.0, y = 0.0, theta = 0.0))]
    fn new(x: f64, y: f64, theta: f64) -> PyResult<Self> {
        Pose2::try_new(x, y, theta).py_err().map(PySE2)
    }

    #[getter]
    fn x(&self) -> f64 {
        self.0.x
    }

    #[getter]
    fn y(&self) -> f64 {
        self.0.y
    }

    #[getter]
    fn theta(&self) -> f64 {
        self.0.theta
    }

    fn __matmul__(&self, other: PySE2) -> PySE2 {
        PySE2(self.0.compose(&other.0))
    }

    fn inverse(&self) -> PySE2 {
        PySE2(self.0.inverse())
    }

    /// `other` expressed in this pose's frame: `self.inverse() @ other`.
    fn relative(&self, other: PySE2) -> PySE2 {
        PySE2(self.0.relative(&other.0))
    }

    fn interpolate(&self, other: PySE2, t: f64) -> PyResult<PySE2> {
        se2::interpolate_batch(&self.0.to_array(), &other.0.to_array(), t)
            .py_err()
            .map(|v| PySE2(Pose2::new(v[0], v[1], v[2])))
    }

    fn transform_points<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let points = real_array(points, "points")?;
        transform(py, self.0, &points, false)
    }

    fn inverse_transform_points<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let points = real_array(points, "points")?;
        transform(py, self.0, &points, true)
    }

    /// The homogeneous 3x3 matrix.
    fn as_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m = self.0.to_matrix();
        to_numpy(py, m.transpose().as_slice().to_vec(), &[3, 3])
    }

    /// `(x, y, theta)` as a float64 array of shape (3,).
    fn as_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.0.to_array().to_vec(), &[3])
    }

    #[staticmethod]
    fn from_matrix(matrix: &Bound<'_, PyAny>) -> PyResult<PySE2> {
        let matrix = real_array(matrix, "matrix")?;
        check_shape(&matrix, "matrix", &[Some(3), Some(3)])?;
        let m = nalgebra::Matrix3::from_row_slice(&contiguous(&matrix));
        Pose2::try_from_matrix(&m).py_err().map(PySE2)
    }

    fn __repr__(&self) -> String {
        format!(
            "SE2(x={:?}, y={:?}, theta={:?})",
            self.0.x, self.0.y, self.0.theta
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .extract::<PySE2>()
            .is_ok_and(|o| o.0.to_array() == self.0.to_array())
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        for v in self.0.to_array() {
            (if v == 0.0 { 0.0f64 } else { v }).to_bits().hash(&mut h); // -0.0 == 0.0
        }
        h.finish()
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let p = slf.get().0;
        let args = PyTuple::new(slf.py(), [p.x, p.y, p.theta])?;
        Ok((slf.get_type().into_any(), args))
    }
}

fn transform<'py>(
    py: Python<'py>,
    pose: Pose2,
    points: &PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let flat = rows(points, "points", 2)?;
    let n = flat.len() / 2;
    let out = py
        .detach(|| se2::transform_points_batch(&pose, &flat, inverse))
        .py_err()?;
    to_numpy(py, out, &[n, 2])
}

type PoseBatchFn = fn(&[f64], &[f64]) -> p3_core::Result<Vec<f64>>;

fn pairwise<'py>(
    py: Python<'py>,
    a: &PyReadonlyArrayDyn<'py, f64>,
    b: &PyReadonlyArrayDyn<'py, f64>,
    f: PoseBatchFn,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (a, b) = (rows(a, "a", 3)?, rows(b, "b", 3)?);
    let out = py.detach(|| f(&a, &b)).py_err()?;
    let n = out.len() / 3;
    to_numpy(py, out, &[n, 3])
}

/// Batched `a[i] @ b[i]` on `(N, 3)` float64 arrays (either may have one row, broadcast).
#[pyfunction]
pub fn se2_compose<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    pairwise(py, &a, &b, se2::compose_batch)
}

/// Batched `a[i]^-1 @ b[i]`.
#[pyfunction]
pub fn se2_relative<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    pairwise(py, &a, &b, se2::relative_batch)
}

#[pyfunction]
pub fn se2_interpolate<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    t: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (a, b) = (rows(&a, "a", 3)?, rows(&b, "b", 3)?);
    let out = py.detach(|| se2::interpolate_batch(&a, &b, t)).py_err()?;
    let n = out.len() / 3;
    to_numpy(py, out, &[n, 3])
}

#[pyfunction]
pub fn se2_inverse<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = rows(&a, "a", 3)?;
    let out = py.detach(|| se2::inverse_batch(&a)).py_err()?;
    let n = out.len() / 3;
    to_numpy(py, out, &[n, 3])
}

#[pyfunction]
pub fn se2_transform_points<'py>(
    py: Python<'py>,
    pose: PySE2,
    points: PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    transform(py, pose.0, &points, inverse)
}

/// Wraps a 1-D float64 array of angles to (-pi, pi].
#[pyfunction]
pub fn wrap_angles<'py>(
    py: Python<'py>,
    angles: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    check_shape(&angles, "angles", &[None])?;
    let a = contiguous(&angles);
    let out = py.detach(|| se2::wrap_angles(&a)).py_err()?;
    let n = out.len();
    to_numpy(py, out, &[n])
}

/// Symmetry-aware angle distance of 1-D float64 arrays (one side may have length 1, broadcast).
#[pyfunction]
pub fn angle_distance<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    order: u32,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    check_shape(&a, "a", &[None])?;
    check_shape(&b, "b", &[None])?;
    let (a, b) = (contiguous(&a), contiguous(&b));
    let out = py
        .detach(|| se2::try_angle_distance(&a, &b, order))
        .py_err()?;
    let n = out.len();
    to_numpy(py, out, &[n])
}
