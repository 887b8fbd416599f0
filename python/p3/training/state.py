"""The training state (weights, optimisers, generator, step, the weights' moving average) and its
checkpoints: saving, resuming with the same settings on the same demonstrations, the newest state
of a run directory."""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from ..config import ModelConfig, TrainConfig
from ..data import Demonstrations
from ..files import atomic_write
from ..model import C4_NETWORK, CHECKPOINT_FORMAT, CheckpointError, Transporter, load_checkpoint


RESUME_FILE = "resume.pt"


def data_fingerprint(demos: Demonstrations, episodes: int | None = None) -> dict:
    """What a checkpoint records of the demonstrations it was trained on: their directory, task,
    rendering, workspace and the episode files used (a resumed run must see the same task, rendering
    and workspace and at least those files; the directory may move)."""
    chosen = demos.paths[: episodes if episodes is not None else len(demos)]
    meta = demos.metadata
    fingerprint = {"path": str(demos.root.resolve()), "task": demos.task, "render": meta.get("render"), "workspace": meta.get("workspace"), "episodes": [p.name for p in chosen]}
    if meta.get("perturb"):  # only where set: the fingerprints of every other directory stay as they were
        fingerprint["perturb"] = meta["perturb"]
    return fingerprint


def latest_checkpoint(out: str | os.PathLike) -> Path | None:
    """The newest state in `out`: the last snapshot `step-NNNNNN.pt`, or the periodic `resume.pt`
    where that is further along; None when there is none."""
    out = Path(out)
    found = sorted(out.glob("step-*.pt"))
    latest = found[-1] if found else None
    resume = out / RESUME_FILE
    if resume.is_file():
        try:
            step = torch.load(resume, map_location="cpu", weights_only=True)["step"]
        except Exception as e:  # torch raises many kinds for a bad file
            raise CheckpointError(f"{resume}: unreadable resume state ({type(e).__name__}: {e}); delete it to resume from the last snapshot") from None
        if latest is None or step > int(latest.stem.split("-")[1]):
            return resume
    return latest


def _comparable(train_cfg: dict) -> dict:
    """The training settings a resumed run must share with its checkpoint (not its length). Settings
    added since a checkpoint was written take their defaults."""
    full = {**TrainConfig().to_dict(), **train_cfg}
    full["modules"] = list(full["modules"])  # a tuple here, a list once through JSON or torch.load
    return {k: v for k, v in full.items() if k not in ("steps", "snapshots")}


@dataclass
class TrainingState:
    """Everything a step changes and a checkpoint keeps."""

    model: Transporter
    opt_attention: torch.optim.Optimizer
    opt_transport: torch.optim.Optimizer
    generator: torch.Generator
    step: int = 0
    averaged: Transporter | None = None  # the weights' moving average (TrainConfig.ema > 0)
    # Wall time of the steps so far, over every resumed part (the time between the last save and an
    # interruption is lost with its steps); None: resumed from a checkpoint of a p3 that did not record it.
    seconds: float | None = 0.0

    @staticmethod
    def new(model: Transporter, train_cfg: TrainConfig) -> TrainingState:
        return TrainingState(
            model,
            torch.optim.Adam(model.attention.parameters(), lr=train_cfg.lr),
            torch.optim.Adam(model.transport.parameters(), lr=train_cfg.lr),
            torch.Generator().manual_seed(train_cfg.seed),
            averaged=copy.deepcopy(model) if train_cfg.ema > 0 else None,
        )

    def to_channels_last(self) -> TrainingState:
        """NHWC weights for the model and its average: what bf16 training on AMX wants, and faster in
        fp32 on a CPU too (`p3.training.precision.channels_last` says when training uses it)."""
        for model in (self.model, self.averaged):
            if model is not None:
                model.to_channels_last()
        return self

    @torch.no_grad()
    def update_average(self, ema: float) -> None:
        """Moves the average towards the weights after step `self.step`, with the warmed-up decay."""
        if self.averaged is None:
            return
        decay = min(ema, (1 + self.step) / (10 + self.step))
        for mine, theirs in ((self.averaged.attention, self.model.attention), (self.averaged.transport, self.model.transport)):
            for avg, now in zip(mine.parameters(), theirs.parameters()):
                avg.lerp_(now, 1 - decay)
            for avg, now in zip(mine.buffers(), theirs.buffers()):
                avg.copy_(now)

    @staticmethod
    def resume(path: Path, model_cfg: ModelConfig, train_cfg: TrainConfig, device: torch.device, data: dict | None = None) -> TrainingState:
        """The state of a checkpoint, which must have been written with the same settings and, where
        both say (`data_fingerprint`), on demonstrations that `data` still holds (more may have come)."""
        model, ckpt = load_checkpoint(path, device=str(device), averaged=False)
        if model.cfg.to_dict() != model_cfg.to_dict() or _comparable(ckpt["train"]) != _comparable(train_cfg.to_dict()):
            raise CheckpointError(f"{path}: trained with other settings; use another output directory")
        before = ckpt.get("data")
        # The demonstrations may grow (p3 teach adds one after another), not change.
        same = before is None or data is None or (
            all(before.get(k) == data.get(k) for k in ("task", "render", "workspace") if k in before) and before.get("perturb", 0.0) == data.get("perturb", 0.0)
        )
        if data is not None and before is not None and (not same or not set(before["episodes"]) <= set(data["episodes"])):
            raise CheckpointError(
                f"{path}: trained on other demonstrations ({before['task']}, {before.get('render')} rendering, {len(before['episodes'])} episodes from "
                f"{before['path']}) than {data['path']} ({data['task']}, {data.get('render')} rendering, {len(data['episodes'])} episodes); use another output directory"
            )
        state = TrainingState.new(model, train_cfg)
        state.opt_attention.load_state_dict(ckpt["opt_attention"])
        state.opt_transport.load_state_dict(ckpt["opt_transport"])
        state.generator.set_state(ckpt["generator"])
        state.step = ckpt["step"]
        state.seconds = ckpt.get("train_seconds")
        if state.averaged is not None:
            if "attention_ema" not in ckpt:
                raise CheckpointError(f"{path}: has no weight average to resume")
            state.averaged.attention.load_state_dict(ckpt["attention_ema"])
            state.averaged.transport.load_state_dict(ckpt["transport_ema"])
        return state

    def save(self, path: Path, model_cfg: ModelConfig, train_cfg: TrainConfig, extra: dict | None = None) -> Path:
        """Writes the state; `extra` holds what `train` records beside it (the recipe, the inference
        the model is meant for, the demonstrations' fingerprint)."""
        state = {
            **(extra or {}),
            "format": CHECKPOINT_FORMAT,
            "c4_network": C4_NETWORK,
            "step": self.step,
            "train_seconds": self.seconds,
            "model": model_cfg.to_dict(),
            "train": train_cfg.to_dict(),
            "attention": self.model.attention.state_dict(),
            "transport": self.model.transport.state_dict(),
            "opt_attention": self.opt_attention.state_dict(),
            "opt_transport": self.opt_transport.state_dict(),
            "generator": self.generator.get_state(),
        }
        if self.averaged is not None:
            state["attention_ema"] = self.averaged.attention.state_dict()
            state["transport_ema"] = self.averaged.transport.state_dict()
        return atomic_write(path, lambda tmp: torch.save(state, tmp))


# The averaged weights of a module are taken as broken when, on the training demonstrations, their mean
# error exceeds the last iterate's by more than this (benchmarks/results_average_check.py: a broken
