"""A Transporter model (attention + transport) with its configuration, observation preparation at the
model's resolution, and checkpoint files."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from ._core import P3Error, Workspace
from .config import ModelConfig
from .networks import Attention, Transport

__all__ = ["CheckpointError", "Transporter", "load_checkpoint", "prepare_observations", "training_device"]

CHECKPOINT_FORMAT = "p3-transporter-checkpoint-1"
# What a checkpoint written before a ModelConfig setting existed was trained with: no skip connections,
# the place read as the gripper's.
SETTINGS_BEFORE_THEY_EXISTED = {"skips": False, "place_anchor": "pick"}
# The C4 network a checkpoint's weights are for. Before version 2 its stride-2 stages kept every other
# pixel of an even side too (exact on odd sides only); p3 no longer builds that network, and its
# weights in today's would give other logits, so such checkpoints are refused rather than misread.
C4_NETWORK = 2


def training_device(name: str | None = None) -> torch.device:
    """The device called `name`; None: CUDA where present, else the CPU (what train and eval default to)."""
    if name is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class CheckpointError(P3Error):
    """A checkpoint file is missing, corrupt or not a p3 checkpoint."""


def prepare_observations(height: np.ndarray | torch.Tensor, color: np.ndarray | torch.Tensor, downsample: int) -> torch.Tensor:
    """(N, H, W) heights (metres) and (N, H, W, 3) uint8 colours at 3.125 mm to the networks' input
    (N, 4, H/d, W/d) float32: colour averaged and height max-pooled over d x d pixels."""
    h = torch.as_tensor(np.asarray(height), dtype=torch.float32)
    c = torch.as_tensor(np.asarray(color)).to(torch.float32) / 255.0
    if h.ndim == 2:
        h, c = h[None], c[None]
    h = h[:, None]  # (N, 1, H, W)
    c = c.permute(0, 3, 1, 2)  # (N, 3, H, W)
    if downsample > 1:
        h = F.max_pool2d(h, downsample)
        c = F.avg_pool2d(c, downsample)
    return torch.cat([c, h], dim=1).contiguous()


@dataclass
class Transporter:
    """The two modules, trained independently, and their shared configuration."""

    cfg: ModelConfig
    attention: Attention
    transport: Transport

    @staticmethod
    def new(cfg: ModelConfig) -> Transporter:
        return Transporter(cfg, Attention(cfg), Transport(cfg))

    @property
    def workspace(self) -> Workspace:
        return self.cfg.workspace

    def to_channels_last(self) -> Transporter:
        """NHWC weights: with bf16 on CPUs with AMX, convolutions run several times faster. (C4
        convolutions keep their 5-d free weights; the kernels they expand follow their input.)"""
        for module in (self.attention, self.transport):
            for m in module.modules():
                if isinstance(m, torch.nn.Conv2d):
                    m.to(memory_format=torch.channels_last)
        return self

    def to(self, device: torch.device | str) -> Transporter:
        self.attention.to(device)
        self.transport.to(device)
        return self

    def eval(self) -> Transporter:
        self.attention.eval()
        self.transport.eval()
        return self


def load_checkpoint(path: str | os.PathLike, device: str = "cpu", averaged: bool = True) -> tuple[Transporter, dict]:
    """The model of a checkpoint file and the whole checkpoint dict (step, configs, optimiser states).
    A model trained with a weight average (`TrainConfig.ema`) is loaded with the averaged weights, what
    it is meant to be used with, unless `averaged` is False (the last iterate, what training resumes)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch raises many kinds for a bad file
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a p3 checkpoint")
    # Checkpoints from before a setting existed were trained as it was then.
    cfg = ModelConfig(**{**SETTINGS_BEFORE_THEY_EXISTED, **ckpt["model"]})
    version = ckpt.get("c4_network", 1)
    if cfg.backbone == "c4" and version != C4_NETWORK:
        before = " (before p3 made it exact on even image sides: its stride-2 stages kept every other pixel)" if version == 1 else ""
        raise CheckpointError(
            f"{path}: a C4 model of C4 network version {version}{before}, this p3 builds version {C4_NETWORK}; "
            "its weights would give other logits here: train it again, into a new output directory"
        )
    model = Transporter.new(cfg)
    suffix = "_ema" if averaged and "attention_ema" in ckpt else ""
    model.attention.load_state_dict(ckpt["attention" + suffix])
    model.transport.load_state_dict(ckpt["transport" + suffix])
    return model.to(device), ckpt
