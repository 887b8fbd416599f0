//! The error metrics every result of p3 is judged by (metres and radians here; the Python surface
//! reports mm and degrees).
//!
//! - Attention error of a predicted pick: against every valid pick (grasp set) of the scene, the
//!   translation to the set's nearest position and the rotation error there (gripper symmetry, order 2).
//!   Among the sets within [`HIT_RADIUS`], the one with the smallest rotation error counts (a hit); if
//!   none is that close, the nearest set counts and it is a miss.
//! - Transport error of a predicted place, given the true pick: the same rule against every valid place
//!   pose `T_target * R(2*pi*j/k) * G`, the rotation compared modulo the object's symmetry (`2*pi/k`):
//!   it is the error of the orientation the object will have, so it never exceeds `pi/k` (and is 0
//!   for continuous symmetry).
//! - Execution error of a final object pose: translation and symmetry-aware rotation against the
//!   nearest free target of the object's shape, and whether the object lies inside that target's slot.

use rayon::prelude::*;

use crate::error::{Error, Result, ensure_finite, ensure_rows};
use crate::oracle::{Scene, inside_slot};
use crate::poseset::PoseSet;
use crate::se2::Pose2;
use crate::shapes;

/// Predictions closer than this (metres) to a valid pose count as hits.
pub const HIT_RADIUS: f64 = 0.01;

/// Errors closer than this (metres or radians) are treated as equal when choosing among poses.
const TIE: f64 = 1e-12;

/// Batches of at least this many predictions are evaluated in parallel.
const PARALLEL_MIN_LEN: usize = 4096;

/// Error of one predicted pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseError {
    /// Metres.
    pub translation: f64,
    /// Radians.
    pub rotation: f64,
    /// Whether a valid pose lay within [`HIT_RADIUS`].
    pub hit: bool,
}

/// The metric rule for one predicted pose against candidate sets, rotation compared with symmetry
/// `order` (`None`: every orientation is equivalent, the rotation error is 0).
#[inline]
pub fn best_error(sets: &[PoseSet], x: f64, y: f64, theta: f64, order: Option<u32>) -> PoseError {
    let mut best_hit: Option<(f64, f64)> = None;
    let mut nearest = (f64::INFINITY, f64::INFINITY);
    for s in sets {
        let (t, r) = match order {
            Some(k) => s.error([x, y], theta, k),
            None => (s.error([x, y], theta, 1).0, 0.0),
        };
        // Rotation ties (within rounding) go to the nearer pose: the symmetric turns of one target
        // all have the same rotation error modulo the symmetry.
        if t < HIT_RADIUS
            && best_hit.is_none_or(|(bt, br)| r < br - TIE || (r <= br + TIE && t < bt))
        {
            best_hit = Some((t, r));
        }
        if t < nearest.0 - TIE || (t <= nearest.0 + TIE && r < nearest.1) {
            nearest = (t, r);
        }
    }
    match best_hit {
        Some((translation, rotation)) => PoseError {
            translation,
            rotation,
            hit: true,
        },
        None => PoseError {
            translation: nearest.0,
            rotation: nearest.1,
            hit: false,
        },
    }
}

fn map_poses<T: Send, F>(poses: &[f64], f: F) -> Result<Vec<T>>
where
    F: Fn(f64, f64, f64) -> T + Sync,
{
    let n = ensure_rows("poses", poses.len(), 3)?;
    ensure_finite("poses", poses)?;
    let g = |p: &[f64]| f(p[0], p[1], p[2]);
    Ok(if n >= PARALLEL_MIN_LEN {
        poses.par_chunks_exact(3).map(g).collect()
    } else {
        poses.chunks_exact(3).map(g).collect()
    })
}

/// Attention errors of predicted picks, a flat `(N, 3)` buffer of `(x, y, theta)`.
///
/// # Errors
/// [`Error::InvalidParameter`] when the scene has no valid pick; shape and NaN errors of the buffer.
pub fn attention_errors(scene: &Scene, picks: &[f64]) -> Result<Vec<PoseError>> {
    let sets: Vec<PoseSet> = scene.valid_picks().map(|(_, s)| s.clone()).collect();
    if sets.is_empty() {
        return Err(Error::invalid(
            "scene",
            "it has no valid pick (every object is placed or cannot be grasped)",
        ));
    }
    map_poses(picks, |x, y, t| best_error(&sets, x, y, t, Some(2)))
}

/// Transport errors of predicted places of object `object` picked at `true_pick`.
///
/// # Errors
/// As [`Scene::place_sets`], and shape and NaN errors of the buffer.
pub fn transport_errors(
    scene: &Scene,
    object: usize,
    true_pick: &Pose2,
    places: &[f64],
) -> Result<Vec<PoseError>> {
    let sets = scene.place_sets(object, true_pick)?;
    let order = shapes::library()[scene.objects()[object].shape]
        .symmetry
        .order();
    map_poses(places, |x, y, t| best_error(&sets, x, y, t, order))
}

/// Error of a final object pose after execution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExecutionError {
    /// Metres, to the nearest free target of the object's shape.
    pub translation: f64,
    /// Radians, symmetry-aware.
    pub rotation: f64,
    /// Whether the object lies inside that target's slot.
    pub inside: bool,
}

/// Execution errors of final poses of object `object`, a flat `(N, 3)` buffer.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad index or an object without a free target; buffer errors.
pub fn execution_errors(
    scene: &Scene,
    object: usize,
    final_poses: &[f64],
) -> Result<Vec<ExecutionError>> {
    let free = scene.free_targets(object)?;
    let shape = &shapes::library()[scene.objects()[object].shape];
    if free.is_empty() {
        return Err(Error::invalid(
            "object_index",
            format!(
                "object {object} ({}) has no free target in the scene",
                shape.name
            ),
        ));
    }
    let targets: Vec<_> = free.iter().map(|&s| scene.targets()[s]).collect();
    let clearance = scene.fixture().clearance;
    map_poses(final_poses, |x, y, theta| {
        let target = targets
            .iter()
            .min_by(|a, b| {
                let da = (a.pose.x - x).hypot(a.pose.y - y);
                let db = (b.pose.x - x).hypot(b.pose.y - y);
                da.total_cmp(&db)
            })
            .expect("free targets are not empty");
        let pose = Pose2::new(x, y, theta);
        ExecutionError {
            translation: (target.pose.x - x).hypot(target.pose.y - y),
            rotation: shape.symmetry.angle_distance(theta, target.pose.theta),
            inside: inside_slot(shape, &pose, target, clearance),
        }
    })
}
