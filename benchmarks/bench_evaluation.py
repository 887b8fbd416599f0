"""What one closed-loop test costs, side by side in one run: `p3.evaluation.evaluate` with the
transport's error from the oracle's pick (one more place inference a step; `p3 eval`'s default)
against without it (`transport_errors=False`, what `p3 benchmark` tests with, whose table does not
report that error). Same episodes, same outcomes; random weights at the `cpu` preset (the cost of
inference does not depend on what the weights learned), the `p3-fast` recipe's inference.

    python benchmarks/bench_evaluation.py --episodes 3 --threads 1
    python benchmarks/bench_evaluation.py --task assembling-kits --episodes 1 --threads 1
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch
from _common import machine

from p3 import recipes
from p3.data import generate
from p3.evaluation import evaluate
from p3.model import Transporter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="block-insertion-cube")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    recipe = recipes.get("p3-fast")
    print(f"{machine()}, {torch.get_num_threads()} threads, fp32, {args.task}, {args.episodes} episodes, the `p3-fast` recipe's inference\n")
    with tempfile.TemporaryDirectory() as root:
        test = generate(args.task, args.episodes, "test", f"{root}/test", progress=False)
        torch.manual_seed(0)
        model = Transporter.new(recipe.model_config())
        times, results = {}, {}
        # Alternating, so that a slow spell of the machine hits both.
        for transport_errors in (True, False, True, False):
            t0 = time.perf_counter()
            results[transport_errors] = evaluate(model, test, recipe.inference, progress=False, transport_errors=transport_errors)
            times.setdefault(transport_errors, []).append(time.perf_counter() - t0)
    same = results[True]["episodes"] == results[False]["episodes"]
    steps = results[True]["summary"]["steps"]
    full, lean = min(times[True]), min(times[False])
    print("| closed-loop test | s | s per attempt | ratio |")
    print("|---|---|---|---|")
    print(f"| with the transport's error from the oracle's pick (`p3 eval`) | {full:.1f} | {full / steps:.2f} | 1.00x |")
    print(f"| without it (`p3 benchmark`) | {lean:.1f} | {lean / steps:.2f} | {full / lean:.2f}x |")
    print(f"\n{steps} attempts; the episodes' outcomes {'the same' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
