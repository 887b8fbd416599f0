"""The training loop: one step of each module on a batch (`train_step`), and `train`, which runs a
whole training with snapshots, resuming, the average's check and progress."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import torch

from .._core import InvalidParameterError
from ..config import InferenceConfig, ModelConfig, TrainConfig
from ..data import Demonstrations
from ..files import atomic_write
from ..model import CheckpointError, Transporter, training_device
from ..progress import bar
from .augmentation import augment, turn_objects
from .average import _record_average_check, check_average
from .labels import LabelledSteps
from .losses import attention_loss, transport_loss
from .precision import autocast, channels_last, resolve_precision
from .state import RESUME_FILE, TrainingState, data_fingerprint, latest_checkpoint


def train_step(state: TrainingState, data: LabelledSteps, cfg: TrainConfig, device: torch.device, precision: str = "fp32") -> tuple[float, float]:
    """One weight update of each module of `cfg.modules` on one batch; returns the two losses (NaN for
    a module not trained)."""
    index = torch.randint(len(data), (cfg.batch_size,), generator=state.generator)
    batch = data.batch(index)
    if cfg.turn_objects:
        batch = turn_objects(batch, state.generator)
    if cfg.augment:
        batch = augment(batch, state.generator)
    batch = batch.to(device)
    if channels_last(precision, device):
        batch.obs = batch.obs.contiguous(memory_format=torch.channels_last)
    rate = cfg.lr_at(state.step)
    losses = []
    for module, loss_of, opt in (("attention", attention_loss, state.opt_attention), ("transport", transport_loss, state.opt_transport)):
        if module not in cfg.modules:
            losses.append(float("nan"))  # not trained: no loss
            continue
        for group in opt.param_groups:
            group["lr"] = rate
        opt.zero_grad(set_to_none=True)
        with autocast(precision, device):
            loss = loss_of(state.model, batch, cfg, state.generator)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    state.step += 1
    state.update_average(cfg.ema)
    return losses[0], losses[1]


def train(
    data: str | os.PathLike | Demonstrations,
    out: str | os.PathLike,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    episodes: int | None = None,
    device: str | None = None,
    precision: str = "auto",
    progress: bool = True,
    resume_every: int | None = 250,
    on_step: Callable[[int, int, float, float], None] | None = None,
    recipe: str | None = None,
    inference: InferenceConfig | None = None,
) -> Path:
    """Trains attention and transport on `data` for `train_cfg.steps` steps, writing `step-NNNNNN.pt`
    checkpoints at the snapshot steps and the last step into `out`, and every `resume_every` steps the
    state to continue from (`resume.pt`, replaced each time; None: only the snapshots). Resumes from the
    newest state in `out` (whose settings must match): resumed and uninterrupted runs give the same
    weights. `precision` is "auto" (bf16 autocast where the device supports it natively), "fp32" or
    "bf16". `on_step(step, steps, attention_loss, transport_loss)` is called after every step (the
    background training of `p3 teach` reports its progress through it). `recipe` (its name) and
    `inference` (what the model is meant to be used with; `p3 eval`'s default) are recorded in every
    checkpoint. Returns the checkpoint of step `train_cfg.steps`; asking for fewer steps than `out`
    already holds, where no snapshot of that step exists, is an error."""
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    model_cfg.check_workspace(demos.workspace, f"{demos.root} (the training demonstrations)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dev = training_device(device)
    precision = resolve_precision(precision, dev)
    fingerprint = data_fingerprint(demos, episodes)
    extra = {"recipe": recipe, "inference": None if inference is None else inference.to_dict(), "data": fingerprint}
    latest = latest_checkpoint(out)
    if latest is not None:
        state = TrainingState.resume(latest, model_cfg, train_cfg, dev, fingerprint)
        if state.step == train_cfg.steps:
            return latest
        if state.step > train_cfg.steps:
            snapshot = out / f"step-{train_cfg.steps:06d}.pt"
            if snapshot.is_file():
                return snapshot
            raise CheckpointError(
                f"{out}: already trained to step {state.step}, past the {train_cfg.steps} steps asked for, with no snapshot at step "
                f"{train_cfg.steps}; ask for {state.step} steps or more, or use another output directory"
            )
    else:
        torch.manual_seed(train_cfg.seed)
        state = TrainingState.new(Transporter.new(model_cfg).to(dev), train_cfg)
    if channels_last(precision, dev):
        state.to_channels_last()
    steps = LabelledSteps(demos, model_cfg, episodes)
    if train_cfg.turn_objects and torch.isnan(steps.object_radius).any():
        raise InvalidParameterError("turn_objects needs the picked objects' shapes and poses, which recordings without a scene do not have; train without it")
    if train_cfg.pick_labels == "grasp-set" and steps.pick_set_xy is None:
        raise InvalidParameterError("pick_labels='grasp-set' needs the picked objects' shapes and poses, which recordings without a scene do not have; train with 'demonstrated'")
    run = {**extra, "model": model_cfg.to_dict(), "train": train_cfg.to_dict(), "device": str(dev), "precision": precision}
    atomic_write(out / "config.json", lambda p: p.write_text(json.dumps(run, indent=2)))
    snapshots = set(train_cfg.snapshots) | {train_cfg.steps}
    state.model.attention.train()
    state.model.transport.train()
    shown = bar(train_cfg.steps, "training", "step", progress, initial=state.step)
    start, before = time.perf_counter(), state.seconds
    while state.step < train_cfg.steps:
        la, lt = train_step(state, steps, train_cfg, dev, precision)
        shown.update(1)
        shown.set_postfix_str(", ".join(f"{name} loss {v:.3f}" for name, v in (("attention", la), ("transport", lt)) if v == v), refresh=False)  # NaN: not trained
        if on_step is not None:
            on_step(state.step, train_cfg.steps, la, lt)
        if state.averaged is not None and train_cfg.average_check_every and state.step % train_cfg.average_check_every == 0:
            _record_average_check(out, check_average(state, demos, episodes))
        if before is not None:
            state.seconds = before + time.perf_counter() - start
        if state.step in snapshots:
            latest = state.save(out / f"step-{state.step:06d}.pt", model_cfg, train_cfg, extra)
        elif resume_every and state.step % resume_every == 0:
            state.save(out / RESUME_FILE, model_cfg, train_cfg, extra)
    shown.close()
    (out / RESUME_FILE).unlink(missing_ok=True)  # the last snapshot holds the final state
    return latest
