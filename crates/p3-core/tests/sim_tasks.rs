//! The simulator against its contract: the oracle solves every task, the same seed and actions give
//! bit-identical results, and long randomised runs stay finite and in place.

use std::f64::consts::PI;

use p3_core::oracle::{Oracle, SplitMix64};
use p3_core::se2::Pose2;
use p3_core::sim::{Env, RenderMode, task_names};

/// Rolls the oracle out on `n` seeds and returns the seeds of the episodes that do not end with every
/// object placed.
fn unsolved(task: &str, n: u64) -> Vec<u64> {
    let mut env = Env::new(task, RenderMode::Ortho).unwrap();
    let mut failed = Vec::new();
    for seed in 0..n {
        env.reset(seed).unwrap();
        let mut oracle = Oracle::new(seed);
        while let Ok((_, pick, place)) = oracle.sample(env.scene().unwrap()) {
            if env.step(&pick, &place).unwrap().done {
                break;
            }
        }
        let objects = env.scene().unwrap().objects().len();
        if !(0..objects).all(|i| env.is_placed(i).unwrap()) {
            failed.push(seed);
        }
    }
    failed
}

macro_rules! oracle_solves {
    ($($name:ident: $task:expr, $n:expr;)*) => {
        $(
            #[test]
            fn $name() {
                let failed = unsolved($task, $n);
                // Up to 1% may fail (a block spawned so that no grasp clears the fixture wall).
                assert!(
                    failed.len() as u64 * 100 <= $n,
                    "{}: the oracle failed {} of {} episodes, seeds {failed:?}",
                    $task,
                    failed.len(),
                    $n
                );
            }
        )*
        /// The tasks that have an oracle test above.
        const ORACLE_TESTED: &[&str] = &[$($task),*];
    };
}

oracle_solves! {
    oracle_solves_block_insertion_l: "block-insertion-l", 1000;
    oracle_solves_block_insertion_t: "block-insertion-t", 1000;
    oracle_solves_block_insertion_cuboid: "block-insertion-cuboid", 1000;
    oracle_solves_block_insertion_long_cuboid: "block-insertion-long-cuboid", 1000;
    oracle_solves_block_insertion_double_l: "block-insertion-double-l", 1000;
    oracle_solves_block_insertion_cube: "block-insertion-cube", 1000;
    oracle_solves_block_insertion_cross: "block-insertion-cross", 1000;
    oracle_solves_assembling_kits: "assembling-kits", 200;
    oracle_solves_assembling_kits_unseen: "assembling-kits-unseen", 200;
}

#[test]
fn every_registered_task_has_an_oracle_test() {
    let mut registered = task_names();
    let mut tested: Vec<String> = ORACLE_TESTED.iter().map(|t| t.to_string()).collect();
    registered.sort_unstable();
    tested.sort_unstable();
    assert_eq!(registered, tested);
}

/// A pick near the oracle's, off by up to 12 mm and 25 degrees, and the oracle's place for it.
fn perturbed_step(
    env: &mut Env,
    oracle: &mut Oracle,
    rng: &mut SplitMix64,
) -> Option<p3_core::sim::StepResult> {
    let scene = env.scene().unwrap().clone();
    let (i, pick, _) = oracle.sample(&scene).ok()?;
    let noise = |rng: &mut SplitMix64, s: f64| (rng.next_f64() * 2.0 - 1.0) * s;
    let pick = pick.compose(&Pose2::new(
        noise(rng, 0.012),
        noise(rng, 0.012),
        noise(rng, 25f64.to_radians()),
    ));
    let place = oracle.sample_place(&scene, i, &pick).ok()?;
    Some(env.step(&pick, &place).unwrap())
}

/// FNV-1a: a digest that does not depend on the Rust version, unlike `DefaultHasher`.
struct Fnv(u64);

impl Fnv {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }
}

fn digest(task: &str, seeds: u64) -> u64 {
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    let mut env = Env::new(task, RenderMode::Ortho).unwrap();
    for seed in 0..seeds {
        env.reset(seed).unwrap();
        let mut oracle = Oracle::new(seed);
        let mut rng = SplitMix64::new(seed + 1000);
        for _ in 0..3 {
            let Some(r) = perturbed_step(&mut env, &mut oracle, &mut rng) else {
                break;
            };
            h.write(r.failure.map_or("ok", |f| f.name()).as_bytes());
            for p in [r.object_pose, r.object_in_gripper].into_iter().flatten() {
                for v in p.to_array() {
                    h.write(&v.to_bits().to_le_bytes());
                }
            }
            if r.done {
                break;
            }
        }
    }
    h.0
}

#[test]
fn the_same_seed_and_actions_give_bit_identical_results() {
    // Golden digest of perturbed pick-and-places. If the simulator changes on purpose, re-mint it:
    // run this test, and copy the digest it prints into EXPECTED.
    const EXPECTED: [u64; 2] = [15598539695940976896, 6839225211877359535];
    let now = [
        digest("block-insertion-cube", 12),
        digest("assembling-kits", 4),
    ];
    assert_eq!(
        now,
        [
            digest("block-insertion-cube", 12),
            digest("assembling-kits", 4)
        ],
        "not deterministic within a run"
    );
    assert_eq!(
        now, EXPECTED,
        "the simulator's results changed: if on purpose, set EXPECTED = {now:?}"
    );
}

#[test]
fn long_randomised_runs_stay_finite_and_do_not_explode() {
    for task in [
        "block-insertion-l",
        "block-insertion-cross",
        "assembling-kits-unseen",
    ] {
        let mut env = Env::new(task, RenderMode::Ortho).unwrap();
        let [[x0, x1], [y0, y1], _] = env.workspace().bounds();
        for seed in 0..40 {
            env.reset(seed).unwrap();
            let mut oracle = Oracle::new(seed);
            let mut rng = SplitMix64::new(seed);
            for _ in 0..10 {
                let before: Vec<Pose2> = env
                    .scene()
                    .unwrap()
                    .objects()
                    .iter()
                    .map(|o| o.pose)
                    .collect();
                let Some(r) = perturbed_step(&mut env, &mut oracle, &mut rng) else {
                    break;
                };
                let after: Vec<Pose2> = env
                    .scene()
                    .unwrap()
                    .objects()
                    .iter()
                    .map(|o| o.pose)
                    .collect();
                for b in &after {
                    assert!(
                        b.to_array().iter().all(|v| v.is_finite()),
                        "{task} seed {seed}: NaN pose"
                    );
                    // An object's centre stays on the table (a pushed object may hang over its edge).
                    assert!(
                        (x0..=x1).contains(&b.x) && (y0..=y1).contains(&b.y),
                        "{task} seed {seed}: object left the workspace, to {b:?}"
                    );
                }
                if let (Some(i), false) = (r.object_index, r.grasped) {
                    // A failed grasp may push the object, never fling it.
                    let d = (before[i].x - after[i].x).hypot(before[i].y - after[i].y);
                    assert!(
                        d < 0.06,
                        "{task} seed {seed}: a failed grasp moved the object {d} m"
                    );
                }
                if let Some(g) = r.object_in_gripper {
                    assert!(
                        g.x.hypot(g.y) < 0.06 && g.theta.abs() <= PI,
                        "{task} seed {seed}: in-hand pose {g:?}"
                    );
                }
                if r.done {
                    break;
                }
            }
        }
    }
}
