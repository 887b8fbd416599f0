//! Bindings of `p3_core::projection`: `Camera`, depth back-projection, heightmaps and fusion.

use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use p3_core::projection::{self, Camera, Heightmap};
use pyo3::prelude::*;

use crate::arrays::{check_shape, contiguous, real_array, rows, to_numpy};
use crate::errors::{IntoPy, InvalidParameterError, ShapeError};
use crate::workspace::PyWorkspace;

/// A pinhole camera: 3x3 intrinsics (pixels), 4x4 camera-to-world pose (metres, optical frame:
/// z forward, x right, y down) and the image size `(height, width)`.
#[pyclass(name = "Camera", module = "p3", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyCamera(pub Camera);

fn matrix3(a: &PyReadonlyArrayDyn<'_, f64>, name: &str) -> PyResult<nalgebra::Matrix3<f64>> {
    check_shape(a, name, &[Some(3), Some(3)])?;
    Ok(nalgebra::Matrix3::from_row_slice(&contiguous(a)))
}

fn image_size(size: (i64, i64)) -> PyResult<(usize, usize)> {
    match (usize::try_from(size.0), usize::try_from(size.1)) {
        (Ok(h), Ok(w)) => Ok((h, w)),
        _ => Err(InvalidParameterError::new_err(format!(
            "invalid image_size: must be positive (height, width), got {size:?}"
        ))),
    }
}

#[pymethods]
impl PyCamera {
    #[new]
    fn new(
        intrinsics: &Bound<'_, PyAny>,
        pose: &Bound<'_, PyAny>,
        image_size: (i64, i64),
    ) -> PyResult<Self> {
        let intrinsics = real_array(intrinsics, "intrinsics")?;
        let k = matrix3(&intrinsics, "intrinsics")?;
        let pose = real_array(pose, "pose")?;
        check_shape(&pose, "pose", &[Some(4), Some(4)])?;
        let t = nalgebra::Matrix4::from_row_slice(&contiguous(&pose));
        Camera::try_new(k, t, self::image_size(image_size)?)
            .py_err()
            .map(PyCamera)
    }

    /// A camera at `position` turned by Euler angles `(roll, pitch, yaw)` about the fixed x, y, z axes.
    #[staticmethod]
    fn from_euler(
        intrinsics: &Bound<'_, PyAny>,
        position: [f64; 3],
        euler_xyz: [f64; 3],
        image_size: (i64, i64),
    ) -> PyResult<Self> {
        let intrinsics = real_array(intrinsics, "intrinsics")?;
        let k = matrix3(&intrinsics, "intrinsics")?;
        Camera::try_from_euler(k, position, euler_xyz, self::image_size(image_size)?)
            .py_err()
            .map(PyCamera)
    }

    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(
            py,
            self.0.intrinsics().transpose().as_slice().to_vec(),
            &[3, 3],
        )
    }

    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.0.pose().transpose().as_slice().to_vec(), &[4, 4])
    }

    /// `(height, width)` in pixels.
    #[getter]
    fn image_size(&self) -> (usize, usize) {
        self.0.image_size()
    }

    fn __repr__(&self) -> String {
        let p = self.0.pose();
        format!(
            "Camera(image_size={:?}, position=({}, {}, {}))",
            self.0.image_size(),
            p[(0, 3)],
            p[(1, 3)],
            p[(2, 3)]
        )
    }
}

/// The three default cameras of ravens (front, left, right).
#[pyfunction]
pub fn ravens_default_cameras() -> Vec<PyCamera> {
    Camera::ravens_default().into_iter().map(PyCamera).collect()
}

/// `(H, W)` float64 depth to `(H, W, 3)` float64 camera-frame points (NaN where depth is invalid).
#[pyfunction]
pub fn depth_to_points<'py>(
    py: Python<'py>,
    depth: PyReadonlyArrayDyn<'py, f64>,
    intrinsics: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    check_shape(&depth, "depth", &[None, None])?;
    let k = matrix3(&intrinsics, "intrinsics")?;
    let (h, w) = (depth.shape()[0], depth.shape()[1]);
    let d = contiguous(&depth);
    let out = py
        .detach(|| projection::depth_to_points(&d, h, w, &k))
        .py_err()?;
    to_numpy(py, out, &[h, w, 3])
}

type HeightColor<'py> = (Bound<'py, PyArrayDyn<f32>>, Bound<'py, PyArrayDyn<u8>>);

fn heightmap_to_numpy<'py>(py: Python<'py>, hm: Heightmap) -> PyResult<HeightColor<'py>> {
    let (r, c) = (hm.rows, hm.cols);
    Ok((
        to_numpy(py, hm.height, &[r, c])?,
        to_numpy(py, hm.color, &[r, c, 3])?,
    ))
}

/// `(N, 3)` float64 world points and `(N, 3)` uint8 colours to `(height, color)` on the workspace grid.
#[pyfunction]
pub fn heightmap<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    colors: PyReadonlyArrayDyn<'py, u8>,
    workspace: PyWorkspace,
) -> PyResult<HeightColor<'py>> {
    let p = rows(&points, "points", 3)?;
    let c = rows(&colors, "colors", 3)?;
    let hm = py
        .detach(|| projection::heightmap(&p, &c, &workspace.0))
        .py_err()?;
    heightmap_to_numpy(py, hm)
}

/// Fuses cameras' `(H, W, 3)` uint8 colour and `(H, W)` float32 depth images into one heightmap.
#[pyfunction]
pub fn fuse<'py>(
    py: Python<'py>,
    cameras: Vec<PyCamera>,
    colors: Vec<PyReadonlyArrayDyn<'py, u8>>,
    depths: Vec<PyReadonlyArrayDyn<'py, f32>>,
    workspace: PyWorkspace,
) -> PyResult<HeightColor<'py>> {
    if colors.len() != cameras.len() || depths.len() != cameras.len() {
        return Err(ShapeError::new_err(format!(
            "images: expected one colour and one depth image per camera ({}), got {} colour and {} \
             depth images",
            cameras.len(),
            colors.len(),
            depths.len()
        )));
    }
    for (i, cam) in cameras.iter().enumerate() {
        let (h, w) = cam.0.image_size();
        check_shape(
            &colors[i],
            &format!("colors[{i}]"),
            &[Some(h), Some(w), Some(3)],
        )?;
        check_shape(&depths[i], &format!("depths[{i}]"), &[Some(h), Some(w)])?;
    }
    let color_data: Vec<_> = colors.iter().map(contiguous).collect();
    let depth_data: Vec<_> = depths.iter().map(contiguous).collect();
    let cams: Vec<Camera> = cameras.into_iter().map(|c| c.0).collect();
    let hm = py
        .detach(|| {
            let c: Vec<&[u8]> = color_data.iter().map(|c| c.as_ref()).collect();
            let d: Vec<&[f32]> = depth_data.iter().map(|d| d.as_ref()).collect();
            projection::fuse(&cams, &c, &d, &workspace.0)
        })
        .py_err()?;
    heightmap_to_numpy(py, hm)
}
