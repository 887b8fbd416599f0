"""The results table of RESULTS.md: cube and L insertion, 10 and 100 demonstrations, a fixed step budget
on a preset (`fast` by default), the baseline (discrete training, discrete inference) against the paper's method
(exact training, iterative inference with step scaling 4), both ic-cr, evaluated closed loop on test
episodes in the simulator.

    python benchmarks/results_insertion.py --steps 400 --test 20 --out runs/results
    python benchmarks/results_insertion.py --no-skips ...   # the backbone before skip connections
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.data import generate
from p3.evaluation import evaluate, format_table, write_results
from p3.model import load_checkpoint
from p3.training import train

METHODS = {
    "baseline": ("discrete", InferenceConfig.discrete()),
    "exact + iterative s=4": ("exact", InferenceConfig.iterative(4, 4)),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--out", default="runs/results")
    parser.add_argument("--tasks", default="block-insertion-cube,block-insertion-l")
    parser.add_argument("--demos", default="10,100")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--no-skips", action="store_true", help="the plain hourglass backbone")
    args = parser.parse_args()
    root = Path(args.out)
    results = {}
    t0 = time.perf_counter()
    for task in args.tasks.split(","):
        test_dir = generate(task, args.test, "test", root / f"{task}-test", render="cameras", progress=False)
        for n in (int(d) for d in args.demos.split(",")):
            train_dir = generate(task, n, "train", root / f"{task}-train-{n}", render="cameras", progress=False)
            for name, (method, inference) in METHODS.items():
                cfg = ModelConfig.preset(args.preset, attention="ic", transport="cr", skips=not args.no_skips)
                ckpt = train(train_dir, root / f"{task}-{n}-{method}", cfg, TrainConfig(method=method, steps=args.steps, lr=args.lr), progress=False)
                model, _ = load_checkpoint(ckpt)
                result = evaluate(model, test_dir, inference, progress=False)
                write_results(result, root / f"{task}-{n}-{method}-eval")
                results[f"{task}, {n} demos, {name}"] = result
                print(f"{task} {n} {name}: done at {time.perf_counter() - t0:.0f} s", flush=True)
                (root / "table.md").write_text(format_table(results) + "\n")
    (root / "all.json").write_text(json.dumps({k: v["summary"] for k, v in results.items()}, indent=2))
    print(format_table(results))


if __name__ == "__main__":
    main()
