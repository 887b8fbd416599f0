//! Generated input against the core's public functions: projection (random intrinsics, poses and depth
//! images with NaN, inf, zeros and negatives), grasp segments (every shape at random poses in a scene
//! with neighbours), and the metrics (random predictions, extreme and non-finite values included).
//! Each call either fails with an `Error` or gives a result that keeps the laws: never a panic.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use p3_core::fixtures::FixtureParams;
use p3_core::grasp::GripperParams;
use p3_core::metrics::{MAX_POSE_VALUE, attention_errors, execution_errors, transport_errors};
use p3_core::oracle::{Scene, SceneObject, Target};
use p3_core::projection::{Camera, depth_to_points, fuse, heightmap, transform_points3};
use p3_core::se2::Pose2;
use p3_core::shapes::library;
use p3_core::workspace::Workspace;
use proptest::prelude::*;

/// Any f64, the special values weighted up.
fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -2.0..2.0f64,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(f64::MIN_POSITIVE),
        1 => prop::num::f64::ANY,
    ]
}

/// Depth values as a camera reports them: mostly plausible, some missing (0), NaN, inf or negative.
fn depth_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => 0.3..1.2f32,
        1 => Just(0.0f32),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(-0.5f32),
        1 => prop::num::f32::ANY,
    ]
}

fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Matrix3<f64> {
    Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn depth_to_points_errs_or_gives_points_on_the_rays(
        // Mostly images of the stated size, some of another (empty ones included).
        (rows, cols, depth) in (0usize..6, 0usize..6, 0usize..3).prop_flat_map(|(r, c, off)| {
            let n = if off == 0 { r * c + 1 } else { r * c };
            (Just(r), Just(c), prop::collection::vec(any_value(), n..=n))
        }),
        k in (any_value(), any_value(), any_value(), any_value()),
    ) {
        let k = pinhole(k.0, k.1, k.2, k.3);
        if let Ok(points) = depth_to_points(&depth, rows, cols, &k) {
            prop_assert_eq!(points.len(), 3 * rows * cols);
            for (i, p) in points.chunks_exact(3).enumerate() {
                let d = depth[i];
                if d.is_finite() && d > 0.0 {
                    // The point lies at the pixel's depth along its ray.
                    prop_assert!(p[2] == d || (p[2] - d).abs() <= 1e-12 * d.abs());
                } else {
                    prop_assert!(p.iter().all(|v| v.is_nan()), "invalid depth {} gave {:?}", d, p);
                }
            }
        }
    }

    #[test]
    fn cameras_from_random_matrices_are_valid_or_errors(
        k in (any_value(), any_value(), any_value(), any_value()),
        euler in (any_value(), any_value(), any_value()),
        position in (any_value(), any_value(), any_value()),
        size in (0usize..3, 0usize..3),
    ) {
        let k = pinhole(k.0, k.1, k.2, k.3);
        let position = [position.0, position.1, position.2];
        let _ = Camera::try_from_euler(k, position, [euler.0, euler.1, euler.2], size);
        // A matrix that is almost a pose: a random rotation with a perturbed entry.
        let mut pose = Matrix4::identity();
        if [euler.0, euler.1, euler.2].iter().all(|v| v.is_finite()) {
            let r = Rotation3::from_euler_angles(euler.0, euler.1, euler.2);
            pose.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        }
        pose[(0, 1)] += position[0];
        pose.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::from(position));
        let _ = Camera::try_new(k, pose, size);
    }

    #[test]
    fn fusion_of_random_depth_images_stays_finite_and_in_bounds(
        depth in prop::collection::vec(depth_value(), 48),
        color in prop::collection::vec(any::<u8>(), 48 * 3),
        (fx, cx, cy) in (10.0..100.0f64, 0.0..8.0f64, 0.0..6.0f64),
        tilt in -0.5..0.5f64,
    ) {
        let ws = Workspace::try_new([[-0.2, 0.2], [-0.2, 0.2], [0.0, 0.3]], 0.05).unwrap();
        let camera = Camera::try_from_euler(
            pinhole(fx, fx, cx, cy),
            [0.0, 0.0, 1.0],
            [PI + tilt, 0.0, 0.0],
            (6, 8),
        )
        .unwrap();
        let hm = fuse(&[camera], &[&color], &[&depth], &ws).unwrap();
        let z_max = 0.3;
        prop_assert!(hm.height.iter().all(|h| h.is_finite() && *h >= 0.0 && f64::from(*h) <= z_max + 1e-6));
        prop_assert_eq!(hm.color.len(), 3 * hm.height.len());
    }

    #[test]
    fn fusion_equals_the_composition_of_projection_transform_and_heightmap(
        depth in prop::collection::vec(prop_oneof![4 => 0.05..2.5f32, 1 => depth_value()], 20 * 24),
        (fx, skew, cx, cy) in (8.0..60.0f64, -3.0..3.0f64, -4.0..28.0f64, -4.0..24.0f64),
        position in (-1.0..1.0f64, -1.0..1.0f64, -0.2..1.5f64),
        euler in (-PI..PI, -PI..PI, -PI..PI),
    ) {
        // Cameras anywhere, looking anywhere: above the workspace, beside it, inside it, away from it.
        // The fusion skips the pixels whose rays miss the workspace; the points it keeps must be exactly
        // those of the composition, bit for bit.
        let ws = Workspace::try_new([[-0.3, 0.3], [-0.2, 0.2], [0.0, 0.3]], 0.05).unwrap();
        let k = Matrix3::new(fx, skew, cx, 0.0, fx * 1.1, cy, 0.0, 0.0, 1.0);
        let camera = Camera::try_from_euler(k, [position.0, position.1, position.2], [euler.0, euler.1, euler.2], (20, 24)).unwrap();
        let color: Vec<u8> = (0..depth.len() * 3).map(|i| (i * 7 % 256) as u8).collect();
        let fused = fuse(std::slice::from_ref(&camera), &[&color], &[&depth], &ws).unwrap();
        let depth64: Vec<f64> = depth.iter().map(|&d| f64::from(d)).collect();
        let points = depth_to_points(&depth64, 20, 24, camera.intrinsics()).unwrap();
        let composed = heightmap(&transform_points3(camera.pose(), &points).unwrap(), &color, &ws).unwrap();
        prop_assert_eq!(fused, composed);
    }

    #[test]
    fn heightmaps_of_random_points_drop_what_is_invalid(
        points in prop::collection::vec(any_value(), 0..60),
    ) {
        let ws = Workspace::try_new([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]], 0.25).unwrap();
        let colors = vec![200u8; points.len()];
        match heightmap(&points, &colors, &ws) {
            Ok(hm) => prop_assert!(hm.height.iter().all(|h| h.is_finite() && *h >= 0.0 && *h <= 1.0)),
            Err(_) => prop_assert!(points.len() % 3 != 0, "only ragged buffers are errors"),
        }
    }
}

/// A scene with the object of `shape` at `pose`, a neighbour of `other` close by, and their targets
/// far away.
fn scene_with_neighbour(shape: usize, pose: Pose2, other: usize, offset: Pose2) -> Option<Scene> {
    Scene::with_fixtures(
        vec![
            SceneObject { shape, pose },
            SceneObject {
                shape: other,
                pose: pose.compose(&offset),
            },
        ],
        vec![
            Target {
                shape,
                pose: Pose2::new(pose.x + 0.5, pose.y, 0.3),
            },
            Target {
                shape: other,
                pose: Pose2::new(pose.x + 0.5, pose.y + 0.25, -0.7),
            },
        ],
        GripperParams::default(),
        FixtureParams::default(),
    )
    .ok()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn grasp_segments_of_every_shape_at_random_poses_are_finite_and_on_the_object(
        shape in 0..library().len(),
        other in 0..library().len(),
        (x, y, theta) in (-3.0..3.0f64, -3.0..3.0f64, -10.0..10.0f64),
        (dx, dy, dt) in (-0.15..0.15f64, -0.15..0.15f64, -PI..PI),
    ) {
        let pose = Pose2::new(x, y, theta);
        // Neighbours may overlap the object: the scene refuses them or clips the grasps.
        let Some(scene) = scene_with_neighbour(shape, pose, other, Pose2::new(dx, dy, dt)) else {
            return Ok(());
        };
        let reach = library()[shape].footprint.outer.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
        for set in scene.grasp_sets(0) {
            for k in 0..=4 {
                let p = set.pose_at(f64::from(k) / 4.0);
                prop_assert!(p.to_array().iter().all(|v| v.is_finite()));
                // Every grasp centre lies within the object's circumscribed circle.
                prop_assert!((p.x - x).hypot(p.y - y) <= reach + 1e-9, "{:?} off the object", p);
            }
        }
    }

    #[test]
    fn metrics_of_random_predictions_err_on_non_finite_input_and_are_bounded_otherwise(
        shape in 0..library().len(),
        preds in prop::collection::vec((any_value(), any_value(), any_value()), 1..12),
        scale in prop_oneof![Just(1.0), Just(1e6), Just(1e-9)],
    ) {
        let Some(scene) = scene_with_neighbour(shape, Pose2::new(0.5, 0.0, 0.4), shape, Pose2::new(0.0, 0.2, 0.0)) else {
            return Ok(());
        };
        let flat: Vec<f64> = preds.iter().flat_map(|&(x, y, t)| [x * scale, y * scale, t * scale]).collect();
        // Finite and within range: otherwise an error.
        let finite = flat.iter().all(|v| v.abs() <= MAX_POSE_VALUE);
        let order = library()[shape].symmetry.order();
        let bound = |k: u32| PI / f64::from(k) + 1e-9;
        match attention_errors(&scene, &flat) {
            Ok(errors) => {
                prop_assert!(finite);
                for e in errors {
                    prop_assert!(e.translation.is_finite() && e.translation >= 0.0 && e.rotation >= 0.0 && e.rotation <= bound(2), "{:?}", e);
                }
            }
            Err(_) => prop_assert!(!finite || scene.valid_picks().next().is_none()),
        }
        if let Some(pick) = scene.grasp_sets(0).first().map(|s| s.pose_at(0.5)) {
            match transport_errors(&scene, 0, &pick, &flat) {
                Ok(errors) => {
                    prop_assert!(finite);
                    for e in errors {
                        prop_assert!(e.translation.is_finite() && e.translation >= 0.0 && e.rotation >= 0.0);
                        prop_assert!(e.rotation <= order.map_or(0.0, bound), "{:?}", e);
                    }
                }
                Err(_) => prop_assert!(!finite),
            }
        }
        match execution_errors(&scene, 0, &flat) {
            Ok(errors) => {
                prop_assert!(finite);
                prop_assert!(errors.iter().all(|e| e.translation.is_finite() && e.translation >= 0.0 && e.rotation >= 0.0));
            }
            Err(_) => prop_assert!(!finite),
        }
    }
}

// Regressions of what the generators above found.

#[test]
fn predictions_beyond_the_range_are_errors_that_name_the_row() {
    // 9.5e153 m used to give an infinite translation error (the squared distance overflows).
    let scene =
        scene_with_neighbour(0, Pose2::new(0.5, 0.0, 0.4), 0, Pose2::new(0.0, 0.2, 0.0)).unwrap();
    let e = attention_errors(&scene, &[0.5, 0.0, 0.0, 9.48e153, 0.0, 0.0]).unwrap_err();
    assert!(e.to_string().contains("row 1 holds 9.48e153"), "{e}");
    assert!(attention_errors(&scene, &[0.5, 0.0, 2e6]).is_err());
}

#[test]
fn an_image_without_columns_gives_no_points() {
    // Panicked ("chunk_size must not be zero") before.
    let k = pinhole(450.0, 450.0, 320.0, 240.0);
    assert_eq!(depth_to_points(&[], 3, 0, &k).unwrap(), Vec::<f64>::new());
    assert_eq!(depth_to_points(&[], 0, 4, &k).unwrap(), Vec::<f64>::new());
}

#[test]
fn a_prediction_far_away_has_a_finite_rotation_error() {
    // 244 km away, the squared distance's rounding exceeded the absolute tie tolerance, so no candidate
    // counted as the nearest and the rotation error came out infinite.
    for shape in 0..library().len() {
        let scene = scene_with_neighbour(
            shape,
            Pose2::new(0.5, 0.0, 0.4),
            shape,
            Pose2::new(0.0, 0.2, 0.0),
        )
        .unwrap();
        for far in [244_505.77, -3.0e5, 0.99 * MAX_POSE_VALUE] {
            for e in attention_errors(&scene, &[far, 0.24, 0.0, 0.3, far, 2.0]).unwrap() {
                assert!(
                    e.rotation.is_finite() && e.rotation <= PI / 2.0,
                    "{shape}: {e:?}"
                );
            }
        }
    }
}
