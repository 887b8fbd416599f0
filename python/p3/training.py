"""Training of the attention and transport modules, independently, with the discrete method (rotation
bins, cross-entropy) or the exact method (the crop rotated exactly to the label as the positive, random
rotations as negatives), SE(2) data augmentation, Adam, batches larger than 1, bf16 autocast where the
processor supports it, snapshots and resuming.

Every tensor a loss builds follows the device of the batch, so one code path trains on the CPU, on CUDA
and on any other device torch has.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from ._core import InvalidParameterError, shape_info
from .config import InferenceConfig, ModelConfig, TrainConfig
from .data import Demonstrations
from .files import atomic_write
from .model import CHECKPOINT_FORMAT, CheckpointError, Transporter, load_checkpoint, prepare_observations, training_device
from .networks import pixels_of

__all__ = [
    "PRECISIONS",
    "Batch",
    "StepData",
    "attention_loss",
    "augment",
    "autocast",
    "average_broken",
    "average_errors",
    "bf16_supported",
    "check_average",
    "crop_centre_offset",
    "latest_checkpoint",
    "resolve_precision",
    "train",
    "transport_loss",
    "turn_objects",
]

TAU = 2 * math.pi
PRECISIONS = ("auto", "fp32", "bf16")


@dataclass
class Batch:
    """Observations (B, 4, H, W) and labels: pick and place pixels (B, 2) (row, col) and angles (B,).

    Optionally `pick_rc` and `place_rc` (B, 2): the labels' continuous pixel coordinates (row, col),
    pixel (i, j) spanning [i, i + 1) x [j, j + 1), for labels between pixel centres (None: the centres);
    and the places equivalent to the demonstrated one under the object's rotational symmetry:
    `equivalent_px` (B, J, 2) gripper pixels of the object turned about its centre by
    `equivalent_rotations` (B, J) radians, where `equivalent_valid` (B, J) (objects of lower order, or
    outside the image, have invalid rows). `object_radius` (B,): the radius in pixels, about the pick, of a
    disc that holds the whole picked object (for `turn_objects`)."""

    obs: torch.Tensor
    pick_px: torch.Tensor
    place_px: torch.Tensor
    pick_theta: torch.Tensor
    place_theta: torch.Tensor
    equivalent_px: torch.Tensor | None = None
    equivalent_rotations: torch.Tensor | None = None
    equivalent_valid: torch.Tensor | None = None
    pick_rc: torch.Tensor | None = None
    place_rc: torch.Tensor | None = None
    object_radius: torch.Tensor | None = None

    def to(self, device: torch.device) -> Batch:
        return Batch(*(None if t is None else t.to(device) for t in self.tensors()))

    def tensors(self) -> tuple:
        return (
            self.obs,
            self.pick_px,
            self.place_px,
            self.pick_theta,
            self.place_theta,
            self.equivalent_px,
            self.equivalent_rotations,
            self.equivalent_valid,
            self.pick_rc,
            self.place_rc,
            self.object_radius,
        )

    def select(self, index: torch.Tensor) -> Batch:
        """The samples at `index` (B',)."""
        return Batch(*(None if t is None else t[index] for t in self.tensors()))

    def continuous(self, which: str) -> torch.Tensor:
        """The continuous (row, col) of the "pick" or "place" label (pixel centres where not given)."""
        rc = self.pick_rc if which == "pick" else self.place_rc
        px = self.pick_px if which == "pick" else self.place_px
        return rc if rc is not None else px.to(torch.float32) + 0.5


def equivalent_places(objects: np.ndarray, picks: np.ndarray, places: np.ndarray, orders: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gripper poses that put the object where the demonstrated place does, up to its symmetry: for
    each step, the object centre `objects` (N, 2) (world, at the pick), the pick and place (N, 3) and
    the order k (N,), the place turned about the object's centre at the place by 2*pi*j/k for
    j = 1 .. k - 1. Returns positions (N, J, 2), rotations (N, J) and validity (N, J), J = max k - 1
    (continuous symmetry, order 0, counts as none)."""
    k = np.where(orders > 0, orders, 1)
    n, j_max = len(k), int(k.max()) - 1
    pos = np.zeros((n, max(j_max, 0), 2))
    rot = np.zeros((n, max(j_max, 0)))
    valid = np.zeros((n, max(j_max, 0)), bool)
    c, s = np.cos(picks[:, 2]), np.sin(picks[:, 2])
    d = objects - picks[:, :2]
    in_gripper = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)  # R(-theta) d
    c, s = np.cos(places[:, 2]), np.sin(places[:, 2])
    centre = places[:, :2] + np.stack([c * in_gripper[:, 0] - s * in_gripper[:, 1], s * in_gripper[:, 0] + c * in_gripper[:, 1]], axis=1)
    arm = places[:, :2] - centre
    for j in range(1, j_max + 1):
        a = 2 * np.pi * j / k
        ca, sa = np.cos(a), np.sin(a)
        pos[:, j - 1] = centre + np.stack([ca * arm[:, 0] - sa * arm[:, 1], sa * arm[:, 0] + ca * arm[:, 1]], axis=1)
        rot[:, j - 1] = a
        valid[:, j - 1] = j < k
    return pos, rot, valid


class StepData:
    """Every step of some demonstrations, at the model's resolution, in memory."""

    def __init__(self, demos: Demonstrations, cfg: ModelConfig, episodes: int | None = None) -> None:
        chosen = list(range(len(demos)))[: episodes if episodes is not None else len(demos)]
        heights, colors, picks, places, centres, orders, circumradii = [], [], [], [], [], [], []
        for i in chosen:
            ep = demos[i]
            heights.append(ep.height[: ep.steps])
            colors.append(ep.color[: ep.steps])
            picks.append(ep.pick)
            places.append(ep.place)
            # The object's pose when the episode began: until it is picked, only pushes move it.
            centres.append(np.array([ep.scene["objects"][int(o)][1][:2] for o in ep.object_index]))
            circumradii.append(np.array([shape_info(ep.scene["objects"][int(o)][0]).circumradius for o in ep.object_index]))
            orders.append(ep.symmetry)
        self.obs = prepare_observations(np.concatenate(heights), np.concatenate(colors), cfg.downsample)
        self.pick = torch.as_tensor(np.concatenate(picks), dtype=torch.float64)
        self.place = torch.as_tensor(np.concatenate(places), dtype=torch.float64)
        pos, rot, valid = equivalent_places(np.concatenate(centres), self.pick.numpy(), self.place.numpy(), np.concatenate(orders))
        self.equivalent_xy = torch.as_tensor(pos)  # (N, J, 2) world
        self.equivalent_rotations = torch.as_tensor(rot, dtype=torch.float32)
        self.equivalent_valid = torch.as_tensor(valid)
        # The picked object lies within its circumradius of its centre, so within this of the pick.
        reach = np.linalg.norm(np.concatenate(centres) - self.pick.numpy()[:, :2], axis=1) + np.concatenate(circumradii)
        self.object_radius = torch.as_tensor(reach / cfg.pixel_size + 1.5, dtype=torch.float32)  # + a margin of 1.5 px
        self.cfg = cfg
        self.episodes = len(chosen)

    def __len__(self) -> int:
        return len(self.obs)

    def batch(self, index: torch.Tensor) -> Batch:
        shape = self.cfg.image_shape
        grid = self.cfg.workspace
        b, j = len(index), self.equivalent_xy.shape[1]
        xy = self.equivalent_xy[index].reshape(b * j, 2)
        (x0, x1), (y0, y1), _ = grid.bounds
        inside = (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
        equivalent_px = pixels_of(torch.cat([xy, torch.zeros(b * j, 1, dtype=xy.dtype)], 1), grid.bounds, grid.pixel_size, shape)
        def continuous(poses: torch.Tensor) -> torch.Tensor:
            return torch.stack([(poses[:, 1] - y0) / grid.pixel_size, (poses[:, 0] - x0) / grid.pixel_size], dim=1).float()

        return Batch(
            obs=self.obs[index],
            pick_px=pixels_of(self.pick[index], grid.bounds, grid.pixel_size, shape),
            place_px=pixels_of(self.place[index], grid.bounds, grid.pixel_size, shape),
            pick_theta=self.pick[index, 2].float(),
            place_theta=self.place[index, 2].float(),
            equivalent_px=equivalent_px.view(b, j, 2),
            equivalent_rotations=self.equivalent_rotations[index],
            equivalent_valid=self.equivalent_valid[index] & inside.view(b, j),
            pick_rc=continuous(self.pick[index]),
            place_rc=continuous(self.place[index]),
            object_radius=self.object_radius[index],
        )


def _pixel_centres(h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(x = col, y = row) of every pixel centre of an h x w image, each (H, W)."""
    rows = torch.arange(h, dtype=torch.float32) + 0.5
    cols = torch.arange(w, dtype=torch.float32) + 0.5
    qy, qx = torch.meshgrid(rows, cols, indexing="ij")
    return qx, qy


def _sample_nearest(obs: torch.Tensor, sx: torch.Tensor, sy: torch.Tensor, padding: str) -> torch.Tensor:
    """The observation (B, C, H, W) sampled, nearest pixel, at (x = col, y = row) points (B, H, W)."""
    h, w = obs.shape[-2:]
    grid = torch.stack([(sx - 0.5) * 2 / (w - 1) - 1, (sy - 0.5) * 2 / (h - 1) - 1], dim=-1)
    return F.grid_sample(obs, grid, mode="nearest", padding_mode=padding, align_corners=True)


def augment(batch: Batch, generator: torch.Generator, tries: int = 10) -> Batch:
    """A random planar rigid motion per sample (rotation about the image centre, uniform; translation
    with a standard deviation of a sixth of the smaller side), applied to the observation (nearest
    sampling, so heights stay exact) and to the labels. Samples whose labels would leave the image keep
    their motion-free version after `tries` draws. Runs on the CPU (the generator's device)."""
    b, _, h, w = batch.obs.shape
    centre = torch.tensor([w / 2.0, h / 2.0])
    phi = torch.zeros(b)
    shift = torch.zeros(b, 2)
    pick_rc, place_rc = batch.continuous("pick").clone(), batch.continuous("place").clone()
    todo = torch.ones(b, dtype=torch.bool)

    def moved_rc(rc: torch.Tensor, phi: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        p = torch.stack([rc[:, 1], rc[:, 0]], dim=1) - centre  # (x = col, y = row) about the centre
        c, s = torch.cos(phi), torch.sin(phi)
        q = torch.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], dim=1) + centre + shift
        return torch.stack([q[:, 1], q[:, 0]], dim=1)

    def moved(px: torch.Tensor, phi: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        return torch.floor(moved_rc(px.to(torch.float32) + 0.5, phi, shift)).long()

    def within(rc: torch.Tensor) -> torch.Tensor:
        return (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)

    for _ in range(tries):
        cand_phi = torch.rand(b, generator=generator) * TAU - math.pi
        cand_shift = torch.randn(b, 2, generator=generator) * (min(h, w) / 6.0)
        a, p = moved_rc(batch.continuous("pick"), cand_phi, cand_shift), moved_rc(batch.continuous("place"), cand_phi, cand_shift)
        inside = within(a) & within(p)
        take = todo & inside
        phi[take], shift[take] = cand_phi[take], cand_shift[take]
        pick_rc[take], place_rc[take] = a[take], p[take]
        todo &= ~inside
        if not todo.any():
            break
    # Output pixel centre q samples the input at R(-phi)(q - centre - shift) + centre.
    qx, qy = _pixel_centres(h, w)
    dx = qx[None] - centre[0] - shift[:, 0, None, None]
    dy = qy[None] - centre[1] - shift[:, 1, None, None]
    c, s = torch.cos(phi)[:, None, None], torch.sin(phi)[:, None, None]
    obs = _sample_nearest(batch.obs, c * dx + s * dy + centre[0], -s * dx + c * dy + centre[1], "zeros")
    moved_batch = Batch(
        obs,
        torch.floor(pick_rc).long(),
        torch.floor(place_rc).long(),
        batch.pick_theta + phi,
        batch.place_theta + phi,
        pick_rc=pick_rc,
        place_rc=place_rc,
        object_radius=batch.object_radius,
    )
    if batch.equivalent_px is not None and batch.equivalent_px.shape[1] > 0:
        j = batch.equivalent_px.shape[1]
        eq = moved(batch.equivalent_px.reshape(b * j, 2), phi.repeat_interleave(j), shift.repeat_interleave(j, dim=0)).view(b, j, 2)
        inside = (eq[..., 0] >= 0) & (eq[..., 0] < h) & (eq[..., 1] >= 0) & (eq[..., 1] < w)
        moved_batch.equivalent_px = eq.clamp(min=0)
        moved_batch.equivalent_px[..., 0].clamp_(max=h - 1)
        moved_batch.equivalent_px[..., 1].clamp_(max=w - 1)
        moved_batch.equivalent_rotations = batch.equivalent_rotations
        moved_batch.equivalent_valid = batch.equivalent_valid & inside
    return moved_batch


def turn_objects(batch: Batch, generator: torch.Generator) -> Batch:
    """Each sample's picked object turned in place by a random angle (uniform): the disc of
    `batch.object_radius` pixels about the pick pixel is rotated about the pick (nearest sampling) and
    the pick's label turns with it. The place label stays: the same gripper pose puts the turned object
    into the same slot, so the transport's label (place minus pick rotation) changes by minus the angle.
    SE(2) augmentation moves a scene rigidly and so keeps each demonstration's object-to-slot
    arrangement, which ten demonstrations let the transport memorise; this changes the arrangement.
    Samples whose disc would leave the image or come within its own radius of the place stay as they
    are. Runs on the CPU (the generator's device)."""
    if batch.object_radius is None:
        raise InvalidParameterError("turn_objects needs the batch's object_radius (StepData.batch gives it)")
    b, _, h, w = batch.obs.shape
    alpha = torch.rand(b, generator=generator) * TAU - math.pi
    pick, place, radius = batch.continuous("pick"), batch.continuous("place"), batch.object_radius
    inside = (pick[:, 0] - radius >= 0) & (pick[:, 0] + radius <= h) & (pick[:, 1] - radius >= 0) & (pick[:, 1] + radius <= w)
    apart = torch.linalg.norm(place - pick, dim=1) > 2 * radius
    alpha = torch.where(inside & apart, alpha, torch.zeros_like(alpha))
    # Output pixel centre q inside the disc samples the input at R(-alpha)(q - pick) + pick, in (x = col,
    # y = row) coordinates as `augment` rotates; outside it samples itself.
    qx, qy = _pixel_centres(h, w)
    dx = qx[None] - pick[:, 1, None, None]
    dy = qy[None] - pick[:, 0, None, None]
    c, s = torch.cos(alpha)[:, None, None], torch.sin(alpha)[:, None, None]
    disc = dx**2 + dy**2 <= radius[:, None, None] ** 2
    sx = torch.where(disc, c * dx + s * dy, dx) + pick[:, 1, None, None]
    sy = torch.where(disc, -s * dx + c * dy, dy) + pick[:, 0, None, None]
    turned = Batch(*batch.tensors())
    turned.obs = _sample_nearest(batch.obs, sx, sy, "border")
    turned.pick_theta = batch.pick_theta + alpha
    return turned


def _pixel_targets(px: torch.Tensor, w: int) -> torch.Tensor:
    return px[:, 0] * w + px[:, 1]


def position_targets(rc: torch.Tensor, h: int, w: int, sigma: float) -> torch.Tensor:
    """Soft position labels (B, H * W): a Gaussian of `sigma` pixels around the continuous label
    positions `rc` (B, 2), sampled at the pixel centres and normalised. Its logarithm is quadratic, so
    a network that fits it has logits whose parabola vertex (`p3.inference.refine_peak`) is the label."""
    rows = torch.arange(h, device=rc.device, dtype=torch.float32) + 0.5
    cols = torch.arange(w, device=rc.device, dtype=torch.float32) + 0.5
    d2 = (rows[None, :, None] - rc[:, 0, None, None]) ** 2 + (cols[None, None, :] - rc[:, 1, None, None]) ** 2  # (B, H, W)
    return torch.softmax(-d2.reshape(len(rc), h * w) / (2 * sigma**2), dim=1)


def crop_centre_offset(batch: Batch, turn: torch.Tensor) -> torch.Tensor:
    """Where the centre of the query crop goes relative to the gripper, in pixels (..., 2) as (row, col),
    when the object turns by `turn` (B,) or (B, J) radians from pick to place: R(turn) (c - p), with c
    the centre of the pick's pixel (where the crop is cut) and p the pick (`ModelConfig.place_anchor`
    "crop": the transport's label is the place plus this)."""
    d = batch.pick_px.to(torch.float32) + 0.5 - batch.continuous("pick")  # (B, 2) (row = y, col = x)
    shape = (-1,) + (1,) * (turn.dim() - 1)
    dy, dx = d[:, 0].view(shape), d[:, 1].view(shape)
    c, s = torch.cos(turn), torch.sin(turn)
    return torch.stack([s * dx + c * dy, c * dx - s * dy], dim=-1)


def _floor_pixels(rc: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """The pixels (..., 2) of continuous (row, col) positions (..., 2), clamped to the image."""
    return torch.stack([torch.floor(rc[..., 0]).clamp(0, h - 1), torch.floor(rc[..., 1]).clamp(0, w - 1)], dim=-1).long()


def _place_label(model: Transporter, batch: Batch, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The transport's position label for a turn `delta` (B,) from pick to place: its continuous (row,
    col) (B, 2) and its pixel (B, 2), for the model's `place_anchor`."""
    if model.cfg.place_anchor == "pick":
        return batch.continuous("place"), batch.place_px
    rc = batch.continuous("place") + crop_centre_offset(batch, delta)
    return rc, _floor_pixels(rc, *model.cfg.image_shape)


def _position_loss(logits: torch.Tensor, batch: Batch, which: str, sigma: float) -> torch.Tensor:
    """Cross-entropy of position logits (B, H, W) against the label: one-hot at its pixel (sigma = 0,
    as in Transporter Networks) or soft around its continuous position."""
    b, h, w = logits.shape
    flat = logits.reshape(b, h * w).float()
    if sigma == 0:
        px = batch.pick_px if which == "pick" else batch.place_px
        return F.cross_entropy(flat, _pixel_targets(px, w))
    return F.cross_entropy(flat, position_targets(batch.continuous(which), h, w, sigma))



def attention_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy of the pick position over pixels plus that of the pick rotation: over `pick_bins`
    bins spanning pi (discrete), or over the exactly rotated crop and `pick_negatives` random ones (exact)."""
    logits, maps = model.attention.features(batch.obs)  # (B, H, W)
    b, h, w = logits.shape
    dev = logits.device
    position = _position_loss(logits, batch, "pick", cfg.position_sigma)
    theta = torch.remainder(batch.pick_theta, math.pi)  # the 2-jaw gripper: angles mod pi
    if cfg.method == "discrete":
        n = cfg.pick_bins
        angles = (torch.arange(n, dtype=torch.float32, device=dev) * math.pi / n).expand(b, n)
        target = torch.round(theta / (math.pi / n)).long() % n
    else:
        # The generator lives on the CPU; its draws follow the batch to its device.
        negatives = torch.rand(b, cfg.pick_negatives, generator=generator).to(dev) * math.pi
        angles = torch.cat([theta[:, None], negatives], dim=1)
        target = torch.zeros(b, dtype=torch.long, device=dev)
    scores = model.attention.rotation_logits(maps, batch.pick_px, angles).float()
    return position + F.cross_entropy(scores, target)


def transport_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy over (rotation, row, col) of the place: the rotations are `place_bins` bins spanning
    2*pi (discrete), or the exact rotation from pick to place and `place_negatives` random ones (exact).
    With `cfg.symmetric_labels` (and a batch that carries its equivalent places) see
    `_symmetric_transport_loss`."""
    if cfg.symmetric_labels and batch.equivalent_px is not None and batch.equivalent_px.shape[1] > 0:
        return _symmetric_transport_loss(model, batch, cfg, generator)
    b, _, h, w = batch.obs.shape
    dev = batch.obs.device
    delta = torch.remainder(batch.place_theta - batch.pick_theta, TAU)
    if cfg.method == "discrete":
        n = cfg.place_bins
        rotations = (torch.arange(n, dtype=torch.float32, device=dev) * TAU / n).expand(b, n)
        bins = torch.round(delta / (TAU / n)).long() % n
    else:
        negatives = torch.rand(b, cfg.place_negatives, generator=generator).to(dev) * TAU
        rotations = torch.cat([delta[:, None], negatives], dim=1)
        bins = torch.zeros(b, dtype=torch.long, device=dev)
    logits = model.transport.logits(batch.obs, batch.pick_px, rotations).float()  # (B, R, H, W)
    r = rotations.shape[1]
    place_rc, place_px = _place_label(model, batch, delta)
    if cfg.position_sigma == 0:
        target = bins * h * w + _pixel_targets(place_px, w)
        return F.cross_entropy(logits.reshape(b, r * h * w), target)
    # The label's rotation, softly at the place: -sum q log p over that rotation's pixels.
    log_p = torch.log_softmax(logits.reshape(b, r * h * w), dim=1).view(b, r, h * w)
    at_rotation = log_p[torch.arange(b, device=dev), bins]  # (B, H * W)
    q = position_targets(place_rc, h, w, cfg.position_sigma)
    return -(q * at_rotation).sum(dim=1).mean()


def _symmetric_transport_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """The transport's cross-entropy when every place equivalent under the object's symmetry is a
    correct answer: the probability of all of them together is maximised (-log of their sum). Discrete:
    the bin of each equivalent rotation at its own place pixel. Exact: the J equivalent rotations join the
    demonstrated one as positives, and the negatives (`place_negatives` - J of them, so the cost is
    unchanged) are drawn at least 5 degrees from every positive."""
    b, _, h, w = batch.obs.shape
    dev = batch.obs.device
    delta = torch.remainder(batch.place_theta - batch.pick_theta, TAU)
    eq_rot = torch.remainder(delta[:, None] + batch.equivalent_rotations, TAU)  # (B, J)
    j = eq_rot.shape[1]
    positives_px = torch.cat([batch.place_px[:, None], batch.equivalent_px], dim=1)  # (B, 1 + J, 2)
    if model.cfg.place_anchor == "crop":
        # Each positive moved to where the crop's centre goes under its own turn (equivalent places are
        # known to the pixel only, so the shift is added to their pixels' centres).
        turns = torch.cat([delta[:, None], eq_rot], dim=1)  # (B, 1 + J)
        rc = torch.cat([batch.continuous("place")[:, None], batch.equivalent_px.to(torch.float32) + 0.5], dim=1) + crop_centre_offset(batch, turns)
        positives_px = _floor_pixels(rc, h, w)
    valid = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=dev), batch.equivalent_valid], dim=1)
    if cfg.method == "discrete":
        n = cfg.place_bins
        rotations = (torch.arange(n, dtype=torch.float32, device=dev) * TAU / n).expand(b, n)
        bins = torch.round(torch.cat([delta[:, None], eq_rot], dim=1) / (TAU / n)).long() % n  # (B, 1 + J)
    else:
        margin = math.radians(5.0)
        # Positives repeat with the period 2*pi / k (the first equivalent rotation; 2*pi for an object
        # without symmetry); a negative is an offset in [margin, period - margin] from the demonstrated
        # rotation plus a random whole number of periods.
        period = torch.where(batch.equivalent_rotations[:, 0] > 0, batch.equivalent_rotations[:, 0], torch.full((b,), TAU, device=dev))
        count = max(cfg.place_negatives - j, 1)
        u = torch.rand(b, count, generator=generator).to(dev)
        copies = torch.floor(torch.rand(b, count, generator=generator).to(dev) * torch.round(TAU / period)[:, None])
        offset = margin + u * (period[:, None] - 2 * margin)
        negatives = torch.remainder(delta[:, None] + offset + copies * period[:, None], TAU)
        rotations = torch.cat([delta[:, None], eq_rot, negatives], dim=1)
        bins = torch.arange(1 + j, device=dev).expand(b, 1 + j)
    logits = model.transport.logits(batch.obs, batch.pick_px, rotations).float()  # (B, R, H, W)
    r = rotations.shape[1]
    log_p = torch.log_softmax(logits.reshape(b, r * h * w), dim=1)
    targets = bins * h * w + _pixel_targets(positives_px.reshape(-1, 2), w).view(b, 1 + j)
    picked = log_p.gather(1, targets).masked_fill(~valid, -math.inf)
    return -torch.logsumexp(picked, dim=1).mean()


def bf16_supported(device: torch.device) -> bool:
    """Whether `device` runs bf16 matrix products natively: AVX-512 BF16 or AMX on a CPU; CUDA devices
    that report bf16 support."""
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        probes = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
        return any(p is not None and p() for p in probes)
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """"auto" becomes "bf16" where `device` supports it natively and "fp32" elsewhere; asking for "bf16"
    where it is not supported raises `InvalidParameterError`."""
    if precision not in PRECISIONS:
        raise InvalidParameterError(f"invalid precision: expected one of {', '.join(map(repr, PRECISIONS))}, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_supported(device) else "fp32"
    if precision == "bf16" and not bf16_supported(device):
        raise InvalidParameterError(
            f"invalid precision: 'bf16' needs native bf16 support (AVX-512 BF16 or AMX on a CPU, a bf16-capable GPU); {device} has none; use 'fp32' or 'auto'"
        )
    return precision


def autocast(precision: str, device: torch.device) -> AbstractContextManager:
    """The autocast context of a resolved precision: bf16 convolutions, fp32 elsewhere (the losses and the
    FFT correlation cast to fp32 themselves)."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return nullcontext()


RESUME_FILE = "resume.pt"


def data_fingerprint(demos: Demonstrations, episodes: int | None = None) -> dict:
    """What a checkpoint records of the demonstrations it was trained on: their directory, task and the
    episode files used (a resumed run must see the same task and at least those files; the directory
    may move)."""
    chosen = demos.paths[: episodes if episodes is not None else len(demos)]
    return {"path": str(demos.root.resolve()), "task": demos.task, "episodes": [p.name for p in chosen]}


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

    @staticmethod
    def new(model: Transporter, train_cfg: TrainConfig) -> TrainingState:
        return TrainingState(
            model,
            torch.optim.Adam(model.attention.parameters(), lr=train_cfg.lr),
            torch.optim.Adam(model.transport.parameters(), lr=train_cfg.lr),
            torch.Generator().manual_seed(train_cfg.seed),
            averaged=copy.deepcopy(model) if train_cfg.ema > 0 else None,
        )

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
        if data is not None and before is not None and (before["task"] != data["task"] or not set(before["episodes"]) <= set(data["episodes"])):
            raise CheckpointError(
                f"{path}: trained on other demonstrations ({before['task']}, {len(before['episodes'])} episodes from {before['path']}) than "
                f"{data['path']} ({data['task']}, {len(data['episodes'])} episodes); use another output directory"
            )
        state = TrainingState.new(model, train_cfg)
        state.opt_attention.load_state_dict(ckpt["opt_attention"])
        state.opt_transport.load_state_dict(ckpt["opt_transport"])
        state.generator.set_state(ckpt["generator"])
        state.step = ckpt["step"]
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
            "step": self.step,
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
# average is off by tens of millimetres, a healthy one within a millimetre of the last iterate).
AVERAGE_TOLERANCE_MM = 5.0
AVERAGE_TOLERANCE_DEG = 10.0


def average_errors(averaged: Transporter, last: Transporter, demos: Demonstrations, episodes: int | None = None) -> dict[str, dict[str, float]]:
    """The mean errors (mm, degrees) of each module on the training demonstrations themselves (replayed
    along the oracle's trajectories, plain discrete inference), with the averaged weights and with the
    last iterate: `{module: {"averaged_mm", "averaged_deg", "last_mm", "last_deg"}}`."""
    from .config import InferenceConfig
    from .evaluation import evaluate_module  # evaluation imports the simulator; only needed here

    result: dict[str, dict[str, float]] = {}
    for module in ("attention", "transport"):
        row = {}
        for name, model in (("averaged", averaged), ("last", last)):
            summary = evaluate_module(model, demos, module, InferenceConfig.discrete(), episodes)["summary"]
            row[f"{name}_mm"], row[f"{name}_deg"] = summary[f"{module}_mm"], summary[f"{module}_deg"]
        result[module] = row
    return result


def average_broken(errors: dict[str, float]) -> bool:
    """Whether one module's `average_errors` show broken averaged weights."""
    return errors["averaged_mm"] > errors["last_mm"] + AVERAGE_TOLERANCE_MM or errors["averaged_deg"] > errors["last_deg"] + AVERAGE_TOLERANCE_DEG


def check_average(state: TrainingState, demos: Demonstrations, episodes: int | None = None) -> list[dict]:
    """Restarts the average of every trained module whose averaged weights have broken (see
    `AVERAGE_TOLERANCE_MM`): a sudden move of the weights inside the average's window leaves an average
    of weights from both sides that fits neither. Returns one record per module, with `restarted`."""
    if state.averaged is None:
        raise InvalidParameterError("this training state keeps no weight average")
    errors = average_errors(state.averaged, state.model, demos, episodes)
    state.model.attention.train()  # evaluation left the weights in eval mode
    state.model.transport.train()
    records = []
    for module, e in errors.items():
        broken = average_broken(e)
        if broken:
            getattr(state.averaged, module).load_state_dict(getattr(state.model, module).state_dict())
        records.append({"step": state.step, "module": module, **{k: round(v, 4) for k, v in e.items()}, "restarted": broken})
    return records


def train_step(state: TrainingState, data: StepData, cfg: TrainConfig, device: torch.device, precision: str = "fp32") -> tuple[float, float]:
    """One weight update of each module of `cfg.modules` on one batch; returns the two losses (NaN for
    a module not trained)."""
    index = torch.randint(len(data), (cfg.batch_size,), generator=state.generator)
    batch = data.batch(index)
    if cfg.turn_objects:
        batch = turn_objects(batch, state.generator)
    if cfg.augment:
        batch = augment(batch, state.generator)
    batch = batch.to(device)
    if precision == "bf16":
        batch.obs = batch.obs.contiguous(memory_format=torch.channels_last)
    losses = []
    for module, loss_of, opt in (("attention", attention_loss, state.opt_attention), ("transport", transport_loss, state.opt_transport)):
        if module not in cfg.modules:
            losses.append(float("nan"))  # not trained: no loss
            continue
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
    if precision == "bf16":
        # NHWC is what makes bf16 fast on AMX; in fp32 it gains little, and torch 2.15's oneDNN crashes
        # in the backward pass of some small fp32 NHWC convolutions.
        state.model.to_channels_last()
        if state.averaged is not None:
            state.averaged.to_channels_last()
    steps = StepData(demos, model_cfg, episodes)
    run = {**extra, "model": model_cfg.to_dict(), "train": train_cfg.to_dict(), "device": str(dev), "precision": precision}
    atomic_write(out / "config.json", lambda p: p.write_text(json.dumps(run, indent=2)))
    snapshots = set(train_cfg.snapshots) | {train_cfg.steps}
    state.model.attention.train()
    state.model.transport.train()
    t0, start = time.perf_counter(), state.step
    while state.step < train_cfg.steps:
        la, lt = train_step(state, steps, train_cfg, dev, precision)
        if progress:
            _progress(state.step, train_cfg.steps, la, lt, t0, start)
        if on_step is not None:
            on_step(state.step, train_cfg.steps, la, lt)
        if state.averaged is not None and train_cfg.average_check_every and state.step % train_cfg.average_check_every == 0:
            _record_average_check(out, check_average(state, demos, episodes))
        if state.step in snapshots:
            latest = state.save(out / f"step-{state.step:06d}.pt", model_cfg, train_cfg, extra)
        elif resume_every and state.step % resume_every == 0:
            state.save(out / RESUME_FILE, model_cfg, train_cfg, extra)
    (out / RESUME_FILE).unlink(missing_ok=True)  # the last snapshot holds the final state
    return latest


AVERAGE_CHECKS_FILE = "average-checks.json"


def _record_average_check(out: Path, records: list[dict]) -> None:
    """Appends one step's checks to `average-checks.json` in the run directory and reports every
    restart (always: it changes the model)."""
    path = out / AVERAGE_CHECKS_FILE
    done = [r for r in (json.loads(path.read_text()) if path.exists() else []) if r["step"] != records[0]["step"]]  # a resumed run redoes its step
    atomic_write(path, lambda p: p.write_text(json.dumps(done + records, indent=2)))
    for r in records:
        if r["restarted"]:
            sys.stderr.write(
                f"\nstep {r['step']}: the {r['module']}'s averaged weights broke on the training demonstrations "
                f"({r['averaged_mm']:.1f} mm / {r['averaged_deg']:.1f} deg against the last iterate's {r['last_mm']:.1f} mm / "
                f"{r['last_deg']:.1f} deg); its average restarts from the last iterate\n"
            )


def _progress(step: int, total: int, la: float, lt: float, t0: float, start: int, stream=sys.stderr) -> None:
    width = 30
    filled = int(width * step / total)
    elapsed = max(time.perf_counter() - t0, 1e-9)
    rate = (step - start) / elapsed
    eta = (total - step) / max(rate, 1e-9)
    losses = "".join(f"{name} loss {v:.3f}, " for name, v in (("attention", la), ("transport", lt)) if v == v)  # NaN: not trained
    stream.write(
        f"\r[{'#' * filled}{'.' * (width - filled)}] step {step}/{total}, {losses}"
        f"{1 / max(rate, 1e-9):.2f} s/step, {eta / 60:.0f} min left "
    )
    if step == total:
        stream.write("\n")
    stream.flush()
