//! Bindings of `p3_core::shapes` and the gripper description.

use numpy::PyArrayDyn;
use p3_core::grasp::GripperParams;
use p3_core::shapes::{self, Shape, Symmetry};
use pyo3::prelude::*;

use crate::arrays::to_numpy;
use crate::errors::IntoPy;

/// One object of the library (read-only): footprint in the object frame (metres), height, colour and
/// rotational symmetry.
#[pyclass(name = "ShapeInfo", module = "p3", frozen)]
pub struct PyShape(pub &'static Shape);

fn polygon<'py>(py: Python<'py>, points: &[[f64; 2]]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    to_numpy(py, points.as_flattened().to_vec(), &[points.len(), 2])
}

#[pymethods]
impl PyShape {
    #[getter]
    fn name(&self) -> &'static str {
        self.0.name
    }

    /// `(N, 2)` outer boundary, counter-clockwise, metres.
    #[getter]
    fn outline<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        polygon(py, &self.0.footprint.outer)
    }

    /// Holes as `(M, 2)` arrays, clockwise.
    #[getter]
    fn holes<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyArrayDyn<f64>>>> {
        self.0
            .footprint
            .holes
            .iter()
            .map(|h| polygon(py, h))
            .collect()
    }

    #[getter]
    fn height(&self) -> f64 {
        self.0.height
    }

    #[getter]
    fn color(&self) -> (u8, u8, u8) {
        let [r, g, b] = self.0.color;
        (r, g, b)
    }

    /// The rotational symmetry order k, or None for continuous symmetry.
    #[getter]
    fn symmetry_order(&self) -> Option<u32> {
        self.0.symmetry.order()
    }

    #[getter]
    fn area(&self) -> f64 {
        self.0.footprint.area()
    }

    #[getter]
    fn circumradius(&self) -> f64 {
        self.0.footprint.circumradius()
    }

    fn __repr__(&self) -> String {
        let sym = match self.0.symmetry {
            Symmetry::Order(k) => k.to_string(),
            Symmetry::Continuous => "continuous".into(),
        };
        format!("ShapeInfo(name={:?}, symmetry={sym})", self.0.name)
    }
}

#[pyfunction]
pub fn shape_names() -> Vec<&'static str> {
    shapes::names()
}

#[pyfunction]
pub fn shape_info(name: &str) -> PyResult<PyShape> {
    shapes::by_name(name).py_err().map(PyShape)
}

/// Shape names of the task families: (insertion, kit train, kit test).
#[pyfunction]
pub fn task_shapes() -> (Vec<&'static str>, Vec<&'static str>, Vec<&'static str>) {
    (
        shapes::INSERTION_SHAPES.to_vec(),
        shapes::KIT_TRAIN_SHAPES.to_vec(),
        shapes::KIT_TEST_SHAPES.to_vec(),
    )
}

/// The 2-jaw parallel gripper (metres).
#[pyclass(name = "Gripper", module = "p3", frozen, from_py_object)]
#[derive(Clone, Copy)]
pub struct PyGripper(pub GripperParams);

#[pymethods]
impl PyGripper {
    #[new]
    #[pyo3(signature = (max_opening = 0.1, pad_width = 0.02, jaw_thickness = 0.01, pad_height = 0.025, approach_clearance = 0.005))]
    fn new(
        max_opening: f64,
        pad_width: f64,
        jaw_thickness: f64,
        pad_height: f64,
        approach_clearance: f64,
    ) -> PyResult<Self> {
        let g = GripperParams {
            max_opening,
            pad_width,
            jaw_thickness,
            pad_height,
            approach_clearance,
        };
        g.validate().py_err()?;
        Ok(PyGripper(g))
    }

    #[getter]
    fn max_opening(&self) -> f64 {
        self.0.max_opening
    }
    #[getter]
    fn pad_width(&self) -> f64 {
        self.0.pad_width
    }
    #[getter]
    fn jaw_thickness(&self) -> f64 {
        self.0.jaw_thickness
    }
    #[getter]
    fn pad_height(&self) -> f64 {
        self.0.pad_height
    }
    #[getter]
    fn approach_clearance(&self) -> f64 {
        self.0.approach_clearance
    }

    fn __repr__(&self) -> String {
        let g = &self.0;
        format!(
            "Gripper(max_opening={:?}, pad_width={:?}, jaw_thickness={:?}, pad_height={:?}, approach_clearance={:?})",
            g.max_opening, g.pad_width, g.jaw_thickness, g.pad_height, g.approach_clearance
        )
    }
}
