//! Rolls the oracle out on a task and prints the success rate.
//!
//!     cargo run --release -p p3-core --example rollout -- block-insertion-cube 100

use p3_core::oracle::Oracle;
use p3_core::sim::{Env, RenderMode};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let task = args.get(1).map_or("block-insertion-cube", String::as_str);
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(100);
    let mut env = Env::new(task, RenderMode::Ortho).expect("known task");
    let (mut ok, mut failures) = (0, std::collections::BTreeMap::new());
    let start = std::time::Instant::now();
    for seed in 0..n {
        env.reset(seed).expect("spawn");
        let mut oracle = Oracle::new(seed);
        loop {
            let (_, pick, place) = match oracle.sample(env.scene().unwrap()) {
                Ok(s) => s,
                Err(e) => {
                    *failures.entry(format!("oracle: {e}")).or_insert(0) += 1;
                    break;
                }
            };
            let r = env.step(&pick, &place).expect("step");
            if let Some(f) = r.failure {
                *failures
                    .entry(format!("{} (seed {seed})", f.name()))
                    .or_insert(0) += 1;
            }
            if r.done {
                break;
            }
        }
        let scene = env.scene().unwrap();
        if (0..scene.objects().len()).all(|i| env.is_placed(i).unwrap()) {
            ok += 1;
        }
    }
    println!("{task}: {ok}/{n} solved in {:?}", start.elapsed());
    for (k, v) in failures.iter().take(20) {
        println!("  {k}: {v}");
    }
}
