"""How much of a pick's yaw error reaches the placed object? The oracle's pick turned by e degrees,
the oracle's place for the unturned pick, on 20 training-split episodes per insertion task (even seeds
0-38, never a test seed): the placed object's yaw error against e. Closing parallel jaws on an object
picked off its grasp turns it onto the jaws (the grasp's relation restored: nothing carried over) or
not (held as it lay: all of e carried over); the policy's place is the pick's yaw plus the transport's
rotation, so e reaches the slot in the second case only.

    python results/pick-yaw-carryover/run.py   # writes results/pick-yaw-carryover/rows.csv, prints the table
"""

import csv
import math
from pathlib import Path

import numpy as np

import p3
from p3.sim import make_env

TASKS = [f"block-insertion-{t}" for t in ("cross", "cube", "cuboid", "long-cuboid", "l", "double-l", "t")]
TURNS_DEG = (-3.0, -2.0, -1.0, 1.0, 2.0, 3.0)
SEEDS = range(0, 40, 2)
OUT = Path(__file__).with_name("rows.csv")


def main() -> None:
    rows = []
    for task in TASKS:
        env = make_env(task, render="ortho")
        for e in TURNS_DEG:
            for seed in SEEDS:
                env.reset(seed)
                oracle = p3.Oracle(env.scene, seed=seed)
                i, pick = oracle.sample_pick()
                place = oracle.sample_place(i, pick)
                result = env.step(p3.SE2(pick.x, pick.y, pick.theta + math.radians(e)), place)
                mm, deg = result.execution_error or (float("nan"), float("nan"))
                rows.append({"task": task, "seed": seed, "pick_turn_deg": e, "execution_mm": mm, "execution_deg": deg, "success": bool(result.success), "failure": result.failure or ""})
    with OUT.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print("| task | carried over (mean placed yaw error / pick's turn) at 1 / 2 / 3 deg | strict success at 1 / 2 / 3 deg |\n|---|---|---|")
    for task in TASKS:
        carried, success = [], []
        for m in (1.0, 2.0, 3.0):
            sel = [r for r in rows if r["task"] == task and abs(r["pick_turn_deg"]) == m]
            carried.append(np.nanmean([r["execution_deg"] for r in sel]) / m)
            success.append(np.mean([r["success"] for r in sel]))
        print(f"| {task} | {' / '.join(f'{c:.2f}' for c in carried)} | {' / '.join(f'{s:.0%}' for s in success)} |")


if __name__ == "__main__":
    main()
