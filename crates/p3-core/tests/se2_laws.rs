//! Laws of SE(2): the group axioms, the wrap, the symmetry-aware angle distance, and that the batched
//! functions agree with the single-pose ones.

use std::f64::consts::{PI, TAU};

use p3_core::se2::{self, Pose2, angle_distance, wrap_angle};
use proptest::prelude::*;

const TOL: f64 = 1e-9;

fn pose() -> impl Strategy<Value = Pose2> {
    (-10.0..10.0f64, -10.0..10.0f64, -20.0..20.0f64).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

fn point() -> impl Strategy<Value = [f64; 2]> {
    (-10.0..10.0f64, -10.0..10.0f64).prop_map(|(x, y)| [x, y])
}

fn assert_pose_close(a: Pose2, b: Pose2) {
    assert!(
        (a.x - b.x).abs() < TOL
            && (a.y - b.y).abs() < TOL
            && angle_distance(a.theta, b.theta, 1) < TOL,
        "{a:?} != {b:?}"
    );
}

proptest! {
    #[test]
    fn composition_is_associative(a in pose(), b in pose(), c in pose()) {
        assert_pose_close((a * b) * c, a * (b * c));
    }

    #[test]
    fn inverse_cancels_on_both_sides(a in pose()) {
        assert_pose_close(a * a.inverse(), Pose2::IDENTITY);
        assert_pose_close(a.inverse() * a, Pose2::IDENTITY);
    }

    #[test]
    fn identity_is_neutral(a in pose()) {
        assert_pose_close(a * Pose2::IDENTITY, a);
        assert_pose_close(Pose2::IDENTITY * a, a);
    }

    #[test]
    fn inverse_of_product_reverses_order(a in pose(), b in pose()) {
        assert_pose_close((a * b).inverse(), b.inverse() * a.inverse());
    }

    #[test]
    fn composition_acts_on_points_in_order(a in pose(), b in pose(), p in point()) {
        let direct = (a * b).transform_point(p);
        let stepwise = a.transform_point(b.transform_point(p));
        prop_assert!((direct[0] - stepwise[0]).abs() < TOL && (direct[1] - stepwise[1]).abs() < TOL);
    }

    #[test]
    fn inverse_transform_undoes_transform(a in pose(), p in point()) {
        let q = a.inverse_transform_point(a.transform_point(p));
        prop_assert!((q[0] - p[0]).abs() < TOL && (q[1] - p[1]).abs() < TOL);
    }

    #[test]
    fn relative_recovers_the_second_pose(a in pose(), b in pose()) {
        assert_pose_close(a * a.relative(&b), b);
    }

    #[test]
    fn interpolation_hits_both_ends(a in pose(), b in pose()) {
        assert_pose_close(a.interpolate(&b, 0.0), a);
        assert_pose_close(a.interpolate(&b, 1.0), b);
    }

    #[test]
    fn matrix_round_trip(a in pose()) {
        assert_pose_close(Pose2::try_from_matrix(&a.to_matrix()).unwrap(), a);
        assert_pose_close(Pose2::try_from_matrix(&(a.to_matrix() * a.inverse().to_matrix())).unwrap(),
                          Pose2::IDENTITY);
    }

    #[test]
    fn wrap_lands_in_half_open_range_and_is_idempotent(t in -1e4..1e4f64) {
        let w = wrap_angle(t);
        prop_assert!(w > -PI && w <= PI, "wrap({t}) = {w}");
        prop_assert_eq!(wrap_angle(w), w);
        // The wrap only removes whole turns.
        let turns = (t - w) / TAU;
        prop_assert!((turns - turns.round()).abs() < 1e-9);
    }

    #[test]
    fn angle_distance_is_symmetric_and_bounded(a in -50.0..50.0f64, b in -50.0..50.0f64, k in 1u32..9) {
        let d = angle_distance(a, b, k);
        prop_assert!((d - angle_distance(b, a, k)).abs() < TOL);
        prop_assert!((0.0..=PI / f64::from(k) + 1e-12).contains(&d), "d = {d} for order {k}");
    }

    #[test]
    fn angle_distance_ignores_symmetric_turns(a in -10.0..10.0f64, b in -10.0..10.0f64, k in 1u32..9, j in -5i32..5) {
        let shifted = b + f64::from(j) * TAU / f64::from(k);
        prop_assert!((angle_distance(a, b, k) - angle_distance(a, shifted, k)).abs() < 1e-9);
    }

    #[test]
    fn batched_functions_match_single_poses(poses in prop::collection::vec((pose(), pose()), 1..40)) {
        let a: Vec<f64> = poses.iter().flat_map(|(p, _)| p.to_array()).collect();
        let b: Vec<f64> = poses.iter().flat_map(|(_, q)| q.to_array()).collect();
        let composed = se2::compose_batch(&a, &b).unwrap();
        let relative = se2::relative_batch(&a, &b).unwrap();
        let inverted = se2::inverse_batch(&a).unwrap();
        for (i, (p, q)) in poses.iter().enumerate() {
            let row = |v: &[f64]| Pose2::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
            prop_assert_eq!(row(&composed), p.compose(q));
            prop_assert_eq!(row(&relative), p.relative(q));
            prop_assert_eq!(row(&inverted), p.inverse());
        }
    }
}

#[test]
fn angle_distance_known_values() {
    assert!((angle_distance(0.0, PI, 1) - PI).abs() < 1e-12);
    assert!(angle_distance(0.0, PI, 2).abs() < 1e-12);
    assert!((angle_distance(0.0, PI / 4.0, 4) - PI / 4.0).abs() < 1e-12);
    assert!((angle_distance(0.0, 0.3 * PI, 4) - 0.2 * PI).abs() < 1e-12);
    assert!((angle_distance(3.1, -3.1, 1) - (TAU - 6.2)).abs() < 1e-12);
}

#[test]
fn rotation_is_counter_clockwise() {
    let p = Pose2::rotation(PI / 2.0).transform_point([1.0, 0.0]);
    assert!(p[0].abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12);
}

#[test]
fn large_batches_run_in_parallel_with_the_same_result() {
    let n = se2::PARALLEL_MIN_LEN + 17;
    let a: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
    let b: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.11).cos() * 2.0).collect();
    let batched = se2::compose_batch(&a, &b).unwrap();
    for i in (0..n).step_by(997) {
        let p = Pose2::new(a[3 * i], a[3 * i + 1], a[3 * i + 2]);
        let q = Pose2::new(b[3 * i], b[3 * i + 1], b[3 * i + 2]);
        assert_eq!(&batched[3 * i..3 * i + 3], &p.compose(&q).to_array());
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    assert!(matches!(
        Pose2::try_new(f64::NAN, 0.0, 0.0),
        Err(p3_core::Error::NonFinite { .. })
    ));
    assert!(matches!(
        se2::compose_batch(&[0.0; 4], &[0.0; 3]),
        Err(p3_core::Error::Shape { .. })
    ));
    assert!(matches!(
        se2::compose_batch(&[0.0; 6], &[0.0; 9]),
        Err(p3_core::Error::Shape { .. })
    ));
    assert!(matches!(
        se2::inverse_batch(&[0.0, f64::INFINITY, 0.0]),
        Err(p3_core::Error::NonFinite { .. })
    ));
    assert!(matches!(
        se2::try_angle_distance(&[0.0], &[0.0], 0),
        Err(p3_core::Error::InvalidParameter { .. })
    ));
    let shear = nalgebra::Matrix3::new(1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(matches!(
        Pose2::try_from_matrix(&shear),
        Err(p3_core::Error::InvalidParameter { .. })
    ));
    let mirror = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(Pose2::try_from_matrix(&mirror).is_err());
}
