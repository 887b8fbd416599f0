//! The object library: declared symmetries are the footprints' real ones, frames sit at the centre
//! of symmetry, every object is graspable by the default gripper, and five objects fit a kit.

use std::f64::consts::TAU;

use p3_core::fixtures::{FixtureParams, KIT_POCKETS, slot};
use p3_core::grasp::{GripperParams, object_grasps};
use p3_core::polygon::{self, Point};
use p3_core::se2::Pose2;
use p3_core::shapes::{self, KIT_TEST_SHAPES, KIT_TRAIN_SHAPES, Shape, Symmetry, library};

/// Whether rotating every boundary by `angle` maps its vertex set onto itself (within `tol` metres).
fn invariant_under(shape: &Shape, angle: f64, tol: f64) -> bool {
    let r = Pose2::rotation(angle);
    let same = |poly: &[Point]| {
        poly.iter().all(|&p| {
            let q = r.transform_point(p);
            poly.iter()
                .any(|&o| polygon::norm(polygon::sub(o, q)) < tol)
        })
    };
    same(&shape.footprint.outer) && shape.footprint.holes.iter().all(|h| same(h))
}

#[test]
fn declared_symmetry_order_is_the_footprints_order() {
    for shape in library() {
        match shape.symmetry {
            Symmetry::Order(k) => {
                assert!(
                    invariant_under(shape, TAU / f64::from(k), 1e-9),
                    "{} does not look the same after 360/{k} degrees",
                    shape.name
                );
                for larger in (k + 1)..=24 {
                    assert!(
                        !invariant_under(shape, TAU / f64::from(larger), 1e-6),
                        "{} also has symmetry order {larger}, more than the declared {k}",
                        shape.name
                    );
                }
            }
            Symmetry::Continuous => {
                let round = shape.round.expect("continuous shapes carry their radii");
                // The polygon is a regular circle approximation: invariant under its own step, and every
                // vertex at the exact radius.
                let step = TAU / shapes::CIRCLE_SIDES as f64;
                assert!(invariant_under(shape, step, 1e-9), "{}", shape.name);
                for p in &shape.footprint.outer {
                    assert!((polygon::norm(*p) - round.outer_radius).abs() < 1e-12);
                }
                for h in &shape.footprint.holes {
                    for p in h {
                        let ri = round.inner_radius.expect("a hole has a radius");
                        assert!((polygon::norm(*p) - ri).abs() < 1e-12);
                    }
                }
            }
        }
    }
}

#[test]
fn asymmetric_objects_have_their_frame_at_the_centroid() {
    for shape in library()
        .iter()
        .filter(|s| s.symmetry == Symmetry::Order(1))
    {
        let c = polygon::centroid(&shape.footprint.outer, &shape.footprint.holes);
        assert!(polygon::norm(c) < 1e-12, "{} centroid at {c:?}", shape.name);
    }
}

#[test]
fn boundaries_are_oriented_and_simple() {
    for shape in library() {
        let f = &shape.footprint;
        assert!(
            polygon::signed_area(&f.outer) > 0.0,
            "{} outer must be CCW",
            shape.name
        );
        for h in &f.holes {
            assert!(
                polygon::signed_area(h) < 0.0,
                "{} holes must be CW",
                shape.name
            );
        }
        let edges: Vec<_> = f.edges().collect();
        for (i, &(a, b)) in edges.iter().enumerate() {
            for &(p, q) in &edges[i + 1..] {
                assert!(
                    !polygon::segments_cross(a, b, p, q),
                    "{} self-intersects",
                    shape.name
                );
            }
        }
        assert!(shape.height > 0.0 && f.area() > 0.0);
    }
}

#[test]
fn every_object_is_graspable_by_the_default_gripper() {
    let gripper = GripperParams::default();
    for shape in library() {
        let sets = object_grasps(shape, &gripper).unwrap().pose_sets();
        let length: f64 = sets.iter().map(|s| s.length()).sum();
        assert!(
            length >= 0.01,
            "{}: only {:.1} mm of grasp segments",
            shape.name,
            length * 1e3
        );
    }
}

#[test]
fn five_objects_fit_the_kit_whatever_their_yaw() {
    let params = FixtureParams::default();
    let [w, h] = params.kit_size;
    let radius = |name: &str| {
        let s = shapes::by_name(name).unwrap();
        slot(s, params.clearance).circumradius()
    };
    let largest = KIT_TRAIN_SHAPES
        .iter()
        .chain(KIT_TEST_SHAPES.iter())
        .map(|n| radius(n))
        .fold(0.0, f64::max);
    // Pockets of any yaw stay clear of each other and inside the board.
    for (i, p) in KIT_POCKETS.iter().enumerate() {
        assert!(
            p[0].abs() + largest < w / 2.0 && p[1].abs() + largest < h / 2.0,
            "pocket {i} leaves the board"
        );
        for q in &KIT_POCKETS[i + 1..] {
            let d = polygon::norm(polygon::sub(*p, *q));
            assert!(
                d > 2.0 * largest,
                "pockets {p:?} and {q:?} may overlap: {d} < 2 * {largest}"
            );
        }
    }
}

#[test]
fn unknown_shape_names_list_the_known_ones() {
    let err = shapes::by_name("cubee").unwrap_err().to_string();
    assert!(
        err.contains("cubee") && err.contains("cube") && err.contains("hexagon"),
        "{err}"
    );
}
