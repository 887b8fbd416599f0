"""Import of a robot's RGB-D recordings (`p3 import`): calibrated cameras' images of every step, fused
onto the declared workspace, with the recorded picks and places, written as a p3 demonstration
directory that `p3 train`, `p3 eval` and `p3 show` read.

    RECORDINGS/
      cameras.json    {"workspace": {"bounds": [[x0, x1], [y0, y1], [z0, z1]], "pixel_size": 0.003125},
                       "cameras": [{"name": "front", "intrinsics": 3x3, "camera_to_world": 4x4 (optical
                                    frame: x right, y down, z forward), "image_size": [height, width]}, ...]}
      episode_000/
        actions.json  [{"pick": [x, y, theta], "place": [x, y, theta], "symmetry": 4, "object": [x, y, theta]}, ...]
                      one per step; "symmetry" and "object" (the moved object's pose before the step) optional
        step_000/     color_<name>.png (8-bit RGB), depth_<name>.npy (float32, metres along the optical
                      axis, 0 or NaN where invalid): the observation before the step
        ...           (one more step folder, the observation after the last step, is optional)

Poses are gripper poses in the world frame (metres, radians); `symmetry` (the rotational symmetry
order of the object moved, default 1) and `object` (its pose before the step, whose position is the
centre its symmetric places turn about; default: the pick's) are optional, and other keys are ignored. Every file is checked
before an episode is written; a bad one raises a `RecordingError` naming the file and the problem,
and nothing half is written (each episode file appears whole or not at all). Importing again resumes:
episodes already written are kept.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from ._core import Camera, P3Error, Workspace
from .data import demonstration_metadata, write_episode
from .files import atomic_write
from .grid import off_workspace
from .progress import bar
from .projection import fuse

__all__ = ["RecordingError", "import_recordings", "read_cameras", "read_episode", "record_simulator"]

EPISODE_DIR = re.compile(r"^episode_(\d+)$")
STEP_DIR = re.compile(r"^step_(\d+)$")
MIN_COVERAGE = 0.1  # a fused heightmap where fewer cells than this saw any point: the cameras miss the workspace


class RecordingError(P3Error, ValueError):
    """A recording that cannot be imported: a missing or unreadable file, a wrong size, a bad value."""


def _json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordingError(f"{path}: unreadable JSON ({e})") from None


def _matrix(value: object, shape: tuple[int, int], what: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RecordingError(f"{what}: expected a {shape[0]}x{shape[1]} matrix of numbers, got {value!r}") from None
    if m.shape != shape or not np.isfinite(m).all():
        raise RecordingError(f"{what}: expected a finite {shape[0]}x{shape[1]} matrix, got shape {m.shape}")
    return m


def read_cameras(root: str | os.PathLike) -> tuple[Workspace, list[str], list[Camera]]:
    """The workspace and the named cameras of `root/cameras.json`."""
    path = Path(root) / "cameras.json"
    raw = _json(path)
    if not isinstance(raw, dict) or not isinstance(raw.get("workspace"), dict) or not isinstance(raw.get("cameras"), list) or not raw["cameras"]:
        raise RecordingError(f"{path}: expected {{'workspace': {{'bounds', 'pixel_size'}}, 'cameras': [...]}} with at least one camera")
    try:
        workspace = Workspace(raw["workspace"]["bounds"], raw["workspace"]["pixel_size"])
    except (KeyError, TypeError, P3Error) as e:
        raise RecordingError(f"{path}: bad workspace {raw['workspace']!r} ({e})") from None
    names, cameras = [], []
    for i, cam in enumerate(raw["cameras"]):
        what = f"{path}: cameras[{i}]"
        if not isinstance(cam, dict) or not isinstance(cam.get("name"), str) or not re.fullmatch(r"[A-Za-z0-9_-]+", cam["name"]):
            raise RecordingError(f"{what}: expected a 'name' of letters, digits, '_' or '-'")
        if cam["name"] in names:
            raise RecordingError(f"{what}: the name {cam['name']!r} is taken by another camera")
        size = cam.get("image_size")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
            raise RecordingError(f"{what}: expected 'image_size' [height, width] in pixels, got {size!r}")
        try:
            cameras.append(Camera(_matrix(cam.get("intrinsics"), (3, 3), f"{what} intrinsics"), _matrix(cam.get("camera_to_world"), (4, 4), f"{what} camera_to_world"), tuple(size)))
        except P3Error as e:
            raise RecordingError(f"{what}: {e}") from None
        names.append(cam["name"])
    return workspace, names, cameras


def _color(path: Path, size: tuple[int, int]) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.mode != "RGB":
                raise RecordingError(f"{path}: expected an 8-bit RGB PNG, got mode {im.mode}")
            color = np.asarray(im)
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing (every camera of cameras.json needs a colour image at every step)") from None
    except (OSError, UnidentifiedImageError) as e:
        raise RecordingError(f"{path}: unreadable image ({e})") from None
    if color.shape[:2] != size:
        raise RecordingError(f"{path}: image of {color.shape[0]}x{color.shape[1]} pixels, cameras.json declares {size[0]}x{size[1]}")
    return color


def _depth(path: Path, size: tuple[int, int]) -> np.ndarray:
    try:
        depth = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing (every camera of cameras.json needs a depth image at every step)") from None
    except (OSError, ValueError) as e:
        raise RecordingError(f"{path}: unreadable .npy ({e})") from None
    if depth.dtype != np.float32 or depth.shape != size:
        raise RecordingError(f"{path}: expected float32 depth of shape {size}, got {depth.dtype} {depth.shape}")
    valid = ~np.isnan(depth) & (depth != 0)
    bad = valid & ~(np.isfinite(depth) & (depth > 0))
    if bad.any():
        raise RecordingError(f"{path}: {int(bad.sum())} depths are neither valid (finite, > 0) nor marked invalid (0 or NaN)")
    return np.where(valid, depth, 0).astype(np.float32)


def _actions(path: Path, workspace: Workspace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    raw = _json(path)
    if not isinstance(raw, list) or not raw:
        raise RecordingError(f"{path}: expected a non-empty list of {{'pick': [x, y, theta], 'place': [x, y, theta]}}")
    poses = {"pick": [], "place": [], "object": []}
    symmetry = []
    for t, action in enumerate(raw):
        if not isinstance(action, dict):
            raise RecordingError(f"{path}: step {t}: expected an object with 'pick' and 'place'")
        for key in ("pick", "place", "object"):
            if key == "object" and "object" not in action:
                continue
            pose = action.get(key)
            try:
                p = np.asarray(pose, dtype=np.float64)
            except (TypeError, ValueError):
                p = np.array([])
            if p.shape != (3,) or not np.isfinite(p).all():
                raise RecordingError(f"{path}: step {t}: '{key}' must be [x, y, theta] of finite numbers, got {pose!r}")
            problem = off_workspace(p[0], p[1], workspace)
            if problem:
                raise RecordingError(f"{path}: step {t}: the {key} {problem}")
            poses[key].append(p)
        order = action.get("symmetry", 1)
        if isinstance(order, bool) or not isinstance(order, int) or order < 0:
            raise RecordingError(f"{path}: step {t}: 'symmetry' must be an integer >= 0 (1: none, 0: continuous), got {order!r}")
        symmetry.append(order)
    objects = None
    if poses["object"]:
        if len(poses["object"]) != len(raw):
            raise RecordingError(f"{path}: 'object' is given for {len(poses['object'])} of {len(raw)} steps: give it for every step or none")
        objects = np.array(poses["object"])
    return np.array(poses["pick"]), np.array(poses["place"]), np.array(symmetry, dtype=np.int64), objects


def read_episode(folder: Path, workspace: Workspace, names: list[str], cameras: list[Camera]) -> dict:
    """One episode folder, checked and fused: the arrays of its episode file."""
    picks, places, symmetry, objects = _actions(folder / "actions.json", workspace)
    steps = sorted((int(m.group(1)), p) for p in folder.iterdir() if p.is_dir() and (m := STEP_DIR.match(p.name)))
    if [i for i, _ in steps] != list(range(len(steps))):
        raise RecordingError(f"{folder}: step folders must be step_000, step_001, ... without gaps, got {[p.name for _, p in steps]}")
    t = len(picks)
    if len(steps) not in (t, t + 1):
        raise RecordingError(f"{folder}: {len(steps)} step folders for {t} actions (one per action, and optionally one after the last)")
    heights, colors = [], []
    for _, step in steps:
        images = [_color(step / f"color_{n}.png", c.image_size) for n, c in zip(names, cameras)]
        depths = [_depth(step / f"depth_{n}.npy", c.image_size) for n, c in zip(names, cameras)]
        height, color = fuse(cameras, images, depths, workspace)
        # Which cells received any point: fused again with white images (a black table is seen too).
        _, seen = fuse(cameras, [np.full_like(c, 255) for c in images], depths, workspace)
        coverage = float((seen[..., 0] > 0).mean())
        if coverage < MIN_COVERAGE:
            raise RecordingError(
                f"{step}: the cameras saw only {100 * coverage:.1f}% of the workspace's cells; check camera_to_world (the optical "
                "frame: x right, y down, z forward) and the workspace bounds"
            )
        heights.append(height)
        colors.append(color)
    if len(steps) == t:  # no observation after the last step: it repeats the last one (training never reads it)
        heights.append(heights[-1])
        colors.append(colors[-1])
    arrays = {"height": np.stack(heights), "color": np.stack(colors), "pick": picks, "place": places, "symmetry": symmetry}
    if objects is not None:
        arrays["object_pose"] = objects
    return arrays


def import_recordings(root: str | os.PathLike, out: str | os.PathLike, task: str = "recorded", progress: bool = True) -> Path:
    """Imports every episode folder of `root` into the demonstration directory `out` (see the module
    docstring); resumes where an earlier import stopped. Returns `out`."""
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such recordings directory")
    workspace, names, cameras = read_cameras(root)
    episodes = sorted((int(m.group(1)), p) for p in root.iterdir() if p.is_dir() and (m := EPISODE_DIR.match(p.name)))
    if not episodes:
        raise RecordingError(f"{root}: no episode folders (episode_000, episode_001, ...)")
    calibration = [{"name": n, "intrinsics": c.intrinsics.tolist(), "camera_to_world": c.pose.tolist(), "image_size": list(c.image_size)} for n, c in zip(names, cameras)]
    meta = json.loads(json.dumps(demonstration_metadata(task, "recorded", workspace, source=f"p3 import {root.resolve()}", cameras=calibration)))
    meta_path = out / "metadata.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        for key in ("task", "workspace", "cameras"):
            if old.get(key) != meta[key]:
                raise RecordingError(f"{meta_path}: holds another {key} ({old.get(key)!r}) than these recordings: import into another directory")
    todo = [(k, folder) for k, folder in episodes if not (out / f"episode_{k:06d}.npz").exists()]
    with bar(len(episodes), "import", "episode", progress, initial=len(episodes) - len(todo)) as shown:
        for k, folder in todo:
            arrays = read_episode(folder, workspace, names, cameras)
            if not meta_path.exists():  # written with the first good episode: a failed start leaves nothing
                out.mkdir(parents=True, exist_ok=True)
                atomic_write(meta_path, lambda p: p.write_text(json.dumps(meta, indent=2)))
            write_episode(out / f"episode_{k:06d}.npz", arrays)
            shown.update(1)
    return out


def record_simulator(task: str, seeds, root: str | os.PathLike, bounds=None, final: bool = True, symmetry: bool = True) -> Path:
    """Recordings of the simulator's oracle episodes in the layout above, as a robot with p3's three
    default cameras would write them (no scene, no object names): for trying `p3 import` and robot
    adapters without a robot. `bounds` declares another workspace (the poses must lie inside it);
    `final=False` leaves out the observation after the last step; `symmetry` records the orders."""
    from PIL import Image

    from ._core import Oracle, shape_info
    from .cameras import ravens_default
    from .sim import make_env

    env = make_env(task, render="cameras")
    names = ("front", "left", "right")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    ws = {"bounds": bounds or [list(b) for b in env.workspace.bounds], "pixel_size": env.workspace.pixel_size}
    spec = [{"name": n, "intrinsics": c.intrinsics.tolist(), "camera_to_world": c.pose.tolist(), "image_size": list(c.image_size)} for n, c in zip(names, ravens_default())]
    atomic_write(root / "cameras.json", lambda p: p.write_text(json.dumps({"workspace": ws, "cameras": spec}, indent=1)))
    for k, seed in enumerate(seeds):
        folder = root / f"episode_{k:03d}"
        folder.mkdir(exist_ok=True)
        obs, actions, observations = env.reset(seed), [], []
        for t in range(env.max_steps):
            observations.append(obs)
            oracle = Oracle(env.scene, seed=seed * 1000 + t)
            i, pick = oracle.sample_pick()
            place = oracle.sample_place(i, pick)
            action = {"pick": pick.as_array().tolist(), "place": place.as_array().tolist()}
            if symmetry:
                action["symmetry"] = shape_info(env.scene.objects[i][0]).symmetry_order or 0
            actions.append(action)
            result = env.step(pick, place)
            obs = result.observation
            if result.done:
                break
        if final:
            observations.append(obs)
        atomic_write(folder / "actions.json", lambda p: p.write_text(json.dumps(actions)))
        for t, o in enumerate(observations):
            step = folder / f"step_{t:03d}"
            step.mkdir(exist_ok=True)
            for name, (color, depth) in zip(names, o.camera_images):
                Image.fromarray(color).save(step / f"color_{name}.png")
                np.save(step / f"depth_{name}.npy", depth)
    return root
