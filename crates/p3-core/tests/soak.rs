//! Soak: every task, many seeds, pick-and-places that are random (anywhere on and around the table,
//! any angle) or the oracle's with noise. After every step the simulator must still hold its contract:
//! no panic, finite poses, every object on the table unless its step reported it leaving the workspace,
//! no object resting on the table inside a wall, the kit board or another object, a success only with a
//! grasp and without a failure, and finite observations.
//!
//! The CI-sized soak runs with the tests; the benchmark-sized one (10^4 episodes) is ignored by default:
//!
//!     cargo test --release -p p3-core --test soak -- --ignored --nocapture

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;

use p3_core::oracle::{Oracle, SplitMix64};
use p3_core::polygon::point_segment_distance;
use p3_core::se2::Pose2;
use p3_core::shapes::Footprint;
use p3_core::sim::env::overlaps;
use p3_core::sim::{Env, Failure, RenderMode, StepResult, task_names};

/// What a soak saw.
#[derive(Default, Debug)]
struct Report {
    episodes: usize,
    steps: usize,
    successes: usize,
    /// Steps per failure kind (and "none").
    outcomes: BTreeMap<&'static str, usize>,
    /// Broken invariants, each with its task, seed and step.
    anomalies: Vec<String>,
}

/// How far (metres) beyond the workspace random poses may fall, so that leaving it is exercised too.
const MARGIN: f64 = 0.03;
/// Noise of the noisy oracle: up to 8 mm and 15 degrees, uniform.
const NOISE_M: f64 = 0.008;
const NOISE_RAD: f64 = 15.0 * PI / 180.0;
/// Overlaps shallower than this (metres) are contact, not penetration.
const CONTACT: f64 = 1e-6;

fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

fn random_pose(rng: &mut SplitMix64, bounds: [[f64; 2]; 3]) -> Pose2 {
    let [[x0, x1], [y0, y1], _] = bounds;
    Pose2::new(
        uniform(rng, x0 - MARGIN, x1 + MARGIN),
        uniform(rng, y0 - MARGIN, y1 + MARGIN),
        uniform(rng, -PI, PI),
    )
}

fn jitter(rng: &mut SplitMix64, p: &Pose2) -> Pose2 {
    let mut n = |s: f64| uniform(rng, -s, s);
    p.compose(&Pose2::new(n(NOISE_M), n(NOISE_M), n(NOISE_RAD)))
}

/// The contract after one step; `outside` holds the objects reported leaving the workspace so far.
fn check(env: &Env, r: &StepResult, outside: &mut BTreeSet<usize>) -> Result<(), String> {
    if r.success && (r.failure.is_some() || !r.grasped) {
        return Err(format!(
            "success with failure {:?}, grasped {}",
            r.failure, r.grasped
        ));
    }
    if r.grasped && r.object_pose.is_none() {
        return Err("a grasp without the object's pose".into());
    }
    if let Some((t, a)) = r.execution_error
        && !(t.is_finite() && a.is_finite())
    {
        return Err(format!("execution error ({t}, {a})"));
    }
    if let (Some(Failure::OutOfWorkspace), Some(i)) = (r.failure, r.object_index) {
        outside.insert(i);
    }
    let scene = env.scene().map_err(|e| e.to_string())?;
    let [[x0, x1], [y0, y1], _] = env.workspace().bounds();
    for (i, o) in scene.objects().iter().enumerate() {
        let p = o.pose;
        if !p.to_array().iter().all(|v| v.is_finite()) {
            return Err(format!("object {i} at a non-finite pose {p:?}"));
        }
        let on_table = p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1;
        if !on_table && !outside.contains(&i) {
            return Err(format!(
                "object {i} left the workspace unreported, to {p:?}"
            ));
        }
    }
    // Obstacles come first among the prisms, then the objects in scene order.
    let prisms = env.prisms().map_err(|e| e.to_string())?;
    let obstacles = scene.obstacles().len();
    for (k, a) in prisms.iter().enumerate().skip(obstacles) {
        if a.base > 0.0 {
            continue; // resting on top of something: reported as not flat, not a penetration
        }
        for (m, b) in prisms.iter().enumerate() {
            if m == k || (m >= obstacles && (b.base > 0.0 || m < k)) {
                continue;
            }
            if overlaps(&a.footprint, &b.footprint)
                && penetration(&a.footprint, &b.footprint) > CONTACT
            {
                let what = if m < obstacles {
                    format!("obstacle {m}")
                } else {
                    format!("object {}", m - obstacles)
                };
                return Err(format!(
                    "object {} rests on the table inside {what}",
                    k - obstacles
                ));
            }
        }
    }
    Ok(())
}

/// How deep two overlapping footprints interpenetrate: the largest distance of a vertex of one inside
/// the other to that other's boundary (0 when they only touch).
fn penetration(a: &Footprint, b: &Footprint) -> f64 {
    let depth = |p: &Footprint, q: &Footprint| {
        p.outer
            .iter()
            .filter(|v| q.contains(**v))
            .map(|&v| {
                q.edges()
                    .map(|(s, e)| point_segment_distance(v, s, e).0)
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    };
    depth(a, b).max(depth(b, a))
}

/// One episode of the soak, its steps and anomalies added to `report`.
fn soak_episode(env: &mut Env, task: &str, seed: u64, report: &mut Report) {
    let bounds = env.workspace().bounds();
    report.episodes += 1;
    env.reset(seed).unwrap();
    let mut rng = SplitMix64::new(seed ^ 0x5eed_50a4);
    let mut oracle = Oracle::new(seed);
    let mut outside = BTreeSet::new();
    // Episodes alternate: random actions, or the oracle's with noise (random once it has none).
    let noisy_oracle = seed % 2 == 1;
    for step in 0.. {
        let scene = env.scene().unwrap().clone();
        let (pick, place) = match noisy_oracle.then(|| oracle.sample(&scene).ok()).flatten() {
            Some((_, pick, place)) => (jitter(&mut rng, &pick), jitter(&mut rng, &place)),
            None => (random_pose(&mut rng, bounds), random_pose(&mut rng, bounds)),
        };
        let r = env.step(&pick, &place).unwrap();
        report.steps += 1;
        report.successes += usize::from(r.success);
        *report
            .outcomes
            .entry(r.failure.map_or("none", Failure::name))
            .or_default() += 1;
        if let Err(e) = check(env, &r, &mut outside) {
            report.anomalies.push(format!(
                "{task} seed {seed} step {step}: {e} (pick {pick:?}, place {place:?}, failure {:?}, grasped {})",
                r.failure, r.grasped
            ));
            break;
        }
        if r.done {
            break;
        }
    }
    let obs = env.observe().unwrap();
    if !obs.heightmap.height.iter().all(|h| h.is_finite()) {
        report
            .anomalies
            .push(format!("{task} seed {seed}: non-finite heights"));
    }
}

fn soak(seeds_per_task: u64) -> Report {
    let mut report = Report::default();
    for task in task_names() {
        let mut env = Env::new(&task, RenderMode::Ortho).unwrap();
        for seed in 0..seeds_per_task {
            soak_episode(&mut env, &task, seed, &mut report);
        }
    }
    report
}

fn print(report: &Report) {
    println!(
        "episodes {}, steps {}, successes {}",
        report.episodes, report.steps, report.successes
    );
    for (kind, n) in &report.outcomes {
        println!("  failure {kind}: {n}");
    }
    println!("anomalies: {}", report.anomalies.len());
    for a in report.anomalies.iter().take(20) {
        println!("  {a}");
    }
}

#[test]
fn soak_every_task_with_random_and_noisy_actions() {
    let report = soak(24);
    print(&report);
    assert!(report.anomalies.is_empty(), "{:#?}", report.anomalies);
    // Every failure kind occurs, so the soak reaches every branch of a step.
    for kind in [
        "none",
        "out_of_workspace",
        "collision_on_descent",
        "nothing_grasped",
        "not_flat",
    ] {
        assert!(report.outcomes.contains_key(kind), "{kind} never occurred");
    }
}

#[test]
fn a_failed_grasp_does_not_push_an_object_into_a_wall() {
    // Found by the soak: the jaws closed beside a cuboid without holding it and pushed it into its
    // fixture's wall (the closing simulation has no walls); such a push is blocked now.
    let mut env = Env::new("block-insertion-cuboid", RenderMode::Ortho).unwrap();
    let mut report = Report::default();
    soak_episode(&mut env, "block-insertion-cuboid", 9, &mut report);
    assert!(report.anomalies.is_empty(), "{:#?}", report.anomalies);
    assert!(report.outcomes.contains_key("nothing_grasped"));
}

#[test]
fn a_failed_grasp_does_not_push_an_object_off_the_table() {
    // Found by the benchmark-sized soak: a failed grasp near the table's edge pushed a kit object's
    // centre out of the workspace without a failure saying so.
    let mut env = Env::new("assembling-kits-unseen", RenderMode::Ortho).unwrap();
    let mut report = Report::default();
    soak_episode(&mut env, "assembling-kits-unseen", 230, &mut report);
    assert!(report.anomalies.is_empty(), "{:#?}", report.anomalies);
}

#[test]
#[ignore = "benchmark-sized: about 10^4 episodes, run with --release"]
fn soak_ten_thousand_episodes() {
    let tasks = task_names().len() as u64;
    let start = std::time::Instant::now();
    let report = soak(10_000u64.div_ceil(tasks));
    print(&report);
    println!("{:.1} s", start.elapsed().as_secs_f64());
    assert!(report.anomalies.is_empty());
}
