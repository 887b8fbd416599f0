"""How precise a place must be to pass the success test, per insertion task: the oracle's pick, the
oracle's place perturbed by a uniform error in x and in y (independently, +-t) and a uniform yaw error
(+-r), the simulator's own success (flat inside the slot, 2 mm clearance per side), over test seeds.

    python benchmarks/results_tolerance.py                                   # cube and L, 200 seeds a cell
    python benchmarks/results_tolerance.py --tasks block-insertion-t --seeds 500 --out results/tolerance

Seconds on one core (the simulator's step is a few milliseconds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import p3
from p3.files import atomic_write

TRANSLATIONS_MM = (0.5, 1.0, 1.5625, 2.0, 3.125)  # 1.5625: a perfect pixel classifier at 3.125 mm (half a pixel)
YAWS_DEG = (0.0, 1.0, 2.0, 3.0, 5.0)


def success_rate(task: str, t_mm: float, r_deg: float, seeds: int, rng: np.random.Generator) -> float:
    env = p3.make_env(task, render="ortho")
    successes = 0
    for seed in range(1, 2 * seeds, 2):  # test seeds
        env.reset(seed)
        pick, place = p3.Oracle(env.scene, seed=seed).sample()
        dx, dy = rng.uniform(-t_mm, t_mm, 2) / 1000
        dtheta = np.radians(rng.uniform(-r_deg, r_deg))
        successes += env.step(pick, p3.SE2(place.x + dx, place.y + dy, place.theta + dtheta)).success
    return successes / seeds


def table(task: str, seeds: int, rng: np.random.Generator) -> str:
    lines = [
        f"{task}, {seeds} test seeds a cell: success with the oracle's place off by up to +-t per axis and +-r in yaw",
        "",
        "| t per axis | " + " | ".join(f"r = {r:g} deg" for r in YAWS_DEG) + " |",
        "|---|" + "---|" * len(YAWS_DEG),
    ]
    for t in TRANSLATIONS_MM:
        cells = [f"{100 * success_rate(task, t, r, seeds, rng):.0f}%" for r in YAWS_DEG]
        lines.append(f"| {t:g} mm | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="block-insertion-cube,block-insertion-l")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--out", default=None, help="a directory for table.md (default: print only)")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    rng = np.random.default_rng(0)
    text = "\n\n".join(table(task, args.seeds, rng) for task in args.tasks.split(",")) + "\n"
    print(text, end="")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "table.md", lambda p: p.write_text(text))


if __name__ == "__main__":
    main()
