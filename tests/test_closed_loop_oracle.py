"""A perfect policy closes the loop: the oracle's picks and places, run through `evaluate_policy` (the
closed loop `evaluate` runs for a model), put every object into its slot with no error the metrics
can see. This pins the frames the loop, the simulator and the metrics share: the same oracle reporting
its poses in another frame (x and y swapped, y mirrored, or the yaw's sign flipped) fails. About a
second in all."""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import pytest

from p3 import SE2, Oracle
from p3.data import Demonstrations, generate
from p3.evaluation import evaluate_policy, format_table

EPISODES = 10


class OraclePolicy:
    """The oracle as a policy: its pick for the scene, and for a given pick the place of the object
    that pick holds (the scene's nearest). `frame` maps a world pose to the pose the policy reports,
    and the pick the loop hands back into the policy's own frame (each frame here is its own inverse)."""

    def __init__(self, frame: Callable[[SE2], SE2] = lambda pose: pose, seed: int = 0) -> None:
        self.frame, self.seed = frame, seed

    def check_workspace(self, workspace, what) -> None:
        pass  # it reads the scene, on any workspace

    def pick(self, obs, scene) -> SE2:
        _, pick = Oracle(scene, self.seed).sample_pick()
        return self.frame(pick)

    def place(self, obs, scene, pick: SE2) -> SE2:
        pick = self.frame(pick)
        i, _ = scene.nearest_pick(pick)
        return self.frame(Oracle(scene, self.seed).sample_place(i, pick))


FRAMES = {
    "x and y swapped": lambda p: SE2(p.y, p.x, p.theta),
    "y mirrored": lambda p: SE2(p.x, -p.y, -p.theta),  # image rows taken for y growing the other way
    "yaw flipped": lambda p: SE2(p.x, p.y, -p.theta),
}


@pytest.fixture(scope="module", params=["block-insertion-cube", "block-insertion-l"])
def test_set(request, tmp_path_factory) -> Demonstrations:
    return Demonstrations(generate(request.param, EPISODES, "test", tmp_path_factory.mktemp(request.param), render="ortho", progress=False))


def test_the_oracle_policy_succeeds_in_every_episode_without_error(test_set):
    result = evaluate_policy(OraclePolicy(), test_set, progress=False)
    s = result["summary"]
    assert result["task"] == test_set.task and s["episodes"] == EPISODES
    assert s["success_rate"] >= 0.95, [e for e in result["episodes"] if not e["success"]]
    # The oracle's pick is on a grasp segment and its place is a target pose: nothing to measure.
    for key in ("attention_mm", "attention_deg", "transport_mm", "transport_deg"):
        assert s[key] < 1e-6, (key, s[key])
    # Executed, the object ends where it should, within what the simulated grasp moves it (measured:
    # 0.001 mm and 0.001 degrees).
    assert s["execution_mm"] < 0.05 and s["execution_deg"] < 0.05, s
    assert all(math.isfinite(r["execution_mm"]) for r in result["steps"])


@pytest.mark.parametrize("frame", FRAMES)
def test_the_oracle_in_another_frame_fails(test_set, frame):
    result = evaluate_policy(OraclePolicy(FRAMES[frame]), test_set, progress=False)
    assert result["summary"]["success_rate"] <= 0.1, result["summary"]  # measured: 0


class OracleForFirst:
    """The oracle until `n` objects of the scene are placed, then picks outside the workspace (a failed
    attempt that moves nothing)."""

    def __init__(self, n: int) -> None:
        self.n, self.oracle = n, OraclePolicy()

    def check_workspace(self, workspace, what) -> None:
        pass

    def pick(self, obs, scene) -> SE2:
        placed = len(scene.objects) - len(scene.pending())
        return self.oracle.pick(obs, scene) if placed < self.n else SE2(-10.0, -10.0, 0.0)

    def place(self, obs, scene, pick: SE2) -> SE2:
        return self.oracle.place(obs, scene, pick) if pick.x > -5 else pick


class TwoThenOneOff(OracleForFirst):
    """Two objects placed flat, then a third once, 4 mm off: within ravens' 1 cm, not flat in its slot."""

    def __init__(self) -> None:
        super().__init__(2)

    def pick(self, obs, scene) -> SE2:
        placed = len(scene.objects) - len(scene.pending())
        self.tries = 0 if placed == 0 else self.tries + (placed >= 2)
        return self.oracle.pick(obs, scene) if self.tries <= 1 else SE2(-10.0, -10.0, 0.0)

    def place(self, obs, scene, pick: SE2) -> SE2:
        if pick.x < -5:
            return pick
        place = self.oracle.place(obs, scene, pick)
        return SE2(place.x + 0.004, place.y, place.theta) if self.tries == 1 else place


def test_an_episode_records_the_fraction_of_objects_flat_in_their_slots(tmp_path):
    from p3.benchmark import episodes_csv, table_markdown
    from p3.evaluation import summarize

    kits = Demonstrations(generate("assembling-kits", 3, "test", tmp_path / "kits", render="ortho", progress=False))
    whole = evaluate_policy(OraclePolicy(), kits, progress=False)
    assert all(e["success"] and e["placed"] == 1.0 for e in whole["episodes"])
    off = evaluate_policy(TwoThenOneOff(), kits, progress=False)
    assert [(e["placed"], e["loose"]) for e in off["episodes"]] == [(0.4, 0.6)] * 3  # strict object by object, not the loose fraction
    two = evaluate_policy(OracleForFirst(2), kits, progress=False)
    assert [e["placed"] for e in two["episodes"]] == [0.4] * 3 and not any(e["success"] for e in two["episodes"])
    assert two["summary"]["objects_placed_rate"] == pytest.approx(0.4) and two["summary"]["success_rate"] == 0
    assert format_table({"two": two}).endswith("| 0% | 40% | 40% |")  # strict, loose, objects flat
    # The benchmark table gives the kits' strict cell the fraction beside it, where every episode has it.
    row = {"unit": "u", "task": "assembling-kits", "demos": 10, "recipe": "p3-fast", "seed": 0, "success": 0.0, "loose_success": 0.5,
           "execution_mm": 1.0, "execution_deg": 1.0, "steps": 1, "train_seconds": 60.0, "test_episodes": 3, "episodes": json.dumps(two["episodes"])}
    assert "| 0% (n = 1), 40% of objects / 50% (n = 1) |" in table_markdown([row])
    older = [{k: v for k, v in e.items() if k != "placed"} for e in two["episodes"]]
    assert "| 0% (n = 1) / 50% (n = 1) |" in table_markdown([{**row, "episodes": json.dumps(older)}])
    # A unit resumed across p3 versions has it for some episodes only: then nowhere.
    mixed = [two["episodes"][0], *older[1:]]
    assert "| 0% (n = 1) / 50% (n = 1) |" in table_markdown([{**row, "episodes": json.dumps(mixed)}])
    assert math.isnan(summarize([], mixed)["objects_placed_rate"])
    assert all(line.endswith(",") for line in episodes_csv([{**row, "episodes": json.dumps(older)}]).splitlines()[1:])  # empty, not 0
