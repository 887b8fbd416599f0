"""The interactive teaching loop of the paper's Section V-B: the model proposes a pick, the operator
corrects it at the pre-pick pose, the robot grasps; the model proposes a place for the corrected pick,
the operator corrects it at the pre-place pose, the robot places and releases; the observation and the
corrected poses become a training sample, and the model trains `steps_per_demo` more steps in a
background process while the next set-up is prepared.

A teaching directory holds:

    teach.json      the settings (a resumed session must match them)
    samples/        the corrected demonstrations, in the format of `p3 demos` (`p3 train`/`p3 eval` read it)
    model/          the background training's checkpoints (`step-NNNNNN.pt` after each demonstration)
    log.json        every proposal and correction, per demonstration and step
    session.json    the wall time spent teaching and training so far, and whether the session is finished
    training.json   the background training's progress (what the browser page shows)
    test-N/, eval.json, eval.csv   the evaluation (`evaluate_teaching`)

Everything is written atomically; a stopped session resumes after its last finished demonstration.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .._core import SE2, ShapeError
from .._validate import int_at_least
from ..config import InferenceConfig, ModelConfig, TrainConfig
from ..data import demonstration_metadata, write_episode
from ..grid import off_workspace
from ..inference import infer_pick, infer_place
from ..model import prepare_observations
from ..sim import split_seed
from .background import BackgroundTrainer, _Weights
from .operators import Operator, Proposal, correction_size
from .robot import Robot
from ..training import latest_checkpoint
from .session import LOG_FILE, SESSION_FILE, TeachError, _check_settings, _read_json, _write_json, read_log

__all__ = ["TeachConfig", "teach"]


@dataclass(frozen=True)
class TeachConfig:
    """`demos` set-ups to teach, `steps_per_demo` weight updates after each. With `wait`, a proposal
    waits until the model has trained on every earlier sample (as when setting up the next task takes
    longer than the training, the paper's protocol); without it, proposals come at once from the newest
    weights on disk while the training goes on."""

    demos: int = 10
    steps_per_demo: int = 500
    wait: bool = True

    def __post_init__(self) -> None:
        int_at_least(self.demos, "demos", 1)
        int_at_least(self.steps_per_demo, "steps_per_demo", 1)



def _pose_list(pose: SE2) -> list[float]:
    return [float(v) for v in pose.as_array()]



def teach(
    task: str,
    robot: Robot,
    operator: Operator,
    out: str | os.PathLike,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    config: TeachConfig = TeachConfig(),
    inference: InferenceConfig | None = None,
    device: str | None = None,
    precision: str = "auto",
    max_steps: int | None = None,
    progress: bool = True,
    recipe: str | None = None,
) -> Path:
    """Teaches `config.demos` demonstrations of `task` on `robot` with `operator`'s corrections and
    trains `config.steps_per_demo` steps after each (so `train_cfg.steps` is not used); resumes a
    stopped session in `out`. Set-up `k` is scene seed `split_seed("train", k)`. A step whose grasp
    holds nothing is logged but not stored, and the step is proposed again (at most `max_steps`
    attempts per set-up; default: the robot's `max_steps`, else 10). `inference` proposes (default: the
    default recipe's); it and `recipe` (the settings' name) are recorded in the checkpoints. Returns the last checkpoint."""
    from .. import recipes

    inference = recipes.get().inference if inference is None else inference
    model_cfg.check_workspace(robot.workspace, "the robot")  # before anything is proposed or stored
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    max_steps = max_steps if max_steps is not None else int(getattr(robot, "max_steps", 10))
    int_at_least(max_steps, "max_steps", 1)
    settings = {
        "task": task,
        "model": model_cfg.to_dict(),
        "train": {k: v for k, v in train_cfg.to_dict().items() if k not in ("steps", "snapshots")},
        "steps_per_demo": config.steps_per_demo,
        "demos": config.demos,
        "inference": inference.to_dict(),
    }
    settings = json.loads(json.dumps(settings))  # as a reader sees it (tuples become lists)
    _check_settings(out, settings)
    samples = out / "samples"
    samples.mkdir(exist_ok=True)
    if not (samples / "metadata.json").exists():
        _write_json(samples / "metadata.json", demonstration_metadata(task, getattr(robot, "render", "cameras"), robot.workspace, source="p3 teach"))
    log = read_log(out)
    infer_device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    trainer = BackgroundTrainer(out, model_cfg, train_cfg, device, precision, recipe, inference)
    weights = _Weights(out / "model", model_cfg, train_cfg, infer_device)
    stored = sum(1 for d in log if d["stored"])

    def train_after(k: int) -> None:
        if stored:
            trainer.request(config.steps_per_demo * k)

    session_path = out / SESSION_FILE
    before = _read_json(session_path, "session record") if session_path.exists() else {}
    wall0 = float(before.get("wall_s", 0.0)) if isinstance(before, dict) else 0.0
    started = time.perf_counter()

    finished = False

    def record() -> None:
        _write_json(session_path, {"wall_s": wall0 + time.perf_counter() - started, "finished": finished})

    try:
        train_after(len(log))  # a resumed session: finish the training its last demonstration asked for
        for k in range(len(log), config.demos):
            if config.wait:
                trainer.wait(progress, tick=record)
                if progress and stored:
                    sys.stderr.write("\n")
            seed = split_seed("train", k)
            set_up = robot.set_up(seed)
            heights, colors, picks, places, objects, object_poses, symmetry, steps = [], [], [], [], [], [], [], []
            t0 = time.perf_counter()
            for attempt in range(max_steps):
                trainer.poll()
                view = robot.observe()
                entry = _teach_step(robot, operator, weights, view, inference, model_cfg.downsample, infer_device, k, len(picks), set_up)
                entry["attempt"] = attempt
                steps.append(entry)
                if entry["stored"]:
                    heights.append(view.height)
                    colors.append(view.color)
                    picks.append(entry["pick"]["corrected"])
                    places.append(entry["place"]["corrected"])
                    objects.append(entry["held"])
                    object_poses.append(entry["held_from"])
                    symmetry.append(set_up.symmetry(entry["held"]))
                if progress:
                    _report(k, config.demos, entry)
                if entry["done"]:
                    break
            if picks:
                final = robot.observe()
                heights.append(final.height)
                colors.append(final.color)
                arrays = {
                    "height": np.stack(heights).astype(np.float32),
                    "color": np.stack(colors).astype(np.uint8),
                    "pick": np.array(picks),
                    "place": np.array(places),
                    "symmetry": np.array(symmetry, dtype=np.int64),
                    "seed": np.array(seed, dtype=np.int64),
                }
                if set_up.known:  # a real robot's set-up may not know its objects: the sample is then a recording
                    arrays["object_index"] = np.array(objects, dtype=np.int64)
                    arrays["scene"] = np.array(json.dumps(set_up.description()))
                known = sum(pose is not None for pose in object_poses)
                if known == len(object_poses):  # where each step's object lay, not the set-up's first poses
                    arrays["object_pose"] = np.array(object_poses, dtype=np.float64)
                elif known and progress:  # an episode's poses are all or none (the log keeps them)
                    sys.stderr.write(f"demonstration {k + 1}: the robot gave the held object's pose for {known} of {len(object_poses)} steps; none stored\n")
                write_episode(samples / f"episode_{seed:06d}.npz", arrays)
                stored += 1
            log.append({"demo": k, "seed": seed, "stored": len(picks), "seconds": time.perf_counter() - t0, "steps": steps})
            _write_json(out / LOG_FILE, log)
            record()
            train_after(k + 1)
        trainer.wait(progress, tick=record)
        if progress:
            sys.stderr.write("\n")
        finished = True
    finally:
        # Also when stopped (Ctrl-C, an error): the time spent since the last record counts, since
        # the training it paid for is kept (its last 25 steps' state) and resumed from.
        record()
        trainer.stop()
    last = latest_checkpoint(out / "model")
    if last is None:
        raise TeachError(f"{out}: no demonstration was stored (every grasp held nothing), so nothing was trained")
    return last


def _teach_step(robot: Robot, operator: Operator, weights: _Weights, view, inference: InferenceConfig, downsample: int, device: str, demo: int, step: int, set_up) -> dict:
    """One pick-and-place of the protocol on the newest weights; its log entry. When the grasp holds
    nothing, no place is proposed and the step is not stored."""
    model = weights.newest()
    rows, cols = model.cfg.data_workspace.shape
    if np.shape(view.height) != (rows, cols) or np.shape(view.color) != (rows, cols, 3):
        raise ShapeError(
            f"robot.observe(): a heightmap of {np.shape(view.height)} and colours of {np.shape(view.color)}, the workspace grid is {rows} x {cols} "
            "(fuse onto the robot's workspace: p3.projection.fuse(cameras, colors, depths, robot.workspace))"
        )
    x = prepare_observations(view.height, view.color, downsample).to(device)
    proposed_pick, _ = infer_pick(model, x, inference)
    robot.move_to_pre_pose(proposed_pick)
    pick_fix = operator.correct(Proposal("pick", proposed_pick, view, demo, step))
    pick = robot.servo(pick_fix.pose)
    held = robot.grasp()
    held_from = _held_object_pose(robot) if held is not None else None  # before the place moves it
    entry = {
        "weights_step": weights.step, "pick": _correction_entry(proposed_pick, pick, pick_fix.accepted, 2), "place": None, "held": held,
        "held_from": None if held_from is None else _pose_list(held_from), "stored": held is not None,
    }
    if held is not None:
        proposed_place, _ = infer_place(model, x, pick, inference)
        robot.move_to_pre_pose(proposed_place)
        place_fix = operator.correct(Proposal("place", proposed_place, view, demo, step, pick=pick))
        place = robot.servo(place_fix.pose)
        robot.place()
        entry["place"] = _correction_entry(proposed_place, place, place_fix.accepted, 1)  # as the transport error compares
    outcome = robot.release()
    entry.update(success=outcome.success, failure=outcome.failure, done=outcome.done)
    return entry


def _held_object_pose(robot: Robot) -> SE2 | None:
    """The robot's optional `held_object_pose()`, checked: a pose on its workspace, or None."""
    method = getattr(robot, "held_object_pose", None)
    if method is None:
        return None
    if not callable(method):
        raise TeachError(f"robot.held_object_pose must be a method, got a {type(method).__name__} (a property?)")
    pose = method()
    if pose is None:
        return None
    if not isinstance(pose, SE2):
        raise TeachError(f"robot.held_object_pose(): expected a p3.SE2 or None, got {type(pose).__name__}")
    problem = off_workspace(pose.x, pose.y, robot.workspace)
    if problem:
        raise TeachError(f"robot.held_object_pose(): {problem} (metres, the workspace frame)")
    return pose


def _correction_entry(proposed: SE2, corrected: SE2, accepted: bool, order: int) -> dict:
    mm, deg = correction_size(proposed, corrected, order)
    return {"proposed": _pose_list(proposed), "corrected": _pose_list(corrected), "accepted": accepted, "mm": mm, "deg": deg}


def _report(k: int, n: int, entry: dict) -> None:
    def part(name: str) -> str:
        e = entry[name]
        return f"{name} accepted" if e["accepted"] else f"{name} corrected by {e['mm']:.1f} mm / {e['deg']:.1f} deg"

    if entry["held"] is None:
        rest = ", the grasp held nothing (not stored)"
    else:
        rest = f", {part('place')}" + {True: ", success", False: f", {entry['failure'] or 'no success'}", None: ""}[entry["success"]]
    sys.stderr.write(f"demonstration {k + 1}/{n} (weights of step {entry['weights_step']}): {part('pick')}{rest}\n")


