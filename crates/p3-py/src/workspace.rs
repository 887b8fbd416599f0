//! Binding of `p3_core::workspace::Workspace`.

use numpy::PyArrayDyn;
use p3_core::workspace::{DEFAULT_BOUNDS, DEFAULT_PIXEL_SIZE, Workspace};
use pyo3::prelude::*;

use crate::arrays::{real_array, rows, to_numpy};
use crate::errors::{IntoPy, InvalidParameterError};

/// `((x_min, x_max), (y_min, y_max), (z_min, z_max))` as Python sees it.
type Bounds = ((f64, f64), (f64, f64), (f64, f64));

/// Workspace bounds in the world frame (metres) and the square pixel size (metres) of its grid.
#[pyclass(name = "Workspace", module = "p3", frozen, from_py_object)]
#[derive(Clone, Copy)]
pub struct PyWorkspace(pub Workspace);

fn parse_bounds(bounds: Vec<Vec<f64>>) -> PyResult<[[f64; 2]; 3]> {
    if bounds.len() != 3 || bounds.iter().any(|b| b.len() != 2) {
        let got: Vec<usize> = bounds.iter().map(Vec::len).collect();
        return Err(InvalidParameterError::new_err(format!(
            "invalid bounds: expected ((x_min, x_max), (y_min, y_max), (z_min, z_max)), got {} \
             pairs of lengths {got:?}",
            bounds.len()
        )));
    }
    Ok([
        [bounds[0][0], bounds[0][1]],
        [bounds[1][0], bounds[1][1]],
        [bounds[2][0], bounds[2][1]],
    ])
}

#[pymethods]
impl PyWorkspace {
    #[new]
    #[pyo3(signature = (bounds = None, pixel_size = DEFAULT_PIXEL_SIZE))]
    fn new(bounds: Option<Vec<Vec<f64>>>, pixel_size: f64) -> PyResult<Self> {
        let bounds = bounds.map_or(Ok(DEFAULT_BOUNDS), parse_bounds)?;
        Workspace::try_new(bounds, pixel_size)
            .py_err()
            .map(PyWorkspace)
    }

    #[getter]
    fn bounds(&self) -> Bounds {
        let [x, y, z] = self.0.bounds();
        ((x[0], x[1]), (y[0], y[1]), (z[0], z[1]))
    }

    #[getter]
    fn pixel_size(&self) -> f64 {
        self.0.pixel_size()
    }

    /// `(rows, cols)`: rows along y, columns along x.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        self.0.shape()
    }

    /// `(N, 2)` world `(x, y)` in metres to `(N, 2)` int64 `(row, col)`, by floor.
    fn world_to_pixel<'py>(
        &self,
        py: Python<'py>,
        xy: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<i64>>> {
        let xy = real_array(xy, "xy")?;
        let flat = rows(&xy, "xy", 2)?;
        let out = py.detach(|| self.0.world_to_pixel_batch(&flat)).py_err()?;
        let n = out.len() / 2;
        to_numpy(py, out, &[n, 2])
    }

    /// `(N, 2)` `(row, col)` to `(N, 2)` world `(x, y)` of the pixel centres, in metres.
    fn pixel_to_world<'py>(
        &self,
        py: Python<'py>,
        rc: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let rc = real_array(rc, "rc")?;
        let flat = rows(&rc, "rc", 2)?;
        let out = py.detach(|| self.0.pixel_to_world_batch(&flat)).py_err()?;
        let n = out.len() / 2;
        to_numpy(py, out, &[n, 2])
    }

    fn __repr__(&self) -> String {
        let [x, y, z] = self.0.bounds();
        format!(
            "Workspace(bounds=(({:?}, {:?}), ({:?}, {:?}), ({:?}, {:?})), pixel_size={:?})",
            x[0],
            x[1],
            y[0],
            y[1],
            z[0],
            z[1],
            self.0.pixel_size()
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.extract::<PyWorkspace>().is_ok_and(|o| o.0 == self.0)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bounds, f64))> {
        let ws = slf.get();
        Ok((slf.get_type().into_any(), (ws.bounds(), ws.pixel_size())))
    }
}
