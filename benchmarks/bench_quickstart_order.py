"""The quickstart's two trainings one after the other against side by side, in one run: the training
step of the `p3-fast` recipe and of the baseline, each alone on every thread, then both at once on one
thread each (two processes), and what the two orders' training time comes to for the quickstart's
1000 and 300 steps (the step times alone, without snapshots, checks and evaluations).

    python benchmarks/bench_quickstart_order.py                        # 10 cube demonstrations
    python benchmarks/bench_quickstart_order.py --steps 20 --data DIR

Side by side: the baseline's steps on one thread beside the p3-fast recipe's; when they are done the
p3-fast recipe takes every thread for the rest (what `p3 quickstart` does since its `--side-by-side`).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from pathlib import Path

from _common import machine

QUICKSTART_STEPS = {"p3-fast": 1000, "baseline": 300}


def step_seconds(recipe_name: str, data: str, threads: int, steps: int, together=None) -> float:
    """Seconds per training step of a recipe on `threads` threads, after three steps of warm-up.
    `together` (a barrier and a counter shared with the other process): both start timing at once,
    and each keeps training, untimed, until the other has timed its steps too, so that every timed
    step had the other training beside it."""
    import torch

    from p3 import recipes
    from p3.data import Demonstrations
    from p3.model import Transporter
    from p3.training import LabelledSteps, TrainingState, resolve_precision, train_step
    from p3.training.precision import channels_last

    torch.set_num_threads(threads)
    recipe = recipes.get(recipe_name)
    demos = Demonstrations(data)
    model_cfg, train_cfg = recipe.model_config(workspace=demos.workspace), recipe.train_config()
    device = torch.device("cpu")
    precision = resolve_precision("auto", device)
    torch.manual_seed(0)
    state = TrainingState.new(Transporter.new(model_cfg), train_cfg)
    if channels_last(precision, device):
        state.to_channels_last()
    labelled = LabelledSteps(demos, model_cfg)
    for _ in range(3):
        train_step(state, labelled, train_cfg, device, precision)
    if together is not None:
        together[0].wait()
    t0 = time.perf_counter()
    for _ in range(steps):
        train_step(state, labelled, train_cfg, device, precision)
    seconds = (time.perf_counter() - t0) / steps
    if together is not None:
        barrier, timed = together
        timed.append(recipe_name)
        while len(timed) < barrier.parties:
            train_step(state, labelled, train_cfg, device, precision)
    return seconds


def _worker(recipe_name: str, data: str, steps: int, together, results) -> None:
    results[recipe_name] = step_seconds(recipe_name, data, 1, steps, together)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="runs/data/cube-train", help="training demonstrations (default: 10 of the cube, generated if missing)")
    parser.add_argument("--steps", type=int, default=10, help="timed steps per measurement (default: 10)")
    args = parser.parse_args()
    import torch

    from p3.data import generate

    if not Path(args.data, "metadata.json").is_file():
        generate("block-insertion-cube", 10, "train", args.data, progress=False)
    threads = torch.get_num_threads()
    alone = {name: step_seconds(name, args.data, threads, args.steps) for name in QUICKSTART_STEPS}
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        together, results = (manager.Barrier(len(QUICKSTART_STEPS)), manager.list()), manager.dict()
        procs = [context.Process(target=_worker, args=(name, args.data, args.steps, together, results)) for name in QUICKSTART_STEPS]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        beside = dict(results)
    fast, base = QUICKSTART_STEPS["p3-fast"], QUICKSTART_STEPS["baseline"]
    sequential = base * alone["baseline"] + fast * alone["p3-fast"]
    baseline_done = base * beside["baseline"]
    fast_by_then = min(fast, baseline_done / beside["p3-fast"])
    parallel = max(baseline_done, fast * beside["p3-fast"]) if fast_by_then >= fast else baseline_done + (fast - fast_by_then) * alone["p3-fast"]
    print(f"processor: {machine()}, {threads} threads, {os.cpu_count()} cores; {args.steps} timed steps each")
    print("| measurement | p3-fast, s per step | baseline, s per step |")
    print("|---|---|---|")
    print(f"| alone, {threads} threads | {alone['p3-fast']:.3f} | {alone['baseline']:.3f} |")
    print(f"| side by side, 1 thread each | {beside['p3-fast']:.3f} | {beside['baseline']:.3f} |")
    print()
    print(f"quickstart trainings ({fast} + {base} steps): one after the other {sequential:.0f} s, side by side {parallel:.0f} s ({sequential / parallel:.2f}x)")


if __name__ == "__main__":
    main()
