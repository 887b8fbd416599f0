"""`p3.Policy`: a checkpoint as a deployable policy. It acts as `predict` does, says how sure it is,
takes batches and camera images, and refuses observations that do not fit its workspace."""

from __future__ import annotations

import numpy as np
import pytest

import p3
from p3 import recipes
from p3.config import InferenceConfig
from p3.data import generate
from p3.inference import predict
from p3.model import load_checkpoint, prepare_observations
from p3.training import train


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy")
    demos = generate("block-insertion-cube", 1, "train", root / "demos", render="ortho", progress=False)
    recipe = recipes.get("p3")
    return train(demos, root / "model", recipe.model_config("tiny"), recipe.train_config(steps=2), progress=False, recipe="p3", inference=recipe.inference)


@pytest.fixture(scope="module")
def observation():
    env = p3.make_env("block-insertion-cube", render="cameras")
    return env.reset(1)


def test_policy_acts_as_predict_does_with_the_recorded_inference(checkpoint, observation):
    policy = p3.Policy.load(checkpoint, precision="fp32")
    assert policy.inference == recipes.get("p3").inference and str(policy.device) == "cpu"
    action = policy.act(observation.height, observation.color, maps=True)
    model, _ = load_checkpoint(checkpoint)
    pick, place = predict(model.eval(), prepare_observations(observation.height, observation.color, model.cfg.downsample), policy.inference)
    np.testing.assert_allclose(action.pick.as_array(), pick.as_array(), atol=1e-9)
    np.testing.assert_allclose(action.place.as_array(), place.as_array(), atol=1e-9)
    assert 0 < action.pick_confidence <= 1 and 0 < action.place_confidence <= 1
    h, w = model.cfg.image_shape
    assert action.pick_logits.shape == (h, w) and action.place_logits.shape == (policy.inference.place.n, h, w)
    probability = np.exp(action.pick_logits - action.pick_logits.max())
    assert action.pick_confidence == pytest.approx(probability.max() / probability.sum(), rel=1e-5)
    assert policy.act(observation.height, observation.color).pick_logits is None  # maps only when asked


def test_a_batch_gives_one_action_per_observation(checkpoint, observation):
    policy = p3.Policy.load(checkpoint, precision="fp32")
    other = p3.make_env("block-insertion-cube", render="ortho").reset(3)
    actions = policy.act(np.stack([observation.height, other.height]), np.stack([observation.color, other.color]))
    assert isinstance(actions, list) and len(actions) == 2
    for action, obs in zip(actions, (observation, other)):
        np.testing.assert_allclose(action.pick.as_array(), policy.act(obs.height, obs.color).pick.as_array(), atol=1e-9)


def test_camera_images_are_fused_into_the_workspace_first(checkpoint, observation):
    policy = p3.Policy.load(checkpoint, precision="fp32")
    colors, depths = zip(*observation.camera_images)
    action = policy.act_from_cameras(p3.cameras.ravens_default(), list(colors), list(depths))
    height, color = p3.projection.fuse(p3.cameras.ravens_default(), list(colors), list(depths), policy.workspace)
    # A fresh policy: this one remembers its pick on that scene and would now pick away from it (the recipe's repeat radius).
    again = p3.Policy.load(checkpoint, precision="fp32").act(height, color)
    np.testing.assert_allclose(action.pick.as_array(), again.pick.as_array(), atol=1e-9)


def test_observations_that_do_not_fit_are_refused_by_name(checkpoint, observation):
    policy = p3.Policy.load(checkpoint, precision="fp32")
    h, c = observation.height, observation.color
    with pytest.raises(p3.ShapeError, match=r"height: expected shape \(320, 160\).*got \(160, 80\)"):
        policy.act(h[::2, ::2], c[::2, ::2])
    with pytest.raises(p3.ShapeError, match="color"):
        policy.act(h, c[:, :-1])
    with pytest.raises(p3.DTypeError, match="color: expected dtype uint8"):
        policy.act(h, c.astype(np.float32))
    bad = h.copy()
    bad[3, 4] = np.nan
    with pytest.raises(p3.NonFiniteError, match="1 values are not finite"):
        policy.act(bad, c)


def test_an_explicit_inference_overrides_the_recorded_one(checkpoint):
    policy = p3.Policy.load(checkpoint, inference=InferenceConfig.discrete(), precision="fp32")
    assert policy.inference == InferenceConfig.discrete()


def test_bf16_where_supported_gives_a_valid_action(checkpoint, observation):
    from p3.training import bf16_supported
    import torch

    if not bf16_supported(torch.device("cpu")):
        pytest.skip("this CPU has no native bf16")
    policy = p3.Policy.load(checkpoint)  # precision "auto"
    assert policy.precision == "bf16"
    action = policy.act(observation.height, observation.color)
    assert np.isfinite(action.pick.as_array()).all() and 0 < action.place_confidence <= 1


def test_the_policy_and_the_evaluations_read_the_quarter_views(checkpoint, observation, monkeypatch):
    """The quarter views reach inference from every caller: `p3.Policy` acts as `predict` with them
    (and not as without them), and the evaluations ask for the four turns of the scene."""
    import dataclasses

    from p3 import inference as inference_module
    from p3.evaluation import evaluate, evaluate_recorded
    from p3.inference import predict_pick

    four = dataclasses.replace(recipes.get("p3").inference, quarter_views=True)
    policy = p3.Policy.load(checkpoint, inference=four, precision="fp32")
    action = policy.act(observation.height, observation.color, maps=True)
    model, _ = load_checkpoint(checkpoint)
    x = prepare_observations(observation.height, observation.color, model.cfg.downsample)
    _, logits = predict_pick(model.eval(), x, four.pick, turned_view=True, quarter_views=True)
    _, two = predict_pick(model, x, four.pick, turned_view=True)
    np.testing.assert_allclose(action.pick_logits, logits.numpy(), atol=1e-6)
    assert np.abs(action.pick_logits - two.numpy()).max() > 1e-3
    asked = []
    real = inference_module.view_turns
    monkeypatch.setattr(inference_module, "view_turns", lambda turned, quarter: asked.append((turned, quarter)) or real(turned, quarter))
    demos = checkpoint.parent.parent / "demos"
    evaluate(model, demos, four, episodes=1, progress=False)
    evaluate_recorded(model, demos, "transport", four, episodes=1)
    assert asked and set(asked) == {(True, True)}


def test_the_quarter_views_need_the_turned_view():
    from p3.inference import view_turns

    assert view_turns(False, False) == (0,) and view_turns(True, False) == (0, 2) and sorted(view_turns(True, True)) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="turned view"):
        view_turns(False, True)
    with pytest.raises(p3.InvalidParameterError, match="quarter_views"):
        InferenceConfig(turned_view=False, quarter_views=True)
