"""Learning-rate schedules: the rate each update uses, as the optimisers see it."""

import math

import pytest
import torch

from p3 import InvalidParameterError
from p3.config import ModelConfig, TrainConfig
from p3.data import Demonstrations, generate
from p3.model import Transporter
from p3.training import LabelledSteps, TrainingState, train_step


def test_cosine_with_warm_up_rises_then_falls_to_zero():
    cfg = TrainConfig(steps=100, lr=2.0, lr_schedule="cosine", warmup_steps=10)
    assert cfg.lr_at(0) == pytest.approx(2.0 * 0.1 * 0.5 * (1 + math.cos(0)))
    assert cfg.lr_at(9) == pytest.approx(2.0 * 0.5 * (1 + math.cos(math.pi * 0.09)))  # warm-up done at its last step
    assert cfg.lr_at(50) == pytest.approx(1.0)  # half-way down the cosine
    assert cfg.lr_at(100) == 0.0 and cfg.lr_at(250) == 0.0  # stays at 0 past the end
    rates = [cfg.lr_at(s) for s in range(10, 100)]
    assert all(a > b for a, b in zip(rates, rates[1:]))
    constant = TrainConfig(steps=100, lr=2.0)
    assert {constant.lr_at(s) for s in (0, 50, 99)} == {2.0}


def test_every_update_uses_the_scheduled_rate(tmp_path):
    cube = Demonstrations(generate("block-insertion-cube", 1, "train", tmp_path / "cube", render="ortho", progress=False))
    model_cfg = ModelConfig.preset("tiny", transport="qr")
    cfg = TrainConfig(method="exact", steps=6, batch_size=1, lr=1e-3, lr_schedule="cosine", warmup_steps=2)
    state = TrainingState.new(Transporter.new(model_cfg), cfg)
    data = LabelledSteps(cube, model_cfg)
    used = []  # the rate each optimiser has when it steps
    for opt in (state.opt_attention, state.opt_transport):
        step_of = opt.step
        opt.step = lambda *a, _opt=opt, _step=step_of, **k: (used.append(_opt.param_groups[0]["lr"]), _step(*a, **k))[1]
    for step in range(cfg.steps):
        train_step(state, data, cfg, torch.device("cpu"))
        assert used[-2:] == pytest.approx([cfg.lr_at(step)] * 2)
    assert len(used) == 2 * cfg.steps


def test_a_warm_up_longer_than_a_tenth_of_the_run_shrinks_with_it():
    short = TrainConfig(steps=50, lr=1.0, warmup_steps=100)  # a recipe's 100 warm-up steps, a 50-step run
    assert short.lr_at(0) == pytest.approx(1 / 5) and short.lr_at(4) == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [dict(lr_schedule="linear"), dict(warmup_steps=-1), dict(warmup_steps=1.5)])
def test_bad_schedules_are_refused_by_name(bad):
    with pytest.raises(InvalidParameterError, match=next(iter(bad))):
        TrainConfig(**bad)
