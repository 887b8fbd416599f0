"""Demonstrations on disk: one compressed `.npz` file per episode and a small `metadata.json`.

An episode file holds the observation before every step and after the last one (`height` (T+1, H, W)
float32, `color` (T+1, H, W, 3) uint8) and the `pick` and `place` poses (T, 3); optionally the
rotational symmetry order of the object moved at each step (`symmetry` (T,); 1 where not given), and,
for episodes from the simulator, the index of that object, the scene description (object and target
names and poses) and the seed. Recordings of a real robot (`p3 import`) have no scene: everything that
trains, checks or evaluates a model works from the observations and poses alone.
Files are written atomically (a temporary file, then a rename), so a half-written episode is never
read; generation resumes where it stopped.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from ._core import SE2, Gripper, Oracle, P3Error, Workspace, shape_info
from ._validate import int_at_least
from .files import atomic_write
from .processes import spawn_pool, usable_cores
from .progress import bar
from .sim import make_env, split_seed

__all__ = ["DataError", "Demonstrations", "Episode", "StepDataset", "demonstration_metadata", "generate", "observation_tensor", "write_episode"]

FORMAT = "p3-demonstrations"
FORMAT_VERSION = 1
EPISODE_PATTERN = re.compile(r"^episode_(\d{6})\.npz$")
_EPISODE_KEYS = {"height", "color", "pick", "place"}  # required; "symmetry", "object_index", "seed" and "scene" may be absent


class DataError(P3Error):
    """A demonstration directory or file is missing, corrupt, foreign or inconsistent."""


@dataclass(frozen=True)
class Episode:
    """One demonstration. Poses are `(x, y, theta)` rows in metres and radians."""

    path: Path
    seed: int | None  # None: not from the simulator
    height: np.ndarray  # (T+1, H, W) float32
    color: np.ndarray  # (T+1, H, W, 3) uint8
    pick: np.ndarray  # (T, 3)
    place: np.ndarray  # (T, 3)
    object_index: np.ndarray | None  # (T,); None where the objects are not known
    scene: dict | None  # the simulator's scene description; None for recordings
    symmetry: np.ndarray  # (T,) rotational symmetry order of the object moved at each step; 0: continuous
    object_pose: np.ndarray | None = None  # (T, 3) the moved object's pose before each step, where recorded

    @property
    def steps(self) -> int:
        return len(self.pick)


def demonstration_metadata(task: str, render: str, workspace, **extra: object) -> dict:
    """The `metadata.json` of a demonstration directory (`extra`: further keys, e.g. its source)."""
    ws = workspace
    g = Gripper()
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "task": task,
        "render": render,
        "workspace": {"bounds": ws.bounds, "pixel_size": ws.pixel_size},
        "gripper": {k: getattr(g, k) for k in ("max_opening", "pad_width", "jaw_thickness", "pad_height", "approach_clearance")},
        "p3_version": __version__,
        **extra,
    }


def symmetry_order(shape: str) -> int:
    """The rotational symmetry order k of a shape (1: none), 0 for a continuous one (a ring)."""
    return shape_info(shape).symmetry_order or 0


# A perturbed place (`record_episode(perturb=...)`) misses the oracle's by this much: far enough that
# the object lands beside its slot or tilted on its rim (measured on the kits: every one tilted), near
# enough that it lands where the policy's own misses do.
PERTURB_MM = (3.0, 10.0)
PERTURB_DEG = (5.0, 20.0)


def _perturbed(place: SE2, rng: np.random.Generator) -> SE2:
    direction = rng.uniform(0.0, 2 * np.pi)
    distance = rng.uniform(*PERTURB_MM) / 1000
    turn = np.deg2rad(rng.uniform(*PERTURB_DEG)) * rng.choice([-1.0, 1.0])
    return SE2(place.x + distance * np.cos(direction), place.y + distance * np.sin(direction), place.theta + turn)


def check_perturb(perturb: object) -> float:
    """`perturb` as a float, or a P3Error naming it: a probability in [0, 1) (1 would never record a step)."""
    if isinstance(perturb, bool) or not isinstance(perturb, (int, float)) or not 0 <= perturb < 1:
        raise P3Error(f"invalid perturb: expected a probability in [0, 1), got {perturb!r}")
    return float(perturb)


def record_episode(env, seed: int, perturb: float = 0.0) -> dict:
    """Runs the oracle on the episode of `seed` and returns the arrays of its file.

    `perturb` (not in the paper; noise injection in the manner of DART, Laskey et al. 2017): each
    step's place is, with this probability, moved 3-10 mm and turned 5-20 degrees off the oracle's, so
    that the object lands beside or tilted on its slot; that step is executed but not recorded (a
    wrong place is no label), and the recorded episode goes on from the scene it left, where the
    oracle picks the object up again. The oracle's own demonstrations never leave an object astray, so
    a policy trained on them has never seen one to recover. Such episodes record the moved object's
    pose before each step (`object_pose`): it is no longer the scene's first pose after a slip."""
    perturb = check_perturb(perturb)
    rng = np.random.default_rng([seed, 0x9E3779B9])  # the perturbations' own stream: the oracle's draws stay the same
    obs = env.reset(seed)
    heights, colors = [obs.height], [obs.color]
    picks, places, objects, object_poses = [], [], [], []
    scene = env.scene
    description = {
        "objects": [[name, list(p.as_array())] for name, p in scene.objects],
        "targets": [[name, list(p.as_array())] for name, p in scene.targets],
    }
    symmetry = []
    for t in range(env.max_steps):
        # The scene changes with every step: a fresh oracle over the current one, seeded per step.
        oracle = Oracle(env.scene, seed=seed * 1000 + t)
        i, pick = oracle.sample_pick()
        place = oracle.sample_place(i, pick)
        moved_from = env.scene.objects[i][1].as_array()
        slip = perturb > 0 and rng.random() < perturb
        result = env.step(pick, _perturbed(place, rng) if slip else place)
        if slip:  # executed, not recorded: the next recorded step starts from what the slip left
            heights[-1], colors[-1] = result.observation.height, result.observation.color
        else:
            picks.append(pick.as_array())
            places.append(place.as_array())
            objects.append(i)
            object_poses.append(moved_from)
            symmetry.append(symmetry_order(scene.objects[i][0]))
            heights.append(result.observation.height)
            colors.append(result.observation.color)
        if result.done or not env.scene.grasp_segments():
            break
    if not picks:  # every step slipped: the episode has nothing to learn from; record it unperturbed
        return record_episode(env, seed)
    arrays = {
        "height": np.stack(heights),
        "color": np.stack(colors),
        "pick": np.array(picks),
        "place": np.array(places),
        "object_index": np.array(objects, dtype=np.int64),
        "symmetry": np.array(symmetry, dtype=np.int64),
        "seed": np.array(seed, dtype=np.int64),
        "scene": np.array(json.dumps(description)),
    }
    if perturb > 0:
        arrays["object_pose"] = np.array(object_poses)
    return arrays


# Every entry of an episode file gets this timestamp, so that a file depends on its seed only (the same
# bytes from a serial and a parallel run, today or next year).
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def write_episode(path: str | os.PathLike, arrays: dict) -> Path:
    """Writes an episode's arrays atomically as a compressed `.npz` that `np.load` reads; the bytes
    depend only on the arrays (no timestamps), unlike `np.savez_compressed`."""

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as z:
            for key, value in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                with z.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)

    return atomic_write(path, write)


# One environment per worker process, made by the pool's initializer.
_worker_env = None


def _init_worker(task: str, render: str) -> None:
    global _worker_env
    _worker_env = make_env(task, render=render)


def _record_and_write(job: tuple[int, str, float]) -> int:
    seed, path, perturb = job
    write_episode(path, record_episode(_worker_env, seed, perturb))
    return seed


def generate(
    task: str,
    n: int,
    split: str,
    out: str | os.PathLike,
    render: str = "cameras",
    progress: bool = True,
    seed_start: int = 0,
    workers: int | None = None,
    perturb: float = 0.0,
) -> Path:
    """Writes `n` oracle demonstrations of `task` into `out`, skipping episodes that are already there:
    the first `n` seeds of `split` (even seeds for "train", odd ones for "test") from `seed_start` on.
    `workers` processes record and write them in parallel (default: one per core; 1: in this process);
    the files are the same either way. `perturb`: the probability of a place knocked off the oracle's
    and its recovery (`record_episode`; recorded in the metadata). Returns the directory."""
    int_at_least(n, "n", 1)
    int_at_least(seed_start, "seed_start", 0)
    perturb = check_perturb(perturb)
    if perturb and split != "train":
        raise P3Error(f"invalid perturb: {perturb!r} for the {split} split; a test episode is played from its seed's scene, whatever was recorded (perturb the training demonstrations only)")
    if workers is None:
        workers = usable_cores()
    int_at_least(workers, "workers", 1)
    first = (seed_start + (split == "train")) // 2  # index of the split's first seed >= seed_start
    env = make_env(task, render=render)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    meta_path = root / "metadata.json"
    # Through JSON and back, so that it compares equal to what a reader sees (tuples become lists).
    meta = json.loads(json.dumps(demonstration_metadata(task, render, env.workspace, **({"perturb": perturb} if perturb else {}))))
    if meta_path.exists():
        old = _read_metadata(root)
        for key in ("task", "render", "workspace", "gripper"):
            if old.get(key) != meta[key]:
                raise DataError(f"{meta_path}: holds {key} {old.get(key)!r}, not {meta[key]!r}: use another directory")
        if old.get("perturb", 0.0) != perturb:
            raise DataError(f"{meta_path}: holds episodes with perturb {old.get('perturb', 0.0)!r}, not {perturb!r}: use another directory")
    else:
        atomic_write(meta_path, lambda p: p.write_text(json.dumps(meta, indent=2)))
    seeds = [split_seed(split, first + i) for i in range(n)]
    todo = [(seed, str(root / f"episode_{seed:06d}.npz"), perturb) for seed in seeds]
    todo = [job for job in todo if not os.path.exists(job[1])]
    # Starting a process costs about as much as a few dozen episodes: small jobs stay in this process.
    workers = min(workers, max(1, len(todo) // 32))
    with bar(n, f"{task} {split}", "episode", progress, initial=n - len(todo)) as shown:
        if workers == 1:
            for seed, path, _ in todo:
                write_episode(path, record_episode(env, seed, perturb))
                shown.update(1)
        else:
            with spawn_pool(workers, _init_worker, (task, render)) as pool:
                for _ in pool.map(_record_and_write, todo, chunksize=max(1, min(16, len(todo) // (4 * workers)))):
                    shown.update(1)
    return root


def _read_metadata(root: Path) -> dict:
    path = root / "metadata.json"
    if not path.is_file():
        raise DataError(f"{root}: no metadata.json; is this a p3 demonstration directory?")
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"{path}: unreadable metadata ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DataError(f"{path}: not p3 demonstration metadata")
    if meta.get("format_version") != FORMAT_VERSION:
        raise DataError(f"{path}: format version {meta.get('format_version')!r}, this p3 reads {FORMAT_VERSION}")
    return meta


def _load_episode(path: Path) -> Episode:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = _EPISODE_KEYS - set(z.files)
            if missing:
                raise DataError(f"{path}: not a p3 episode (missing {sorted(missing)})")
            arrays = {k: z[k] for k in _EPISODE_KEYS | ({"symmetry", "object_index", "seed", "scene", "object_pose"} & set(z.files))}
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise DataError(f"{path}: corrupt episode file ({type(e).__name__}: {e})") from None
    t = len(arrays["pick"])
    h, c = arrays["height"], arrays["color"]
    if h.ndim != 3 or c.shape != (*h.shape, 3) or len(h) != t + 1 or arrays["place"].shape != (t, 3):
        raise DataError(f"{path}: inconsistent episode arrays (height {h.shape}, color {c.shape}, {t} picks)")
    scene, object_index = None, arrays.get("object_index")
    try:
        if "scene" in arrays:
            scene = json.loads(str(arrays["scene"]))
            names = [name for name, _ in scene["objects"]]
            if object_index is None or object_index.shape != (t,) or any(not 0 <= int(i) < len(names) for i in object_index):
                raise ValueError(f"object_index {None if object_index is None else object_index.tolist()} for {len(names)} objects")
        if "symmetry" in arrays:
            symmetry = arrays["symmetry"]
        elif scene is not None:  # files written before the symmetry was recorded: it follows from the scene
            symmetry = np.array([symmetry_order(names[i]) for i in object_index], dtype=np.int64)
        else:
            symmetry = np.ones(t, dtype=np.int64)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as e:
        raise DataError(f"{path}: corrupt scene description ({type(e).__name__}: {e})") from None
    if symmetry.shape != (t,) or not np.issubdtype(symmetry.dtype, np.integer) or (symmetry < 0).any():
        raise DataError(f"{path}: inconsistent episode arrays (symmetry {symmetry.shape} {symmetry.dtype}, {t} picks; orders are integers >= 0)")
    object_pose = arrays.get("object_pose")
    if object_pose is not None and object_pose.shape != (t, 3):
        raise DataError(f"{path}: inconsistent episode arrays (object_pose {object_pose.shape}, {t} picks)")
    poses = np.concatenate([arrays["pick"], arrays["place"], *([object_pose] if object_pose is not None else [])])
    if not np.isfinite(poses).all() or not np.isfinite(h).all():
        raise DataError(f"{path}: non-finite poses or heights")
    return Episode(
        path=path,
        seed=int(arrays["seed"]) if "seed" in arrays else None,
        height=h,
        color=c,
        pick=arrays["pick"],
        place=arrays["place"],
        object_index=object_index,
        scene=scene,
        symmetry=symmetry,
        object_pose=object_pose,
    )


class Demonstrations:
    """The demonstrations in a directory written by `generate` (or `p3 demos`)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(f"{self.root}: no such demonstration directory")
        self.metadata = _read_metadata(self.root)
        self.paths = sorted(p for p in self.root.iterdir() if EPISODE_PATTERN.match(p.name))
        if not self.paths:
            raise DataError(f"{self.root}: no episode files")

    @property
    def task(self) -> str:
        return self.metadata["task"]

    @property
    def simulated(self) -> bool:
        """Whether the simulator can replay these episodes: a task it knows, and episodes with seeds
        and scenes (the first episode is read to tell)."""
        from .sim import task_names

        return self.task in task_names() and self[0].scene is not None and self[0].seed is not None

    @property
    def workspace(self) -> Workspace:
        """The workspace the observations are on (the default one for files that do not say)."""
        ws = self.metadata.get("workspace")
        if ws is None:
            return Workspace()
        try:
            return Workspace(ws["bounds"], ws["pixel_size"])
        except (KeyError, TypeError, P3Error) as e:
            raise DataError(f"{self.root / 'metadata.json'}: unreadable workspace {ws!r} ({e})") from None

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> Episode:
        ep = _load_episode(self.paths[i])
        if ep.height.shape[1:] != self.workspace.shape:
            raise DataError(f"{ep.path}: observations of {ep.height.shape[1]} x {ep.height.shape[2]} cells, the directory's workspace has {self.workspace.shape[0]} x {self.workspace.shape[1]}")
        return ep

    def __iter__(self) -> Iterator[Episode]:
        for i in range(len(self)):
            yield self[i]


def observation_tensor(height: np.ndarray, color: np.ndarray) -> np.ndarray:
    """The networks' input: (H, W, 4) float32, RGB in [0, 1] and height in metres."""
    return np.concatenate([color.astype(np.float32) / 255.0, height[..., None].astype(np.float32)], axis=-1)


class StepDataset:
    """A torch-style dataset over every step of some demonstrations, for training loops of one's own
    (p3's trainer uses `p3.training.LabelledSteps`, at the model's resolution with its labels): item `k` is a dict with `obs`
    (H, W, 4) float32, `pick` and `place` (3,) float32 tensors (x, y, theta). Episodes are loaded once
    and kept in memory (they are small)."""

    def __init__(self, demos: Demonstrations, episodes: int | None = None) -> None:
        import torch

        self._torch = torch
        chosen = range(len(demos)) if episodes is None else range(min(episodes, len(demos)))
        self.episodes = [demos[i] for i in chosen]
        self.index = [(e, t) for e, ep in enumerate(self.episodes) for t in range(ep.steps)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> dict:
        e, t = self.index[k]
        ep = self.episodes[e]
        torch = self._torch
        return {
            "obs": torch.from_numpy(observation_tensor(ep.height[t], ep.color[t])),
            "pick": torch.tensor(ep.pick[t], dtype=torch.float32),
            "place": torch.tensor(ep.place[t], dtype=torch.float32),
        }

