"""A pick that moved nothing is not repeated (`InferenceConfig.repeat_radius_mm`): on an observation
identical to the one it last picked on, a policy picks away from its earlier picks there; on any other
observation, and with the setting at 0 (the paper's recipes'), as before. Pins the exclusion's geometry, the
memory's reset, the deployable policy's copy of its input, the setting's checks, and that resume files
written before the setting existed keep their key."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest
import torch

import p3
from p3 import recipes
from p3.cli import _inference, build_parser
from p3.config import InferenceConfig, ModelConfig
from p3.evaluation import ModelPolicy, _evaluation_key
from p3.inference import predict_pick
from p3.model import Transporter

CFG = ModelConfig.preset("tiny")
SEARCH = InferenceConfig.iterative().pick


def distance_mm(a, b) -> float:
    return 1000 * math.hypot(a.x - b.x, a.y - b.y)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return Transporter.new(CFG).eval()


@pytest.mark.parametrize("candidates", [1, 8])
def test_the_pick_keeps_its_distance_from_the_picks_to_avoid(model, candidates):
    torch.manual_seed(1)
    obs = torch.rand(1, 4, *CFG.image_shape)
    first, logits = predict_pick(model, obs, SEARCH, candidates=candidates)
    second, _ = predict_pick(model, obs, SEARCH, candidates=candidates, avoid=[first], avoid_mm=30.0)
    half_pixel = 1000 * model.workspace.pixel_size / 2 * math.sqrt(2)  # the sub-pixel step moves within its pixel
    assert distance_mm(second, first) > 30.0 - half_pixel
    third, _ = predict_pick(model, obs, SEARCH, candidates=candidates, avoid=[first, second], avoid_mm=30.0)
    assert min(distance_mm(third, first), distance_mm(third, second)) > 30.0 - half_pixel
    # Without candidates the pick is the best logit left outside the discs.
    if candidates == 1:
        (row, col), = model.workspace.world_to_pixel([[second.x, second.y]])
        ws = model.workspace
        rows, cols = np.meshgrid(np.arange(logits.shape[0]) + 0.5, np.arange(logits.shape[1]) + 0.5, indexing="ij")
        x, y = ws.bounds[0][0] + cols * ws.pixel_size, ws.bounds[1][0] + rows * ws.pixel_size
        outside = 1000 * np.hypot(x - first.x, y - first.y) > 30.0
        best = np.unravel_index(np.argmax(np.where(outside, logits.numpy(), -np.inf)), logits.shape)
        assert (int(row), int(col)) == tuple(int(v) for v in best)
    # Nothing to avoid, a radius of 0, or discs that cover the whole workspace: the plain pick.
    for avoid, mm in (([], 30.0), ([first], 0.0), ([first], 10_000.0)):
        again, _ = predict_pick(model, obs, SEARCH, candidates=candidates, avoid=avoid, avoid_mm=mm)
        assert again.as_array().tolist() == first.as_array().tolist()


def observation(seed: int):
    return p3.make_env("block-insertion-cube", render="ortho").reset(seed)


def test_the_evaluation_policy_moves_on_only_where_the_observation_repeats(model):
    inference = dataclasses.replace(recipes.get("p3-fast").inference, turned_view=False, quarter_views=False, repeat_radius_mm=20.0)
    policy = ModelPolicy(model, inference)
    obs, scene = observation(1), None  # the model's policy reads the observation only
    first = policy.pick(obs, scene)
    second = policy.pick(observation(1), scene)  # another observation of the same scene: the attempt moved nothing
    assert distance_mm(second, first) > 15.0
    other = observation(3)
    fresh = policy.pick(other, scene)
    assert fresh.as_array().tolist() == ModelPolicy(model, inference).pick(other, scene).as_array().tolist()  # a new scene: memory reset
    off = ModelPolicy(model, dataclasses.replace(inference, repeat_radius_mm=0.0))
    assert off.pick(obs, scene).as_array().tolist() == off.pick(obs, scene).as_array().tolist() == first.as_array().tolist()


def test_the_deployable_policy_compares_a_copy_of_what_it_saw(model):
    inference = dataclasses.replace(InferenceConfig.iterative(4, 4, pick_candidates=8), repeat_radius_mm=20.0)
    policy = p3.Policy(model, inference, precision="fp32")
    obs = observation(1)
    height, color = obs.height.copy(), obs.color.copy()
    policy.act(height, color)
    height[0, 0] += 0.01  # the caller refills its buffer in place with a scene where one cell moved: new
    plain = p3.Policy(model, inference, precision="fp32").act(height, color).pick
    assert policy.act(height, color).pick.as_array().tolist() == plain.as_array().tolist()
    again = policy.act(height, color).pick  # the same again: the last attempt moved nothing
    assert distance_mm(again, plain) > 15.0


def test_a_robot_tells_the_policy_which_picks_moved_nothing(model):
    # Off the simulator no two observations are identical; the caller's gripper knows instead.
    inference = InferenceConfig.iterative(4, 4, pick_candidates=8)  # repeat_radius_mm 0
    policy = p3.Policy(model, inference, precision="fp32")
    obs = observation(1)
    first = policy.act(obs.height, obs.color).pick
    assert policy.act(obs.height, obs.color, avoid=[]).pick.as_array().tolist() == first.as_array().tolist()
    away = policy.act(obs.height, obs.color, avoid=[first], avoid_mm=30.0).pick
    half_pixel = 1000 * model.workspace.pixel_size / 2 * math.sqrt(2)
    assert distance_mm(away, first) > 30.0 - half_pixel
    def at(p, mm=None, avoid=(first,)):
        return p.act(obs.height, obs.color, avoid=list(avoid), avoid_mm=mm).pick.as_array().tolist()

    by_default = at(policy)  # 10 mm where the inference sets none
    assert by_default == at(policy, 10.0) != first.as_array().tolist()
    assert at(policy, 1.0) != by_default
    # Where the inference sets a radius, that is the default; and the caller's poses do not enter the
    # policy's own memory of its picks on this observation (only what it picked does).
    remembering = p3.Policy(model, dataclasses.replace(inference, repeat_radius_mm=20.0), precision="fp32")
    assert at(remembering) == at(policy, 20.0) != by_default
    picked = remembering.act(obs.height, obs.color, avoid=[first]).pick
    again = remembering.act(obs.height, obs.color).pick  # the same observation: it moved nothing
    assert again.as_array().tolist() == at(policy, 20.0, avoid=[picked])
    # The cameras' entry point passes them on.
    colors, depths = (list(images) for images in zip(*p3.make_env("block-insertion-cube", render="cameras").reset(1).camera_images))
    cameras = p3.cameras.ravens_default()
    plain_cam = policy.act_from_cameras(cameras, colors, depths).pick
    moved = policy.act_from_cameras(cameras, colors, depths, avoid=[plain_cam], avoid_mm=30.0).pick
    assert distance_mm(moved, plain_cam) > 30.0 - half_pixel
    batch = policy.act(np.stack([obs.height] * 2), np.stack([obs.color] * 2), avoid=[first], avoid_mm=30.0)
    assert [a.pick.as_array().tolist() for a in batch] == [away.as_array().tolist()] * 2
    for bad_avoid in (first, [first.as_array()], "pick"):
        with pytest.raises(p3.InvalidParameterError, match=r"^avoid:"):
            policy.act(obs.height, obs.color, avoid=bad_avoid)
    for bad_mm in (-1.0, math.nan, math.inf, True, "10"):
        with pytest.raises(p3.InvalidParameterError, match="avoid_mm"):
            policy.act(obs.height, obs.color, avoid=[first], avoid_mm=bad_mm)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, True, "10"])
def test_a_bad_radius_is_refused_by_name(bad):
    with pytest.raises(p3.InvalidParameterError, match="repeat_radius_mm"):
        InferenceConfig(repeat_radius_mm=bad)


def test_the_cli_sets_it_and_older_settings_read_as_off():
    args = build_parser().parse_args(["eval", "--model", "m.pt", "--data", "d", "--repeat-radius", "10"])
    assert _inference(args, recipes.get("p3-fast").inference).repeat_radius_mm == 10.0
    args = build_parser().parse_args(["eval", "--model", "m.pt", "--data", "d", "--repeat-radius", "-1"])
    with pytest.raises(SystemExit, match="--repeat-radius"):
        _inference(args, recipes.get("p3-fast").inference)
    stored = recipes.get("p3-fast").inference.to_dict()
    del stored["repeat_radius_mm"]  # a checkpoint of an older p3: trained before the setting, it is off
    assert InferenceConfig.from_dict(stored) == dataclasses.replace(recipes.get("p3-fast").inference, repeat_radius_mm=0.0)
    assert {name: r.inference.repeat_radius_mm for name, r in recipes.RECIPES.items()} == {"p3": 10.0, "p3-fast": 10.0, "c4-fast": 10.0, "paper": 0.0, "baseline": 0.0}


def test_resume_files_written_before_the_setting_keep_their_key(model):
    inference = dataclasses.replace(recipes.get("p3-fast").inference, repeat_radius_mm=0.0)  # as the recipe was then
    older = inference.to_dict()
    del older["repeat_radius_mm"]
    digest = hashlib.sha256(json.dumps([older, model.cfg.to_dict()], sort_keys=True, default=str).encode())
    for module in (model.attention, model.transport):
        for name, tensor in module.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().contiguous().view(-1).view(torch.uint8).numpy().tobytes())
    assert _evaluation_key(model, inference) == digest.hexdigest()
    assert _evaluation_key(model, dataclasses.replace(inference, repeat_radius_mm=10.0)) != digest.hexdigest()
