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
use crate::oracle::{Scene, Target, inside_slot};
use crate::poseset::PoseSet;
use crate::se2::{Pose2, SymmetricAngle};
use crate::shapes;

/// Predictions closer than this (metres) to a valid pose count as hits.
pub const HIT_RADIUS: f64 = 0.01;

/// Groups whose distances a prediction keeps at hand.
const GROUPS_CACHED: usize = 8;

/// Errors closer than this (metres or radians) are treated as equal when choosing among poses.
const TIE: f64 = 1e-12;

/// Angles of one group this close modulo the symmetry (radians; rounding of the turns that made them)
/// share one rotation error.
const UNIFORM_ANGLE: f64 = 1e-12;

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
    /// Every segment's angle is the same modulo the rule's symmetry (the symmetric turns of one
    /// target): one rotation error serves the whole group.
    uniform: bool,
    /// Every segment is a single point (valid places): the distance needs no projection.
    points: bool,
}

/// Candidate pose sets of one metric evaluation: straight segments in spatial groups, other sets (arcs)
/// apart.
#[derive(Clone, Debug)]
pub struct Candidates {
    groups: Vec<Group>,
    others: Vec<PoseSet>,
    rule: RotationRule,
}

impl Candidates {
    /// Candidates from `(group, set)` pairs, rotations compared by `rule`; sets sharing a group key
    /// should lie close together.
    pub fn new<'a>(
        sets: impl IntoIterator<Item = (usize, &'a PoseSet)>,
        rule: RotationRule,
    ) -> Self {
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
                let first = segments[0].theta;
                let uniform = segments
                    .iter()
                    .all(|s| rule.error(s.theta, first) <= UNIFORM_ANGLE);
                let points = segments.iter().all(|s| s.inv_len2 == 0.0);
                Group {
                    centre,
                    radius,
                    segments,
                    uniform,
                    points,
                }
            })
            .collect();
        Candidates {
            groups,
            others,
            rule,
        }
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

/// How a metric compares rotations: modulo a symmetry, or not at all (every orientation equivalent).
#[derive(Clone, Copy, Debug)]
pub struct RotationRule {
    symmetry: Option<SymmetricAngle>,
    order: u32,
}

impl RotationRule {
    /// Symmetry `order` (`None`: continuous symmetry, the rotation error is always 0).
    pub fn new(order: Option<u32>) -> Self {
        RotationRule {
            symmetry: order.map(SymmetricAngle::new),
            order: order.unwrap_or(1),
        }
    }

    #[inline(always)]
    fn error(self, theta: f64, t: f64) -> f64 {
        self.symmetry.map_or(0.0, |s| s.distance(theta, t))
    }

    fn set_error(self, s: &PoseSet, x: f64, y: f64, theta: f64) -> (f64, f64) {
        let (t, r) = s.error([x, y], theta, self.order);
        (t, if self.symmetry.is_some() { r } else { 0.0 })
    }
}

/// How a place's rotation is compared: over the full turn, against each valid place's own angle. The
/// valid places already hold every symmetric turn of the object about its centre; a place turned
/// about the gripper instead (what comparing modulo the object's 2*pi/k would also accept) carries an
/// object held off its centre to another position, off its target.
const PLACE_ORDER: Option<u32> = Some(1);

/// The metric rule for one predicted pose against the candidates (rotation compared by their rule).
///
/// A first pass finds the smallest distance, overall and per group; a second one, over the nearby
/// groups only, either chooses among the hits or, for a miss, takes the rotation at the nearest
/// candidate (ties to the smaller rotation). A uniform group (the symmetric turns of one target) needs
/// no second pass over its segments: its nearest segment and one rotation stand for all of them.
/// Inside a group the passes run without branches: predictions fall anywhere, so "is this segment
/// nearer, is it a hit?" is a coin flip the processor would mispredict, and computing every segment's
/// rotation costs less than one misprediction.
#[inline]
pub fn best_error(c: &Candidates, x: f64, y: f64, theta: f64) -> PoseError {
    let rule = c.rule;
    let rotation = |t: f64| rule.error(theta, t);
    let hit_d2 = HIT_RADIUS * HIT_RADIUS;
    // A group whose circle lies farther than both the hit radius and some group's farthest point
    // holds neither a hit nor the nearest candidate. The farthest point of the group with the nearest
    // centre stands for "some group's" (one square root, not one per group); the comparisons are on
    // squared distances. Scenes have a handful of groups: their squared centre distances and nearest
    // segments stay in small arrays (past them, groups are treated as not uniform and their distances
    // recomputed).
    let centre_d2 = |g: &Group| {
        let (dx, dy) = (x - g.centre[0], y - g.centre[1]);
        dx * dx + dy * dy
    };
    let mut distances2 = [0.0f64; GROUPS_CACHED];
    let mut group_min = [f64::INFINITY; GROUPS_CACHED];
    let (mut nearest_centre2, mut nearest_radius) = (f64::INFINITY, 0.0);
    for (i, g) in c.groups.iter().enumerate() {
        let d2 = centre_d2(g);
        if i < GROUPS_CACHED {
            distances2[i] = d2;
        }
        let closer = d2 < nearest_centre2;
        nearest_radius = if closer { g.radius } else { nearest_radius };
        nearest_centre2 = if closer { d2 } else { nearest_centre2 };
    }
    let min_far = nearest_centre2.sqrt() + nearest_radius; // not hypot: it is several times slower
    // Whether every point of group `g` lies farther than `t` (>= 0) from the prediction.
    let beyond = |i: usize, g: &Group, t: f64| {
        let d2 = if i < GROUPS_CACHED {
            distances2[i]
        } else {
            centre_d2(g)
        };
        let reach = t + g.radius;
        d2 > reach * reach
    };
    let uniform = |i: usize, g: &Group| g.uniform && i < GROUPS_CACHED;
    let skip = min_far.max(HIT_RADIUS) + TIE;
    let mut min_d2 = f64::INFINITY;
    for (i, g) in c.groups.iter().enumerate() {
        if beyond(i, g, skip) {
            continue;
        }
        let mut m = f64::INFINITY;
        if g.points {
            // The same values as `distance2` (its projection is 0 for a point), at a third of the work.
            for s in &g.segments {
                let (px, py) = (x - s.a[0], y - s.a[1]);
                let d2 = px * px + py * py;
                m = if d2 < m { d2 } else { m };
            }
        } else {
            for s in &g.segments {
                let d2 = s.distance2(x, y);
                m = if d2 < m { d2 } else { m };
            }
        }
        if i < GROUPS_CACHED {
            group_min[i] = m;
        }
        min_d2 = min_d2.min(m);
    }
    // Other sets (arcs: round objects) are rare and dearer; their errors are computed where needed.
    let others = || c.others.iter().map(|s| rule.set_error(s, x, y, theta));
    let mut nearest = min_d2.sqrt();
    let mut other_hit = false;
    for (t, _) in others() {
        nearest = nearest.min(t);
        other_hit |= t < HIT_RADIUS;
    }
    // Hits: the smallest rotation; rotation ties (within rounding) go to the nearer pose.
    // (squared distance, rotation) of the best hit so far; the root is taken once, for the winner.
    let (mut hit_d, mut hit_r) = (f64::INFINITY, f64::INFINITY);
    let mut offer = |d2: f64, r: f64, is_hit: bool| {
        let better = is_hit & ((r < hit_r - TIE) | ((r <= hit_r + TIE) & (d2 < hit_d)));
        hit_d = if better { d2 } else { hit_d };
        hit_r = if better { r } else { hit_r };
    };
    if min_d2 < hit_d2 || other_hit {
        for (i, g) in c.groups.iter().enumerate() {
            if beyond(i, g, HIT_RADIUS + TIE) {
                continue;
            }
            if uniform(i, g) {
                let d2 = group_min[i];
                offer(d2, rotation(g.segments[0].theta), d2 < hit_d2);
                continue;
            }
            for s in &g.segments {
                let d2 = s.distance2(x, y);
                offer(d2, rotation(s.theta), d2 < hit_d2);
            }
        }
        for (t, r) in others() {
            offer(t * t, r, t < HIT_RADIUS);
        }
        return PoseError {
            translation: hit_d.sqrt(),
            rotation: hit_r,
            hit: true,
        };
    }
    // A miss: the smallest rotation among the candidates as near as the nearest (within rounding;
    // relative as well, as far away TIE is below the resolution of the squared distances).
    let reach = nearest * (1.0 + 1e-12) + TIE;
    let reach2 = reach * reach;
    let mut rot = f64::INFINITY;
    for (i, g) in c.groups.iter().enumerate() {
        if beyond(i, g, reach) {
            continue;
        }
        if uniform(i, g) {
            if group_min[i] <= reach2 {
                rot = rot.min(rotation(g.segments[0].theta));
            }
            continue;
        }
        for s in &g.segments {
            let r = rotation(s.theta);
            rot = if (s.distance2(x, y) <= reach2) & (r < rot) {
                r
            } else {
                rot
            };
        }
    }
    for (t, r) in others() {
        if t <= reach {
            rot = rot.min(r);
        }
    }
    PoseError {
        translation: nearest,
        rotation: rot,
        hit: false,
    }
}

/// Units the batched metrics write in: metres and radians times these factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Units {
    pub length: f64,
    pub angle: f64,
}

impl Units {
    /// Metres and radians, the core's units.
    pub const SI: Units = Units {
        length: 1.0,
        angle: 1.0,
    };
    /// Millimetres and degrees, the units of p3's results.
    pub const MM_DEG: Units = Units {
        length: 1e3,
        angle: 180.0 / std::f64::consts::PI,
    };
}

/// Where a batched metric writes its results: one entry per prediction in each column (translation,
/// rotation, and the hit or inside flag), so that callers (the Python binding) hand over their output
/// arrays and nothing is copied.
pub struct Columns<'a> {
    pub translation: &'a mut [f64],
    pub rotation: &'a mut [f64],
    pub flag: &'a mut [bool],
}

/// One metric's rule for one pose: `(translation, rotation, flag)` in metres and radians.
trait Metric {
    fn error(&self, x: f64, y: f64, theta: f64) -> (f64, f64, bool);
}

/// Attention and transport errors: the best pose among candidates.
struct Nearest<'a> {
    sets: &'a Candidates,
}

impl Metric for Nearest<'_> {
    #[inline(always)]
    fn error(&self, x: f64, y: f64, theta: f64) -> (f64, f64, bool) {
        let e = best_error(self.sets, x, y, theta);
        (e.translation, e.rotation, e.hit)
    }
}

/// Execution errors: against the nearest free target of the object's shape.
struct Execution<'a> {
    targets: &'a [Target],
    shape: &'a shapes::Shape,
    clearance: f64,
}

impl Metric for Execution<'_> {
    #[inline(always)]
    fn error(&self, x: f64, y: f64, theta: f64) -> (f64, f64, bool) {
        let target = self
            .targets
            .iter()
            .min_by(|a, b| {
                let da = (a.pose.x - x).hypot(a.pose.y - y);
                let db = (b.pose.x - x).hypot(b.pose.y - y);
                da.total_cmp(&db)
            })
            .expect("free targets are not empty");
        let pose = Pose2::new(x, y, theta);
        (
            (target.pose.x - x).hypot(target.pose.y - y),
            self.shape.symmetry.angle_distance(theta, target.pose.theta),
            inside_slot(self.shape, &pose, target, self.clearance),
        )
    }
}

/// Runs `m` on every `(x, y, theta)` row of `poses` (in parallel for large batches) and writes its
/// `(translation, rotation, flag)` into `out`, scaled to `units`.
fn fill<M: Metric + Sync>(poses: &[f64], units: Units, out: Columns<'_>, m: M) -> Result<()> {
    let n = ensure_rows("poses", poses.len(), 3)?;
    for (name, len) in [
        ("translation", out.translation.len()),
        ("rotation", out.rotation.len()),
        ("flag", out.flag.len()),
    ] {
        if len != n {
            return Err(Error::shape(name, format!("({n},)"), format!("({len},)")));
        }
    }
    // The range check rides along with the evaluation (one pass over the input); a bad row is then
    // looked up again for the message.
    let finite = if n >= PARALLEL_MIN_LEN {
        poses
            .par_chunks(3 * CHUNK_ROWS)
            .zip(
                out.translation.par_chunks_mut(CHUNK_ROWS).zip(
                    out.rotation
                        .par_chunks_mut(CHUNK_ROWS)
                        .zip(out.flag.par_chunks_mut(CHUNK_ROWS)),
                ),
            )
            .map(|(p, (t, (r, h)))| fill_rows(p, units, t, r, h, &m))
            .reduce(|| true, |a, b| a & b)
    } else {
        fill_rows(poses, units, out.translation, out.rotation, out.flag, &m)
    };
    if finite {
        return Ok(());
    }
    ensure_finite("poses", poses)?;
    let (row, v) = poses
        .chunks_exact(3)
        .enumerate()
        .find_map(|(i, p)| p.iter().find(|v| v.abs() > MAX_POSE_VALUE).map(|v| (i, *v)))
        .expect("a value out of range");
    Err(Error::invalid(
        "poses",
        format!(
            "row {row} holds {v:e}: p3 evaluates poses within {MAX_POSE_VALUE:e} metres and radians of \
             the origin (farther, squared distances overflow and angles lose their turns)"
        ),
    ))
}

/// The largest coordinate (metres) or angle (radians) the metrics accept.
pub const MAX_POSE_VALUE: f64 = 1e6;

/// Rows per parallel work item of [`fill`].
const CHUNK_ROWS: usize = 1024;

/// The rows of one chunk; `true` when every input value was finite and within [`MAX_POSE_VALUE`].
#[inline(always)]
fn fill_rows<M: Metric>(
    p: &[f64],
    units: Units,
    t: &mut [f64],
    r: &mut [f64],
    h: &mut [bool],
    m: &M,
) -> bool {
    let mut finite = true;
    for (((p, t), r), h) in p.chunks_exact(3).zip(t).zip(r).zip(h) {
        let (x, y, theta) = (p[0], p[1], p[2]);
        let (et, er, eh) = m.error(x, y, theta);
        *t = et * units.length;
        *r = er * units.angle;
        *h = eh;
        // Also false for NaN; the comparison is cheaper than is_finite on each.
        finite &= (x.abs() <= MAX_POSE_VALUE)
            & (y.abs() <= MAX_POSE_VALUE)
            & (theta.abs() <= MAX_POSE_VALUE);
    }
    finite
}

/// Columns of `n` zeros, filled by `fill` and read back as `T`s (the core's `Vec` API).
fn collect<T>(
    n: usize,
    run: impl FnOnce(Columns<'_>) -> Result<()>,
    make: impl Fn(f64, f64, bool) -> T,
) -> Result<Vec<T>> {
    let (mut t, mut r, mut h) = (vec![0.0; n], vec![0.0; n], vec![false; n]);
    run(Columns {
        translation: &mut t,
        rotation: &mut r,
        flag: &mut h,
    })?;
    Ok(t.into_iter()
        .zip(r)
        .zip(h)
        .map(|((t, r), h)| make(t, r, h))
        .collect())
}

fn pose_error(translation: f64, rotation: f64, hit: bool) -> PoseError {
    PoseError {
        translation,
        rotation,
        hit,
    }
}

/// Attention errors of predicted picks, a flat `(N, 3)` buffer of `(x, y, theta)`, written into `out`.
///
/// # Errors
/// [`Error::InvalidParameter`] when the scene has no valid pick; shape and NaN errors of the buffer and
/// shape errors of the columns.
pub fn attention_errors_into(
    scene: &Scene,
    picks: &[f64],
    units: Units,
    out: Columns<'_>,
) -> Result<()> {
    let sets = Candidates::new(scene.valid_picks(), RotationRule::new(Some(2)));
    if sets.is_empty() {
        return Err(Error::invalid(
            "scene",
            "it has no valid pick (every object is placed or cannot be grasped)",
        ));
    }
    fill(picks, units, out, Nearest { sets: &sets })
}

/// [`attention_errors_into`] in metres and radians, as a vector.
///
/// # Errors
/// As [`attention_errors_into`].
pub fn attention_errors(scene: &Scene, picks: &[f64]) -> Result<Vec<PoseError>> {
    let n = ensure_rows("poses", picks.len(), 3)?;
    collect(
        n,
        |out| attention_errors_into(scene, picks, Units::SI, out),
        pose_error,
    )
}

/// Transport errors of predicted places of object `object` picked at `true_pick`, written into `out`.
///
/// # Errors
/// As [`Scene::place_sets`], and shape and NaN errors of the buffer and the columns.
pub fn transport_errors_into(
    scene: &Scene,
    object: usize,
    true_pick: &Pose2,
    places: &[f64],
    units: Units,
    out: Columns<'_>,
) -> Result<()> {
    let valid = scene.place_sets(object, true_pick)?;
    // The poses of one target (its symmetric turns) come together: group them.
    let per_target = valid.len() / scene.free_targets(object)?.len();
    let sets = Candidates::new(
        valid.iter().enumerate().map(|(i, s)| (i / per_target, s)),
        RotationRule::new(PLACE_ORDER),
    );
    fill(places, units, out, Nearest { sets: &sets })
}

/// [`transport_errors_into`] in metres and radians, as a vector.
///
/// # Errors
/// As [`transport_errors_into`].
pub fn transport_errors(
    scene: &Scene,
    object: usize,
    true_pick: &Pose2,
    places: &[f64],
) -> Result<Vec<PoseError>> {
    let n = ensure_rows("poses", places.len(), 3)?;
    collect(
        n,
        |out| transport_errors_into(scene, object, true_pick, places, Units::SI, out),
        pose_error,
    )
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

/// Execution errors of final poses of object `object`, a flat `(N, 3)` buffer, written into `out`
/// (the flag: inside the slot).
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad index or an object without a free target; buffer errors.
pub fn execution_errors_into(
    scene: &Scene,
    object: usize,
    final_poses: &[f64],
    units: Units,
    out: Columns<'_>,
) -> Result<()> {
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
    fill(
        final_poses,
        units,
        out,
        Execution {
            targets: &targets,
            shape,
            clearance: scene.fixture().clearance,
        },
    )
}

/// [`execution_errors_into`] in metres and radians, as a vector.
///
/// # Errors
/// As [`execution_errors_into`].
pub fn execution_errors(
    scene: &Scene,
    object: usize,
    final_poses: &[f64],
) -> Result<Vec<ExecutionError>> {
    let n = ensure_rows("poses", final_poses.len(), 3)?;
    collect(
        n,
        |out| execution_errors_into(scene, object, final_poses, Units::SI, out),
        |translation, rotation, inside| ExecutionError {
            translation,
            rotation,
            inside,
        },
    )
}

/// The valid pose a prediction is measured against: the set the metric's rule chooses (among the sets
/// within [`HIT_RADIUS`] the smallest rotation error, else the nearest set) and its pose nearest to the
/// prediction ([`PoseSet::nearest`]). Returns the set's key with the pose; its translation and rotation
/// from the prediction are the metric's errors. This is what an operator corrects a proposal to.
fn nearest_valid<'a>(
    sets: impl IntoIterator<Item = (usize, &'a PoseSet)>,
    order: Option<u32>,
    pose: &Pose2,
) -> Option<(usize, Pose2)> {
    let rule = RotationRule::new(order);
    let (x, y, theta) = (pose.x, pose.y, pose.theta);
    let scored: Vec<_> = sets
        .into_iter()
        .map(|(key, s)| {
            let (t, r) = rule.set_error(s, x, y, theta);
            (key, s, t, r)
        })
        .collect();
    // Hits: the smallest rotation, ties (within rounding) to the nearer; a miss: the nearest, ties to
    // the smaller rotation. As in `best_error`.
    let hits: Vec<_> = scored.iter().filter(|c| c.2 < HIT_RADIUS).collect();
    let chosen = if hits.is_empty() {
        let nearest = scored.iter().map(|c| c.2).fold(f64::INFINITY, f64::min);
        let reach = nearest * (1.0 + 1e-12) + TIE;
        scored
            .iter()
            .filter(|c| c.2 <= reach)
            .min_by(|a, b| a.3.total_cmp(&b.3))?
    } else {
        let smallest = hits.iter().map(|c| c.3).fold(f64::INFINITY, f64::min);
        *hits
            .iter()
            .filter(|c| c.3 <= smallest + TIE)
            .min_by(|a, b| a.2.total_cmp(&b.2))?
    };
    Some((chosen.0, chosen.1.nearest([x, y], theta, order)))
}

fn ensure_pose(name: &str, pose: &Pose2) -> Result<()> {
    ensure_finite(name, &pose.to_array())?;
    if pose.to_array().iter().any(|v| v.abs() > MAX_POSE_VALUE) {
        return Err(Error::invalid(
            name,
            format!(
                "its values must lie within +-{MAX_POSE_VALUE:e}, got {:?}",
                pose.to_array()
            ),
        ));
    }
    Ok(())
}

/// The valid pick nearest to `pick` by the attention error's rule: the object it grasps and the pose
/// on its grasp segment (gripper angle turned by 180 degrees where that is nearer). The attention error
/// of `pick` is the translation and rotation between the two.
///
/// # Errors
/// [`Error::InvalidParameter`] when the scene has no valid pick or `pick` is out of range;
/// [`Error::NonFinite`] for NaN or infinite values.
pub fn nearest_pick(scene: &Scene, pick: &Pose2) -> Result<(usize, Pose2)> {
    ensure_pose("pick", pick)?;
    nearest_valid(scene.valid_picks(), Some(2), pick).ok_or_else(|| {
        Error::invalid(
            "scene",
            "it has no valid pick (every object is placed or cannot be grasped)",
        )
    })
}

/// The valid place nearest to `place` by the transport error's rule, for object `object` held at
/// `pick`: one of the poses `T_target * R(2*pi*j/k) * G` (for an object of continuous symmetry, a
/// point of their circle with its own angle), where the held object lies exactly on its target.
///
/// # Errors
/// As [`Scene::place_sets`]; out-of-range and non-finite values of `place`.
pub fn nearest_place(scene: &Scene, object: usize, pick: &Pose2, place: &Pose2) -> Result<Pose2> {
    ensure_pose("place", place)?;
    let valid = scene.place_sets(object, pick)?;
    nearest_valid(valid.iter().map(|s| (0, s)), PLACE_ORDER, place)
        .map(|(_, p)| p)
        .ok_or_else(|| Error::invalid("object", format!("object {object} has no free target")))
}
