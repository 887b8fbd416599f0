"""What the teaching loop needs from a robot (`Robot`), and the simulator's implementation (`SimRobot`).

A step of interactive teaching, as the robot sees it: `observe` the scene, `move_to_pre_pose` above the
proposed pick, let the operator `servo` the gripper to the corrected pose, `grasp`, `move_to_pre_pose`
above the proposed place, `servo` again, `place` (lower) and `release`. A real adapter (a UR10e with a
RealSense camera, say) implements the same methods with its drivers; see the README's "Interactive
teaching" for what each must do. p3 ships no real driver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .. import projection
from .._core import SE2, P3Error, UnknownNameError, Workspace, shape_info
from ..cameras import ravens_default
from ..data import symmetry_order
from ..sim import make_env, simulate_grasp

__all__ = ["Heightmap", "Outcome", "Robot", "SetUp", "SimRobot"]


def _in_library(name: str) -> bool:
    try:
        shape_info(name)
    except UnknownNameError:
        return False
    return True


@dataclass(frozen=True)
class Heightmap:
    """A top-down observation on the workspace grid: `height` (rows, cols) float32 in metres above the
    table, `color` (rows, cols, 3) uint8; rows follow y, columns x (`p3.Workspace`)."""

    height: np.ndarray
    color: np.ndarray


@dataclass(frozen=True)
class SetUp:
    """A scene the operator set up: the objects and targets by shape name and pose (poses may be
    unknown to a real robot: `None`)."""

    objects: tuple[tuple[str, SE2 | None], ...]
    targets: tuple[tuple[str, SE2 | None], ...]
    symmetries: tuple[int, ...] | None = None  # per object; None: the shape library's, 1 for a name it does not know

    @property
    def known(self) -> bool:
        """Whether every object's pose is known and its name in the shape library (the stored sample
        then keeps the scene, as the simulator's episodes do)."""
        return all(pose is not None and _in_library(name) for name, pose in self.objects)

    def description(self) -> dict:
        """The scene as an episode file records it."""

        def rows(items: tuple[tuple[str, SE2 | None], ...]) -> list:
            return [[name, None if pose is None else [float(v) for v in pose.as_array()]] for name, pose in items]

        return {"objects": rows(self.objects), "targets": rows(self.targets)}

    def symmetry(self, object_index: int) -> int:
        """The rotational symmetry order of an object (1: none, 0: continuous): as given, else the
        shape library's, else 1."""
        if self.symmetries is not None:
            return int(self.symmetries[object_index])
        name = self.objects[object_index][0]
        return symmetry_order(name) if _in_library(name) else 1


@dataclass(frozen=True)
class Outcome:
    """What a release tells: whether the set-up is finished (`done`), and where the robot can judge
    it, whether the placed object is where it belongs (`success`; None when unknown) and why not."""

    done: bool
    success: bool | None = None
    failure: str | None = None


@runtime_checkable
class Robot(Protocol):
    """What interactive teaching needs from a robot. Poses are gripper poses in the workspace frame
    (`p3.SE2`: x, y in metres, theta the yaw of the closing direction).

    Optional: a method `held_object_pose() -> SE2 | None`, asked after `grasp` and before `place`:
    where the object the jaws hold lay before the grasp (the object's pose, workspace frame; None
    when unknown). A set-up's poses are its first ones; an attempt
    that moves an object without finishing it leaves them stale, and the labels of a later step on
    that object are centred on where it lies only if the robot says so (`SimRobot` does)."""

    @property
    def workspace(self) -> Workspace:
        """The grid the observations are on."""
        ...

    def set_up(self, seed: int) -> SetUp:
        """Returns once scene number `seed` is set up (a real robot waits for the operator)."""
        ...

    def observe(self) -> Heightmap:
        """The scene now, fused from the cameras onto the workspace grid (`p3.projection.fuse`)."""
        ...

    def move_to_pre_pose(self, pose: SE2) -> None:
        """Moves the open gripper above `pose` (the pre-pick or pre-place pose)."""
        ...

    def servo(self, pose: SE2) -> SE2:
        """Moves the gripper, still above the scene, to the operator's correction `pose`; returns the
        pose it reached (a real robot: the one the operator jogged it to)."""
        ...

    def grasp(self) -> int | None:
        """Descends at the current pose, closes the jaws and lifts; the index of the object held in
        the set-up, or None when the jaws closed on nothing."""
        ...

    def place(self) -> None:
        """Lowers the held object at the current pose."""
        ...

    def release(self) -> Outcome:
        """Opens the jaws and retreats."""
        ...


class SimRobot:
    """The `Robot` of p3's simulator. With `render="cameras"` it observes through three simulated
    RealSense cameras whose colour and depth images are fused by `p3.projection.fuse`, as a real camera
    adapter would; `render="ortho"` observes the exact top-down view (fast, for tests).

    The 2.5D simulator runs a pick-and-place as one physical step, so `release` executes the grasp at
    the pose of `grasp` and the place at the pose of `place`; `grasp` answers beforehand whether the
    jaws will hold the object (`p3.sim.simulate_grasp`)."""

    def __init__(self, task: str, render: str = "cameras", depth_noise: float = 0.0) -> None:
        self.env = make_env(task, render=render, depth_noise=depth_noise)
        self.task = task
        self.render = render
        self.cameras = ravens_default()
        self._pose: SE2 | None = None
        self._pick: SE2 | None = None
        self._place: SE2 | None = None
        self._held: int | None = None
        self._held_from: SE2 | None = None
        self._ready = False
        self.last_step = None  # the simulator's `StepResult` of the last release

    @property
    def workspace(self) -> Workspace:
        return self.env.workspace

    @property
    def scene(self):
        """The simulator's scene now (what the simulated operator corrects against)."""
        return self.env.scene

    @property
    def max_steps(self) -> int:
        return self.env.max_steps

    def set_up(self, seed: int) -> SetUp:
        self.env.reset(seed)
        self._pose = self._pick = self._place = self._held = self._held_from = None
        self._ready = True
        scene = self.env.scene
        return SetUp(tuple(scene.objects), tuple(scene.targets))

    def _require_set_up(self) -> None:
        if not self._ready:
            raise P3Error("SimRobot: call set_up(seed) first")

    def observe(self) -> Heightmap:
        self._require_set_up()
        obs = self.env.observe()
        if self.render == "cameras":
            images = obs.camera_images
            height, color = projection.fuse(self.cameras, [c for c, _ in images], [d for _, d in images], self.workspace)
            return Heightmap(height, color)
        return Heightmap(obs.height, obs.color)

    def move_to_pre_pose(self, pose: SE2) -> None:
        self._require_set_up()
        self._pose = pose

    def servo(self, pose: SE2) -> SE2:
        if self._pose is None:
            raise P3Error("SimRobot: move_to_pre_pose first")
        self._pose = pose
        return pose

    def grasp(self) -> int | None:
        if self._pose is None:
            raise P3Error("SimRobot: move_to_pre_pose first")
        self._pick = self._pose
        scene = self.env.scene
        self._held = self._held_from = None
        for i in scene.pending():
            name, pose = scene.objects[i]
            if simulate_grasp(name, pose, self._pick).held:
                self._held, self._held_from = i, pose
                break
        return self._held

    def held_object_pose(self) -> SE2 | None:
        """Where the object the last grasp holds lay before it (None: the jaws hold nothing)."""
        return self._held_from

    def place(self) -> None:
        if self._pick is None:
            raise P3Error("SimRobot: grasp first")
        self._place = self._pose

    def release(self) -> Outcome:
        if self._pick is None:
            raise P3Error("SimRobot: grasp first")
        if self._held is None or self._place is None:
            # The jaws closed on nothing: opening them changes nothing in the scene.
            self._pose = self._pick = self._place = self._held_from = None
            return Outcome(done=False, success=False, failure="nothing held")
        result = self.env.step(self._pick, self._place)
        self.last_step = result
        self._pose = self._pick = self._place = self._held = self._held_from = None
        # What is left that cannot be grasped (a block resting on a wall) ends the set-up too.
        done = bool(result.done) or not self.env.scene.grasp_segments()
        return Outcome(done=done, success=bool(result.success), failure=result.failure)
