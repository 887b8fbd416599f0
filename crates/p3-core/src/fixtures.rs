//! Targets the objects go into: the slot of a block-insertion fixture and the pockets of the kit
//! board, as footprints shared by the simulator (walls it collides with) and the metrics (is an object
//! inside its slot?).
//!
//! A slot is the object's footprint grown by the clearance on every side. A fixture is a low wall of
//! constant thickness around its slot. The kit board is a low plate with five pockets.

use crate::grasp::Obstacle;
use crate::polygon::{self, Point};
use crate::se2::Pose2;
use crate::shapes::{Footprint, Shape};

/// Dimensions of fixtures and kits (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixtureParams {
    /// Gap between an object and its slot's wall, on every side.
    pub clearance: f64,
    pub wall_thickness: f64,
    pub wall_height: f64,
    /// Size `(x, y)` of the kit board.
    pub kit_size: [f64; 2],
    pub kit_height: f64,
}

impl Default for FixtureParams {
    fn default() -> Self {
        FixtureParams {
            clearance: 0.002,
            wall_thickness: 0.01,
            wall_height: 0.02,
            kit_size: [0.34, 0.22],
            kit_height: 0.01,
        }
    }
}

/// Pocket centres in the kit board's frame: three in the back row, two in the front.
pub const KIT_POCKETS: [Point; 5] = [
    [-0.11, 0.05],
    [0.0, 0.05],
    [0.11, 0.05],
    [-0.055, -0.05],
    [0.055, -0.05],
];

/// The slot of `shape`: its footprint grown by `clearance` (round shapes: exact radii).
pub fn slot(shape: &Shape, clearance: f64) -> Footprint {
    match &shape.round {
        Some(r) => Footprint::new(
            polygon::regular(crate::shapes::CIRCLE_SIDES, r.outer_radius + clearance),
            r.inner_radius
                .map(|ri| polygon::regular(crate::shapes::CIRCLE_SIDES, ri - clearance))
                .into_iter()
                .collect(),
        ),
        None => shape.footprint.grown(clearance),
    }
}

/// The walls of a block-insertion fixture for `shape` at `pose` (world frame): a band of
/// `wall_thickness` around the slot, and an island inside a ring's slot.
pub fn fixture_walls(shape: &Shape, pose: &Pose2, params: &FixtureParams) -> Vec<Obstacle> {
    let slot = slot(shape, params.clearance);
    let outer = polygon::offset(&slot.outer, params.wall_thickness);
    let mut hole = slot.outer.clone();
    hole.reverse();
    let mut walls = vec![Footprint {
        outer,
        holes: vec![hole],
    }];
    walls.extend(islands(&slot));
    walls
        .into_iter()
        .map(|f| Obstacle {
            footprint: f.transformed(pose),
            height: params.wall_height,
        })
        .collect()
}

/// The material left inside a slot's holes (the post inside a ring's slot).
fn islands(slot: &Footprint) -> Vec<Footprint> {
    slot.holes
        .iter()
        .map(|h| {
            let mut outer = h.clone();
            outer.reverse();
            Footprint {
                outer,
                holes: vec![],
            }
        })
        .collect()
}

/// The kit board at `pose` with pockets for `pockets` (shape and pose of each pocket, world frame):
/// the plate with the pockets cut out, plus the islands inside ring pockets.
pub fn kit_board(
    pose: &Pose2,
    pockets: &[(&Shape, Pose2)],
    params: &FixtureParams,
) -> Vec<Obstacle> {
    let [w, h] = params.kit_size;
    let plate: Vec<Point> = [
        [-w / 2.0, -h / 2.0],
        [w / 2.0, -h / 2.0],
        [w / 2.0, h / 2.0],
        [-w / 2.0, h / 2.0],
    ]
    .iter()
    .map(|&p| pose.transform_point(p))
    .collect();
    let slots: Vec<Footprint> = pockets
        .iter()
        .map(|(shape, p)| slot(shape, params.clearance).transformed(p))
        .collect();
    let holes = slots
        .iter()
        .map(|s| {
            let mut h = s.outer.clone();
            h.reverse();
            h
        })
        .collect();
    let mut out = vec![Obstacle {
        footprint: Footprint {
            outer: plate,
            holes,
        },
        height: params.kit_height,
    }];
    out.extend(slots.iter().flat_map(islands).map(|f| Obstacle {
        footprint: f,
        height: params.kit_height,
    }));
    out
}

/// World poses of the five pockets of a kit board at `board`, each turned by its own yaw.
pub fn kit_pocket_poses(board: &Pose2, yaws: &[f64; 5]) -> [Pose2; 5] {
    std::array::from_fn(|i| {
        let [x, y] = KIT_POCKETS[i];
        board.compose(&Pose2::new(x, y, yaws[i]))
    })
}
