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
use crate::se2::{Pose2, angle_distance};
use crate::shapes;

/// Predictions closer than this (metres) to a valid pose count as hits.
pub const HIT_RADIUS: f64 = 0.01;

/// Groups whose distances a prediction keeps at hand.
const GROUPS_CACHED: usize = 8;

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

/// A straight pose set prepared for the hot loop: start, direction, inverse squared length, angle.
#[derive(Clone, Copy, Debug)]
struct Segment {
    a: [f64; 2],
    ab: [f64; 2],
    inv_len2: f64,
    theta: f64,
}

/// Straight segments close together (one object's grasps, one target's places) and a circle that
/// holds them all, so that a prediction far from the circle can skip them.
#[derive(Clone, Debug)]
struct Group {
    centre: [f64; 2],
    radius: f64,
    segments: Vec<Segment>,
}

/// Candidate pose sets of one metric evaluation: straight segments in spatial groups, other sets (arcs)
/// apart.
#[derive(Clone, Debug)]
pub struct Candidates {
    groups: Vec<Group>,
    others: Vec<PoseSet>,
}

impl Candidates {
    /// Candidates from `(group, set)` pairs; sets sharing a group key should lie close together.
    pub fn new<'a>(sets: impl IntoIterator<Item = (usize, &'a PoseSet)>) -> Self {
        let mut groups: Vec<(usize, Vec<Segment>)> = Vec::new();
        let mut others = Vec::new();
        for (key, s) in sets {
            match *s {
                PoseSet::Segment { a, b, theta } => {
                    let ab = [b[0] - a[0], b[1] - a[1]];
                    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
                    let seg = Segment {
                        a,
                        ab,
                        inv_len2: if len2 > 0.0 { 1.0 / len2 } else { 0.0 },
                        theta,
                    };
                    match groups.iter_mut().find(|(k, _)| *k == key) {
                        Some((_, v)) => v.push(seg),
                        None => groups.push((key, vec![seg])),
                    }
                }
                PoseSet::Arc { .. } => others.push(s.clone()),
            }
        }
        let groups = groups
            .into_iter()
            .map(|(_, segments)| {
                let ends = || {
                    segments
                        .iter()
                        .flat_map(|s| [s.a, [s.a[0] + s.ab[0], s.a[1] + s.ab[1]]])
                };
                let n = 2.0 * segments.len() as f64;
                let (sx, sy) = ends().fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
                let centre = [sx / n, sy / n];
                // Segments are convex: the farthest point of each is an end point.
                let radius = ends()
                    .map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1]))
                    .fold(0.0, f64::max);
                Group {
                    centre,
                    radius,
                    segments,
                }
            })
            .collect();
        Candidates { groups, others }
    }

    pub fn is_empty(&self) -> bool {
        self.groups.is_empty() && self.others.is_empty()
    }
}

impl Segment {
    /// Squared distance from `(x, y)` to the segment.
    #[inline(always)]
    fn distance2(&self, x: f64, y: f64) -> f64 {
        let (px, py) = (x - self.a[0], y - self.a[1]);
        let u = ((px * self.ab[0] + py * self.ab[1]) * self.inv_len2).clamp(0.0, 1.0);
        let (dx, dy) = (px - u * self.ab[0], py - u * self.ab[1]);
        dx * dx + dy * dy
    }
}

/// The metric rule for one predicted pose against the candidates, rotation compared with symmetry
/// `order` (`None`: every orientation is equivalent, the rotation error is 0).
///
/// A first pass finds the hits (rotation computed only for them) and the smallest distance; only a
/// miss needs the second pass, for the rotation at the nearest candidate (ties to the smaller rotation).
#[inline]
pub fn best_error(c: &Candidates, x: f64, y: f64, theta: f64, order: Option<u32>) -> PoseError {
    let rotation = |t: f64| order.map_or(0.0, |k| angle_distance(theta, t, k));
    let other = |s: &PoseSet| {
        let (t, r) = s.error([x, y], theta, order.unwrap_or(1));
        (t, if order.is_some() { r } else { 0.0 })
    };
    let hit_d2 = HIT_RADIUS * HIT_RADIUS;
    let mut hit: Option<(f64, f64)> = None;
    // Rotation ties (within rounding) go to the nearer pose: the symmetric turns of one target all have
    // the same rotation error modulo the symmetry.
    let mut offer_hit = |t: f64, r: f64| {
        if hit.is_none_or(|(bt, br)| r < br - TIE || (r <= br + TIE && t < bt)) {
            hit = Some((t, r));
        }
    };
    // A group whose circle lies farther than both the hit radius and some group's farthest point
    // holds neither a hit nor the nearest candidate. Scenes have a handful of groups: their centre
    // distances stay in a small array (recomputed past it).
    let centre_distance = |g: &Group| {
        let (dx, dy) = (x - g.centre[0], y - g.centre[1]);
        (dx * dx + dy * dy).sqrt() // not hypot: it is several times slower
    };
    let mut distances = [0.0f64; GROUPS_CACHED];
    let mut min_far = f64::INFINITY;
    for (i, g) in c.groups.iter().enumerate() {
        let d = centre_distance(g);
        if i < GROUPS_CACHED {
            distances[i] = d;
        }
        min_far = min_far.min(d + g.radius);
    }
    let near = |i: usize, g: &Group| {
        (if i < GROUPS_CACHED {
            distances[i]
        } else {
            centre_distance(g)
        }) - g.radius
    };
    let skip = min_far.max(HIT_RADIUS) + TIE;
    // The nearest segment so far, its distance and angle, and whether another one ties with it (then a
    // second pass picks the smallest rotation among the tied ones).
    let (mut min_d2, mut min_t, mut min_theta, mut tied) =
        (f64::INFINITY, f64::INFINITY, 0.0, false);
    for (i, g) in c.groups.iter().enumerate() {
        if near(i, g) > skip {
            continue;
        }
        for s in &g.segments {
            let d2 = s.distance2(x, y);
            if d2 < hit_d2 {
                offer_hit(d2.sqrt(), rotation(s.theta));
            }
            // |d - min_t| <= TIE in squared terms: |d2 - min_d2| <= 2 * TIE * min_t (+ TIE^2).
            let band = 2.0 * TIE * min_t.min(1e3) + TIE * TIE;
            if d2 < min_d2 {
                tied = min_d2 - d2 <= band;
                min_d2 = d2;
                min_t = d2.sqrt();
                min_theta = s.theta;
            } else if d2 - min_d2 <= band {
                tied = true;
            }
        }
    }
    let min_d2 = min_d2;
    let mut nearest = min_d2.sqrt();
    for s in &c.others {
        let (t, r) = other(s);
        nearest = nearest.min(t);
        if t < HIT_RADIUS {
            offer_hit(t, r);
        }
    }
    if let Some((translation, rotation)) = hit {
        return PoseError {
            translation,
            rotation,
            hit: true,
        };
    }
    if !tied && c.others.is_empty() {
        return PoseError {
            translation: nearest,
            rotation: rotation(min_theta),
            hit: false,
        };
    }
    let mut rot = f64::INFINITY;
    for (i, g) in c.groups.iter().enumerate() {
        if near(i, g) > nearest + TIE {
            continue;
        }
        for s in &g.segments {
            if s.distance2(x, y).sqrt() <= nearest + TIE {
                rot = rot.min(rotation(s.theta));
            }
        }
    }
    for s in &c.others {
        let (t, r) = other(s);
        if t <= nearest + TIE {
            rot = rot.min(r);
        }
    }
    PoseError {
        translation: nearest,
        rotation: rot,
        hit: false,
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
    let sets = Candidates::new(scene.valid_picks());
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
    let valid = scene.place_sets(object, true_pick)?;
    // The poses of one target (its symmetric turns) come together: group them.
    let per_target = valid.len() / scene.free_targets(object)?.len();
    let sets = Candidates::new(valid.iter().enumerate().map(|(i, s)| (i / per_target, s)));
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
