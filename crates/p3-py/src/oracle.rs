//! Bindings of `p3_core::oracle`: `Scene`, its grasp segments and place poses, and `Oracle`.

use std::sync::Arc;

use p3_core::fixtures::FixtureParams;
use p3_core::grasp::GripperParams;
use p3_core::metrics;
use p3_core::oracle::{Oracle, Scene, SceneObject, Target};
use p3_core::poseset::PoseSet;
use p3_core::se2::Pose2;
use p3_core::shapes;
use pyo3::prelude::*;

use crate::errors::IntoPy;
use crate::se2::PySE2;
use crate::shapes::PyGripper;

/// A valid pick set of a scene (world frame): a straight segment of gripper centres with one angle
/// (`kind == "segment"`), or an arc of centres whose closing axis is radial (`kind == "arc"`; radius 0
/// means one centre with every angle in `arcs`).
#[pyclass(name = "GraspSegment", module = "p3", frozen)]
pub struct PyGraspSegment {
    #[pyo3(get)]
    object_index: usize,
    set: PoseSet,
}

#[pymethods]
impl PyGraspSegment {
    #[getter]
    fn kind(&self) -> &'static str {
        match self.set {
            PoseSet::Segment { .. } => "segment",
            PoseSet::Arc { .. } => "arc",
        }
    }

    /// Start point `(x, y)` of a segment (metres).
    #[getter]
    fn start(&self) -> Option<(f64, f64)> {
        match self.set {
            PoseSet::Segment { a, .. } => Some((a[0], a[1])),
            PoseSet::Arc { .. } => None,
        }
    }

    #[getter]
    fn end(&self) -> Option<(f64, f64)> {
        match self.set {
            PoseSet::Segment { b, .. } => Some((b[0], b[1])),
            PoseSet::Arc { .. } => None,
        }
    }

    /// Gripper angle of a segment (radians, in [0, pi) in the object frame, rotated with the object).
    #[getter]
    fn angle(&self) -> Option<f64> {
        match self.set {
            PoseSet::Segment { theta, .. } => Some(theta),
            PoseSet::Arc { .. } => None,
        }
    }

    #[getter]
    fn centre(&self) -> Option<(f64, f64)> {
        match self.set {
            PoseSet::Arc { centre, .. } => Some((centre[0], centre[1])),
            PoseSet::Segment { .. } => None,
        }
    }

    #[getter]
    fn radius(&self) -> Option<f64> {
        match self.set {
            PoseSet::Arc { radius, .. } => Some(radius),
            PoseSet::Segment { .. } => None,
        }
    }

    /// Polar-angle intervals of an arc, radians.
    #[getter]
    fn arcs(&self) -> Option<Vec<(f64, f64)>> {
        match &self.set {
            PoseSet::Arc { arcs, .. } => Some(arcs.clone()),
            PoseSet::Segment { .. } => None,
        }
    }

    /// Length of the set of centres, metres.
    #[getter]
    fn length(&self) -> f64 {
        self.set.length()
    }

    /// The pose at fraction `u` in [0, 1] along the set.
    fn pose_at(&self, u: f64) -> PySE2 {
        PySE2(self.set.pose_at(u.clamp(0.0, 1.0)))
    }

    fn __repr__(&self) -> String {
        match &self.set {
            PoseSet::Segment { a, b, theta } => format!(
                "GraspSegment(object_index={}, start=({:.4}, {:.4}), end=({:.4}, {:.4}), angle={:.4})",
                self.object_index, a[0], a[1], b[0], b[1], theta
            ),
            PoseSet::Arc { centre, radius, .. } => format!(
                "GraspSegment(object_index={}, arc centre=({:.4}, {:.4}), radius={:.4})",
                self.object_index, centre[0], centre[1], radius
            ),
        }
    }
}

fn parse_items(items: Vec<(String, PySE2)>) -> PyResult<Vec<(usize, Pose2)>> {
    items
        .into_iter()
        .map(|(name, pose)| Ok((shapes::index_of(&name).py_err()?, pose.0)))
        .collect()
}

/// Objects and targets with poses in the world frame; see the module docs of `p3.Scene`.
#[pyclass(name = "Scene", module = "p3", frozen)]
pub struct PyScene(pub Arc<Scene>);

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (objects, targets = vec![], fixtures = false, gripper = None))]
    fn new(
        py: Python<'_>,
        objects: Vec<(String, PySE2)>,
        targets: Vec<(String, PySE2)>,
        fixtures: bool,
        gripper: Option<PyGripper>,
    ) -> PyResult<Self> {
        let objects: Vec<SceneObject> = parse_items(objects)?
            .into_iter()
            .map(|(shape, pose)| SceneObject { shape, pose })
            .collect();
        let targets: Vec<Target> = parse_items(targets)?
            .into_iter()
            .map(|(shape, pose)| Target { shape, pose })
            .collect();
        let gripper = gripper.map_or_else(GripperParams::default, |g| g.0);
        let fixture = FixtureParams::default();
        let scene = py
            .detach(|| {
                if fixtures {
                    Scene::with_fixtures(objects, targets, gripper, fixture)
                } else {
                    Scene::try_new(objects, targets, vec![], gripper, fixture)
                }
            })
            .py_err()?;
        Ok(PyScene(Arc::new(scene)))
    }

    /// `[(shape_name, SE2), ...]` of the objects.
    #[getter]
    fn objects(&self) -> Vec<(&'static str, PySE2)> {
        self.0
            .objects()
            .iter()
            .map(|o| (shapes::library()[o.shape].name, PySE2(o.pose)))
            .collect()
    }

    #[getter]
    fn targets(&self) -> Vec<(&'static str, PySE2)> {
        self.0
            .targets()
            .iter()
            .map(|t| (shapes::library()[t.shape].name, PySE2(t.pose)))
            .collect()
    }

    #[getter]
    fn gripper(&self) -> PyGripper {
        PyGripper(*self.0.gripper())
    }

    /// Index of the target object `i` sits in, or None.
    fn placed(&self, object_index: usize) -> PyResult<Option<usize>> {
        self.0.free_targets(object_index).py_err()?;
        Ok(self.0.placed(object_index))
    }

    /// Indices of the objects not yet in a target.
    fn pending(&self) -> Vec<usize> {
        self.0.pending().collect()
    }

    /// Every valid pick: the grasp segments (world frame) of the objects not yet in a target.
    fn grasp_segments(&self) -> Vec<PyGraspSegment> {
        self.0
            .valid_picks()
            .map(|(i, s)| PyGraspSegment {
                object_index: i,
                set: s.clone(),
            })
            .collect()
    }

    /// Every valid place pose of object `object_index` picked at `pick`: one per free target of its
    /// shape and per symmetric turn. For continuous symmetry, samples 1 degree apart.
    fn place_poses(&self, object_index: usize, pick: PySE2) -> PyResult<Vec<PySE2>> {
        let sets = self.0.place_sets(object_index, &pick.0).py_err()?;
        Ok(sets
            .iter()
            .flat_map(|s| match s {
                PoseSet::Segment { .. } => vec![s.pose_at(0.0)],
                PoseSet::Arc { .. } => (0..360).map(|d| s.pose_at(f64::from(d) / 360.0)).collect(),
            })
            .map(PySE2)
            .collect())
    }

    /// The valid pick nearest to `pick` by the attention error's rule, as `(object_index, pose)`: the
    /// pose an operator corrects the proposal to; the attention error of `pick` is its distance to it.
    fn nearest_pick(&self, pick: PySE2) -> PyResult<(usize, PySE2)> {
        let (i, pose) = metrics::nearest_pick(&self.0, &pick.0).py_err()?;
        Ok((i, PySE2(pose)))
    }

    /// The valid place nearest to `place` by the transport error's rule, for object `object_index`
    /// held at `pick`: a pose at which the held object lies exactly on a free target (in one of its
    /// symmetric turns about its centre).
    fn nearest_place(&self, object_index: usize, pick: PySE2, place: PySE2) -> PyResult<PySE2> {
        metrics::nearest_place(&self.0, object_index, &pick.0, &place.0)
            .map(PySE2)
            .py_err()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene({} objects, {} targets, {} obstacles)",
            self.0.objects().len(),
            self.0.targets().len(),
            self.0.obstacles().len()
        )
    }
}

/// The scripted expert over a scene, with its own seeded generator.
#[pyclass(name = "Oracle", module = "p3")]
pub struct PyOracle {
    scene: Arc<Scene>,
    oracle: Oracle,
}

#[pymethods]
impl PyOracle {
    #[new]
    #[pyo3(signature = (scene, seed = 0))]
    fn new(scene: &PyScene, seed: u64) -> Self {
        PyOracle {
            scene: scene.0.clone(),
            oracle: Oracle::new(seed),
        }
    }

    /// A pick and its place: `(pick, place)` as `SE2` gripper poses.
    fn sample(&mut self) -> PyResult<(PySE2, PySE2)> {
        let (_, pick, place) = self.oracle.sample(&self.scene).py_err()?;
        Ok((PySE2(pick), PySE2(place)))
    }

    /// A pick: `(object_index, pick)`.
    fn sample_pick(&mut self) -> PyResult<(usize, PySE2)> {
        let (i, pick) = self.oracle.sample_pick(&self.scene).py_err()?;
        Ok((i, PySE2(pick)))
    }

    /// A place pose for object `object_index` picked at `pick`.
    fn sample_place(&mut self, object_index: usize, pick: PySE2) -> PyResult<PySE2> {
        self.oracle
            .sample_place(&self.scene, object_index, &pick.0)
            .py_err()
            .map(PySE2)
    }
}
