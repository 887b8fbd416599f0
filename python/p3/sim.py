"""The 2.5D task simulator: `make_env(name)` gives an environment with `reset(seed)`, `step(pick,
place)` and `scene`; `simulate_grasp` closes the jaws on one object.

Tasks: `block-insertion-SHAPE` for the seven insertion shapes, `assembling-kits` (training objects) and
`assembling-kits-unseen` (test objects). Seeds: use even seeds for training data and odd seeds for
test data (`split_seed`).
"""

from __future__ import annotations

from ._core import SE2, Env, GraspResult, InvalidParameterError, Observation, StepResult, sim_params, task_names
from ._core import simulate_grasp as _simulate_grasp

__all__ = [
    "SIM_PARAMS",
    "Env",
    "GraspResult",
    "Observation",
    "StepResult",
    "make_env",
    "simulate_grasp",
    "split_seed",
    "task_names",
]

SIM_PARAMS: dict[str, float] = dict(sim_params())


def make_env(name: str, render: str = "cameras", depth_noise: float = 0.0) -> Env:
    """The environment of task `name`. `render="cameras"` ray-casts the three default cameras and fuses
    them like real depth data; `render="ortho"` renders the exact top-down view (faster). An unknown
    task raises `p3.UnknownNameError` listing the known ones."""
    return Env(name, render, float(depth_noise))


def simulate_grasp(shape: str, object_pose: SE2, pick: SE2, **params: float) -> GraspResult:
    """One grasp: the gripper descends open at `pick` over `shape` lying at `object_pose` and closes.
    `.held` says whether it holds, `.object_in_gripper` is the object's pose in the gripper frame.
    Optional `grip_force`, `table_friction`, `pad_friction` override the defaults in `SIM_PARAMS`."""
    return _simulate_grasp(shape, object_pose, pick, **params)


def split_seed(split: str, index: int) -> int:
    """The `index`-th seed of a split: even seeds for "train", odd seeds for "test"."""
    if split not in ("train", "test"):
        raise InvalidParameterError(f'invalid split: expected "train" or "test", got {split!r}')
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise InvalidParameterError(f"invalid index: expected an integer >= 0, got {index!r}")
    return 2 * index + (split == "test")

