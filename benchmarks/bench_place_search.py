"""The place's rotation search with more angles per round, side by side in one run: `infer_place`
with the `p3-fast` recipe's inference (four views) and the place searched in 3 rounds of 12 angles
(the paper's, the baseline), of 36, and in 2 rounds of 36 at scale 6 (the recipe's since: a first
round 10 degrees apart instead of 30).

    python benchmarks/bench_place_search.py --repeats 5 --threads 1

Random weights (latency does not depend on them), the `cpu` preset, one random observation, fp32, and
bf16 autocast where the processor has it natively.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import torch
from _common import best_time, machine
from results_place_search import parse_search

from p3 import recipes
from p3.config import ModelConfig
from p3.inference import infer_place
from p3.model import Transporter
from p3.se2 import SE2
from p3.training import bf16_supported


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--searches", default="12,36,36x2s6", help="comma-separated place searches, N or NxIsS (results_place_search.py); the first is the baseline")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"{machine()}, {torch.get_num_threads()} threads\n")
    cfg = ModelConfig.preset("cpu")
    h, w = cfg.image_shape
    torch.manual_seed(0)
    model = Transporter.new(cfg).eval()
    obs = torch.rand(1, 4, h, w, generator=torch.Generator().manual_seed(0))
    (x0, x1), (y0, y1), _ = cfg.workspace.bounds
    pick = SE2((x0 + x1) / 2, (y0 + y1) / 2, math.pi / 7)  # the workspace's centre
    base = recipes.get("p3-fast").inference
    counts = args.searches.split(",")
    precisions = ["fp32"] + (["bf16"] if bf16_supported(torch.device("cpu")) else [])
    print("| precision | " + " | ".join(f"place {n}" for n in counts) + " | " + " | ".join(f"{n} against {counts[0]}" for n in counts[1:]) + " |")
    print("|---|" + "---|" * (2 * len(counts) - 1))
    for precision in precisions:
        times = []
        for n in counts:
            inference = dataclasses.replace(base, place=dataclasses.replace(base.place, **parse_search(n)))
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                times.append(best_time(lambda: infer_place(model, obs, pick, inference), args.repeats))
        ratios = " | ".join(f"{t / times[0]:.2f}x the time" for t in times[1:])
        print(f"| {precision} | " + " | ".join(f"{t * 1e3:.0f} ms" for t in times) + f" | {ratios} |", flush=True)


if __name__ == "__main__":
    main()
