"""Signed yaw errors of a trained policy on each episode's first attempt: its pick against the nearest valid grasp
(modulo the jaws' half turn), the object's yaw in the jaws after closing against the demonstration's
relation, and the placed object against its slot (modulo the object's symmetry). Validation episodes
only. Tells whether the pick's and the place's errors carry a bias, and how they add.

    python results/pick-yaw-carryover/signed.py MODEL DATA OUT.csv [EPISODES]
"""

import csv
import math
import sys

import numpy as np

import p3
from p3 import recipes
from p3.data import Demonstrations
from p3.evaluation import ModelPolicy
from p3.model import load_checkpoint
from p3.sim import make_env


def wrap(a: float, period: float) -> float:
    """`a` into [-period/2, period/2)."""
    return (a + period / 2) % period - period / 2


def main(model_path: str, data: str, out: str, episodes: int) -> None:
    model, _ = load_checkpoint(model_path)
    policy = ModelPolicy(model, recipes.get("p3-fast").inference_config(model.cfg))
    demos = Demonstrations(data)
    env = make_env(demos.task, render=demos.metadata.get("render", "cameras"))
    rows = []
    for ep in list(demos)[:episodes]:
        obs = env.reset(ep.seed)
        scene = env.scene
        pick = policy.pick(obs, scene)
        i, ideal = scene.nearest_pick(pick)
        if len(scene.objects) != 1 or len(scene.targets) != 1:
            raise SystemExit(f"{demos.task}: one object and one slot expected (the insertion tasks)")
        _, target = scene.targets[0]
        order = p3.shapes.get(scene.objects[0][0]).symmetry_order
        if not order:
            raise SystemExit(f"{demos.task}: an object of continuous symmetry has no yaw error")
        place = policy.place(obs, scene, pick)
        # The place the oracle would make for this pick: what the transport should have found.
        true_place = scene.nearest_place(i, pick, place)
        result = env.step(pick, place)
        final = result.object_pose if result.grasped else None  # not grasped: the object never moved
        period = 2 * math.pi / order
        rows.append({
            "seed": ep.seed,
            "pick_deg": math.degrees(wrap(pick.theta - ideal.theta, math.pi)),
            # the oracle's nearest place already ranges over the object's symmetric turns: a full turn here
            "place_vs_oracle_deg": math.degrees(wrap(place.theta - true_place.theta, 2 * math.pi)),
            "final_deg": math.degrees(wrap(final.theta - target.theta, period)) if final is not None else float("nan"),
            "success": bool(result.success),
        })
        print(rows[-1], flush=True)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    a = np.array([[r["pick_deg"], r["place_vs_oracle_deg"], r["final_deg"]] for r in rows])
    a = a[np.isfinite(a).all(1)]
    print("mean (bias) pick / place-vs-oracle / final:", np.round(np.nanmean(a, 0), 2), " sd:", np.round(np.nanstd(a, 0, ddof=1), 2))
    print("corr(final, pick) %.2f  corr(final, place-vs-oracle) %.2f" % (np.corrcoef(a[:, 2], a[:, 0])[0, 1], np.corrcoef(a[:, 2], a[:, 1])[0, 1]))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 40)
