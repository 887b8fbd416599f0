"""Learning tests: small settings in which a module must learn rotations that generalise to held-out
scenes, with thresholds chance cannot reach. They fail when learning breaks (the transport without the
backbone's skip connections memorises its training yaws and is at chance on new ones: RESULTS.md).

The scenes (`p3.synthetic`) are drawn directly as observations: an L block at a fixed pick pixel and an
L slot at a fixed place pixel, at uniform random yaws, on a 12.5 mm grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from p3 import synthetic
from p3.config import ModelConfig
from p3.model import Transporter
from p3.training import turn_objects
from p3.synthetic import CROP, PLACE, batch, l_mask, place_rotation_error_deg
from stand_ins import Channel


def train_transport(skips: bool, steps: int = 300) -> tuple[float, float]:
    """The mean place rotation errors (degrees) on the 50 training scenes and on 50 new ones after
    `steps` steps (0: the untrained model, the same initial weights)."""
    cfg = ModelConfig(transport="qr", downsample=4, crop_size=CROP, width=0.125, skips=skips)
    _, train_deg, test_deg = synthetic.train_transport(cfg, steps=steps, scenes=50)
    return train_deg, test_deg


@pytest.mark.parametrize("turned", [False, True])
def test_the_scene_labels_are_consistent_with_the_transport_geometry(turned):
    """With the raw block mask as query and the raw slot hole as key, the correlation already peaks at
    the labelled rotation: the labels follow the transport's rotation convention, also after the block
    was turned in place (`turn_objects`) with its label."""

    rng = np.random.default_rng(1)
    yaws = rng.uniform(-math.pi, math.pi, (10, 2))
    data = batch(yaws)
    # Channel 2 holds the slot's hole, channel 0 the block (both scaled so that they dominate).
    for k, (_, slot_yaw) in enumerate(yaws):
        data.obs[k, 2] = l_mask(float(slot_yaw), PLACE, grow=0.3).float() * 10
    data.obs[:, 0] = data.obs[:, 3] * 250  # the block's height, 10 where it stands
    if turned:
        data.object_radius = torch.full((len(yaws),), 8.0)  # the L reaches about 6 px from its corner
        data = turn_objects(data, torch.Generator().manual_seed(0))
        assert float((data.pick_theta.abs() > 0.3).float().mean()) > 0.5
    model = Transporter.new(ModelConfig(transport="qr", downsample=4, crop_size=CROP, width=0.125, key_channels=1))
    model.transport.key, model.transport.query = Channel(2), Channel(0)
    model.transport.norm = torch.nn.Identity()
    assert place_rotation_error_deg(model, data) < 6.0


@pytest.mark.slow
def test_the_transport_learns_place_rotations_that_generalise():
    train_deg, test_deg = train_transport(skips=True)
    # Chance is 90 degrees for an object without symmetry; measured: about 2 on training, 7 on new scenes.
    assert train_deg < 15.0, train_deg
    assert test_deg < 25.0, test_deg


@pytest.mark.slow
def test_the_plain_hourglass_memorises_instead():
    """The diagnosis of RESULTS.md, pinned: without skips the same training fits its scenes and stays
    near chance on new ones. Fitting is measured against the same model untrained, which is at chance
    on its training scenes as well. 600 steps, not the 300 of the test above: at 300 the fit depends
    on the processor (14 degrees on a Xeon, 30 on an AMD EPYC, both in fp32), at 600 it is clear on both."""
    untrained_deg, _ = train_transport(skips=False, steps=0)
    train_deg, test_deg = train_transport(skips=False, steps=600)
    # Measured on the EPYC: untrained 81 degrees on the training scenes; after 600 steps 9 on them and
    # 91 on new ones (after 300: 30 and 84; on the Xeon after 300: 14 and 74).
    assert untrained_deg > 60.0, untrained_deg
    assert train_deg < 30.0 and train_deg < untrained_deg / 3, (train_deg, untrained_deg)
    assert test_deg > 45.0, test_deg


@pytest.mark.slow
def test_the_attention_learns_pick_rotations_that_generalise():
    cfg = ModelConfig(attention="ic", downsample=4, crop_size=CROP, width=0.125)
    _, train_deg, test_deg = synthetic.train_attention(cfg, steps=150)
    # Chance is 45 degrees (grasps repeat every 180).
    assert train_deg < 10.0, train_deg
    assert test_deg < 12.0, test_deg
