"""Synthetic insertion scenes drawn directly as network observations, for learning tests and
diagnostics that must run in seconds: an L block (40 mm tall, no symmetry) at a fixed pick pixel and an
L slot (walls 20 mm tall around an L hole grown by a margin) at a fixed place pixel, both at given yaws,
on the `fast` preset's 12.5 mm grid (80 x 40). Only the yaws vary, so a transport that generalises must
match the block's orientation to the slot's."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from .config import ModelConfig, TrainConfig
from .model import Transporter
from .training import Batch, attention_loss, augment, transport_loss

__all__ = [
    "CROP",
    "H",
    "PICK",
    "PLACE",
    "W",
    "batch",
    "l_mask",
    "pick_batch",
    "pick_rotation_error_deg",
    "place_rotation_error_deg",
    "scene",
    "train_attention",
    "train_transport",
]

H, W, CROP = 80, 40, 17
PICK, PLACE = (20, 20), (58, 20)
ARM = 1.6  # pixels: the L's arms are 2 ARM wide and 5 ARM long (40 and 100 mm at 12.5 mm pixels)


def l_mask(theta: float, centre: tuple[int, int], grow: float = 0.0) -> torch.Tensor:
    """(H, W) mask of an L (no rotational symmetry) turned counter-clockwise by `theta` about the pixel
    centre `centre` (row, col), grown by `grow` pixels on every side."""
    rows, cols = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    dx, dy = cols - (centre[1] + 0.5), rows - (centre[0] + 0.5)
    c, s = math.cos(theta), math.sin(theta)
    u, v = c * dx + s * dy, -s * dx + c * dy  # in the object's frame
    lo, g = -1.5 * ARM - grow, grow
    long_arm = (u > lo) & (u < 3.5 * ARM + g) & (v > lo) & (v < 0.5 * ARM + g)
    short_arm = (u > lo) & (u < 0.5 * ARM + g) & (v > lo) & (v < 3.5 * ARM + g)
    return long_arm | short_arm


def scene(block_yaw: float, slot_yaw: float) -> torch.Tensor:
    """(4, H, W) observation: grey table, a red 40 mm block, a green slot with 20 mm walls."""
    obs = torch.zeros(4, H, W)
    obs[:3] = 0.18
    block = l_mask(block_yaw, PICK)
    wall = l_mask(slot_yaw, PLACE, grow=1.5) & ~l_mask(slot_yaw, PLACE, grow=0.3)
    obs[3][block], obs[0][block] = 0.04, 0.8
    obs[3][wall], obs[1][wall] = 0.02, 0.6
    return obs


def batch(yaws: np.ndarray) -> Batch:
    """Scenes for rows of (block yaw, slot yaw); the gripper picks at the block's corner pixel with yaw
    0, so the label's place rotation is slot yaw - block yaw."""
    b = len(yaws)
    return Batch(
        obs=torch.stack([scene(float(o), float(s)) for o, s in yaws]),
        pick_px=torch.tensor([PICK] * b),
        place_px=torch.tensor([PLACE] * b),
        pick_theta=torch.zeros(b),
        place_theta=torch.tensor(yaws[:, 1] - yaws[:, 0], dtype=torch.float32),
    )


def place_rotation_error_deg(model: Transporter, data: Batch) -> float:
    """Mean error of the best rotation (over every pixel) among 72 candidates, in degrees."""
    n = 72
    rotations = (torch.arange(n) * 2 * math.pi / n).expand(len(data.obs), n)
    with torch.no_grad():
        logits = model.transport.logits(data.obs, data.pick_px, rotations)  # (B, R, H, W)
    best = rotations[0, logits.flatten(2).amax(dim=2).argmax(dim=1)]
    error = torch.remainder(best - (data.place_theta - data.pick_theta) + math.pi, 2 * math.pi) - math.pi
    return math.degrees(float(error.abs().mean()))


def train_transport(
    cfg: ModelConfig,
    steps: int = 300,
    scenes: int = 50,
    seed: int = 0,
    lr: float = 1e-3,
    augmented: bool = False,
    logit_scale: float = 1.0,
    feature_net: Callable[[], torch.nn.Module] | None = None,
) -> tuple[Transporter, float, float]:
    """Trains the transport alone (discrete, batch 4) on `scenes` random scenes; returns the model and
    its mean place rotation error in degrees on those scenes and on 50 held-out ones (chance: 90).
    `feature_net` builds the key and query networks in place of the configured ResNet43s."""
    rng = np.random.default_rng(seed)
    train_set = batch(rng.uniform(-math.pi, math.pi, (scenes, 2)))
    test = batch(rng.uniform(-math.pi, math.pi, (50, 2)))
    torch.manual_seed(seed)
    model = Transporter.new(cfg)
    if feature_net is not None:
        model.transport.key, model.transport.query = feature_net(), feature_net()
    if logit_scale != 1.0:
        plain = model.transport.logits
        model.transport.logits = lambda *args: plain(*args) * logit_scale
    opt = torch.optim.Adam(model.transport.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    tc = TrainConfig(method="discrete")
    for _ in range(steps):
        b = train_set.select(torch.randint(scenes, (4,), generator=g))
        if augmented:
            b = augment(b, g)
        opt.zero_grad()
        transport_loss(model, b, tc, g).backward()
        opt.step()
    return model, place_rotation_error_deg(model, train_set), place_rotation_error_deg(model, test)


def pick_batch(yaws: np.ndarray) -> Batch:
    """Scenes for rows of (block yaw, slot yaw) labelled for picking: the gripper at the block's corner
    pixel with the block's yaw (a grasp is the same turned by pi)."""
    b = batch(yaws)
    b.pick_theta = torch.tensor(yaws[:, 0], dtype=torch.float32)
    return b


def pick_rotation_error_deg(model: Transporter, data: Batch, n: int = 36) -> float:
    """Mean error (mod pi) of the best of `n` pick rotations at the labelled pixel, in degrees."""
    angles = (torch.arange(n) * math.pi / n).expand(len(data.obs), n)
    with torch.no_grad():
        _, maps = model.attention.features(data.obs)
        scores = model.attention.rotation_logits(maps, data.pick_px, angles)
    best = angles[0, scores.argmax(dim=1)]
    error = torch.remainder(best - data.pick_theta + math.pi / 2, math.pi) - math.pi / 2
    return math.degrees(float(error.abs().mean()))


def train_attention(cfg: ModelConfig, steps: int = 200, scenes: int = 50, seed: int = 0, lr: float = 1e-3) -> tuple[Transporter, float, float]:
    """Trains the attention alone (exact, batch 4) on `scenes` random scenes; returns the model and its
    mean pick rotation error in degrees on them and on 50 held-out ones (chance: 45)."""
    rng = np.random.default_rng(seed)
    train_set = pick_batch(rng.uniform(-math.pi, math.pi, (scenes, 2)))
    test = pick_batch(rng.uniform(-math.pi, math.pi, (50, 2)))
    torch.manual_seed(seed)
    model = Transporter.new(cfg)
    opt = torch.optim.Adam(model.attention.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    tc = TrainConfig(method="exact")
    for _ in range(steps):
        b = train_set.select(torch.randint(scenes, (4,), generator=g))
        opt.zero_grad()
        attention_loss(model, b, tc, g).backward()
        opt.step()
    return model, pick_rotation_error_deg(model, train_set), pick_rotation_error_deg(model, test)
