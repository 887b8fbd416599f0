"""Training of the attention and transport modules, independently, with the discrete method (rotation
bins, cross-entropy) or the exact method (the crop rotated exactly to the label as the positive, random
rotations as negatives), SE(2) data augmentation, Adam, batches larger than 1, snapshots and resuming.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from ._core import Workspace
from .config import ModelConfig, TrainConfig
from .data import Demonstrations, _atomic_write
from .model import CHECKPOINT_FORMAT, CheckpointError, Transporter, load_checkpoint, prepare_observations
from .networks import pixels_of

__all__ = ["Batch", "StepData", "attention_loss", "augment", "train", "transport_loss"]

TAU = 2 * math.pi


@dataclass
class Batch:
    """Observations (B, 4, H, W) and labels: pick and place pixels (B, 2) (row, col) and angles (B,)."""

    obs: torch.Tensor
    pick_px: torch.Tensor
    place_px: torch.Tensor
    pick_theta: torch.Tensor
    place_theta: torch.Tensor


class StepData:
    """Every step of some demonstrations, at the model's resolution, in memory."""

    def __init__(self, demos: Demonstrations, cfg: ModelConfig, episodes: int | None = None) -> None:
        chosen = list(range(len(demos)))[: episodes if episodes is not None else len(demos)]
        heights, colors, picks, places = [], [], [], []
        for i in chosen:
            ep = demos[i]
            heights.append(ep.height[: ep.steps])
            colors.append(ep.color[: ep.steps])
            picks.append(ep.pick)
            places.append(ep.place)
        self.obs = prepare_observations(np.concatenate(heights), np.concatenate(colors), cfg.downsample)
        self.pick = torch.as_tensor(np.concatenate(picks), dtype=torch.float64)
        self.place = torch.as_tensor(np.concatenate(places), dtype=torch.float64)
        self.cfg = cfg
        self.episodes = len(chosen)

    def __len__(self) -> int:
        return len(self.obs)

    def batch(self, index: torch.Tensor) -> Batch:
        grid = Workspace(pixel_size=self.cfg.pixel_size)
        shape = self.cfg.image_shape
        return Batch(
            obs=self.obs[index],
            pick_px=pixels_of(self.pick[index], grid.bounds, grid.pixel_size, shape),
            place_px=pixels_of(self.place[index], grid.bounds, grid.pixel_size, shape),
            pick_theta=self.pick[index, 2].float(),
            place_theta=self.place[index, 2].float(),
        )


def augment(batch: Batch, generator: torch.Generator, tries: int = 10) -> Batch:
    """A random planar rigid motion per sample (rotation about the image centre, uniform; translation
    with a standard deviation of a sixth of the smaller side), applied to the observation (nearest
    sampling, so heights stay exact) and to the labels. Samples whose labels would leave the image keep
    their motion-free version after `tries` draws."""
    b, _, h, w = batch.obs.shape
    centre = torch.tensor([w / 2.0, h / 2.0])
    phi = torch.zeros(b)
    shift = torch.zeros(b, 2)
    pick_px, place_px = batch.pick_px.clone(), batch.place_px.clone()
    todo = torch.ones(b, dtype=torch.bool)

    def moved(px: torch.Tensor, phi: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        p = torch.stack([px[:, 1] + 0.5, px[:, 0] + 0.5], dim=1) - centre  # (x = col, y = row) about the centre
        c, s = torch.cos(phi), torch.sin(phi)
        q = torch.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], dim=1) + centre + shift
        return torch.stack([torch.floor(q[:, 1]), torch.floor(q[:, 0])], dim=1).long()

    for _ in range(tries):
        cand_phi = torch.rand(b, generator=generator) * TAU - math.pi
        cand_shift = torch.randn(b, 2, generator=generator) * (min(h, w) / 6.0)
        a, p = moved(batch.pick_px, cand_phi, cand_shift), moved(batch.place_px, cand_phi, cand_shift)
        inside = (a[:, 0] >= 0) & (a[:, 0] < h) & (a[:, 1] >= 0) & (a[:, 1] < w) & (p[:, 0] >= 0) & (p[:, 0] < h) & (p[:, 1] >= 0) & (p[:, 1] < w)
        take = todo & inside
        phi[take], shift[take] = cand_phi[take], cand_shift[take]
        pick_px[take], place_px[take] = a[take], p[take]
        todo &= ~inside
        if not todo.any():
            break
    # Output pixel centre q samples the input at R(-phi)(q - centre - shift) + centre.
    rows = torch.arange(h, dtype=torch.float32) + 0.5
    cols = torch.arange(w, dtype=torch.float32) + 0.5
    qy, qx = torch.meshgrid(rows, cols, indexing="ij")
    dx = qx[None] - centre[0] - shift[:, 0, None, None]
    dy = qy[None] - centre[1] - shift[:, 1, None, None]
    c, s = torch.cos(phi)[:, None, None], torch.sin(phi)[:, None, None]
    sx = c * dx + s * dy + centre[0]
    sy = -s * dx + c * dy + centre[1]
    grid = torch.stack([(sx - 0.5) * 2 / (w - 1) - 1, (sy - 0.5) * 2 / (h - 1) - 1], dim=-1)
    obs = F.grid_sample(batch.obs, grid, mode="nearest", padding_mode="zeros", align_corners=True)
    return Batch(obs, pick_px, place_px, batch.pick_theta + phi, batch.place_theta + phi)


def _pixel_targets(px: torch.Tensor, w: int) -> torch.Tensor:
    return px[:, 0] * w + px[:, 1]


def attention_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy of the pick position over pixels plus that of the pick rotation: over `pick_bins`
    bins spanning pi (discrete), or over the exactly rotated crop and `pick_negatives` random ones (exact)."""
    logits, maps = model.attention.features(batch.obs)  # (B, H, W)
    b, h, w = logits.shape
    position = F.cross_entropy(logits.reshape(b, h * w), _pixel_targets(batch.pick_px, w))
    theta = torch.remainder(batch.pick_theta, math.pi)  # the 2-jaw gripper: angles mod pi
    if cfg.method == "discrete":
        n = cfg.pick_bins
        angles = (torch.arange(n, dtype=torch.float32) * math.pi / n).expand(b, n)
        target = torch.round(theta / (math.pi / n)).long() % n
    else:
        negatives = torch.rand(b, cfg.pick_negatives, generator=generator) * math.pi
        angles = torch.cat([theta[:, None], negatives], dim=1)
        target = torch.zeros(b, dtype=torch.long)
    rotation = F.cross_entropy(model.attention.rotation_logits(maps, batch.pick_px, angles), target)
    return position + rotation


def transport_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy over (rotation, row, col) of the place: the rotations are `place_bins` bins spanning
    2*pi (discrete), or the exact rotation from pick to place and `place_negatives` random ones (exact)."""
    b, _, h, w = batch.obs.shape
    delta = torch.remainder(batch.place_theta - batch.pick_theta, TAU)
    if cfg.method == "discrete":
        n = cfg.place_bins
        rotations = (torch.arange(n, dtype=torch.float32) * TAU / n).expand(b, n)
        bins = torch.round(delta / (TAU / n)).long() % n
    else:
        negatives = torch.rand(b, cfg.place_negatives, generator=generator) * TAU
        rotations = torch.cat([delta[:, None], negatives], dim=1)
        bins = torch.zeros(b, dtype=torch.long)
    logits = model.transport.logits(batch.obs, batch.pick_px, rotations)  # (B, R, H, W)
    r = rotations.shape[1]
    target = bins * h * w + _pixel_targets(batch.place_px, w)
    return F.cross_entropy(logits.reshape(b, r * h * w), target)


def _device(name: str | None) -> torch.device:
    if name is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _save(path: Path, state: dict) -> None:
    _atomic_write(path, lambda tmp: torch.save(state, tmp))


def _latest_checkpoint(out: Path) -> Path | None:
    found = sorted(out.glob("step-*.pt"))
    return found[-1] if found else None


def train(
    data: str | os.PathLike | Demonstrations,
    out: str | os.PathLike,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    episodes: int | None = None,
    device: str | None = None,
    progress: bool = True,
) -> Path:
    """Trains attention and transport on `data` for `train_cfg.steps` steps, writing `step-NNNNNN.pt`
    checkpoints at the snapshot steps and the last step into `out`. Resumes from the newest checkpoint in
    `out` (whose configurations must match). Returns the last checkpoint's path."""
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dev = _device(device)
    torch.manual_seed(train_cfg.seed)
    model = Transporter.new(model_cfg).to(dev)
    opt_a = torch.optim.Adam(model.attention.parameters(), lr=train_cfg.lr)
    opt_t = torch.optim.Adam(model.transport.parameters(), lr=train_cfg.lr)
    generator = torch.Generator().manual_seed(train_cfg.seed)
    start = 0
    latest = _latest_checkpoint(out)
    if latest is not None:
        loaded, ckpt = load_checkpoint(latest, device=str(dev))
        if ckpt["model"] != model_cfg.to_dict() or {k: v for k, v in ckpt["train"].items() if k not in ("steps", "snapshots")} != {
            k: v for k, v in _train_dict(train_cfg).items() if k not in ("steps", "snapshots")
        }:
            raise CheckpointError(f"{latest}: trained with other settings; use another output directory")
        model = loaded
        opt_a = torch.optim.Adam(model.attention.parameters(), lr=train_cfg.lr)
        opt_t = torch.optim.Adam(model.transport.parameters(), lr=train_cfg.lr)
        opt_a.load_state_dict(ckpt["opt_attention"])
        opt_t.load_state_dict(ckpt["opt_transport"])
        generator.set_state(ckpt["generator"])
        start = ckpt["step"]
    if start >= train_cfg.steps:
        return latest
    steps = StepData(demos, model_cfg, episodes)
    (out / "config.json").write_text(json.dumps({"model": model_cfg.to_dict(), "train": _train_dict(train_cfg), "data": str(demos.root), "episodes": steps.episodes}, indent=2))
    snapshots = set(train_cfg.snapshots) | {train_cfg.steps}
    model.attention.train()
    model.transport.train()
    t0 = time.perf_counter()
    last = latest
    for step in range(start + 1, train_cfg.steps + 1):
        index = torch.randint(len(steps), (train_cfg.batch_size,), generator=generator)
        batch = steps.batch(index)
        if train_cfg.augment:
            batch = augment(batch, generator)
        batch = Batch(*(t.to(dev) for t in (batch.obs, batch.pick_px, batch.place_px, batch.pick_theta, batch.place_theta)))
        opt_a.zero_grad()
        la = attention_loss(model, batch, train_cfg, generator)
        la.backward()
        opt_a.step()
        opt_t.zero_grad()
        lt = transport_loss(model, batch, train_cfg, generator)
        lt.backward()
        opt_t.step()
        if progress:
            _progress(step, train_cfg.steps, float(la.detach()), float(lt.detach()), t0, start)
        if step in snapshots:
            last = out / f"step-{step:06d}.pt"
            _save(
                last,
                {
                    "format": CHECKPOINT_FORMAT,
                    "step": step,
                    "model": model_cfg.to_dict(),
                    "train": _train_dict(train_cfg),
                    "attention": model.attention.state_dict(),
                    "transport": model.transport.state_dict(),
                    "opt_attention": opt_a.state_dict(),
                    "opt_transport": opt_t.state_dict(),
                    "generator": generator.get_state(),
                },
            )
    return last


def _train_dict(cfg: TrainConfig) -> dict:
    d = cfg.to_dict()
    d["snapshots"] = list(d["snapshots"])
    return d


def _progress(step: int, total: int, la: float, lt: float, t0: float, start: int, stream=sys.stderr) -> None:
    width = 30
    filled = int(width * step / total)
    rate = (step - start) / max(time.perf_counter() - t0, 1e-9)
    stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] step {step}/{total}, attention loss {la:.3f}, transport loss {lt:.3f}, {rate:.1f} steps/s")
    if step == total:
        stream.write("\n")
    stream.flush()
