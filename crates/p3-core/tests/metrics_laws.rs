//! Laws of the oracle and the metrics: invariance under a rigid motion of the whole scene and under a
//! symmetric turn of a target, zero error for oracle samples, exact distances, and the bounds.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use p3_core::fixtures::FixtureParams;
use p3_core::grasp::GripperParams;
use p3_core::metrics::{
    attention_errors, execution_errors, nearest_pick, nearest_place, transport_errors,
};
use p3_core::oracle::{Oracle, Scene, SceneObject, Target};
use p3_core::poseset::PoseSet;
use p3_core::se2::{Pose2, angle_distance};
use p3_core::shapes::{self, Symmetry, library};
use proptest::prelude::*;

fn scene(objects: &[(usize, Pose2)], targets: &[(usize, Pose2)]) -> Scene {
    Scene::with_fixtures(
        objects
            .iter()
            .map(|&(shape, pose)| SceneObject { shape, pose })
            .collect(),
        targets
            .iter()
            .map(|&(shape, pose)| Target { shape, pose })
            .collect(),
        GripperParams::default(),
        FixtureParams::default(),
    )
    .unwrap()
}

/// Objects, targets (shape index and pose) and predicted poses.
type SceneParts = (Vec<(usize, Pose2)>, Vec<(usize, Pose2)>, Vec<[f64; 3]>);

/// A scene of three objects of given shapes on a spread-out grid, each with its target, everything at
/// random yaws; and random predicted poses near the objects and targets.
fn scene_parts() -> impl Strategy<Value = SceneParts> {
    let n = library().len();
    (
        prop::collection::vec((0..n, -PI..PI, -PI..PI), 3),
        prop::collection::vec((-0.06..0.06f64, -0.06..0.06f64, -PI..PI, 0usize..6), 1..40),
    )
        .prop_map(|(specs, preds)| {
            let objects: Vec<(usize, Pose2)> = specs
                .iter()
                .enumerate()
                .map(|(i, &(s, yaw, _))| (s, Pose2::new(0.3, -0.35 + 0.35 * i as f64, yaw)))
                .collect();
            let targets: Vec<(usize, Pose2)> = specs
                .iter()
                .enumerate()
                .map(|(i, &(s, _, yaw))| (s, Pose2::new(0.65, -0.35 + 0.35 * i as f64, yaw)))
                .collect();
            let anchors: Vec<Pose2> = objects.iter().chain(&targets).map(|p| p.1).collect();
            let picks = preds
                .iter()
                .map(|&(dx, dy, t, a)| {
                    let p = anchors[a % anchors.len()];
                    [p.x + dx, p.y + dy, t]
                })
                .collect();
            (objects, targets, picks)
        })
}

fn moved(items: &[(usize, Pose2)], m: &Pose2) -> Vec<(usize, Pose2)> {
    items.iter().map(|&(s, p)| (s, m.compose(&p))).collect()
}

fn flat(poses: &[[f64; 3]], m: &Pose2) -> Vec<f64> {
    poses
        .iter()
        .flat_map(|p| m.compose(&Pose2::from_array(*p)).to_array())
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn errors_are_invariant_under_a_rigid_motion_of_the_whole_scene(
        (objects, targets, preds) in scene_parts(),
        mx in -1.0..1.0f64, my in -1.0..1.0f64, mt in -PI..PI,
    ) {
        let m = Pose2::new(mx, my, mt);
        let a = scene(&objects, &targets);
        let b = scene(&moved(&objects, &m), &moved(&targets, &m));
        let ea = attention_errors(&a, &flat(&preds, &Pose2::IDENTITY)).unwrap();
        let eb = attention_errors(&b, &flat(&preds, &m)).unwrap();
        for (x, y) in ea.iter().zip(&eb) {
            prop_assert!((x.translation - y.translation).abs() < 1e-9);
            prop_assert!((x.rotation - y.rotation).abs() < 1e-7, "{x:?} vs {y:?}");
            prop_assert_eq!(x.hit, y.hit);
        }
        let mut oracle = Oracle::new(1);
        let (i, pick, _) = oracle.sample(&a).unwrap();
        let ta = transport_errors(&a, i, &pick, &flat(&preds, &Pose2::IDENTITY)).unwrap();
        let tb = transport_errors(&b, i, &m.compose(&pick), &flat(&preds, &m)).unwrap();
        let xa = execution_errors(&a, i, &flat(&preds, &Pose2::IDENTITY)).unwrap();
        let xb = execution_errors(&b, i, &flat(&preds, &m)).unwrap();
        for (x, y) in ta.iter().zip(&tb) {
            prop_assert!((x.translation - y.translation).abs() < 1e-9);
            prop_assert!((x.rotation - y.rotation).abs() < 1e-7);
        }
        for (x, y) in xa.iter().zip(&xb) {
            prop_assert!((x.translation - y.translation).abs() < 1e-9);
            prop_assert!((x.rotation - y.rotation).abs() < 1e-7);
        }
    }

    #[test]
    fn errors_are_invariant_under_a_symmetric_turn_of_a_target(
        (objects, targets, preds) in scene_parts(), j in 1u32..6,
    ) {
        let a = scene(&objects, &targets);
        let turned: Vec<(usize, Pose2)> = targets
            .iter()
            .map(|&(s, p)| {
                let k = library()[s].symmetry.order().unwrap_or(7);
                (s, p.compose(&Pose2::rotation(TAU * f64::from(j % k) / f64::from(k))))
            })
            .collect();
        let b = scene(&objects, &turned);
        let mut oracle = Oracle::new(2);
        let (i, pick, _) = oracle.sample(&a).unwrap();
        let p = flat(&preds, &Pose2::IDENTITY);
        for (x, y) in transport_errors(&a, i, &pick, &p).unwrap().iter().zip(&transport_errors(&b, i, &pick, &p).unwrap()) {
            prop_assert!((x.translation - y.translation).abs() < 1e-9);
            prop_assert!((x.rotation - y.rotation).abs() < 1e-7);
        }
        for (x, y) in execution_errors(&a, i, &p).unwrap().iter().zip(&execution_errors(&b, i, &p).unwrap()) {
            prop_assert!((x.translation - y.translation).abs() < 1e-9);
            prop_assert!((x.rotation - y.rotation).abs() < 1e-7);
        }
    }

    #[test]
    fn oracle_samples_have_zero_error_and_errors_are_bounded(
        (objects, targets, preds) in scene_parts(), seed in 0u64..1000,
    ) {
        let s = scene(&objects, &targets);
        let mut oracle = Oracle::new(seed);
        for _ in 0..5 {
            let (i, pick, place) = oracle.sample(&s).unwrap();
            let att = attention_errors(&s, &pick.to_array()).unwrap()[0];
            prop_assert!(att.hit && att.translation < 1e-9 && att.rotation < 1e-9, "{att:?}");
            let tr = transport_errors(&s, i, &pick, &place.to_array()).unwrap()[0];
            prop_assert!(tr.hit && tr.translation < 1e-9 && tr.rotation < 1e-9, "{tr:?}");
            // Places compare their rotation over the full turn (the symmetric turns are poses of their own).
            for e in transport_errors(&s, i, &pick, &flat(&preds, &Pose2::IDENTITY)).unwrap() {
                prop_assert!(e.rotation <= PI + 1e-9 && e.translation >= 0.0);
            }
        }
        for e in attention_errors(&s, &flat(&preds, &Pose2::IDENTITY)).unwrap() {
            prop_assert!(e.rotation <= FRAC_PI_2 + 1e-12 && e.translation >= 0.0);
        }
    }

    #[test]
    fn the_nearest_valid_pose_is_valid_and_as_far_from_the_prediction_as_its_error(
        (objects, targets, preds) in scene_parts(), seed in 0u64..1000,
    ) {
        // What an operator corrects a proposal to: a pose the metric counts as exact, at the distance
        // (translation and symmetric rotation) the metric reports for the proposal.
        let s = scene(&objects, &targets);
        let (_, true_pick, _) = Oracle::new(seed).sample(&s).unwrap();
        for p in &preds {
            let pred = Pose2::from_array(*p);
            let e = attention_errors(&s, p).unwrap()[0];
            let (i, q) = nearest_pick(&s, &pred).unwrap();
            let z = attention_errors(&s, &q.to_array()).unwrap()[0];
            prop_assert!(z.hit && z.translation < 1e-9 && z.rotation < 1e-9, "{z:?}");
            prop_assert!(((pred.x - q.x).hypot(pred.y - q.y) - e.translation).abs() < 1e-9);
            prop_assert!((angle_distance(pred.theta, q.theta, 2) - e.rotation).abs() < 1e-9);
            prop_assert!(s.valid_picks().any(|(j, _)| j == i));

            let (o, _, _) = Oracle::new(seed).sample(&s).unwrap();
            let e = transport_errors(&s, o, &true_pick, p).unwrap()[0];
            let q = nearest_place(&s, o, &true_pick, &pred).unwrap();
            let z = transport_errors(&s, o, &true_pick, &q.to_array()).unwrap()[0];
            prop_assert!(z.hit && z.translation < 1e-9 && z.rotation < 1e-9, "{z:?}");
            prop_assert!(((pred.x - q.x).hypot(pred.y - q.y) - e.translation).abs() < 1e-9);
            let rotation = angle_distance(pred.theta, q.theta, 1);
            prop_assert!((rotation - e.rotation).abs() < 1e-9, "{rotation} vs {}", e.rotation);
        }
    }

    #[test]
    fn a_pick_moved_along_the_segment_normal_by_d_has_translation_error_d(
        shape in 0usize..11, yaw in -PI..PI, u in 0.05..0.95f64, d in 0.0..0.0099f64, side in prop::bool::ANY,
    ) {
        let s = scene(&[(shape, Pose2::new(0.5, 0.0, yaw))], &[]);
        for (_, set) in s.valid_picks() {
            let PoseSet::Segment { a, b, theta } = *set else { continue };
            let p = set.pose_at(u);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            if len < 1e-6 {
                continue;
            }
            let sign = if side { 1.0 } else { -1.0 };
            let normal = [-(b[1] - a[1]) / len * sign, (b[0] - a[0]) / len * sign];
            let moved = [p.x + d * normal[0], p.y + d * normal[1], theta];
            let e = attention_errors(&s, &moved).unwrap()[0];
            // No other segment of the same angle may lie closer than the one the pick came from.
            let closer_parallel = s.valid_picks().any(|(_, o)| {
                let (t, r) = o.error([moved[0], moved[1]], theta, 2);
                o != set && r < 1e-9 && t < d - 1e-12
            });
            if !closer_parallel {
                prop_assert!((e.translation - d).abs() < 1e-9, "{} vs {d}", e.translation);
                prop_assert!(e.rotation < 1e-9 && e.hit);
            }
        }
    }
}

#[test]
fn placed_objects_are_not_picks_and_fill_their_target() {
    let cube = shapes::index_of("cube").unwrap();
    let t1 = Pose2::new(0.5, 0.2, 0.3);
    let t2 = Pose2::new(0.5, -0.2, -0.4);
    // Object 0 sits in target 0 (turned by a symmetric quarter turn), object 1 is on the table.
    let s = Scene::try_new(
        vec![
            SceneObject {
                shape: cube,
                pose: t1.compose(&Pose2::new(0.001, 0.0, FRAC_PI_2)),
            },
            SceneObject {
                shape: cube,
                pose: Pose2::new(0.35, 0.0, 0.1),
            },
        ],
        vec![
            Target {
                shape: cube,
                pose: t1,
            },
            Target {
                shape: cube,
                pose: t2,
            },
        ],
        vec![],
        GripperParams::default(),
        FixtureParams::default(),
    )
    .unwrap();
    assert_eq!(s.placed(0), Some(0));
    assert_eq!(s.placed(1), None);
    assert_eq!(s.pending().collect::<Vec<_>>(), vec![1]);
    assert_eq!(s.free_targets(1).unwrap(), vec![1]);
    let mut oracle = Oracle::new(0);
    for _ in 0..20 {
        let (i, pick, place) = oracle.sample(&s).unwrap();
        assert_eq!(i, 1);
        // The place lands in the free target: the object pose after placing is t2 up to symmetry.
        let object_after = place.compose(&s.objects()[1].pose.relative(&pick).inverse());
        assert!((object_after.x - t2.x).abs() < 1e-9 && (object_after.y - t2.y).abs() < 1e-9);
        assert!(Symmetry::Order(4).angle_distance(object_after.theta, t2.theta) < 1e-9);
    }
    // Four symmetric turns into the one free target.
    let pick = s.valid_picks().next().unwrap().1.pose_at(0.5);
    assert_eq!(s.place_sets(1, &pick).unwrap().len(), 4);
}

#[test]
fn several_targets_of_a_shape_are_all_valid() {
    let cuboid = shapes::index_of("cuboid").unwrap();
    let s = scene(
        &[(cuboid, Pose2::new(0.35, 0.0, 0.0))],
        &[
            (cuboid, Pose2::new(0.6, 0.3, 0.5)),
            (cuboid, Pose2::new(0.6, -0.3, 1.0)),
        ],
    );
    let pick = s.valid_picks().next().unwrap().1.pose_at(0.3);
    assert_eq!(s.place_sets(0, &pick).unwrap().len(), 4);
    let mut seen = [false; 2];
    let mut oracle = Oracle::new(5);
    for _ in 0..50 {
        let place = oracle.sample_place(&s, 0, &pick).unwrap();
        seen[usize::from(place.y < 0.0)] = true;
    }
    assert!(seen[0] && seen[1], "the oracle must use both targets");
}

#[test]
fn a_symmetric_turn_of_a_place_is_about_the_object_not_the_gripper() {
    // A cube held 10 mm off its centre (along the jaws' pads): turning the place by 90 degrees about
    // the target's centre keeps the cube on its target (exact); turning it about the gripper's own
    // centre carries the cube 14 mm away (not exact, although the angle differs by the cube's period).
    let cube = shapes::index_of("cube").unwrap();
    let target = Pose2::new(0.6, -0.1, 0.3);
    let s = scene(&[(cube, Pose2::new(0.4, 0.1, 0.0))], &[(cube, target)]);
    let pick = Pose2::new(0.4, 0.11, 0.0);
    assert!(
        attention_errors(&s, &pick.to_array()).unwrap()[0].translation < 1e-9,
        "a valid pick"
    );
    let grasp = Pose2::new(0.4, 0.1, 0.0).relative(&pick);
    let place = target.compose(&grasp);
    let about_object = target.compose(&Pose2::rotation(FRAC_PI_2)).compose(&grasp);
    let about_gripper = place.compose(&Pose2::rotation(FRAC_PI_2));
    for p in [place, about_object] {
        let e = transport_errors(&s, 0, &pick, &p.to_array()).unwrap()[0];
        assert!(e.translation < 1e-9 && e.rotation < 1e-9, "{e:?}");
        let q = nearest_place(&s, 0, &pick, &p).unwrap();
        assert!(
            q.relative(&p).to_array().iter().all(|v| v.abs() < 1e-9),
            "{q:?} vs {p:?}"
        );
    }
    let e = transport_errors(&s, 0, &pick, &about_gripper.to_array()).unwrap()[0];
    assert!(e.translation > 0.005 || e.rotation > 0.1, "{e:?}");
    // Its nearest valid place puts the cube back on its target.
    let q = nearest_place(&s, 0, &pick, &about_gripper).unwrap();
    let lands = q.compose(&grasp.inverse());
    assert!(
        (lands.x - target.x).hypot(lands.y - target.y) < 1e-9,
        "{lands:?}"
    );
}

#[test]
fn the_ring_is_grasped_on_its_wall_and_placed_at_any_angle() {
    let ring = shapes::index_of("ring").unwrap();
    let s = scene(
        &[(ring, Pose2::new(0.4, 0.1, 0.0))],
        &[(ring, Pose2::new(0.6, -0.1, 0.0))],
    );
    let mut oracle = Oracle::new(3);
    let (i, pick, place) = oracle.sample(&s).unwrap();
    let r = ((pick.x - 0.4).powi(2) + (pick.y - 0.1).powi(2)).sqrt();
    assert!((r - 0.02616).abs() < 1e-4, "wall grasp at radius {r}");
    // Any rotation of the place about the target centre is as good.
    let turned = Pose2::new(0.6, -0.1, 0.0)
        .compose(&Pose2::rotation(1.234))
        .compose(&Pose2::new(0.6, -0.1, 0.0).relative(&place));
    let e = transport_errors(&s, i, &pick, &turned.to_array()).unwrap()[0];
    assert!(e.translation < 1e-9 && e.rotation < 1e-9, "{e:?}");
}

#[test]
fn neighbours_clip_grasp_segments() {
    let cube = shapes::index_of("cube").unwrap();
    let alone = scene(&[(cube, Pose2::new(0.5, 0.0, 0.0))], &[]);
    // A second cube 45 mm to the right: the jaw closing along x on the right face (20 mm from the
    // centre, jaws reaching 15 mm further) would overlap it.
    let crowded = scene(
        &[
            (cube, Pose2::new(0.5, 0.0, 0.0)),
            (cube, Pose2::new(0.545, 0.0, 0.0)),
        ],
        &[],
    );
    let length = |s: &Scene| s.grasp_sets(0).iter().map(PoseSet::length).sum::<f64>();
    assert!((length(&alone) - 0.04).abs() < 1e-9);
    assert!(
        (length(&crowded) - 0.02).abs() < 1e-9,
        "{}",
        length(&crowded)
    );
}

#[test]
fn bad_scenes_are_errors() {
    let g = GripperParams::default();
    let f = FixtureParams::default();
    assert!(Scene::try_new(vec![], vec![], vec![], g, f).is_err());
    let nan = SceneObject {
        shape: 0,
        pose: Pose2 {
            x: f64::NAN,
            y: 0.0,
            theta: 0.0,
        },
    };
    assert!(Scene::try_new(vec![nan], vec![], vec![], g, f).is_err());
    let bad = SceneObject {
        shape: 999,
        pose: Pose2::IDENTITY,
    };
    assert!(Scene::try_new(vec![bad], vec![], vec![], g, f).is_err());
    let s = scene(&[(0, Pose2::new(0.5, 0.0, 0.0))], &[]);
    assert!(
        transport_errors(&s, 0, &Pose2::IDENTITY, &[0.0; 3]).is_err(),
        "no target"
    );
    assert!(
        transport_errors(&s, 3, &Pose2::IDENTITY, &[0.0; 3]).is_err(),
        "no such object"
    );
    assert!(attention_errors(&s, &[0.0; 4]).is_err());
    assert!(attention_errors(&s, &[0.0, f64::NAN, 0.0]).is_err());
}
