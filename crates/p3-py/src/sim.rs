//! Bindings of `p3_core::sim`: the environment, its observations and step results, single grasps.

use std::sync::Arc;

use p3_core::grasp::GripperParams;
use p3_core::shapes;
use p3_core::sim::{self, Env, Failure, RenderMode, SimParams, StepResult};
use pyo3::prelude::*;

use crate::arrays::to_numpy;
use crate::errors::IntoPy;
use crate::oracle::PyScene;
use crate::se2::PySE2;
use crate::workspace::PyWorkspace;

/// An observation: `height` (rows, cols) float32 metres above the table, `color` (rows, cols, 3)
/// uint8, and with camera rendering `camera_images`: per camera `(color (H, W, 3) uint8, depth (H, W)
/// float32 metres)`.
#[pyclass(name = "Observation", module = "p3", frozen)]
pub struct PyObservation {
    #[pyo3(get)]
    height: Py<PyAny>,
    #[pyo3(get)]
    color: Py<PyAny>,
    #[pyo3(get)]
    camera_images: Py<PyAny>,
}

fn observation(py: Python<'_>, obs: sim::Observation) -> PyResult<PyObservation> {
    let (r, c) = (obs.heightmap.rows, obs.heightmap.cols);
    let mut images = Vec::new();
    for cam in obs.cameras {
        let (h, w) = (cam.rows, cam.cols);
        images.push((
            to_numpy(py, cam.color, &[h, w, 3])?,
            to_numpy(py, cam.depth, &[h, w])?,
        ));
    }
    Ok(PyObservation {
        height: to_numpy(py, obs.heightmap.height, &[r, c])?
            .into_any()
            .unbind(),
        color: to_numpy(py, obs.heightmap.color, &[r, c, 3])?
            .into_any()
            .unbind(),
        camera_images: images.into_pyobject(py)?.into_any().unbind(),
    })
}

/// The outcome of one pick-and-place.
#[pyclass(name = "StepResult", module = "p3", frozen)]
pub struct PyStepResult {
    /// The object the gripper went for, or None.
    #[pyo3(get)]
    object_index: Option<usize>,
    /// Whether the grasp held.
    #[pyo3(get)]
    grasped: bool,
    /// None, or one of "out_of_workspace", "collision_on_descent", "nothing_grasped", "not_flat".
    #[pyo3(get)]
    failure: Option<&'static str>,
    /// The object's pose after the step, or None when no object was involved.
    #[pyo3(get)]
    object_pose: Option<PySE2>,
    /// The object's pose in the gripper frame after closing, or None.
    #[pyo3(get)]
    object_in_gripper: Option<PySE2>,
    /// The object rests flat inside a target slot of its shape.
    #[pyo3(get)]
    success: bool,
    /// `(translation_mm, rotation_deg)` against the nearest free target, or None.
    #[pyo3(get)]
    execution_error: Option<(f64, f64)>,
    #[pyo3(get)]
    done: bool,
    #[pyo3(get)]
    observation: Py<PyObservation>,
}

#[pymethods]
impl PyStepResult {
    fn __repr__(&self) -> String {
        format!(
            "StepResult(object_index={}, grasped={}, failure={}, success={}, done={})",
            self.object_index.map_or("None".into(), |i| i.to_string()),
            if self.grasped { "True" } else { "False" },
            self.failure.map_or("None".into(), |f| format!("{f:?}")),
            if self.success { "True" } else { "False" },
            if self.done { "True" } else { "False" }
        )
    }
}

fn step_result(r: StepResult, obs: PyObservation, py: Python<'_>) -> PyResult<PyStepResult> {
    Ok(PyStepResult {
        object_index: r.object_index,
        grasped: r.grasped,
        failure: r.failure.map(Failure::name),
        object_pose: r.object_pose.map(PySE2),
        object_in_gripper: r.object_in_gripper.map(PySE2),
        success: r.success,
        execution_error: r.execution_error.map(|(t, a)| (t * 1e3, a.to_degrees())),
        done: r.done,
        observation: Py::new(py, obs)?,
    })
}

/// A task environment: `reset(seed)`, `step(pick, place)`, `scene`.
#[pyclass(name = "Env", module = "p3")]
pub struct PyEnv(Env);

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (task, render = "ortho", depth_noise = 0.0))]
    fn new(task: &str, render: &str, depth_noise: f64) -> PyResult<Self> {
        let mode: RenderMode = render.parse().py_err()?;
        let mut env = Env::new(task, mode).py_err()?;
        env.set_depth_noise(depth_noise).py_err()?;
        Ok(PyEnv(env))
    }

    #[getter]
    fn task(&self) -> String {
        self.0.task().name.clone()
    }

    #[getter]
    fn workspace(&self) -> PyWorkspace {
        PyWorkspace(*self.0.workspace())
    }

    /// `(steps a demonstration takes, the most steps an episode may take)`.
    #[getter]
    fn max_steps(&self) -> usize {
        self.0.task().steps().1
    }

    #[getter]
    fn seed(&self) -> u64 {
        self.0.seed()
    }

    /// The current scene (objects where they are now), for the oracle and the metrics.
    #[getter]
    fn scene(&self) -> PyResult<PyScene> {
        Ok(PyScene(Arc::new(self.0.scene().py_err()?.clone())))
    }

    fn reset(&mut self, py: Python<'_>, seed: u64) -> PyResult<PyObservation> {
        let env = &mut self.0;
        let obs = py.detach(|| env.reset(seed)).py_err()?;
        observation(py, obs)
    }

    fn observe(&self, py: Python<'_>) -> PyResult<PyObservation> {
        let env = &self.0;
        let obs = py.detach(|| env.observe()).py_err()?;
        observation(py, obs)
    }

    fn step(&mut self, py: Python<'_>, pick: PySE2, place: PySE2) -> PyResult<PyStepResult> {
        let env = &mut self.0;
        let (r, obs) = py
            .detach(|| {
                let r = env.step(&pick.0, &place.0)?;
                Ok::<_, p3_core::Error>((r, env.observe()?))
            })
            .py_err()?;
        let o = observation(py, obs)?;
        step_result(r, o, py)
    }

    /// Whether object `i` lies flat inside a target slot of its shape.
    fn is_placed(&self, object_index: usize) -> PyResult<bool> {
        self.0.is_placed(object_index).py_err()
    }
}

#[pyfunction]
pub fn task_names() -> Vec<String> {
    sim::task_names()
}

/// Result of one simulated grasp.
#[pyclass(name = "GraspResult", module = "p3", frozen)]
pub struct PyGraspResult {
    #[pyo3(get)]
    held: bool,
    /// The object's pose in the gripper frame after closing.
    #[pyo3(get)]
    object_in_gripper: PySE2,
    /// Distance between the pads after closing, metres.
    #[pyo3(get)]
    gap: f64,
    /// Distance of each open jaw's pad from the gripper centre before closing, metres.
    #[pyo3(get)]
    half_opening: f64,
    /// Simulation steps the closing took.
    #[pyo3(get)]
    steps: usize,
}

#[pymethods]
impl PyGraspResult {
    fn __repr__(&self) -> String {
        let p = self.object_in_gripper.0;
        format!(
            "GraspResult(held={}, object_in_gripper=SE2(x={:.5}, y={:.5}, theta={:.5}), gap={:.5})",
            if self.held { "True" } else { "False" },
            p.x,
            p.y,
            p.theta,
            self.gap
        )
    }
}

/// Simulates one grasp of `shape` lying at `object_pose`, the gripper descending open at `pick`.
#[pyfunction]
#[pyo3(signature = (shape, object_pose, pick, grip_force = None, table_friction = None, pad_friction = None))]
pub fn simulate_grasp(
    py: Python<'_>,
    shape: &str,
    object_pose: PySE2,
    pick: PySE2,
    grip_force: Option<f64>,
    table_friction: Option<f64>,
    pad_friction: Option<f64>,
) -> PyResult<PyGraspResult> {
    let s = shapes::by_name(shape).py_err()?;
    let mut params = SimParams::default();
    params.grip_force = grip_force.unwrap_or(params.grip_force);
    params.table_friction = table_friction.unwrap_or(params.table_friction);
    params.pad_friction = pad_friction.unwrap_or(params.pad_friction);
    let gripper = GripperParams::default();
    let r = py
        .detach(|| sim::simulate_grasp(s, &object_pose.0, &pick.0, &gripper, &params))
        .py_err()?;
    Ok(PyGraspResult {
        held: r.held,
        object_in_gripper: PySE2(r.object_in_gripper),
        gap: r.gap,
        half_opening: r.half_opening,
        steps: r.steps,
    })
}

/// The lever arm of table friction against spinning for a shape (metres), for cross-checks.
#[pyfunction]
pub fn friction_radius(shape: &str) -> PyResult<f64> {
    Ok(sim::closing::friction_radius(
        shapes::by_name(shape).py_err()?,
    ))
}

/// The simulator's physical parameters as a dict (SI units), for cross-checks.
#[pyfunction]
pub fn sim_params() -> Vec<(&'static str, f64)> {
    SimParams::default().named().to_vec()
}
