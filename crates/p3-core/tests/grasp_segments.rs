//! Grasp segments: each one checked against the definition by independent geometry, and all of them
//! pinned by a golden table.
//!
//! To re-mint the table after changing a shape or the gripper on purpose:
//!     P3_REMINT=1 cargo test -p p3-core --test grasp_segments

use std::fmt::Write;

use p3_core::grasp::{GripperParams, object_grasps};
use p3_core::polygon::{self, Point};
use p3_core::poseset::PoseSet;
use p3_core::shapes::library;

/// Distance from `p` to the nearest boundary edge of a footprint.
fn boundary_distance(edges: &[(Point, Point)], p: Point) -> f64 {
    edges
        .iter()
        .map(|&(a, b)| polygon::point_segment_distance(p, a, b).0)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn segments_hold_the_object_between_both_pads_with_clear_jaws() {
    let g = GripperParams::default();
    for shape in library().iter().filter(|s| s.round.is_none()) {
        let edges: Vec<(Point, Point)> = shape.footprint.edges().collect();
        let grasps = object_grasps(shape, &g).unwrap();
        for face in &grasps.faces {
            let n = face.normal;
            let t = [-n[1], n[0]];
            for &(lo, hi) in &face.intervals {
                for k in 0..=10 {
                    let s = lo + (hi - lo) * f64::from(k) / 10.0;
                    let at = |u: f64, v: f64| {
                        [
                            n[0] * (face.mid + u) + t[0] * (s + v),
                            n[1] * (face.mid + u) + t[1] * (s + v),
                        ]
                    };
                    let half = face.width / 2.0;
                    // Both pads lie on the boundary over their whole width.
                    for j in 0..=8 {
                        let v = g.pad_width * (f64::from(j) / 8.0 - 0.5);
                        for side in [1.0, -1.0] {
                            let d = boundary_distance(&edges, at(side * half, v));
                            assert!(d < 1e-9, "{}: pad point off the face by {d}", shape.name);
                        }
                    }
                    // The jaws, open and while closing, lie outside the object.
                    let depth = g.approach_clearance + g.jaw_thickness;
                    for a in 1..=6 {
                        for j in 0..=8 {
                            let u = half + depth * f64::from(a) / 6.0;
                            let v = 0.999 * g.pad_width * (f64::from(j) / 8.0 - 0.5);
                            for side in [1.0, -1.0] {
                                let p = at(side * u, v);
                                assert!(
                                    !shape.footprint.contains(p),
                                    "{}: jaw inside the object at {p:?}",
                                    shape.name
                                );
                            }
                        }
                    }
                    // Material between the pads, right behind each face.
                    assert!(shape.footprint.contains(at(half - 1e-4, 0.0)));
                    assert!(shape.footprint.contains(at(-half + 1e-4, 0.0)));
                    assert!(face.width + 2.0 * g.approach_clearance <= g.max_opening + 1e-12);
                }
            }
        }
    }
}

fn table() -> String {
    let g = GripperParams::default();
    let mut out =
        String::from("# shape: grasp sets in the object frame (mm, deg), default gripper\n");
    for shape in library() {
        let sets = object_grasps(shape, &g).unwrap().pose_sets();
        writeln!(out, "{}: {} sets", shape.name, sets.len()).unwrap();
        for s in sets {
            let line = match s {
                PoseSet::Segment { a, b, theta } => format!(
                    "  segment ({:.2}, {:.2}) -> ({:.2}, {:.2}) at {:.2}",
                    a[0] * 1e3,
                    a[1] * 1e3,
                    b[0] * 1e3,
                    b[1] * 1e3,
                    theta.to_degrees()
                ),
                PoseSet::Arc { radius, arcs, .. } => format!(
                    "  arc radius {:.2} over {:?}",
                    radius * 1e3,
                    arcs.iter()
                        .map(|(s, e)| format!("{:.2}..{:.2}", s.to_degrees(), e.to_degrees()))
                        .collect::<Vec<_>>()
                ),
            };
            // Normalise "-0.00" so the table does not depend on the sign of a rounding error.
            writeln!(out, "{}", line.replace("-0.00", "0.00")).unwrap();
        }
    }
    out
}

#[test]
fn golden_grasp_table() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/golden/grasp_segments.txt"
    );
    let now = table();
    if std::env::var_os("P3_REMINT").is_some() {
        std::fs::write(path, &now).unwrap();
        return;
    }
    let golden = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        golden == now,
        "the grasp segments changed. If a shape or the gripper changed on purpose, re-mint with\n  \
         P3_REMINT=1 cargo test -p p3-core --test grasp_segments\nnew table:\n{now}"
    );
}
