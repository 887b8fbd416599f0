"""Learning tests: small settings in which a module must learn rotations that generalise to held-out
scenes, with thresholds chance cannot reach. They fail when learning breaks (the transport without the
backbone's skip connections memorises its training yaws and is at chance on new ones: RESULTS.md).

The scenes are drawn directly as observations: an L block (40 mm tall) at the pick pixel and an L slot
(walls 20 mm tall around an L hole grown by a margin) at the place pixel, both at uniform random yaws,
at 12.5 mm network pixels (the `fast` preset's grid)."""

from __future__ import annotations

import math

import numpy as np
import torch

from p3.config import ModelConfig, TrainConfig
from p3.model import Transporter
from p3.training import Batch, transport_loss

H, W, CROP = 80, 40, 17
PICK, PLACE = (20, 20), (58, 20)
ARM = 1.6  # half-width of an arm in pixels; the long side is 5 arms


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


def train_transport(skips: bool, steps: int = 300, scenes: int = 50, seed: int = 0) -> tuple[float, float]:
    """Trains the transport alone (qr, discrete) on `scenes` random scenes; returns the mean place
    rotation error in degrees on them and on 50 held-out ones."""
    rng = np.random.default_rng(seed)
    train_yaws = rng.uniform(-math.pi, math.pi, (scenes, 2))
    test = batch(rng.uniform(-math.pi, math.pi, (50, 2)))
    train_set = batch(train_yaws)
    torch.manual_seed(seed)
    cfg = ModelConfig(transport="qr", downsample=4, crop_size=CROP, width=0.125, skips=skips)
    model = Transporter.new(cfg)
    opt = torch.optim.Adam(model.transport.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    tc = TrainConfig(method="discrete")
    for _ in range(steps):
        i = torch.randint(scenes, (4,), generator=g)
        b = Batch(train_set.obs[i], train_set.pick_px[i], train_set.place_px[i], train_set.pick_theta[i], train_set.place_theta[i])
        opt.zero_grad()
        transport_loss(model, b, tc, g).backward()
        opt.step()
    return place_rotation_error_deg(model, train_set), place_rotation_error_deg(model, test)


def test_the_scene_labels_are_consistent_with_the_transport_geometry():
    """With the raw block mask as query and the raw slot hole as key, the correlation already peaks at
    the labelled rotation: the labels follow the transport's rotation convention."""

    class Channel(torch.nn.Module):
        def __init__(self, channel: int) -> None:
            super().__init__()
            self.channel = channel

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x[:, self.channel : self.channel + 1]

    rng = np.random.default_rng(1)
    yaws = rng.uniform(-math.pi, math.pi, (10, 2))
    data = batch(yaws)
    # Channel 2 holds the slot's hole, channel 0 the block (both scaled so that they dominate).
    for k, (_, slot_yaw) in enumerate(yaws):
        data.obs[k, 2] = l_mask(float(slot_yaw), PLACE, grow=0.3).float() * 10
    data.obs[:, 0] = data.obs[:, 3] * 250  # the block's height, 10 where it stands
    model = Transporter.new(ModelConfig(transport="qr", downsample=4, crop_size=CROP, width=0.125, key_channels=1))
    model.transport.key, model.transport.query = Channel(2), Channel(0)
    model.transport.norm = torch.nn.Identity()
    assert place_rotation_error_deg(model, data) < 6.0


def test_the_transport_learns_place_rotations_that_generalise():
    train_deg, test_deg = train_transport(skips=True)
    # Chance is 90 degrees for an object without symmetry; measured: about 2 on training, 7 on new scenes.
    assert train_deg < 15.0, train_deg
    assert test_deg < 25.0, test_deg


def test_the_plain_hourglass_memorises_instead():
    """The diagnosis of RESULTS.md, pinned: without skips the same training fits its scenes and stays
    near chance on new ones."""
    train_deg, test_deg = train_transport(skips=False)
    assert test_deg > 45.0, test_deg
