//! The tasks, registered by name, and their seeded scenes.
//!
//! - `block-insertion-SHAPE` for the seven insertion shapes: one block and one fixture.
//! - `assembling-kits` (training objects) and `assembling-kits-unseen` (test objects): a kit board with
//!   five pockets and five objects drawn with replacement from the task's objects.
//!
//! Everything is placed at a random pose with uniform yaw, inside the workspace, without overlap and
//! with room for the open gripper around every object (bounding circles plus a margin). Each seed gives
//! one scene; training data uses even seeds and test data odd ones.

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};
use crate::fixtures::{self, FixtureParams, KIT_POCKETS};
use crate::grasp::{GripperParams, Obstacle};
use crate::oracle::{Scene, SceneObject, SplitMix64, Target};
use crate::se2::Pose2;
use crate::shapes::{self, INSERTION_SHAPES, KIT_TEST_SHAPES, KIT_TRAIN_SHAPES};
use crate::workspace::Workspace;

/// Room kept free around every object beyond its circumradius: the open jaws reach 15 mm past a face.
pub const GRIPPER_ROOM: f64 = 0.02;
/// Sampling attempts for one disc.
const MAX_ATTEMPTS: usize = 2_000;
/// Layouts started over before a scene is given up.
const LAYOUT_RESTARTS: usize = 50;

#[derive(Clone, Debug, PartialEq)]
pub enum TaskKind {
    /// Insert one block of this shape (library index) into its fixture.
    Insertion(usize),
    /// Put five objects into the kit; `unseen` draws the test objects.
    Kits { unseen: bool },
}

/// A registered task.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub name: String,
    pub kind: TaskKind,
}

/// Every registered task name.
pub fn task_names() -> Vec<String> {
    INSERTION_SHAPES
        .iter()
        .map(|s| format!("block-insertion-{s}"))
        .chain([
            "assembling-kits".to_owned(),
            "assembling-kits-unseen".to_owned(),
        ])
        .collect()
}

/// Which of the two splits a seed belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Test,
}

impl Split {
    /// The `i`-th seed of the split: even seeds for training, odd seeds for testing.
    pub fn seed(self, i: u64) -> u64 {
        2 * i + u64::from(self == Split::Test)
    }
}

impl Task {
    /// # Errors
    /// [`Error::UnknownName`] listing the registered tasks.
    pub fn by_name(name: &str) -> Result<Task> {
        let kind = if let Some(shape) = name.strip_prefix("block-insertion-") {
            INSERTION_SHAPES.contains(&shape).then(|| {
                TaskKind::Insertion(shapes::index_of(shape).expect("insertion shapes exist"))
            })
        } else {
            match name {
                "assembling-kits" => Some(TaskKind::Kits { unseen: false }),
                "assembling-kits-unseen" => Some(TaskKind::Kits { unseen: true }),
                _ => None,
            }
        };
        kind.map(|kind| Task {
            name: name.to_owned(),
            kind,
        })
        .ok_or_else(|| Error::UnknownName {
            kind: "task",
            name: name.to_owned(),
            known: task_names().join(", "),
        })
    }

    /// Pick-and-place steps a demonstration needs, and the most an episode may take.
    pub fn steps(&self) -> (usize, usize) {
        match self.kind {
            TaskKind::Insertion(_) => (1, 3),
            TaskKind::Kits { .. } => (5, 10),
        }
    }

    /// The scene of seed `seed`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if no valid layout is found (a workspace too small for the task).
    pub fn spawn(
        &self,
        seed: u64,
        ws: &Workspace,
        gripper: &GripperParams,
        fixture: &FixtureParams,
    ) -> Result<Scene> {
        // Mix the task into the seed so that tasks sharing a seed do not share layouts.
        let salt = self.name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x1000_0000_01b3)
        });
        let mut rng = SplitMix64::new(seed ^ salt);
        // An unlucky first placement can leave no room for the rest: start the layout over.
        let mut last = None;
        for _ in 0..LAYOUT_RESTARTS {
            match self.try_spawn(&mut rng, ws, gripper, fixture) {
                Ok(scene) => return Ok(scene),
                Err(e) => last = Some(e),
            }
        }
        Err(last.expect("at least one attempt"))
    }

    fn try_spawn(
        &self,
        rng: &mut SplitMix64,
        ws: &Workspace,
        gripper: &GripperParams,
        fixture: &FixtureParams,
    ) -> Result<Scene> {
        let mut layout = Layout::new(*ws);
        match self.kind {
            TaskKind::Insertion(shape) => {
                let s = &shapes::library()[shape];
                let slot_r =
                    fixtures::slot(s, fixture.clearance).circumradius() + fixture.wall_thickness;
                let target = layout.place(rng, slot_r)?;
                let object = layout.place(rng, s.footprint.circumradius() + GRIPPER_ROOM)?;
                Scene::with_fixtures(
                    vec![SceneObject {
                        shape,
                        pose: object,
                    }],
                    vec![Target {
                        shape,
                        pose: target,
                    }],
                    *gripper,
                    *fixture,
                )
            }
            TaskKind::Kits { unseen } => {
                let names: &[&str] = if unseen {
                    &KIT_TEST_SHAPES
                } else {
                    &KIT_TRAIN_SHAPES
                };
                let [w, h] = fixture.kit_size;
                let board = layout.place(rng, (w * w + h * h).sqrt() / 2.0)?;
                let picks: Vec<usize> = (0..KIT_POCKETS.len())
                    .map(|_| {
                        shapes::index_of(names[rng.below(names.len())]).expect("kit shapes exist")
                    })
                    .collect();
                let yaws: [f64; 5] = std::array::from_fn(|_| rng.next_f64() * TAU - PI);
                let pockets = fixtures::kit_pocket_poses(&board, &yaws);
                let mut objects = Vec::new();
                for &shape in &picks {
                    let r = shapes::library()[shape].footprint.circumradius() + GRIPPER_ROOM;
                    objects.push(SceneObject {
                        shape,
                        pose: layout.place(rng, r)?,
                    });
                }
                let targets: Vec<Target> = picks
                    .iter()
                    .zip(pockets)
                    .map(|(&shape, pose)| Target { shape, pose })
                    .collect();
                let pocket_shapes: Vec<_> = targets
                    .iter()
                    .map(|t| (&shapes::library()[t.shape], t.pose))
                    .collect();
                let board_obstacles: Vec<Obstacle> =
                    fixtures::kit_board(&board, &pocket_shapes, fixture);
                Scene::try_new(objects, targets, board_obstacles, *gripper, *fixture)
            }
        }
    }
}

/// Rejection sampling of non-overlapping discs inside the workspace.
struct Layout {
    ws: Workspace,
    discs: Vec<([f64; 2], f64)>,
}

impl Layout {
    fn new(ws: Workspace) -> Self {
        Layout { ws, discs: vec![] }
    }

    /// A pose with uniform yaw whose disc of `radius` lies inside the workspace and clear of the others.
    fn place(&mut self, rng: &mut SplitMix64, radius: f64) -> Result<Pose2> {
        let [[x0, x1], [y0, y1], _] = self.ws.bounds();
        for _ in 0..MAX_ATTEMPTS {
            let x = x0 + radius + rng.next_f64() * (x1 - x0 - 2.0 * radius);
            let y = y0 + radius + rng.next_f64() * (y1 - y0 - 2.0 * radius);
            let yaw = rng.next_f64() * TAU - PI;
            if x1 - x0 < 2.0 * radius || y1 - y0 < 2.0 * radius {
                break;
            }
            let free = self
                .discs
                .iter()
                .all(|(c, r)| (c[0] - x).hypot(c[1] - y) >= r + radius);
            if free {
                self.discs.push(([x, y], radius));
                return Ok(Pose2::new(x, y, yaw));
            }
        }
        Err(Error::invalid(
            "workspace",
            format!(
                "found no free place for a disc of radius {radius:.3} m after {MAX_ATTEMPTS} tries"
            ),
        ))
    }
}
