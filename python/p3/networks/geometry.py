"""Image-space geometry for the networks, differentiable: rotated crops by bilinear sampling, and
conversions between workspace poses and network pixels.

Conventions (pinned by a test with an asymmetric pattern): tensors are (B, C, H, W) with rows along
world y and columns along world x; rotating a crop by +phi turns its content counter-clockwise in the
world, so an object at yaw theta looks like one at yaw 0 after a rotation by -theta.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from ..grid import from_continuous, to_continuous


def rotated_crops(x: torch.Tensor, centres: torch.Tensor, angles: torch.Tensor, size: int) -> torch.Tensor:
    """Crops of `x` (B, C, H, W) of side `size` (odd) centred on the integer pixels `centres` (B, 2) as
    (row, col), each rotated by every angle of `angles` (B, R) (radians). Returns (B, R, C, size, size);
    outside the image is zero. An `x` of batch 1 serves every centre (several crops of one image)."""
    b = centres.shape[0]
    _, c, h, w = x.shape
    if x.shape[0] not in (1, b):
        raise ValueError(f"rotated_crops: {x.shape[0]} images for {b} centres (expected {b} or 1)")
    r = angles.shape[1]
    half = size // 2
    x = x.contiguous()  # NCHW for the window gather, whatever the caller's memory format
    # An unrotated window large enough to hold the crop at any angle, then bilinear sampling inside it.
    big = int(math.ceil(size * math.sqrt(2.0))) | 1
    pad = big // 2
    padded = F.pad(x, (pad, pad, pad, pad))
    rows = centres[:, 0].long()
    cols = centres[:, 1].long()
    idx = torch.arange(big, device=x.device)
    row_idx = (rows[:, None] + idx[None, :]).clamp(0, h + 2 * pad - 1)  # (B, big)
    col_idx = (cols[:, None] + idx[None, :]).clamp(0, w + 2 * pad - 1)
    image = torch.arange(b, device=x.device) if x.shape[0] == b else torch.zeros(b, dtype=torch.long, device=x.device)
    windows = padded[image[:, None, None], :, row_idx[:, :, None], col_idx[:, None, :]]
    windows = windows.permute(0, 3, 1, 2)  # (B, C, big, big)
    offsets = torch.arange(-half, half + 1, device=x.device, dtype=x.dtype)
    dy, dx = torch.meshgrid(offsets, offsets, indexing="ij")  # output offsets (rows, cols)
    cos, sin = torch.cos(angles), torch.sin(angles)  # (B, R)
    # Output offset o samples the window at R(-phi) o: content turns by +phi.
    sx = cos[..., None, None] * dx + sin[..., None, None] * dy
    sy = -sin[..., None, None] * dx + cos[..., None, None] * dy
    scale = 2.0 / (big - 1)
    grid = torch.stack([(sx + pad) * scale - 1.0, (sy + pad) * scale - 1.0], dim=-1)  # (B, R, S, S, 2)
    sampled = F.grid_sample(
        windows.repeat_interleave(r, dim=0),
        grid.reshape(b * r, size, size, 2),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=True,
    )
    return sampled.view(b, r, c, size, size)


def rotate_maps(x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Square maps `x` (B, C, S, S) with S odd, rotated about their centre pixel by every angle of
    `angles` (B, R): (B, R, C, S, S)."""
    s = x.shape[-1]
    centre = torch.full((x.shape[0], 2), s // 2, device=x.device)
    return rotated_crops(x, centre, angles, s)


def pixels_of(poses: torch.Tensor, bounds, pixel_size: float, shape: tuple[int, int]) -> torch.Tensor:
    """(B, 3) poses (x, y, theta) to (B, 2) integer (row, col), by floor, clamped to the image."""
    row, col = to_continuous(poses[:, 0], poses[:, 1], bounds, pixel_size)
    return torch.stack([torch.floor(row).clamp(0, shape[0] - 1), torch.floor(col).clamp(0, shape[1] - 1)], dim=1).long()


def world_of(pixels: torch.Tensor, bounds, pixel_size: float) -> torch.Tensor:
    """(B, 2) (row, col) to (B, 2) world (x, y) of the pixel centres."""
    x, y = from_continuous(pixels[:, 0].double() + 0.5, pixels[:, 1].double() + 0.5, bounds, pixel_size)
    return torch.stack([x, y], dim=1)
