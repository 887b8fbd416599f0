"""Exact training's random negatives: near ones sit where asked, the rest keep their old draws."""

import math

import pytest
import torch

from p3 import InvalidParameterError
from p3.config import TrainConfig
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
    "bad", [dict(near_negatives=18), dict(near_negatives=-1), dict(near_negatives=2, symmetric_labels=True), dict(near_negative_deg=0.5)]
)
def test_bad_near_negatives_are_refused_by_name(bad):
    with pytest.raises(InvalidParameterError, match="near_negative"):
        TrainConfig(method="exact", **bad)
