//! Sets of gripper poses: a straight segment of positions with one angle, or an arc of positions whose
//! angle turns with them. Grasp segments and the valid place poses of the oracle are both pose sets, and
//! the metrics measure a predicted pose against them.

use std::f64::consts::{PI, TAU};

use crate::polygon::{Point, norm, point_segment_distance, sub};
use crate::se2::{Pose2, angle_distance, wrap_angle};

/// A set of gripper poses.
#[derive(Clone, Debug, PartialEq)]
pub enum PoseSet {
    /// Positions on the segment `a -> b` (a point when `a == b`), all with the angle `theta`.
    Segment { a: Point, b: Point, theta: f64 },
    /// Positions `centre + radius * (cos phi, sin phi)` with angle `phi + offset`, for `phi` in the
    /// closed intervals `arcs` (radians, each `start <= end <= start + 2*pi`). With `radius == 0` the set
    /// is the single position `centre` with every angle `phi + offset` for `phi` in the arcs.
    Arc {
        centre: Point,
        radius: f64,
        offset: f64,
        arcs: Vec<(f64, f64)>,
    },
}

/// Distance of angle `a` to the angles `[s, e] + offset`, measured with symmetry `order`.
fn angle_to_interval(a: f64, s: f64, e: f64, order: u32) -> f64 {
    let period = TAU / f64::from(order);
    if e - s >= period {
        return 0.0;
    }
    let r = (a - s).rem_euclid(period);
    if r <= e - s {
        0.0
    } else {
        angle_distance(a, s, order).min(angle_distance(a, e, order))
    }
}

/// Whether `phi` lies in `[s, e]` modulo 2*pi.
fn in_arc(phi: f64, s: f64, e: f64) -> bool {
    e - s >= TAU || (phi - s).rem_euclid(TAU) <= e - s
}

/// The angle of the arcs nearest to `phi`: `phi` itself where an arc holds it, else the nearest end.
fn nearest_arc_angle(phi: f64, arcs: &[(f64, f64)]) -> f64 {
    if arcs.iter().any(|&(s, e)| in_arc(phi, s, e)) {
        return phi;
    }
    arcs.iter()
        .flat_map(|&(s, e)| [s, e])
        .min_by(|x, y| angle_distance(phi, *x, 1).total_cmp(&angle_distance(phi, *y, 1)))
        .unwrap_or(phi)
}

impl PoseSet {
    /// Total length of the positions (0 for a point or a radius-0 arc).
    pub fn length(&self) -> f64 {
        match self {
            PoseSet::Segment { a, b, .. } => norm(sub(*b, *a)),
            PoseSet::Arc { radius, arcs, .. } => {
                radius * arcs.iter().map(|(s, e)| e - s).sum::<f64>()
            }
        }
    }

    /// The pose at fraction `u` in [0, 1) of the set's length (of its angle range for radius-0 arcs).
    pub fn pose_at(&self, u: f64) -> Pose2 {
        match self {
            PoseSet::Segment { a, b, theta } => {
                Pose2::new(a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), *theta)
            }
            PoseSet::Arc {
                centre,
                radius,
                offset,
                arcs,
            } => {
                let total: f64 = arcs.iter().map(|(s, e)| e - s).sum();
                let mut left = u * total;
                let mut phi = arcs.first().map_or(0.0, |a| a.0);
                for &(s, e) in arcs {
                    if left <= e - s {
                        phi = s + left;
                        break;
                    }
                    left -= e - s;
                    phi = e;
                }
                Pose2::new(
                    centre[0] + radius * phi.cos(),
                    centre[1] + radius * phi.sin(),
                    phi + offset,
                )
            }
        }
    }

    /// Translation (metres) from `p` to the nearest position of the set, and the rotation error
    /// (radians, symmetry `order`) of `theta` against the set's angle there.
    #[inline]
    pub fn error(&self, p: Point, theta: f64, order: u32) -> (f64, f64) {
        match self {
            PoseSet::Segment { a, b, theta: t } => (
                point_segment_distance(p, *a, *b).0,
                angle_distance(theta, *t, order),
            ),
            PoseSet::Arc {
                centre,
                radius,
                offset,
                arcs,
            } => {
                let d = sub(p, *centre);
                if *radius == 0.0 {
                    let rot = arcs
                        .iter()
                        .map(|&(s, e)| angle_to_interval(theta, s + offset, e + offset, order))
                        .fold(PI, f64::min);
                    return (norm(d), rot);
                }
                let nearest_phi = nearest_arc_angle(d[1].atan2(d[0]), arcs);
                let q = [radius * nearest_phi.cos(), radius * nearest_phi.sin()];
                (
                    norm(sub(d, q)),
                    angle_distance(theta, nearest_phi + offset, order),
                )
            }
        }
    }

    /// The pose of the set nearest to `(p, theta)` by the metric's measure ([`PoseSet::error`]): the
    /// nearest position, with the set's angle there turned by the multiple of `2*pi/order` closest to
    /// `theta` (`order == None`: continuous symmetry, `theta` itself). Its translation and rotation
    /// from `(p, theta)` are the two errors `error` reports.
    pub fn nearest(&self, p: Point, theta: f64, order: Option<u32>) -> Pose2 {
        let turned = |t: f64| match order {
            None => wrap_angle(theta),
            Some(k) => {
                let period = TAU / f64::from(k);
                wrap_angle(t + period * ((theta - t) / period).round())
            }
        };
        match self {
            PoseSet::Segment { a, b, theta: t } => {
                let (_, u) = point_segment_distance(p, *a, *b);
                Pose2::new(
                    a[0] + u * (b[0] - a[0]),
                    a[1] + u * (b[1] - a[1]),
                    turned(*t),
                )
            }
            PoseSet::Arc {
                centre,
                radius,
                offset,
                arcs,
            } => {
                if *radius == 0.0 {
                    // One position; the angle nearest `theta` among the arcs' angles.
                    let k = order.unwrap_or(1);
                    let best = arcs
                        .iter()
                        .map(|&(s, e)| {
                            let inside = angle_to_interval(theta, s + offset, e + offset, k) == 0.0;
                            if inside {
                                wrap_angle(theta)
                            } else if angle_distance(theta, s + offset, k)
                                <= angle_distance(theta, e + offset, k)
                            {
                                turned(s + offset)
                            } else {
                                turned(e + offset)
                            }
                        })
                        .min_by(|x, y| {
                            angle_distance(theta, *x, k).total_cmp(&angle_distance(theta, *y, k))
                        })
                        .unwrap_or(theta);
                    return Pose2::new(
                        centre[0],
                        centre[1],
                        if order.is_none() {
                            wrap_angle(theta)
                        } else {
                            best
                        },
                    );
                }
                let d = sub(p, *centre);
                let phi = nearest_arc_angle(d[1].atan2(d[0]), arcs);
                Pose2::new(
                    centre[0] + radius * phi.cos(),
                    centre[1] + radius * phi.sin(),
                    turned(phi + offset),
                )
            }
        }
    }

    /// The set mapped by a rigid motion.
    pub fn transformed(&self, pose: &Pose2) -> PoseSet {
        match self {
            PoseSet::Segment { a, b, theta } => PoseSet::Segment {
                a: pose.transform_point(*a),
                b: pose.transform_point(*b),
                theta: wrap_angle(theta + pose.theta),
            },
            PoseSet::Arc {
                centre,
                radius,
                offset,
                arcs,
            } => PoseSet::Arc {
                centre: pose.transform_point(*centre),
                radius: *radius,
                offset: *offset,
                arcs: arcs
                    .iter()
                    .map(|&(s, e)| {
                        let s2 = wrap_angle(s + pose.theta);
                        (s2, s2 + (e - s))
                    })
                    .collect(),
            },
        }
    }
}
