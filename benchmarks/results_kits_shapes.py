"""Where the kits policy loses, shape by shape: the benchmark's `assembling-kits` model (10
demonstrations, `p3-fast`) played closed loop on the first test episodes of the seen and the held-out
kits (the benchmark's own test episodes, odd seeds from 100001), each object's end recorded: its shape,
whether it lies flat in a pocket (p3's strict test), whether it is within 1 cm and 15 degrees of a
pocket of its shape (ravens' loose test), its error to the nearest such pocket, and how each
pick-and-place ended (the failure the simulator names, the object the pick landed nearest, the pick's
distance and angle to the nearest valid grasp of any object).

    python benchmarks/results_kits_shapes.py --model runs/benchmark-cpu/units/assembling-kits-n10-p3-fast-s0/step-001000.pt \\
        --data runs/benchmark-cpu/data --episodes 10 --out results/kits-shapes

Writes OUT/objects.csv (one row an object), OUT/steps.csv (one row a pick-and-place) and OUT/table.md
(per task and shape: objects, strict and loose rates, mean errors).
"""

from __future__ import annotations

import argparse
import dataclasses
import csv
import math
from collections import defaultdict
from pathlib import Path

from p3 import recipes
from p3.data import Demonstrations
from p3.evaluation import ModelPolicy
from p3.files import atomic_write
from p3.metrics import LOOSE_DEG, LOOSE_MM, attention_error, execution_error
from p3.model import load_checkpoint
from p3.sim import make_env


def play(policy: ModelPolicy, task: str, data: Path, episodes: int) -> tuple[list[dict], list[dict]]:
    demos = Demonstrations(data / f"{task}-test")
    env = make_env(task, render=demos.metadata.get("render", "cameras"))
    objects, steps = [], []
    for ep in list(demos)[:episodes]:
        obs = env.reset(ep.seed)
        for t in range(env.max_steps):
            scene = env.scene
            if not scene.grasp_segments():
                break
            pick = policy.pick(obs, scene)
            nearest, _ = scene.nearest_pick(pick)
            (att_mm,), (att_deg,), _ = attention_error(scene, [pick.as_array()])  # to the nearest valid grasp of any object
            place = policy.place(obs, scene, pick)
            result = env.step(pick, place)
            steps.append({"task": task, "seed": ep.seed, "step": t, "nearest_object": nearest, "shape": scene.objects[nearest][0],
                          "failure": result.failure or "", "placed": result.success, "attention_mm": float(att_mm), "attention_deg": float(att_deg)})
            obs = result.observation
            if result.done:
                break
        scene = env.scene
        for i, (shape, pose) in enumerate(scene.objects):
            mm, deg, _ = execution_error(scene, i, [pose.as_array()])
            objects.append({"task": task, "seed": ep.seed, "object": i, "shape": shape, "strict": scene.placed(i) is not None,
                            "loose": bool(mm[0] < LOOSE_MM and deg[0] < LOOSE_DEG), "error_mm": float(mm[0]), "error_deg": float(deg[0])})
        print(f"{task} seed {ep.seed}: {sum(o['strict'] for o in objects if o['seed'] == ep.seed and o['task'] == task)} of 5 strict, "
              f"{sum(o['loose'] for o in objects if o['seed'] == ep.seed and o['task'] == task)} loose", flush=True)
    return objects, steps


def table(objects: list[dict], steps: list[dict]) -> str:
    groups = defaultdict(list)
    for o in objects:
        groups[o["task"], o["shape"]].append(o)
    picks = defaultdict(list)
    for s in steps:
        picks[s["task"], s["shape"]].append(s)
    lines = ["| task | shape | objects | strict | loose | median error mm / deg | pick-and-places nearest it | their failures |", "|---|---|---|---|---|---|---|---|"]
    for (task, shape), rows in sorted(groups.items()):
        n = len(rows)
        mm = sorted(r["error_mm"] for r in rows)
        deg = sorted(r["error_deg"] for r in rows)
        failures = defaultdict(int)
        for s in picks[task, shape]:
            failures[s["failure"] or ("placed" if s["placed"] else "released, not flat")] += 1
        shown = ", ".join(f"{k} {v}" for k, v in sorted(failures.items(), key=lambda kv: -kv[1]))
        lines.append(f"| {task} | {shape} | {n} | {sum(r['strict'] for r in rows) / n:.0%} | {sum(r['loose'] for r in rows) / n:.0%} | "
                     f"{mm[n // 2]:.1f} / {deg[n // 2]:.1f} | {len(picks[task, shape])} | {shown} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True, help="a benchmark's data directory (TASK-test inside)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--tasks", default="assembling-kits-unseen,assembling-kits")
    ap.add_argument("--out", default="results/kits-shapes")
    ap.add_argument("--repeat-radius", type=float, default=None, metavar="MM", help="InferenceConfig.repeat_radius_mm (default: the recipe's)")
    ap.add_argument(
        "--pick-search", default=None, metavar="N,ROUNDS,SCALE",
        help="the pick's iterative rotation search: N angles a round over pi, ROUNDS rounds, each next one SCALE times narrower (default: the recipe's 6,3,4)",
    )
    args = ap.parse_args()
    model, ckpt = load_checkpoint(args.model)
    inference = recipes.get(ckpt.get("recipe")).inference_config(model.cfg)
    if args.repeat_radius is not None:
        inference = dataclasses.replace(inference, repeat_radius_mm=args.repeat_radius)
    if args.pick_search is not None:
        n, rounds, scale = args.pick_search.split(",")
        pick = dataclasses.replace(inference.pick, n=int(n), iterations=int(rounds), scale=float(scale))
        inference = dataclasses.replace(inference, pick=pick)
    print(f"inference: {inference}", flush=True)
    policy = ModelPolicy(model, inference)
    objects, steps = [], []
    for task in args.tasks.split(","):
        o, s = play(policy, task, Path(args.data), args.episodes)
        objects += o
        steps += s
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in (("objects.csv", objects), ("steps.csv", steps)):
        def write(p, rows=rows):
            with open(p, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
        atomic_write(out / name, write)
    text = table(objects, steps)
    atomic_write(out / "table.md", lambda p: p.write_text(text))
    print(text)
    assert not any(math.isnan(o["error_mm"]) for o in objects)


if __name__ == "__main__":
    main()
