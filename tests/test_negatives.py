"""Exact training's random negatives: near ones sit where asked, the rest keep their old draws."""

import math

import pytest
import torch

from p3 import InvalidParameterError
from p3.config import ModelConfig, TrainConfig
from p3.training.losses import _negatives


def test_without_near_negatives_the_draws_are_the_uniform_ones_of_before():
    # Same generator state, same numbers: runs started before the option resume unchanged.
    cfg = TrainConfig(method="exact")
    drawn = _negatives(torch.tensor([0.3, 2.0]), 35, 2 * math.pi, cfg, torch.Generator().manual_seed(4))
    assert torch.equal(drawn, torch.rand(2, 35, generator=torch.Generator().manual_seed(4)) * 2 * math.pi)


@pytest.mark.parametrize("period", [math.pi, 2 * math.pi])
def test_near_negatives_lie_between_one_degree_and_the_range_on_both_sides(period):
    cfg = TrainConfig(method="exact", near_negatives=12, near_negative_deg=8.0)
    label = torch.tensor([0.001, period - 0.001, 1.0]).repeat(50)  # at both ends of the range: wraps around
    drawn = _negatives(label, 17, period, cfg, torch.Generator().manual_seed(0))
    assert drawn.shape == (150, 17) and bool(((drawn >= 0) & (drawn < period)).all())
    gap = torch.rad2deg(torch.remainder(drawn[:, -12:] - label[:, None] + period / 2, period) - period / 2)
    assert bool((gap.abs() >= 1.0 - 1e-4).all()) and bool((gap.abs() <= 8.0 + 1e-4).all())
    assert (gap > 0).float().mean().item() == pytest.approx(0.5, abs=0.05)  # both sides


@pytest.mark.parametrize(
    "bad", [dict(near_negatives=18), dict(near_negatives=18, symmetric_labels=True), dict(near_negatives=-1), dict(near_negative_deg=0.5)]
)
def test_bad_near_negatives_are_refused_by_name(bad):
    with pytest.raises(InvalidParameterError, match="near_negative"):
        TrainConfig(method="exact", **bad)


def test_the_losses_draw_near_negatives_about_their_own_labels():
    # The pick's about its angle mod pi, the place's about the turn from pick to place mod 2 pi.
    from p3.model import Transporter
    from p3.training import Batch, attention_loss, transport_loss

    cfg = ModelConfig.preset("tiny", transport="qr")
    model = Transporter.new(cfg)
    h, w = cfg.image_shape
    g = torch.Generator().manual_seed(1)
    batch = Batch(
        obs=torch.rand(3, 4, h, w, generator=g), pick_px=torch.tensor([[h // 2, w // 2]] * 3), place_px=torch.tensor([[h // 3, w // 3]] * 3),
        pick_theta=torch.tensor([0.2, 2.9, 4.0]), place_theta=torch.tensor([6.2, 1.0, 4.1]),
    )
    seen = {}
    rotation_logits, logits = model.attention.rotation_logits, model.transport.logits
    model.attention.rotation_logits = lambda maps, px, angles: (seen.setdefault("pick", angles), rotation_logits(maps, px, angles))[1]
    model.transport.logits = lambda obs, px, rotations: (seen.setdefault("place", rotations), logits(obs, px, rotations))[1]
    cfg_train = TrainConfig(method="exact", near_negatives=5)
    attention_loss(model, batch, cfg_train, g)
    transport_loss(model, batch, cfg_train, g)
    for which, label, period in (("pick", torch.remainder(batch.pick_theta, math.pi), math.pi), ("place", torch.remainder(batch.place_theta - batch.pick_theta, 2 * math.pi), 2 * math.pi)):
        angles = seen[which]
        assert torch.allclose(angles[:, 0], label)  # the positive first
        gap = torch.rad2deg(torch.remainder(angles[:, -5:] - label[:, None] + period / 2, period) - period / 2).abs()
        assert bool(((gap >= 1 - 1e-4) & (gap <= 10 + 1e-4)).all()), (which, gap)


def _symmetric_rotations(cfg_train: TrainConfig, order: int, delta: float, samples: int = 40) -> torch.Tensor:
    """The rotations the symmetric transport loss scores for `samples` copies of one place of an
    object of `order` (the demonstrated turn, its J equivalents, then the negatives)."""
    from p3.model import Transporter
    from p3.training import Batch, transport_loss

    cfg = ModelConfig.preset("tiny", transport="qr")
    model = Transporter.new(cfg)
    h, w = cfg.image_shape
    j = 3
    turns = [2 * math.pi * (k + 1) / order for k in range(j)]
    batch = Batch(
        obs=torch.zeros(samples, 4, h, w), pick_px=torch.tensor([[h // 2, w // 2]] * samples), place_px=torch.tensor([[h // 3, w // 3]] * samples),
        pick_theta=torch.zeros(samples), place_theta=torch.full((samples,), delta),
        equivalent_px=torch.tensor([[[h // 3, w // 3]] * j] * samples), equivalent_rotations=torch.tensor([turns] * samples),
        equivalent_valid=torch.tensor([[k + 1 < order for k in range(j)]] * samples),
    )
    seen = {}
    logits = model.transport.logits
    model.transport.logits = lambda obs, px, rotations: (seen.setdefault("place", rotations), logits(obs, px, rotations))[1]
    transport_loss(model, batch, cfg_train, torch.Generator().manual_seed(3))
    return seen["place"]


@pytest.mark.parametrize("order", [2, 4])
def test_symmetric_labels_put_near_negatives_inside_the_margin_and_the_rest_outside(order):
    delta = 0.3
    cfg = TrainConfig(method="exact", symmetric_labels=True, place_negatives=11, near_negatives=4, near_negative_deg=4.0)
    rotations = _symmetric_rotations(cfg, order, delta)
    assert rotations.shape == (40, 1 + 3 + 11 - 3)
    negatives = rotations[:, 4:]
    period = 2 * math.pi / order
    # Distance to the nearest positive (every turn delta + k * period).
    gap = torch.rad2deg((torch.remainder(negatives - delta + period / 2, period) - period / 2).abs())
    far, near = gap[:, :-4], gap[:, -4:]
    assert bool((far >= 5.0 - 1e-3).all())
    assert bool(((near >= 1.0 - 1e-3) & (near <= 4.0 + 1e-3)).all())
    turned = torch.remainder(negatives[:, -4:] - delta, 2 * math.pi)
    assert len(set(torch.round(turned / period).long().remainder(order).flatten().tolist())) == order  # about every positive


def test_symmetric_labels_without_near_negatives_draw_as_before():
    # near_negatives = 0 takes no extra draws: runs started before the option resume unchanged.
    delta = 0.3
    rotations = _symmetric_rotations(TrainConfig(method="exact", symmetric_labels=True, place_negatives=11), 4, delta)
    g = torch.Generator().manual_seed(3)
    u = torch.rand(40, 8, generator=g)
    copies = torch.floor(torch.rand(40, 8, generator=g) * 4)
    margin, period = math.radians(5.0), math.pi / 2
    expected = torch.remainder(delta + margin + u * (period - 2 * margin) + copies * period, 2 * math.pi)
    assert torch.allclose(rotations[:, 4:], expected, atol=1e-6)
