"""Data augmentation of a `Batch`: a random planar rigid motion of the whole scene (`augment`), and the
picked object turned in place (`turn_objects`, not in the paper). Both resample the observation at
the nearest pixel, so heights stay exact, and move the labels with it."""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from .._core import InvalidParameterError
from ..grid import rotate
from .labels import Batch

TAU = 2 * math.pi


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
        x, y = rotate(rc[:, 1] - centre[0], rc[:, 0] - centre[1], phi)  # (x = col, y = row) about the centre
        return torch.stack([y + centre[1] + shift[:, 1], x + centre[0] + shift[:, 0]], dim=1)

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
    if batch.pick_set_rc is not None:
        k = batch.pick_set_rc.shape[1]
        points = moved_rc(batch.pick_set_rc.reshape(b * k, 2), phi.repeat_interleave(k), shift.repeat_interleave(k, dim=0))
        moved_batch.pick_set_rc = points.view(b, k, 2)
        moved_batch.pick_set_valid = batch.pick_set_valid & within(points).view(b, k)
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
        raise InvalidParameterError("turn_objects needs the batch's object_radius (LabelledSteps.batch gives it)")
    if torch.isnan(batch.object_radius).any():
        raise InvalidParameterError("turn_objects needs the picked objects' shapes and poses, which recordings without a scene do not have; train without it")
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
    if batch.pick_set_rc is not None:  # the grasp set turns with the object, about the pick
        ex, ey = rotate(batch.pick_set_rc[..., 1] - pick[:, 1, None], batch.pick_set_rc[..., 0] - pick[:, 0, None], alpha[:, None])
        turned.pick_set_rc = torch.stack([ey + pick[:, 0, None], ex + pick[:, 1, None]], dim=-1)
        turned.pick_set_valid = batch.pick_set_valid & (turned.pick_set_rc[..., 0] >= 0) & (turned.pick_set_rc[..., 0] < h) & (turned.pick_set_rc[..., 1] >= 0) & (turned.pick_set_rc[..., 1] < w)
    return turned

