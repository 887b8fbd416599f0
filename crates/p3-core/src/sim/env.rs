//! The environment: a task's scene, observed through cameras (or the exact top-down render), and the
//! phases of one pick-and-place.
//!
//! 1. Descend open at the pick pose. The gripper pre-opens to the object's extent across the pads plus
//!    the approach clearance; a jaw landing on anything that reaches above the jaws' bottom is a failed
//!    grasp.
//! 2. Close with limited force (rapier2d, see [`super::closing`]): the object may be pushed and turned
//!    into the jaws.
//! 3. Lift and move: the object rides in the gripper to the place pose.
//! 4. Lower and release: an object whose footprint overlaps a wall, the kit board or another object
//!    rests on top of it, not flat: a failure. Otherwise it lies where it was released.

use crate::error::{Error, Result, ensure_finite};
use crate::fixtures::FixtureParams;
use crate::grasp::GripperParams;
use crate::metrics;
use crate::oracle::{Scene, SceneObject, inside_slot};
use crate::polygon::{self, Point};
use crate::projection::{self, Camera, Heightmap};
use crate::render::{self, Prism};
use crate::se2::Pose2;
use crate::shapes::{self, Footprint};
use crate::sim::closing::{SimParams, close_jaws};
use crate::sim::tasks::Task;
use crate::workspace::Workspace;

/// How observations are rendered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RenderMode {
    /// The three default cameras, ray-cast and fused: what a real camera pipeline gives.
    Cameras,
    /// The exact top-down render: fast, and the reference in tests.
    Ortho,
}

impl std::str::FromStr for RenderMode {
    type Err = Error;

    /// `"cameras"` or `"ortho"`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for any other name.
    fn from_str(name: &str) -> Result<RenderMode> {
        match name {
            "cameras" => Ok(RenderMode::Cameras),
            "ortho" => Ok(RenderMode::Ortho),
            other => Err(Error::invalid(
                "render",
                format!("expected \"ortho\" or \"cameras\", got {other:?}"),
            )),
        }
    }
}

/// One camera's raw images: `(H, W, 3)` colour and `(H, W)` depth (metres), row-major.
#[derive(Clone, Debug)]
pub struct CameraImages {
    pub rows: usize,
    pub cols: usize,
    pub color: Vec<u8>,
    pub depth: Vec<f32>,
}

/// An observation: the fused heightmap and colormap, and with camera rendering the raw images.
#[derive(Clone, Debug)]
pub struct Observation {
    pub heightmap: Heightmap,
    /// Per camera, its images (none with the ortho render).
    pub cameras: Vec<CameraImages>,
}

/// Why a pick-and-place failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// The pick or the carried object left the workspace.
    OutOfWorkspace,
    /// An open jaw landed on something taller than the jaws' bottom.
    CollisionOnDescent,
    /// No object under the gripper, or the jaws closed without holding it.
    NothingGrasped,
    /// The object was released overlapping a wall, the kit board or another object.
    NotFlat,
}

impl Failure {
    pub fn name(self) -> &'static str {
        match self {
            Failure::OutOfWorkspace => "out_of_workspace",
            Failure::CollisionOnDescent => "collision_on_descent",
            Failure::NothingGrasped => "nothing_grasped",
            Failure::NotFlat => "not_flat",
        }
    }
}

/// The outcome of one pick-and-place.
#[derive(Clone, Debug)]
pub struct StepResult {
    /// The object the gripper went for, if any.
    pub object_index: Option<usize>,
    pub grasped: bool,
    pub failure: Option<Failure>,
    /// The object's pose after the step (where it was released, or where it was left).
    pub object_pose: Option<Pose2>,
    /// The object's pose in the gripper frame after closing.
    pub object_in_gripper: Option<Pose2>,
    /// The object rests flat inside a target slot of its shape.
    pub success: bool,
    /// Execution error `(translation, rotation)` in metres and radians against the nearest free target.
    pub execution_error: Option<(f64, f64)>,
    /// Every object is placed, or the episode ran out of steps.
    pub done: bool,
}

/// A task environment.
#[derive(Clone, Debug)]
pub struct Env {
    task: Task,
    render: RenderMode,
    workspace: Workspace,
    cameras: Vec<Camera>,
    gripper: GripperParams,
    fixture: FixtureParams,
    params: SimParams,
    /// Standard deviation of the camera depth noise (metres); 0 for none.
    depth_noise: f64,
    scene: Option<Scene>,
    /// Per object, the height it rests at (0 on the table, more on top of something).
    bases: Vec<f64>,
    seed: u64,
    steps: usize,
}

impl Env {
    /// # Errors
    /// [`Error::UnknownName`] for an unknown task.
    pub fn new(task: &str, render: RenderMode) -> Result<Env> {
        Ok(Env {
            task: Task::by_name(task)?,
            render,
            workspace: Workspace::default(),
            cameras: Camera::ravens_default().to_vec(),
            gripper: GripperParams::default(),
            fixture: FixtureParams::default(),
            params: SimParams::default(),
            depth_noise: 0.0,
            scene: None,
            bases: vec![],
            seed: 0,
            steps: 0,
        })
    }

    /// Sets the standard deviation of the camera depth noise (metres; 0 for none).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite value.
    pub fn set_depth_noise(&mut self, sigma: f64) -> Result<()> {
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(Error::invalid(
                "depth_noise",
                format!("expected a standard deviation >= 0 metres, got {sigma}"),
            ));
        }
        self.depth_noise = sigma;
        Ok(())
    }

    pub fn depth_noise(&self) -> f64 {
        self.depth_noise
    }

    pub fn task(&self) -> &Task {
        &self.task
    }

    pub fn workspace(&self) -> &Workspace {
        &self.workspace
    }

    pub fn gripper(&self) -> &GripperParams {
        &self.gripper
    }

    pub fn params(&self) -> &SimParams {
        &self.params
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn steps_taken(&self) -> usize {
        self.steps
    }

    /// The current scene.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] before the first reset.
    pub fn scene(&self) -> Result<&Scene> {
        self.scene
            .as_ref()
            .ok_or_else(|| Error::invalid("env", "call reset(seed) before using the environment"))
    }

    /// Starts the episode of `seed` and returns its first observation.
    ///
    /// # Errors
    /// As [`Task::spawn`].
    pub fn reset(&mut self, seed: u64) -> Result<Observation> {
        let scene = self
            .task
            .spawn(seed, &self.workspace, &self.gripper, &self.fixture)?;
        self.bases = vec![0.0; scene.objects().len()];
        self.scene = Some(scene);
        self.seed = seed;
        self.steps = 0;
        self.observe()
    }

    /// The prisms of the current scene: obstacles (walls, kit board) and objects.
    pub fn prisms(&self) -> Result<Vec<Prism>> {
        let scene = self.scene()?;
        let mut prisms: Vec<Prism> = scene
            .obstacles()
            .iter()
            .map(|o| Prism::new(o.footprint.clone(), 0.0, o.height, [150, 140, 120]))
            .collect();
        for (i, o) in scene.objects().iter().enumerate() {
            let s = &shapes::library()[o.shape];
            let base = self.bases[i];
            prisms.push(Prism::new(
                scene.object_footprint(i),
                base,
                base + s.height,
                s.color,
            ));
        }
        Ok(prisms)
    }

    /// Renders the current scene.
    ///
    /// # Errors
    /// Before the first reset.
    pub fn observe(&self) -> Result<Observation> {
        let prisms = self.prisms()?;
        Ok(match self.render {
            RenderMode::Ortho => Observation {
                heightmap: render::ortho(&prisms, &self.workspace),
                cameras: vec![],
            },
            RenderMode::Cameras => {
                let images: Vec<(Vec<u8>, Vec<f32>)> = self
                    .cameras
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        let seed = self
                            .seed
                            .wrapping_mul(31)
                            .wrapping_add((self.steps * 3 + i) as u64);
                        render::camera(&prisms, c, self.depth_noise, seed)
                    })
                    .collect();
                let colors: Vec<&[u8]> = images.iter().map(|(c, _)| c.as_slice()).collect();
                let depths: Vec<&[f32]> = images.iter().map(|(_, d)| d.as_slice()).collect();
                let heightmap = projection::fuse(&self.cameras, &colors, &depths, &self.workspace)?;
                let cameras = images
                    .into_iter()
                    .zip(&self.cameras)
                    .map(|((color, depth), c)| {
                        let (rows, cols) = c.image_size();
                        CameraImages {
                            rows,
                            cols,
                            color,
                            depth,
                        }
                    })
                    .collect();
                Observation { heightmap, cameras }
            }
        })
    }

    /// Executes one pick-and-place with gripper poses `pick` and `place` (world frame).
    ///
    /// # Errors
    /// [`Error::NonFinite`] for NaN poses, [`Error::InvalidParameter`] before the first reset.
    pub fn step(&mut self, pick: &Pose2, place: &Pose2) -> Result<StepResult> {
        ensure_finite("pick", &pick.to_array())?;
        ensure_finite("place", &place.to_array())?;
        let before = self.scene()?.clone();
        self.steps += 1;
        let max_steps = self.task.steps().1;
        let mut result = StepResult {
            object_index: None,
            grasped: false,
            failure: None,
            object_pose: None,
            object_in_gripper: None,
            success: false,
            execution_error: None,
            done: false,
        };
        let finish = |mut r: StepResult, env: &Env| {
            let scene = env.scene.as_ref().expect("reset before step");
            r.done = scene.pending().next().is_none() || env.steps >= max_steps;
            r
        };
        if !self.in_workspace(pick) {
            result.failure = Some(Failure::OutOfWorkspace);
            return Ok(finish(result, self));
        }
        let Some(i) = self.object_under(&before, pick) else {
            result.failure = Some(Failure::NothingGrasped);
            return Ok(finish(result, self));
        };
        result.object_index = Some(i);
        let object = before.objects()[i];
        let shape = &shapes::library()[object.shape];
        let half_opening = pre_opening(&before.object_footprint(i), pick, &self.gripper);
        if self.jaws_collide(&before, i, pick, half_opening) {
            result.failure = Some(Failure::CollisionOnDescent);
            return Ok(finish(result, self));
        }
        let closing = close_jaws(
            shape,
            pick.relative(&object.pose),
            half_opening,
            &self.gripper,
            &self.params,
        )?;
        let after_close = pick.compose(&closing.object_in_gripper);
        if !closing.held {
            // The jaws may have pushed it; it stays where they left it if it is free to lie there. The
            // closing simulation knows only the jaws and the object, so a push into a wall, the kit
            // board or another object, or off the table, is blocked instead: the object stays put.
            let free = self.bases[i] == 0.0
                && self.in_workspace(&after_close)
                && self.resting_height(&before, i, &after_close) == 0.0;
            let left = if free {
                self.move_object(i, after_close, 0.0)?;
                after_close
            } else {
                object.pose
            };
            result.object_pose = Some(left);
            result.failure = Some(Failure::NothingGrasped);
            return Ok(finish(result, self));
        }
        result.grasped = true;
        result.object_in_gripper = Some(closing.object_in_gripper);
        let released = place.compose(&closing.object_in_gripper);
        result.object_pose = Some(released);
        if !self.in_workspace(&released) {
            self.move_object(i, released, 0.0)?;
            result.failure = Some(Failure::OutOfWorkspace);
            return Ok(finish(result, self));
        }
        let rest = self.resting_height(&before, i, &released);
        self.move_object(i, released, rest)?;
        if rest > 0.0 {
            result.failure = Some(Failure::NotFlat);
        }
        if let Ok(e) = metrics::execution_errors(&before, i, &released.to_array()) {
            result.execution_error = Some((e[0].translation, e[0].rotation));
        }
        result.success = rest == 0.0 && self.scene()?.placed(i).is_some();
        Ok(finish(result, self))
    }

    fn in_workspace(&self, p: &Pose2) -> bool {
        let [[x0, x1], [y0, y1], _] = self.workspace.bounds();
        p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1
    }

    /// The object the gripper goes for: the one under its centre, else the nearest within half the
    /// maximum opening. Objects already resting on top of something are grasped too.
    fn object_under(&self, scene: &Scene, pick: &Pose2) -> Option<usize> {
        let p = [pick.x, pick.y];
        let distance = |i: usize| {
            let f = scene.object_footprint(i);
            if f.contains(p) {
                0.0
            } else {
                f.edges()
                    .map(|(a, b)| polygon::point_segment_distance(p, a, b).0)
                    .fold(f64::INFINITY, f64::min)
            }
        };
        (0..scene.objects().len())
            .map(|i| (i, distance(i)))
            .filter(|&(_, d)| d < self.gripper.max_opening / 2.0)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// Whether an open jaw lands on an obstacle or object that reaches above the jaws' bottom.
    fn jaws_collide(&self, scene: &Scene, i: usize, pick: &Pose2, half_opening: f64) -> bool {
        let top = self.bases[i] + shapes::library()[scene.objects()[i].shape].height;
        let bottom = self.gripper.jaw_bottom(top);
        let hw = self.gripper.pad_width / 2.0;
        let t = self.gripper.jaw_thickness;
        let jaw = |side: f64| -> Vec<Point> {
            let (x0, x1) = (side * half_opening, side * (half_opening + t));
            [[x0, -hw], [x1, -hw], [x1, hw], [x0, hw]]
                .iter()
                .map(|&p| pick.transform_point(p))
                .collect()
        };
        let jaws = [jaw(1.0), jaw(-1.0)];
        let mut tall: Vec<Footprint> = scene
            .obstacles()
            .iter()
            .filter(|o| o.height > bottom + 1e-9)
            .map(|o| o.footprint.clone())
            .collect();
        tall.extend(
            (0..scene.objects().len())
                .filter(|&j| {
                    self.bases[j] + shapes::library()[scene.objects()[j].shape].height
                        > bottom + 1e-9
                })
                .map(|j| scene.object_footprint(j)),
        );
        jaws.iter().any(|jaw| {
            let quad = Footprint {
                outer: jaw.clone(),
                holes: vec![],
            };
            tall.iter().any(|f| overlaps(&quad, f))
        })
    }

    /// Height the object rests at when released at `pose`: 0 on the table, else the top of the highest
    /// obstacle or object its footprint overlaps.
    fn resting_height(&self, scene: &Scene, i: usize, pose: &Pose2) -> f64 {
        let shape = &shapes::library()[scene.objects()[i].shape];
        let f = shape.footprint.transformed(pose);
        let mut rest: f64 = 0.0;
        for o in scene.obstacles() {
            if overlaps(&f, &o.footprint) {
                rest = rest.max(o.height);
            }
        }
        for j in (0..scene.objects().len()).filter(|&j| j != i) {
            if overlaps(&f, &scene.object_footprint(j)) {
                let top = self.bases[j] + shapes::library()[scene.objects()[j].shape].height;
                rest = rest.max(top);
            }
        }
        rest
    }

    fn move_object(&mut self, i: usize, pose: Pose2, base: f64) -> Result<()> {
        let scene = self.scene()?;
        let mut objects: Vec<SceneObject> = scene.objects().to_vec();
        objects[i].pose = pose;
        let rebuilt = Scene::try_new(
            objects,
            scene.targets().to_vec(),
            scene.obstacles().to_vec(),
            *scene.gripper(),
            *scene.fixture(),
        )?;
        self.bases[i] = base;
        self.scene = Some(rebuilt);
        Ok(())
    }

    /// Whether object `i` lies flat inside a target slot of its shape.
    /// Whether object `i` rests flat inside a slot of its shape.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] before the first reset or for an index past the scene's objects.
    pub fn is_placed(&self, i: usize) -> Result<bool> {
        let scene = self.scene()?;
        let n = scene.objects().len();
        let Some(&o) = scene.objects().get(i) else {
            return Err(Error::invalid(
                "object_index",
                format!("the scene has {n} objects, got {i}"),
            ));
        };
        let shape = &shapes::library()[o.shape];
        Ok(self.bases[i] == 0.0
            && scene.targets().iter().any(|t| {
                t.shape == o.shape && inside_slot(shape, &o.pose, t, self.fixture.clearance)
            }))
    }
}

/// Half the pre-grasp opening for a pick of an object with footprint `footprint` (world frame): the
/// extent, across the pads' strip, of the piece of the object the gripper centre is on (or nearest to),
/// plus the approach clearance; at most half the maximum opening.
pub fn pre_opening(footprint: &Footprint, pick: &Pose2, gripper: &GripperParams) -> f64 {
    let local = footprint.transformed(&pick.inverse());
    let hw = gripper.pad_width / 2.0;
    let mut intervals: Vec<(f64, f64)> = Vec::new();
    // Lines across the pads' width, parallel to the closing axis (x in the gripper frame).
    for k in 0..=8 {
        let y = -hw + 2.0 * hw * f64::from(k) / 8.0;
        let mut xs: Vec<f64> = local
            .edges()
            .filter(|(a, b)| (a[1] > y) != (b[1] > y))
            .map(|(a, b)| a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]))
            .collect();
        xs.sort_by(f64::total_cmp);
        intervals.extend(xs.chunks_exact(2).map(|c| (c[0], c[1])));
    }
    intervals.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Merge overlapping intervals into pieces, and take the piece containing (or nearest) 0.
    let mut pieces: Vec<(f64, f64)> = Vec::new();
    for (a, b) in intervals {
        match pieces.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => pieces.push((a, b)),
        }
    }
    let gap = |r: &(f64, f64)| {
        if r.0 <= 0.0 && r.1 >= 0.0 {
            0.0
        } else {
            r.0.abs().min(r.1.abs())
        }
    };
    let reach = pieces
        .iter()
        .min_by(|p, q| gap(p).total_cmp(&gap(q)))
        .map_or(0.0, |&(a, b)| a.abs().max(b.abs()));
    (reach + gripper.approach_clearance).min(gripper.max_opening / 2.0)
}

/// One grasp on its own: the gripper descends open at `pick` over `shape` lying at `object_pose` (both
/// world frame) and closes. No neighbours, no walls.
///
/// # Errors
/// As [`close_jaws`], and [`Error::NonFinite`] for NaN poses.
pub fn simulate_grasp(
    shape: &shapes::Shape,
    object_pose: &Pose2,
    pick: &Pose2,
    gripper: &GripperParams,
    params: &SimParams,
) -> Result<super::ClosingResult> {
    ensure_finite("object_pose", &object_pose.to_array())?;
    ensure_finite("pick", &pick.to_array())?;
    params.validate()?;
    let half = pre_opening(&shape.footprint.transformed(object_pose), pick, gripper);
    close_jaws(shape, pick.relative(object_pose), half, gripper, params)
}

/// Whether two footprints' interiors overlap (touching boundaries do not count).
pub fn overlaps(a: &Footprint, b: &Footprint) -> bool {
    let crossing = a
        .edges()
        .any(|(p, q)| b.edges().any(|(r, s)| polygon::segments_cross(p, q, r, s)));
    if crossing {
        return true;
    }
    // No proper crossing: one may lie inside the other. Test a point just inside each boundary edge.
    let inside_point = |f: &Footprint| {
        f.edges().next().map(|(p, q)| {
            let m = [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0];
            let e = polygon::sub(q, p);
            let l = polygon::norm(e);
            // Material is on the left of every edge.
            [m[0] - e[1] / l * 1e-7, m[1] + e[0] / l * 1e-7]
        })
    };
    inside_point(a).is_some_and(|p| b.contains(p)) || inside_point(b).is_some_and(|p| a.contains(p))
}
