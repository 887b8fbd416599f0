"""Where the lost episodes of `benchmarks/results_views.py` lose: the pick's distance from every grasp
segment of its object (the attention error of DESIGN.md) for the episodes won and lost, per task, and a
figure of the T's pick logits (softmax, the recipe's four views) over its grasp segments.

    python benchmarks/diagnose_picks.py                       # after results_views.py; about a minute
    python benchmarks/diagnose_picks.py --grasp-set runs/grasp-set/t-s0   # and the grasp-set model's picture

Reads results/views/<unit>/eval-four.json and the fresh episodes under runs/benchmark-ten/data/;
writes results/views/picks.md and results/views/t-pick-logits.png.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

import p3
from p3.files import atomic_write

OUT = Path(__file__).resolve().parents[1] / "results" / "views"
TASKS = ("cube", "cuboid", "cross", "long-cuboid", "l", "double-l", "t")


def first_attempts(task: str) -> tuple[list[dict], list[dict]]:
    """The first attempt of each episode under the four views: (won, lost)."""
    run = json.loads((OUT / f"block-insertion-{task}-n10-p3-fast-s0" / "eval-four.json").read_text())
    success = {e["seed"]: e["success"] for e in run["episodes"]}
    first: dict[int, dict] = {}
    for step in run["steps"]:
        first.setdefault(step["seed"], step)
    return [s for k, s in first.items() if success[k]], [s for k, s in first.items() if not success[k]]


def table() -> str:
    lines = [
        "| task | shortest grasp segment (mm) | episodes lost | lost with the pick > 1.5 mm off every segment | lost with the pick's angle > 10 deg off | pick error of the lost (median mm / deg) | of the won |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        segments = p3.Scene([(task, p3.SE2(0.5, 0.0, 0.0))]).grasp_segments()
        shortest = 1000 * min(math.dist(g.start, g.end) for g in segments if g.kind == "segment")
        won, lost = first_attempts(task)

        def median(group: list[dict], key: str) -> float:
            return float(np.median([s[key] for s in group])) if group else float("nan")

        far = sum(s["attention_mm"] > 1.5 for s in lost)
        turned = sum(s["attention_deg"] > 10 for s in lost)
        lines.append(
            f"| {task} | {shortest:.0f} | {len(lost)} of {len(won) + len(lost)} | {far} | {turned} | "
            f"{median(lost, 'attention_mm'):.2f} / {median(lost, 'attention_deg'):.1f} | {median(won, 'attention_mm'):.2f} / {median(won, 'attention_deg'):.1f} |"
        )
    return "\n".join(lines) + "\n"


def figure(checkpoint: Path, rows_file: Path, data: Path, seeds: list[int], path: Path, title: str) -> None:
    """The T's pick probability in a window about the block for the episodes `seeds` of `data`, with
    its grasp segments, the model's pick and the oracle's; each titled with its row of `rows_file`."""
    import matplotlib
    import torch

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from p3.data import Demonstrations
    from p3.policy import Policy

    torch.set_num_threads(1)
    policy = Policy.load(checkpoint, device="cpu")
    demos = {e.seed: e for e in Demonstrations(data)}
    rows = {s["seed"]: s for s in json.loads(rows_file.read_text())["steps"]}
    bounds, size = policy.workspace.bounds, policy.workspace.pixel_size

    def pixel(x: float, y: float) -> tuple[float, float]:  # continuous (row, col), pixel centres at integers
        return (y - bounds[1][0]) / size - 0.5, (x - bounds[0][0]) / size - 0.5

    fig, axes = plt.subplots(1, len(seeds), figsize=(2.6 * len(seeds), 3.0))
    for ax, seed in zip(axes, seeds):
        episode = demos[seed]
        logits = policy.act(episode.height[0], episode.color[0], maps=True).pick_logits
        name, pose = episode.scene["objects"][0]
        r, c = pixel(pose[0], pose[1])
        half = 12
        r0, c0 = int(round(r)) - half, int(round(c)) - half
        window = logits[r0 : r0 + 2 * half, c0 : c0 + 2 * half]
        ax.imshow(np.exp(window - window.max()), cmap="viridis", extent=(c0 - 0.5, c0 + 2 * half - 0.5, r0 + 2 * half - 0.5, r0 - 0.5))
        for g in p3.Scene([(name, p3.SE2(*pose))]).grasp_segments():
            (ra, ca), (rb, cb) = pixel(*g.start), pixel(*g.end)
            ax.plot([ca, cb], [ra, rb], "r-", lw=2)
        step = rows[seed]
        pick = policy.act(episode.height[0], episode.color[0]).pick
        pr, pc = pixel(pick.x, pick.y)
        ax.plot(pc, pr, "w+", ms=12, mew=2)
        dr, dc = pixel(episode.pick[0][0], episode.pick[0][1])
        ax.plot(dc, dr, "wx", ms=7, mew=1)
        ax.set_title(f"seed {seed}: {'won' if step['success'] else 'lost'}\npick {step['attention_mm']:.1f} mm off", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{title}: pick probability (four views), grasp segments (red), its pick (+), the oracle's (x)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, default=Path("runs/benchmark-ten"))
    parser.add_argument("--seeds", default="50013,50043,50101,50029,50015,50117")
    parser.add_argument("--grasp-set", type=Path, default=None, help="also draw this T model trained with --pick-labels grasp-set (its run directory, evaluated into results/grasp-set/t-s0/)")
    args = parser.parse_args()
    text = table()
    atomic_write(OUT / "picks.md", lambda p: p.write_text(text))
    print(text)
    seeds = [int(s) for s in args.seeds.split(",")]
    data = args.runs / "data" / "block-insertion-t-fresh50001"
    unit = "block-insertion-t-n10-p3-fast-s0"
    figure(args.runs / "units" / unit / "step-001000.pt", OUT / unit / "eval-four.json", data, seeds, OUT / "t-pick-logits.png", "T, p3-fast seed 0")
    if args.grasp_set is not None:
        results = OUT.parent / "grasp-set" / "t-s0"
        figure(args.grasp_set / "step-001000.pt", results / "eval-four.json", data, seeds, results / "pick-logits.png", "T, p3-fast with grasp-set pick labels, seed 0")


if __name__ == "__main__":
    main()
