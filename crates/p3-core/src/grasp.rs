//! Grasp segments of a 2-jaw parallel gripper on an object's footprint.
//!
//! A grasp segment is a straight segment of gripper centres (the point midway between the pads) with one
//! gripper angle (the yaw of the closing axis, mod pi), such that a gripper descending open anywhere on it
//! and closing holds the object between both pads without moving it. For flat faces it comes from a
//! pair of antiparallel edges with material between them:
//!
//! - the pads (width `pad_width`) lie fully on both faces, so the segment is the faces' overlap along
//!   the face direction, shrunk by half a pad on each side;
//! - the object's width across the faces plus the approach clearance on each side fits the opening;
//! - each open jaw and the strip it sweeps while closing onto its face are clear of the object itself.
//!
//! In a scene the same sweep test runs against neighbouring objects and walls that reach higher than the
//! bottom of the jaws. Round objects (the ring) get arcs instead: the wall of the ring held with one jaw
//! inside the hole (the closing axis radial), and the whole ring held across its diameter at any angle.

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result, ensure_finite};
use crate::polygon::{Point, cross, dot, norm, sub};
use crate::poseset::PoseSet;
use crate::shapes::{Footprint, Shape};

/// The 2-jaw parallel gripper (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperParams {
    /// Largest distance between the pads.
    pub max_opening: f64,
    /// Width of a pad along the face it touches.
    pub pad_width: f64,
    /// Thickness of a jaw along the closing axis.
    pub jaw_thickness: f64,
    /// How far the pads reach down from the top of the object being grasped.
    pub pad_height: f64,
    /// Gap between each open jaw and its face before closing.
    pub approach_clearance: f64,
}

impl Default for GripperParams {
    fn default() -> Self {
        GripperParams {
            max_opening: 0.1,
            pad_width: 0.02,
            jaw_thickness: 0.01,
            pad_height: 0.025,
            approach_clearance: 0.005,
        }
    }
}

/// Jaws never reach lower than this above the table.
pub const MIN_JAW_Z: f64 = 0.002;
/// Contacts closer than this to a face count as touching the face, not as a collision.
const CONTACT_TOLERANCE: f64 = 1e-7;
/// Angular step of the collision test along the arcs of round objects.
const ARC_STEP: f64 = PI / 720.0;

impl GripperParams {
    /// # Errors
    /// [`Error::NonFinite`] or [`Error::InvalidParameter`] for non-positive sizes or pads that do not fit.
    pub fn validate(&self) -> Result<()> {
        let values = [
            self.max_opening,
            self.pad_width,
            self.jaw_thickness,
            self.pad_height,
            self.approach_clearance,
        ];
        ensure_finite("gripper parameters", &values)?;
        for (name, v) in [
            ("max_opening", self.max_opening),
            ("pad_width", self.pad_width),
            ("jaw_thickness", self.jaw_thickness),
            ("pad_height", self.pad_height),
        ] {
            if v <= 0.0 {
                return Err(Error::invalid(name, format!("must be > 0 metres, got {v}")));
            }
        }
        if self.approach_clearance < 0.0 || 2.0 * self.approach_clearance >= self.max_opening {
            return Err(Error::invalid(
                "approach_clearance",
                format!(
                    "must be >= 0 and leave room in the opening {}, got {}",
                    self.max_opening, self.approach_clearance
                ),
            ));
        }
        Ok(())
    }

    /// Depth of the strip a jaw occupies and sweeps, from its face outward.
    fn sweep_depth(&self) -> f64 {
        self.approach_clearance + self.jaw_thickness
    }

    /// Whether an object `width` across can be grasped.
    fn fits(&self, width: f64) -> bool {
        width > 0.0 && width + 2.0 * self.approach_clearance <= self.max_opening + 1e-12
    }

    /// Height of the bottom of the jaws when grasping an object of `height`.
    pub fn jaw_bottom(&self, object_height: f64) -> f64 {
        (object_height - self.pad_height).max(MIN_JAW_Z)
    }
}

/// A grasp on two antiparallel flat faces, in the object frame. Gripper centres lie on the mid-line
/// `normal . p = mid`, at `tangent . p` in `intervals`, with `tangent = (-normal.y, normal.x)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceGrasp {
    /// Unit outward normal of face A; face B's is its negative.
    pub normal: Point,
    pub mid: f64,
    /// Distance between the faces.
    pub width: f64,
    pub intervals: Vec<(f64, f64)>,
}

/// Grasps of a round object (centred at the frame origin): gripper centres on the circle `radius`
/// with the closing axis radial, or at the centre with any angle when `radius == 0`, for polar angles in
/// `arcs`.
#[derive(Clone, Debug, PartialEq)]
pub struct RoundGrasp {
    pub radius: f64,
    pub width: f64,
    /// Radial extent of the two jaws' sweep strips (inner from, inner to, outer from, outer to), from
    /// the centre along the closing axis.
    jaws: [(f64, f64); 2],
    pub arcs: Vec<(f64, f64)>,
}

/// All grasps of one object, in its frame.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ObjectGrasps {
    pub faces: Vec<FaceGrasp>,
    pub rounds: Vec<RoundGrasp>,
}

/// Something the open jaws must not overlap: a footprint (in the frame the grasps are expressed in)
/// and its height.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    pub footprint: Footprint,
    pub height: f64,
}

fn tangent(n: Point) -> Point {
    [-n[1], n[0]]
}

/// Removes the open interval `(lo, hi)` from a sorted list of disjoint closed intervals.
fn subtract(intervals: &mut Vec<(f64, f64)>, lo: f64, hi: f64) {
    let mut out = Vec::with_capacity(intervals.len() + 1);
    for &(a, b) in intervals.iter() {
        if hi <= a || lo >= b {
            out.push((a, b));
            continue;
        }
        if lo > a {
            out.push((a, lo));
        }
        if hi < b {
            out.push((hi, b));
        }
    }
    *intervals = out;
}

/// The part of edge `p -> q` inside the slab `u0 <= normal . x - c <= u1`, as its range along `t`.
fn slab_range(
    p: Point,
    q: Point,
    normal: Point,
    c: f64,
    u0: f64,
    u1: f64,
    t: Point,
) -> Option<(f64, f64)> {
    let (up, uq) = (dot(normal, p) - c, dot(normal, q) - c);
    let (mut l0, mut l1) = (0.0f64, 1.0f64);
    let du = uq - up;
    if du.abs() < 1e-15 {
        if up < u0 || up > u1 {
            return None;
        }
    } else {
        let (a, b) = ((u0 - up) / du, (u1 - up) / du);
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        l0 = l0.max(a);
        l1 = l1.min(b);
        if l0 > l1 {
            return None;
        }
    }
    let (sp, sq) = (dot(t, p), dot(t, q));
    let (s0, s1) = (sp + l0 * (sq - sp), sp + l1 * (sq - sp));
    Some((s0.min(s1), s0.max(s1)))
}

impl FaceGrasp {
    /// Removes the gripper centres at which a jaw strip would overlap `edges` (`all_edges` blocks both
    /// jaws), and those at which a jaw strip lies wholly inside one of `containers`.
    fn clip(
        &mut self,
        edges: &[(Point, Point)],
        containers: &[&Footprint],
        gripper: &GripperParams,
    ) {
        let t = tangent(self.normal);
        let hw = gripper.pad_width / 2.0;
        let depth = gripper.sweep_depth();
        let n = self.normal;
        let (ca, cb) = (self.mid + self.width / 2.0, -(self.mid - self.width / 2.0));
        let neg = [-n[0], -n[1]];
        for &(p, q) in edges {
            for (normal, c) in [(n, ca), (neg, cb)] {
                if let Some((s0, s1)) = slab_range(p, q, normal, c, CONTACT_TOLERANCE, depth, t) {
                    subtract(&mut self.intervals, s0 - hw, s1 + hw);
                }
            }
        }
        if !containers.is_empty() {
            self.intervals.retain(|&(a, b)| {
                let s = (a + b) / 2.0;
                [(n, ca), (neg, cb)].iter().all(|&(normal, c)| {
                    let u = c + depth / 2.0;
                    let centre = [normal[0] * u + t[0] * s, normal[1] * u + t[1] * s];
                    !containers.iter().any(|f| f.contains(centre))
                })
            });
        }
        self.intervals.retain(|&(a, b)| b - a > 1e-9);
    }

    fn pose_sets(&self) -> impl Iterator<Item = PoseSet> + '_ {
        let t = tangent(self.normal);
        let n = self.normal;
        let theta = n[1].atan2(n[0]).rem_euclid(PI);
        self.intervals.iter().map(move |&(a, b)| PoseSet::Segment {
            a: [n[0] * self.mid + t[0] * a, n[1] * self.mid + t[1] * a],
            b: [n[0] * self.mid + t[0] * b, n[1] * self.mid + t[1] * b],
            theta,
        })
    }
}

/// The four corners of a jaw strip: along direction `dir` (unit) from `r0` to `r1`, `hw` to either side.
fn strip(dir: Point, r0: f64, r1: f64, hw: f64, offset: Point) -> [Point; 4] {
    let t = tangent(dir);
    let at = |r: f64, s: f64| {
        [
            offset[0] + dir[0] * r + t[0] * s,
            offset[1] + dir[1] * r + t[1] * s,
        ]
    };
    [at(r0, -hw), at(r1, -hw), at(r1, hw), at(r0, hw)]
}

fn polygon_overlaps(
    corners: &[Point; 4],
    edges: &[(Point, Point)],
    containers: &[&Footprint],
) -> bool {
    let quad_edges = (0..4).map(|i| (corners[i], corners[(i + 1) % 4]));
    for (a, b) in quad_edges {
        if edges
            .iter()
            .any(|&(p, q)| crate::polygon::segments_cross(a, b, p, q))
        {
            return true;
        }
    }
    // No crossing: either disjoint, or one inside the other.
    let centre = [
        (corners[0][0] + corners[2][0]) / 2.0,
        (corners[0][1] + corners[2][1]) / 2.0,
    ];
    if containers.iter().any(|f| f.contains(centre)) {
        return true;
    }
    edges
        .iter()
        .any(|&(p, _)| crate::polygon::contains(corners, &[], p))
}

impl RoundGrasp {
    fn clip(
        &mut self,
        edges: &[(Point, Point)],
        containers: &[&Footprint],
        gripper: &GripperParams,
    ) {
        let hw = gripper.pad_width / 2.0;
        let steps = (TAU / ARC_STEP).round() as usize;
        let mut free = vec![false; steps];
        for (i, f) in free.iter_mut().enumerate() {
            let phi = i as f64 * ARC_STEP;
            let dir = [phi.cos(), phi.sin()];
            let centre = [dir[0] * self.radius, dir[1] * self.radius];
            let blocked = self.jaws.iter().any(|&(r0, r1)| {
                polygon_overlaps(&strip(dir, r0, r1, hw, centre), edges, containers)
            });
            *f = !blocked;
        }
        // Keep the sampled free runs that lie inside the current arcs.
        let mut arcs = Vec::new();
        let mut i = 0;
        while i < steps {
            if !free[i] {
                i += 1;
                continue;
            }
            let start = i;
            while i < steps && free[i] {
                i += 1;
            }
            arcs.push((start as f64 * ARC_STEP, (i - 1) as f64 * ARC_STEP));
        }
        if free.iter().all(|&f| f) {
            arcs = vec![(0.0, TAU)];
        } else if free[0] && free[steps - 1] && arcs.len() > 1 {
            // Join the run that wraps past 2*pi with the one starting at 0.
            let last = arcs.pop().expect("two runs");
            arcs[0] = (last.0 - TAU, arcs[0].1);
        }
        let mut kept = Vec::new();
        for &(a, b) in &self.arcs {
            for &(c, d) in &arcs {
                for k in [-1.0, 0.0, 1.0] {
                    let (c2, d2) = (c + k * TAU, d + k * TAU);
                    let (lo, hi) = (a.max(c2), b.min(d2));
                    if hi >= lo {
                        kept.push((lo, hi));
                    }
                }
            }
        }
        kept.sort_by(|x, y| x.0.total_cmp(&y.0));
        kept.dedup();
        self.arcs = kept;
    }

    fn pose_set(&self) -> Option<PoseSet> {
        (!self.arcs.is_empty()).then(|| PoseSet::Arc {
            centre: [0.0, 0.0],
            radius: self.radius,
            offset: 0.0,
            arcs: self.arcs.clone(),
        })
    }
}

fn face_grasps(footprint: &Footprint, gripper: &GripperParams) -> Vec<FaceGrasp> {
    let edges: Vec<(Point, Point)> = footprint.edges().collect();
    let hw = gripper.pad_width / 2.0;
    let mut out = Vec::new();
    for (i, &(a1, b1)) in edges.iter().enumerate() {
        let d1 = sub(b1, a1);
        let n1 = [d1[1] / norm(d1), -d1[0] / norm(d1)];
        for &(a2, b2) in &edges[i + 1..] {
            let d2 = sub(b2, a2);
            // Antiparallel: the directions are opposite.
            if cross(d1, d2).abs() > 1e-9 * norm(d1) * norm(d2) || dot(d1, d2) >= 0.0 {
                continue;
            }
            // Face A is the one with normal n1 at n1.p = c1; material lies between when face B (at
            // n1.p = c2) is behind it.
            let (c1, c2) = (dot(n1, a1), dot(n1, a2));
            let width = c1 - c2;
            if !gripper.fits(width) {
                continue;
            }
            let t = tangent(n1);
            let range = |p: Point, q: Point| {
                let (s, e) = (dot(t, p), dot(t, q));
                (s.min(e), s.max(e))
            };
            let (r1, r2) = (range(a1, b1), range(a2, b2));
            let (lo, hi) = (r1.0.max(r2.0) + hw, r1.1.min(r2.1) - hw);
            if hi - lo <= 1e-9 {
                continue;
            }
            let mut grasp = FaceGrasp {
                normal: n1,
                mid: (c1 + c2) / 2.0,
                width,
                intervals: vec![(lo, hi)],
            };
            grasp.clip(&edges, &[], gripper);
            if !grasp.intervals.is_empty() {
                out.push(grasp);
            }
        }
    }
    out
}

fn round_grasps(round: &crate::shapes::Round, gripper: &GripperParams) -> Vec<RoundGrasp> {
    let hw = gripper.pad_width / 2.0;
    let depth = gripper.sweep_depth();
    let ro = round.outer_radius;
    let mut out = Vec::new();
    if gripper.fits(2.0 * ro) {
        out.push(RoundGrasp {
            radius: 0.0,
            width: 2.0 * ro,
            jaws: [
                (ro + CONTACT_TOLERANCE, ro + depth),
                (-ro - depth, -ro - CONTACT_TOLERANCE),
            ],
            arcs: vec![(0.0, TAU)],
        });
    }
    if let Some(ri) = round.inner_radius {
        // A flat pad inside the hole touches the hole's circle with its two ends.
        if ri > hw {
            let inner = (ri * ri - hw * hw).sqrt();
            let width = ro - inner;
            let fits_inside = 2.0 * inner > depth;
            if gripper.fits(width) && fits_inside {
                let rc = (ro + inner) / 2.0;
                out.push(RoundGrasp {
                    radius: rc,
                    width,
                    jaws: [
                        (ro - rc + CONTACT_TOLERANCE, ro - rc + depth),
                        (inner - rc - depth, inner - rc - CONTACT_TOLERANCE),
                    ],
                    arcs: vec![(0.0, TAU)],
                });
            }
        }
    }
    out
}

/// Every grasp of a shape by itself, in its object frame.
///
/// # Errors
/// As [`GripperParams::validate`].
pub fn object_grasps(shape: &Shape, gripper: &GripperParams) -> Result<ObjectGrasps> {
    gripper.validate()?;
    Ok(match &shape.round {
        Some(round) => ObjectGrasps {
            faces: vec![],
            rounds: round_grasps(round, gripper),
        },
        None => ObjectGrasps {
            faces: face_grasps(&shape.footprint, gripper),
            rounds: vec![],
        },
    })
}

impl ObjectGrasps {
    /// The grasps left when the open jaws must also clear `obstacles` (in the object frame) that reach
    /// above the jaws' bottom for an object of `object_height`.
    pub fn clipped(
        &self,
        obstacles: &[Obstacle],
        object_height: f64,
        gripper: &GripperParams,
    ) -> ObjectGrasps {
        let bottom = gripper.jaw_bottom(object_height);
        // Obstacles beyond the jaws' reach cannot clip anything: skip them by bounding circles.
        let reach = self.reach(gripper);
        let within_reach = |o: &Obstacle| {
            let pts = &o.footprint.outer;
            let n = pts.len() as f64;
            let c = pts
                .iter()
                .fold([0.0, 0.0], |acc, p| [acc[0] + p[0] / n, acc[1] + p[1] / n]);
            let r = pts.iter().map(|p| norm(sub(*p, c))).fold(0.0, f64::max);
            norm(c) <= reach + r
        };
        let relevant: Vec<&Obstacle> = obstacles
            .iter()
            .filter(|o| o.height > bottom + 1e-9 && within_reach(o))
            .collect();
        if relevant.is_empty() {
            return self.clone();
        }
        let edges: Vec<(Point, Point)> =
            relevant.iter().flat_map(|o| o.footprint.edges()).collect();
        let containers: Vec<&Footprint> = relevant.iter().map(|o| &o.footprint).collect();
        let mut out = self.clone();
        for g in &mut out.faces {
            g.clip(&edges, &containers, gripper);
        }
        for g in &mut out.rounds {
            g.clip(&edges, &containers, gripper);
        }
        out.faces.retain(|g| !g.intervals.is_empty());
        out.rounds.retain(|g| !g.arcs.is_empty());
        out
    }

    /// The farthest any jaw reaches from the object frame's origin (metres).
    fn reach(&self, gripper: &GripperParams) -> f64 {
        let depth = gripper.sweep_depth();
        let hw = gripper.pad_width / 2.0;
        let faces = self.faces.iter().flat_map(|g| {
            let far = g.mid.abs() + g.width / 2.0 + depth;
            g.intervals
                .iter()
                .map(move |&(a, b)| far.hypot(a.abs().max(b.abs()) + hw))
        });
        let rounds = self.rounds.iter().map(|g| {
            let far = g
                .jaws
                .iter()
                .map(|j| j.0.abs().max(j.1.abs()))
                .fold(0.0, f64::max);
            (g.radius + far).hypot(hw)
        });
        faces.chain(rounds).fold(0.0, f64::max)
    }

    /// The grasps as pose sets in the object frame: segments for faces, arcs for round objects.
    pub fn pose_sets(&self) -> Vec<PoseSet> {
        self.faces
            .iter()
            .flat_map(FaceGrasp::pose_sets)
            .chain(self.rounds.iter().filter_map(RoundGrasp::pose_set))
            .collect()
    }
}
