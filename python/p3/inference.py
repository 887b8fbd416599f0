"""Inference: the pick (position, then rotation) and the place (position and rotation together) of a
trained model, with discrete rotation bins or the iterative search of the paper. Inference does not
need the training method that made the weights."""

from __future__ import annotations

import math

import torch

from ._core import SE2
from .config import InferenceConfig, RotationSearch
from .model import Transporter
from .networks import pixels_of, world_of
from .networks.transport import correlate

__all__ = ["candidate_angles", "predict", "predict_pick", "predict_place"]


def candidate_angles(search: RotationSearch, span: float, iteration: int, best: float) -> list[float]:
    """Angles of one round: the first spans `[0, span)` in `n` steps; each next one has the step divided
    by `scale` and is centred on the last round's best angle."""
    n = search.n
    step = span / n
    if iteration == 0:
        return [k * step for k in range(n)]
    step /= search.scale**iteration
    return [best + (k - (n - 1) / 2) * step for k in range(n)]


def _rounds(search: RotationSearch) -> int:
    return search.iterations if search.method == "iterative" else 1


@torch.no_grad()
def predict_pick(model: Transporter, obs: torch.Tensor, search: RotationSearch) -> tuple[SE2, torch.Tensor]:
    """The pick of one observation (1, 4, H, W): its gripper pose and the position logits (H, W)."""
    logits, maps = model.attention.features(obs)
    h, w = logits.shape[-2:]
    flat = int(torch.argmax(logits.reshape(-1)))
    px = torch.tensor([[flat // w, flat % w]], device=obs.device)
    best = 0.0
    for i in range(_rounds(search)):
        angles = torch.tensor([candidate_angles(search, math.pi, i, best)], dtype=obs.dtype, device=obs.device)
        scores = model.attention.rotation_logits(maps, px, angles)[0]
        best = float(angles[0, int(torch.argmax(scores))])
    ws = model.workspace
    xy = world_of(px.cpu(), ws.bounds, ws.pixel_size)[0]
    return SE2(float(xy[0]), float(xy[1]), math.remainder(best, math.pi)), logits[0]


@torch.no_grad()
def predict_place(model: Transporter, obs: torch.Tensor, pick: SE2, search: RotationSearch) -> tuple[SE2, torch.Tensor]:
    """The place of one observation (1, 4, H, W) for the gripper at `pick`: its pose and the last
    round's logits (R, H, W). Every round re-estimates position and rotation together."""
    ws = model.workspace
    pose = torch.from_numpy(pick.as_array()[None, :])
    pick_px = pixels_of(pose, ws.bounds, ws.pixel_size, model.cfg.image_shape).to(obs.device)
    keys, base = model.transport.encode(obs, pick_px)
    best, px = 0.0, None
    for i in range(_rounds(search)):
        rotations = torch.tensor([candidate_angles(search, 2 * math.pi, i, best)], dtype=obs.dtype, device=obs.device)
        logits = correlate(keys, model.transport.queries(base, pick_px, rotations))[0]  # (R, H, W)
        r, h, w = logits.shape
        flat = int(torch.argmax(logits.reshape(-1)))
        best = float(rotations[0, flat // (h * w)])
        px = torch.tensor([[(flat % (h * w)) // w, flat % w]])
    xy = world_of(px, ws.bounds, ws.pixel_size)[0]
    return SE2(float(xy[0]), float(xy[1]), pick.theta + best), logits


def predict(model: Transporter, obs: torch.Tensor, cfg: InferenceConfig) -> tuple[SE2, SE2]:
    """Pick and place of one observation (1, 4, H, W)."""
    pick, _ = predict_pick(model, obs, cfg.pick)
    place, _ = predict_place(model, obs, pick, cfg.place)
    return pick, place
