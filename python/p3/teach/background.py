"""The background training of a teaching session (one process at a time, continuing the model to
the latest requested step) and the newest weights on disk that the proposals come from."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

from ..config import InferenceConfig, ModelConfig, TrainConfig
from ..data import Demonstrations
from ..files import atomic_write
from ..model import CheckpointError, Transporter, load_checkpoint
from ..training import latest_checkpoint, train
from .session import STATUS_FILE, TICK_S, TeachError, training_status


def _train_in_background(
    samples: str, model_dir: str, status_path: str, model_cfg: ModelConfig, train_cfg: TrainConfig, device: str | None, precision: str,
    recipe: str | None = None, inference: InferenceConfig | None = None,
) -> None:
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
        train(
            samples, model_dir, model_cfg, train_cfg, device=device, precision=precision, progress=False, resume_every=25, on_step=on_step,
            recipe=recipe, inference=inference,
        )
    except Exception as e:
        status(first[0] or 0, False, f"{type(e).__name__}: {e}")
        raise
    status(train_cfg.steps, False)


class BackgroundTrainer:
    """One training process at a time, each continuing the model in `model_dir` to the latest
    requested step on the samples that exist when it starts."""

    def __init__(
        self, out: Path, model_cfg: ModelConfig, train_cfg: TrainConfig, device: str | None, precision: str,
        recipe: str | None = None, inference: InferenceConfig | None = None,
    ) -> None:
        self.out = out
        self.recipe, self.inference = recipe, inference  # recorded in the checkpoints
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
                args=(str(self.out / "samples"), str(self.out / "model"), str(self.out / STATUS_FILE), self.model_cfg, cfg, self.device, self.precision, self.recipe, self.inference),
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
        """Raises CheckpointError when the newest file stays unreadable (corrupt, or from an older p3):
        serving the older weights instead would hide that the operator corrects a stale policy."""
        failed: tuple | None = None
        for _ in range(5):  # a file may be replaced between finding and reading it
            path = latest_checkpoint(self.model_dir)
            if path is None:
                return self.model
            try:  # the training removes resume.pt when it finishes
                stat = path.stat()
            except FileNotFoundError:
                continue
            key = (path, stat.st_mtime_ns, stat.st_ino, stat.st_size)
            if key == self._key:
                return self.model
            try:
                model, ckpt = load_checkpoint(path, device=self.device)
            except CheckpointError as e:
                if failed is not None and failed[0] == key:
                    raise  # the same unchanged file failed twice: not a replacement in progress
                failed = (key, e)
                time.sleep(0.05)
                continue
            self.model, self.step, self._key = model.eval(), int(ckpt["step"]), key
            return self.model
        if failed is not None:
            raise failed[1]
        return self.model


