"""A robot adapter to start from: a `p3.teach.Robot` that replays a folder of recordings (the layout
of `p3 import`, README: Recordings) instead of moving an arm, and the teaching loop run on it.

Every method below is a call a real driver implements: `workspace` (the calibrated table area),
`set_up` (wait for the operator), `observe` (grab the cameras' images and fuse them), `move_to_pre_pose`,
`servo` (the operator jogs the arm; return where it ended), `grasp`, `place`, `release` (and, optional,
`held_object_pose`). Here the images are the recorded ones and the operator is `ReplayOperator`, who
corrects each proposal to the recorded pose; with a real arm the operator is a person (`p3.teach.web.BrowserOperator`).

    python examples/robot_adapter.py                   # recordings of the simulator, taught and tested
    python examples/robot_adapter.py RECORDINGS OUT    # your recordings; OUT is the teaching directory
    p3 teach --task my-task --out OUT --robot examples/robot_adapter.py:RecordedRobot --robot-arg RECORDINGS \
        --operator examples/robot_adapter.py:ReplayOperator   # the same through p3 teach, with all its options
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

import p3
from p3 import recipes
from p3.data import Demonstrations
from p3.recordings import read_cameras, read_episode, record_simulator
from p3.teach import Correction, Heightmap, Outcome, Proposal, SetUp, TeachConfig, teach


class RecordedRobot:
    """Set-up `k` is the k-th episode folder (cyclically); each step shows its recorded images."""

    def __init__(self, recordings: str | Path) -> None:
        self.root = Path(recordings)
        self._workspace, self._names, self._cameras = read_cameras(self.root)
        self.episodes = sorted(p for p in self.root.iterdir() if p.is_dir() and p.name.startswith("episode_"))
        self.episode: dict | None = None
        self.step = 0
        self.pose: p3.SE2 | None = None

    @property
    def workspace(self) -> p3.Workspace:
        return self._workspace

    def set_up(self, seed: int) -> SetUp:
        # A real robot: wait until the operator says the scene is set up. The objects are unknown.
        folder = self.episodes[(seed // 2) % len(self.episodes)]
        self.episode, self.step = read_episode(folder, self._workspace, self._names, self._cameras), 0
        # One object per step here (the recording says only what each step moved), with its symmetry.
        orders = tuple(int(k) for k in self.episode["symmetry"])
        return SetUp(objects=tuple((f"object {t}", None) for t in range(len(orders))), targets=(("target", None),), symmetries=orders)

    def observe(self) -> Heightmap:
        # A real robot: read each camera's colour and depth image and fuse them (p3.projection.fuse).
        return Heightmap(self.episode["height"][self.step], self.episode["color"][self.step])

    def move_to_pre_pose(self, pose: p3.SE2) -> None:
        self.pose = pose  # a real robot: move above the pose, jaws open

    def servo(self, pose: p3.SE2) -> p3.SE2:
        self.pose = pose  # a real robot: follow the operator's jogging; return the pose reached
        return pose

    def grasp(self) -> int | None:
        return self.step  # a real robot: descend, close, lift; the object held, or None if the jaws closed on nothing

    def place(self) -> None:
        pass  # a real robot: lower the held object at self.pose

    def release(self) -> Outcome:
        self.step += 1  # a real robot: open the jaws and retreat
        return Outcome(done=self.step >= len(self.episode["pick"]))

    def held_object_pose(self) -> p3.SE2 | None:
        # Optional: where the held object lay before the grasp (a real robot: a pose estimate, or
        # None); labels then centre on it. Here the recording's "object" where it has one.
        objects = self.episode.get("object_pose")
        return None if objects is None else p3.SE2(*objects[self.step])

    def recorded(self, kind: str) -> p3.SE2:
        return p3.SE2(*self.episode[kind][self.step])


class ReplayOperator:
    """Corrects every proposal to the recorded pose: the demonstration the recording holds."""

    def __init__(self, robot: RecordedRobot) -> None:
        self.robot = robot

    def correct(self, proposal: Proposal) -> Correction:
        pose = self.robot.recorded(proposal.kind)
        return Correction(pose, accepted=bool(np.allclose(pose.as_array(), proposal.pose.as_array())))


def main(argv: list[str]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        if argv:
            recordings, out = Path(argv[0]), Path(argv[1])
        else:
            recordings, out = record_simulator("block-insertion-cube", (0, 2), Path(tmp) / "recordings"), Path(tmp) / "teach"
        robot = RecordedRobot(recordings)
        recipe = recipes.get("p3")
        steps = 500 if argv else 2  # the paper's 500 per demonstration; 2 here, to run in seconds
        last = teach(
            "recorded", robot, ReplayOperator(robot), out, recipe.model_config("cpu" if argv else "tiny", robot.workspace),
            recipe.train_config(), TeachConfig(demos=len(robot.episodes), steps_per_demo=steps), progress=False, recipe=recipe.name,
        )
        samples = Demonstrations(out / "samples")
        print(f"taught {len(samples)} set-ups from {recordings}: {sum(ep.steps for ep in samples)} samples, checkpoint {last.name}")
        policy = p3.Policy.load(last)
        action = policy.act(samples[0].height[0], samples[0].color[0])
        print(f"its first action: pick {action.pick} (confidence {action.pick_confidence:.3f}), place {action.place}")


if __name__ == "__main__":
    main(sys.argv[1:])
