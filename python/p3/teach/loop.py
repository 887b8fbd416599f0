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

import dataclasses
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .._core import SE2, P3Error
from .._validate import int_at_least
from ..config import InferenceConfig, ModelConfig, TrainConfig
from ..data import Demonstrations, demonstration_metadata, generate, write_episode
from ..evaluation import evaluate, write_results
from ..files import atomic_write
from ..inference import predict_pick, predict_place
from ..model import CheckpointError, Transporter, load_checkpoint, prepare_observations
from ..sim import split_seed
from ..training import latest_checkpoint, train
from .operators import Operator, Proposal, correction_size
from .robot import Robot

__all__ = [
    "BackgroundTrainer",
    "TeachConfig",
    "TeachError",
    "corrections_summary",
    "evaluate_teaching",
    "format_corrections",
    "read_log",
    "read_session",
    "session_inference",
    "teach",
    "training_status",
]

SETTINGS_FILE = "teach.json"
LOG_FILE = "log.json"
STATUS_FILE = "training.json"
SESSION_FILE = "session.json"
TICK_S = 10.0  # how often the wall time is recorded while the training runs (what a kill can lose)


class TeachError(P3Error):
    """A teaching directory does not match the session's settings, or the background training failed."""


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


def _write_json(path: Path, value: object) -> None:
    atomic_write(path, lambda p: p.write_text(json.dumps(value, indent=2)))


def _read_json(path: Path, what: str) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise TeachError(f"{path}: unreadable {what} ({type(e).__name__}: {e})") from None


def read_log(out: str | os.PathLike) -> list[dict]:
    """The finished demonstrations of a teaching directory, each with its steps' proposals and
    corrections (empty when none is finished)."""
    path = Path(out) / LOG_FILE
    if not path.exists():
        return []
    log = _read_json(path, "teaching log")
    if not isinstance(log, list):
        raise TeachError(f"{path}: not a teaching log")
    return log


def read_session(out: str | os.PathLike) -> dict:
    """`wall_s`: seconds spent teaching and training (over every resumed part), `finished`."""
    path = Path(out) / SESSION_FILE
    value = _read_json(path, "session record") if path.exists() else {"wall_s": 0.0, "finished": False}
    if not isinstance(value, dict):
        raise TeachError(f"{path}: not a session record")
    return value


def training_status(out: str | os.PathLike) -> dict:
    """The background training's progress (`step`, `target`, `samples`, `running`, `s_per_step`) and
    the dataset size, for progress displays."""
    out = Path(out)
    status = {"step": 0, "target": 0, "running": False}
    path = out / STATUS_FILE
    if path.exists():
        try:
            status.update(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError):
            pass  # being replaced right now: the next read sees it
    samples = out / "samples"
    status["dataset"] = sum(1 for p in samples.glob("episode_*.npz")) if samples.is_dir() else 0
    return status


def _train_in_background(samples: str, model_dir: str, status_path: str, model_cfg: ModelConfig, train_cfg: TrainConfig, device: str | None, precision: str) -> None:
    """The body of the training process: train to `train_cfg.steps` on the samples there are now,
    reporting progress into the status file (also an error, for the parent to raise)."""
    n = len(Demonstrations(samples))
    t0, first = time.perf_counter(), [None]

    def status(step: int, running: bool, error: str | None = None) -> None:
        done = step - (first[0] if first[0] is not None else step)
        rate = (time.perf_counter() - t0) / done if done > 0 else None
        value = {"step": step, "target": train_cfg.steps, "samples": n, "running": running, "s_per_step": rate, "error": error}
        atomic_write(Path(status_path), lambda p: p.write_text(json.dumps(value)))

    def on_step(step: int, steps: int, la: float, lt: float) -> None:
        if first[0] is None:
            first[0] = step - 1
        if step % 10 == 0 or step == steps:
            status(step, True)

    try:
        train(samples, model_dir, model_cfg, train_cfg, device=device, precision=precision, progress=False, resume_every=25, on_step=on_step)
    except Exception as e:
        status(first[0] or 0, False, f"{type(e).__name__}: {e}")
        raise
    status(train_cfg.steps, False)


class BackgroundTrainer:
    """One training process at a time, each continuing the model in `model_dir` to the latest
    requested step on the samples that exist when it starts."""

    def __init__(self, out: Path, model_cfg: ModelConfig, train_cfg: TrainConfig, device: str | None, precision: str) -> None:
        self.out = out
        self.model_cfg, self.train_cfg = model_cfg, train_cfg
        self.device, self.precision = device, precision
        self._context = multiprocessing.get_context("spawn")  # the parent holds threads (torch's, the web server's)
        self._process = None
        self._running_target = 0
        self.target = 0

    def trained(self) -> int:
        path = latest_checkpoint(self.out / "model")
        if path is None:
            return 0
        if path.name.startswith("step-"):
            return int(path.stem.split("-")[1])
        try:
            return int(torch.load(path, map_location="cpu", weights_only=True)["step"])
        except Exception:  # replaced while reading: count what the status file says
            return int(training_status(self.out).get("step", 0))

    def request(self, target: int) -> None:
        self.target = max(self.target, target)
        self.poll()

    def poll(self) -> None:
        """Starts the next training when the last one has finished and more is requested."""
        if self._process is not None:
            if self._process.is_alive():
                return
            self._process.join()
            code, self._process = self._process.exitcode, None
            if code != 0:
                error = training_status(self.out).get("error") or f"exit code {code}"
                raise TeachError(f"the background training failed: {error}")
        if self.target > self.trained():
            cfg = dataclasses.replace(self.train_cfg, steps=self.target, snapshots=())
            self._running_target = self.target
            self._process = self._context.Process(
                target=_train_in_background,
                args=(str(self.out / "samples"), str(self.out / "model"), str(self.out / STATUS_FILE), self.model_cfg, cfg, self.device, self.precision),
                daemon=True,
            )
            self._process.start()

    def wait(self, progress: bool = False, tick: Callable[[], None] | None = None) -> None:
        """Returns when the model has trained to the requested step, calling `tick` every
        `TICK_S` seconds while it waits."""
        shown = ""
        last_tick = time.perf_counter()
        while True:
            self.poll()
            if self._process is None:
                return
            if tick is not None and time.perf_counter() - last_tick >= TICK_S:
                tick()
                last_tick = time.perf_counter()
            if progress:
                s = training_status(self.out)
                line = f"\rtraining in the background: step {s['step']}/{self.target} on {s['dataset']} samples "
                if line != shown:
                    sys.stderr.write(line)
                    sys.stderr.flush()
                    shown = line
            self._process.join(timeout=1.0)

    def stop(self) -> None:
        """Ends a running training (its state of the last 25 steps stays on disk to resume from)."""
        if self._process is not None and self._process.is_alive():
            self._process.terminate()
            self._process.join()
        self._process = None


class _Weights:
    """The newest weights on disk, reloaded when they change; before any training, the model the
    training starts from (same seed, same initialisation)."""

    def __init__(self, model_dir: Path, model_cfg: ModelConfig, train_cfg: TrainConfig, device: str) -> None:
        self.model_dir, self.device = model_dir, device
        torch.manual_seed(train_cfg.seed)
        self.model = Transporter.new(model_cfg).to(device).eval()
        self.step = 0
        self._key: tuple | None = None

    def newest(self) -> Transporter:
        for _ in range(5):  # a file may be replaced between finding and reading it
            path = latest_checkpoint(self.model_dir)
            if path is None:
                return self.model
            key = (path, path.stat().st_mtime_ns) if path.exists() else None
            if key is not None and key == self._key:
                return self.model
            try:
                model, ckpt = load_checkpoint(path, device=self.device)
            except CheckpointError:
                time.sleep(0.05)
                continue
            self.model, self.step, self._key = model.eval(), int(ckpt["step"]), key
            return self.model
        return self.model


def _pose_list(pose: SE2) -> list[float]:
    return [float(v) for v in pose.as_array()]


def _check_settings(out: Path, settings: dict) -> None:
    path = out / SETTINGS_FILE
    if not path.exists():
        _write_json(path, settings)
        return
    old = _read_json(path, "teaching settings")
    if not isinstance(old, dict):
        raise TeachError(f"{path}: not teaching settings")
    if isinstance(old.get("train"), dict):
        # Settings added to TrainConfig since the session began take their defaults.
        defaults = json.loads(json.dumps(TrainConfig().to_dict()))
        old["train"] = {**{k: v for k, v in defaults.items() if k in settings["train"]}, **old["train"]}
    for key in ("task", "model", "train", "steps_per_demo"):
        if old.get(key) != settings[key]:
            raise TeachError(f"{path}: this session was started with {key} {old.get(key)!r}, not {settings[key]!r}: use another directory")
    if old.get("demos") != settings["demos"]:
        _write_json(path, settings)  # more (or fewer) demonstrations: the same session goes on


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
) -> Path:
    """Teaches `config.demos` demonstrations of `task` on `robot` with `operator`'s corrections and
    trains `config.steps_per_demo` steps after each (so `train_cfg.steps` is not used); resumes a
    stopped session in `out`. Set-up `k` is scene seed `split_seed("train", k)`. A step whose grasp
    holds nothing is logged but not stored, and the step is proposed again (at most `max_steps`
    attempts per set-up; default: the robot's `max_steps`, else 10). `inference` proposes (default: the
    default recipe's). Returns the last checkpoint."""
    from ..recipes import get as recipe

    inference = recipe().inference if inference is None else inference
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
    trainer = BackgroundTrainer(out, model_cfg, train_cfg, device, precision)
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
            heights, colors, picks, places, objects, symmetry, steps = [], [], [], [], [], [], []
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
                    "object_index": np.array(objects, dtype=np.int64),
                    "symmetry": np.array(symmetry, dtype=np.int64),
                    "seed": np.array(seed, dtype=np.int64),
                    "scene": np.array(json.dumps(set_up.description())),
                }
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
    x = prepare_observations(view.height, view.color, downsample).to(device)
    proposed_pick, _ = predict_pick(model, x, inference.pick, inference.subpixel, inference.turned_view)
    robot.move_to_pre_pose(proposed_pick)
    pick_fix = operator.correct(Proposal("pick", proposed_pick, view, demo, step))
    pick = robot.servo(pick_fix.pose)
    held = robot.grasp()
    entry = {"weights_step": weights.step, "pick": _correction_entry(proposed_pick, pick, pick_fix.accepted, 2), "place": None, "held": held, "stored": held is not None}
    if held is not None:
        proposed_place, _ = predict_place(model, x, pick, inference.place, inference.subpixel, inference.turned_view)
        robot.move_to_pre_pose(proposed_place)
        place_fix = operator.correct(Proposal("place", proposed_place, view, demo, step, pick=pick))
        place = robot.servo(place_fix.pose)
        robot.place()
        entry["place"] = _correction_entry(proposed_place, place, place_fix.accepted, 1)  # as the transport error compares
    outcome = robot.release()
    entry.update(success=outcome.success, failure=outcome.failure, done=outcome.done)
    return entry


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


def corrections_summary(log: list[dict]) -> dict:
    """How many proposals the operator corrected and by how much, per demonstration and overall."""

    def stats(entries: list[dict]) -> dict:
        fixed = [e for e in entries if not e["accepted"]]
        return {
            "proposals": len(entries),
            "corrected": len(fixed),
            "mean_mm": float(np.mean([e["mm"] for e in fixed])) if fixed else 0.0,
            "mean_deg": float(np.mean([e["deg"] for e in fixed])) if fixed else 0.0,
        }

    per_demo = []
    for d in log:
        row = {"demo": d["demo"], "seed": d["seed"], "stored": d["stored"], "seconds": d["seconds"]}
        for kind in ("pick", "place"):
            row[kind] = stats([s[kind] for s in d["steps"] if s[kind] is not None])
        per_demo.append(row)
    total = {kind: stats([s[kind] for d in log for s in d["steps"] if s[kind] is not None]) for kind in ("pick", "place")}
    return {"demonstrations": len(log), "per_demo": per_demo, **total}


def format_corrections(summary: dict) -> str:
    """The corrections as a Markdown table, one row per demonstration."""
    lines = [
        "| demo | stored steps | pick corrected | pick mm | pick deg | place corrected | place mm | place deg |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def cells(s: dict) -> str:
        return f"{s['corrected']}/{s['proposals']} | {s['mean_mm']:.2f} | {s['mean_deg']:.2f}"

    for row in summary["per_demo"]:
        lines.append(f"| {row['demo'] + 1} | {row['stored']} | {cells(row['pick'])} | {cells(row['place'])} |")
    lines.append(f"| all | {sum(r['stored'] for r in summary['per_demo'])} | {cells(summary['pick'])} | {cells(summary['place'])} |")
    return "\n".join(lines)


def _settings(out: Path) -> dict:
    settings = _read_json(out / SETTINGS_FILE, "teaching settings") if (out / SETTINGS_FILE).exists() else None
    if not isinstance(settings, dict):
        raise TeachError(f"{out}: not a teaching directory (no {SETTINGS_FILE})")
    return settings


def session_inference(out: str | os.PathLike) -> InferenceConfig:
    """The inference a teaching session proposes with (its `teach.json`)."""
    return InferenceConfig.from_dict(_settings(Path(out))["inference"])


def evaluate_teaching(out: str | os.PathLike, episodes: int = 20, inference: InferenceConfig | None = None, render: str | None = None, progress: bool = True) -> dict:
    """Evaluates a teaching session's newest model on `episodes` test set-ups in the simulator (odd
    seeds, never taught) and writes `eval.json`/`eval.csv` with the corrections' summary. Returns the
    evaluation with `corrections` added."""
    out = Path(out)
    int_at_least(episodes, "episodes", 1)
    settings = _settings(out)
    last = latest_checkpoint(out / "model")
    if last is None:
        raise TeachError(f"{out}: nothing trained yet")
    model, ckpt = load_checkpoint(last)
    if inference is None:
        inference = InferenceConfig.from_dict(settings["inference"])
    if render is None:
        render = json.loads((out / "samples" / "metadata.json").read_text()).get("render", "cameras")
    test = generate(settings["task"], episodes, "test", out / f"test-{episodes}", render=render, progress=False)
    result = evaluate(model, test, inference, progress=progress)
    result["checkpoint"] = {"path": str(last), "step": int(ckpt["step"])}
    result["corrections"] = corrections_summary(read_log(out))
    write_results(result, out / "eval")
    return result
