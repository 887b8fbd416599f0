"""Where the simulated operator's corrected places put the cube (RESULTS.md, "Interactive teaching"):
each taught set-up of a teaching log replayed in the simulator (exact top-down view) with its corrected
pick and three places: the stored corrected one (with the servoing noise), the operator's rule without
the noise (the nearest valid place for the object held as it lay relative to the pick), and that rule
applied to the nearest valid pick instead (the object held about as the closing jaws leave it:
centred between them, aligned with them; the simulator's grasp does not centre it exactly). Prints the cube's distance from its slot's centre after each.

    python benchmarks/diagnose_operator_places.py results/teaching/ic-qr/log.json results/teaching/fc-qr/log.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from p3 import SE2
from p3.sim import make_env


def offset_mm(env) -> float:
    """Distance of the (one) object from its target after the last step."""
    (_, obj), (_, target) = env.scene.objects[0], env.scene.targets[0]
    return math.hypot(obj.x - target.x, obj.y - target.y) * 1000


def replay(env, seed: int, pick: SE2, place: SE2) -> tuple[float, str]:
    env.reset(seed)
    result = env.step(pick, place)
    return offset_mm(env), "in" if result.success else str(result.failure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="+", help="log.json files of teaching directories (block-insertion-cube)")
    args = parser.parse_args()
    env = make_env("block-insertion-cube", render="ortho")
    print("| model | set-up | stored place (noise) | rule, held as it lay | rule, held as the jaws leave it |")
    print("|---|---|---|---|---|")
    for path in args.logs:
        totals = [0.0, 0.0, 0.0]
        log = json.loads(Path(path).read_text())
        name = Path(path).parent.name
        for demo in log:
            step = demo["steps"][-1]  # the attempt whose sample was stored
            pick, proposed = SE2(*step["pick"]["corrected"]), SE2(*step["place"]["proposed"])
            env.reset(demo["seed"])
            index, valid_pick = env.scene.nearest_pick(pick)
            places = (
                SE2(*step["place"]["corrected"]),
                env.scene.nearest_place(index, pick, proposed),
                env.scene.nearest_place(index, valid_pick, proposed),
            )
            cells = []
            for k, place in enumerate(places):
                mm, outcome = replay(env, demo["seed"], pick, place)
                totals[k] += mm
                cells.append(f"{mm:.2f} mm ({outcome})")
            print(f"| {name} | {demo['demo'] + 1} | " + " | ".join(cells) + " |")
        print(f"| {name} | mean | " + " | ".join(f"{t / len(log):.2f} mm" for t in totals) + " |")


if __name__ == "__main__":
    main()
