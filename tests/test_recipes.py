"""The recipes are the defaults: `p3 train` and `p3 eval` without flags use the `p3` recipe, flags
override single settings, checkpoints record what they were trained with, and `p3 eval` uses it."""

import argparse
import dataclasses
import json
import subprocess
import sys

import pytest

from p3 import recipes
from p3.cli import _inference, _train_configs, build_parser
from p3.config import InferenceConfig, RotationSearch
from p3.data import generate
from p3.evaluation import write_results
from p3.model import CheckpointError, load_checkpoint
from p3.training import train


def p3(*args):
    return subprocess.run([sys.executable, "-m", "p3.cli", *args], capture_output=True, text=True)


def resolved(*argv):
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o", *argv])
    recipe, model, cfg = _train_configs(args)
    return recipe, model, cfg, _inference(args, recipe.inference)


def test_no_flags_train_the_p3_recipe():
    recipe, model, cfg, inference = resolved()
    assert recipe.name == "p3"
    assert (model.attention, model.transport, model.place_anchor, model.width, model.downsample) == ("ic", "qr", "crop", 0.25, 1)
    assert (cfg.method, cfg.batch_size, cfg.lr, cfg.position_sigma, cfg.ema, cfg.steps) == ("exact", 1, 1e-3, 0.5, 0.999, 5000)
    four_views = InferenceConfig.iterative(4, 4, iterations=3, pick_n=6, subpixel=True, turned_view=True, quarter_views=True, pick_candidates=49)
    assert inference == dataclasses.replace(four_views, place=RotationSearch("iterative", 36, iterations=2, scale=6), repeat_radius_mm=10.0)


def test_p3_and_p3_fast_are_evaluated_with_the_four_turns_pick_candidates_and_2_x_36_place_angles():
    *_, fast = resolved("--recipe", "p3-fast")
    assert fast.pick == InferenceConfig.iterative(4, 4, iterations=3, pick_n=6).pick
    assert fast.place == RotationSearch("iterative", 36, iterations=2, scale=6)  # a first round 10 degrees apart
    assert (fast.subpixel, fast.turned_view, fast.quarter_views, fast.pick_candidates) == (True, True, True, 49)
    assert fast.repeat_radius_mm == 10.0  # no pick repeated on an unchanged scene (the held-out kits)
    assert recipes.get("paper").inference.repeat_radius_mm == recipes.get("baseline").inference.repeat_radius_mm == 0.0  # the paper's as published
    *_, default = resolved()
    assert default == fast  # since the 5000-step model gained from it too (RESULTS.md, "The default recipe at today's inference")
    *_, fewer = resolved("--recipe", "p3-fast", "--no-quarter-views")
    assert fewer == dataclasses.replace(fast, quarter_views=False)  # that one setting, the rest the recipe's


def test_c4_fast_is_p3_fast_on_the_c4_network_from_one_view():
    _, fast_model, fast_train, fast = resolved("--recipe", "p3-fast")
    recipe, model, train, inference = resolved("--recipe", "c4-fast")
    assert model == dataclasses.replace(fast_model, backbone="c4") and train == fast_train
    assert inference == dataclasses.replace(fast, turned_view=False, quarter_views=False)
    assert recipe.inference_config(model) == inference  # nothing left for one_view_for_c4 to take away


def test_a_c4_model_is_meant_for_one_view_unless_the_views_are_asked_for(capsys):
    from p3.cli import _one_view_for_c4

    def recorded(*argv):
        args = build_parser().parse_args(["train", "--data", "d", "--out", "o", *argv])
        _, model, _ = _train_configs(args)
        return _one_view_for_c4(args, model, _inference(args, recipes.get(args.recipe).inference))

    fast = recipes.get("p3-fast").inference
    assert recorded("--recipe", "p3-fast", "--backbone", "c4") == dataclasses.replace(fast, turned_view=False, quarter_views=False)
    assert "one view" in capsys.readouterr().err
    assert recorded("--recipe", "p3-fast", "--backbone", "c4", "--turned-view") == fast  # asked for: the recipe's views kept
    assert recorded("--recipe", "p3-fast", "--backbone", "c4", "--quarter-views") == fast  # asked for: kept
    assert recorded("--recipe", "p3-fast") == fast  # the plain network keeps its recipe's four views


def test_the_python_api_gives_a_c4_model_one_view_too(tmp_path):
    import p3

    fast = recipes.get("p3-fast")
    c4 = fast.model_config("tiny", backbone="c4")
    one_view = dataclasses.replace(fast.inference, turned_view=False, quarter_views=False)
    assert fast.inference_config(c4) == one_view
    assert fast.inference_config(c4, turned_view=True, quarter_views=True) == fast.inference  # asked for: kept
    assert fast.inference_config(c4, turned_view=True) == fast.inference  # either one asked for keeps the recipe's views, as in `p3 train`
    assert fast.inference_config(c4, quarter_views=True) == fast.inference
    assert fast.inference_config(c4, turned_view=False, quarter_views=False) == one_view
    assert fast.inference_config(fast.model_config("tiny")) == fast.inference_config() == fast.inference
    # A checkpoint trained through the API without a recorded inference: the policy falls back to its
    # recipe's inference, from one view for C4.
    demos = generate("block-insertion-cube", 1, "train", tmp_path / "demos", render="ortho", progress=False)
    ckpt = train(demos, tmp_path / "model", c4, fast.train_config(steps=1, warmup_steps=0), progress=False, recipe="p3-fast")
    assert p3.Policy.load(ckpt).inference == one_view


def test_baseline_recipe_is_the_papers_baseline_with_its_pick_anchor():
    _, model, cfg, inference = resolved("--recipe", "baseline")
    assert (model.attention, model.transport, model.place_anchor) == ("ic", "cr", "pick")
    assert (cfg.method, cfg.lr, cfg.position_sigma, cfg.ema) == ("discrete", 1e-4, 0.0, 0.0)
    assert inference == InferenceConfig.discrete(subpixel=False)


def test_a_flag_overrides_one_setting_and_keeps_the_rest():
    _, model, cfg, inference = resolved("--recipe", "paper", "--lr", "3e-4", "--no-augment", "--turned-view", "--place-n", "8")
    paper = recipes.get("paper")
    assert cfg.lr == 3e-4 and cfg.augment is False
    assert cfg.method == paper.train_config().method and model == paper.model_config()
    assert inference.turned_view and inference.place.n == 8 and inference.pick == paper.inference.pick
    _, _, cfg, _ = resolved("--recipe", "p3-fast", "--near-negatives", "4", "--near-negative-deg", "5")
    assert (cfg.near_negatives, cfg.near_negative_deg, cfg.symmetric_labels) == (4, 5.0, True)


def test_a_model_flag_overrides_one_model_setting():
    _, model, _, _ = resolved("--attention", "fc")
    assert (model.attention, model.transport, model.place_anchor) == ("fc", "qr", "crop")
    _, model, _, _ = resolved("--recipe", "baseline", "--place-anchor", "crop", "--preset", "fast")
    assert (model.attention, model.transport, model.place_anchor, model.downsample) == ("ic", "cr", "crop", 4)


def test_switching_the_search_method_starts_from_its_defaults():
    _, _, _, inference = resolved("--inference", "discrete")
    assert inference.pick == InferenceConfig.discrete().pick and inference.place.n == 36
    assert inference.turned_view  # the recipe's view stays
    with pytest.raises(SystemExit):
        resolved("--inference", "discrete", "--pick-scale", "3")
    _, _, _, inference = resolved("--recipe", "paper", "--inference", "discrete", "--quarter-views")  # a recipe with one view
    assert inference.quarter_views and inference.turned_view and inference.place.n == 36


def test_the_quarter_views_bring_the_turned_view_unless_it_is_refused():
    _, _, _, inference = resolved("--recipe", "baseline", "--quarter-views")  # the baseline has no turned view
    assert inference.quarter_views and inference.turned_view
    with pytest.raises(SystemExit, match="--quarter-views needs the turned view"):
        resolved("--quarter-views", "--no-turned-view")
    _, _, _, inference = resolved("--no-turned-view")
    assert not inference.turned_view and not inference.quarter_views


def test_near_negative_degrees_without_near_negatives_are_refused_not_ignored(cube, tmp_path):
    with pytest.raises(recipes.InvalidParameterError, match="near_negative_deg"):
        resolved("--near-negative-deg", "5")  # the p3 recipe has no near negatives
    r = p3("train", "--data", str(cube[0]), "--out", str(tmp_path / "m"), "--near-negatives", "4", "--near-negative-deg", "0.5")
    assert r.returncode != 0 and "near_negative_deg" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "argv, named",
    [
        (("--recipe", "baseline", "--place-negatives", "11"), "--place-negatives"),
        (("--method", "discrete", "--near-negatives", "2"), "--near-negatives"),
        (("--recipe", "p3-fast", "--method", "discrete", "--near-negatives", "2"), "--near-negatives"),
        (("--method", "discrete", "--near-negative-deg", "5"), "--near-negative-deg"),
    ],
)
def test_negatives_with_discrete_training_are_refused_not_ignored(argv, named):
    with pytest.raises(SystemExit, match=f"{named} apply to exact training only"):
        resolved(*argv)
    _, _, cfg, _ = resolved("--recipe", "baseline", "--method", "exact", "--place-negatives", "11")
    assert (cfg.method, cfg.place_negatives) == ("exact", 11)
    _, _, cfg, _ = resolved("--recipe", "p3-fast", "--method", "discrete")  # the recipe's own negatives are not the user's
    assert (cfg.method, cfg.place_negatives) == ("discrete", 11)


def test_unknown_recipe_is_refused():
    with pytest.raises(recipes.InvalidParameterError, match="unknown recipe 'fast'"):
        recipes.get("fast")
    r = p3("train", "--data", "d", "--out", "o", "--recipe", "fast")
    assert r.returncode == 2 and "invalid choice: 'fast'" in r.stderr


@pytest.mark.parametrize("command", sorted(next(a for a in build_parser()._actions if a.dest == "command").choices))
def test_help_shows_every_default(command):
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    formatter = sub._get_formatter()
    for action in sub._actions:
        if action.required or not action.option_strings or isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
            continue
        shown = formatter._get_help_string(action)
        assert "default" in shown or "required" in shown, f"--help of p3 {command} shows no default for {action.option_strings}"
    if command == "train":
        assert "0.001 (p3), 0.001 (p3-fast), 0.001 (c4-fast), 0.0001 (paper), 0.0001 (baseline)" in " ".join(sub.format_help().split())


@pytest.fixture(scope="module")
def cube(tmp_path_factory):
    root = tmp_path_factory.mktemp("cube")
    return generate("block-insertion-cube", 2, "train", root / "train", render="ortho", progress=False), generate(
        "block-insertion-cube", 1, "test", root / "test", render="ortho", progress=False
    )


def test_checkpoint_records_the_recipe_and_eval_uses_its_inference(cube, tmp_path):
    train_dir, test_dir = cube
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "2", "--quiet")
    assert r.returncode == 0, r.stderr
    model, ckpt = load_checkpoint(tmp_path / "m" / "step-000002.pt")
    p3_recipe = recipes.get("p3")
    assert ckpt["recipe"] == "p3" and ckpt["inference"] == p3_recipe.inference.to_dict()
    assert ckpt["train"] == p3_recipe.train_config(steps=2).to_dict()
    assert ckpt["model"] == p3_recipe.model_config("tiny").to_dict()
    assert ckpt["data"]["task"] == "block-insertion-cube" and ckpt["data"]["episodes"] == ["episode_000000.npz", "episode_000002.npz"]
    # No inference flags: the recorded inference (the recipe's four views); a flag overrides it.
    r = p3("eval", "--model", str(tmp_path / "m" / "step-000002.pt"), "--data", str(test_dir), "--out", str(tmp_path / "e.v2"), "--quiet")
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "e.v2.json").read_text())  # a dot in --out is kept, not taken as a suffix
    assert result["inference"] == p3_recipe.inference.to_dict() and result["weights"] == "averaged"
    assert result["model"]["recipe"] == "p3" and result["model"]["step"] == 2
    r = p3("eval", "--model", str(tmp_path / "m" / "step-000002.pt"), "--data", str(test_dir), "--no-turned-view", "--out", str(tmp_path / "plain"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "plain.json").read_text())["inference"]["turned_view"] is False
    r = p3("eval", "--model", str(tmp_path / "m" / "step-000002.pt"), "--data", str(test_dir), "--no-quarter-views", "--out", str(tmp_path / "two"), "--quiet")
    assert r.returncode == 0, r.stderr
    two = json.loads((tmp_path / "two.json").read_text())["inference"]
    assert two["quarter_views"] is False and two["turned_view"] is True  # the turned view alone


def test_eval_uses_the_inference_the_checkpoint_recorded_not_its_recipes(cube, tmp_path):
    train_dir, test_dir = cube
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "1", "--place-n", "8", "--no-turned-view", "--quiet")
    assert r.returncode == 0, r.stderr
    r = p3("eval", "--model", str(tmp_path / "m" / "step-000001.pt"), "--data", str(test_dir), "--out", str(tmp_path / "e"), "--quiet")
    assert r.returncode == 0, r.stderr
    inference = json.loads((tmp_path / "e.json").read_text())["inference"]
    assert inference["place"]["n"] == 8 and inference["turned_view"] is False and inference["pick"]["n"] == 6


def test_eval_and_training_default_to_cuda_where_present(monkeypatch):
    import torch

    from p3 import model as model_module
    from p3.cli import main
    from p3.model import training_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert training_device(None) == torch.device("cuda") and training_device("cpu") == torch.device("cpu")
    asked = []

    def load(path, device="cpu", averaged=True):
        asked.append(device)
        raise model_module.CheckpointError("stop here")

    monkeypatch.setattr(model_module, "load_checkpoint", load)
    assert main(["eval", "--model", "x.pt", "--data", "d"]) == 2
    assert main(["eval", "--model", "x.pt", "--data", "d", "--device", "cpu"]) == 2
    assert asked == ["cuda", "cpu"]


def test_eval_of_a_model_without_average_says_last(cube, tmp_path):
    train_dir, test_dir = cube
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "b"), "--recipe", "baseline", "--preset", "tiny", "--steps", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    r = p3("eval", "--model", str(tmp_path / "b" / "step-000001.pt"), "--data", str(test_dir), "--out", str(tmp_path / "e"), "--quiet")
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "e.json").read_text())
    assert result["weights"] == "last"  # it has no average to use
    assert result["inference"] == recipes.get("baseline").inference.to_dict()


def test_fewer_steps_than_trained_is_an_error_unless_a_snapshot_has_them(cube, tmp_path):
    train_dir, _ = cube
    recipe = recipes.get("baseline")
    model = recipe.model_config("tiny")
    train(train_dir, tmp_path / "m", model, recipe.train_config(steps=3, snapshots=(1,)), progress=False)
    assert train(train_dir, tmp_path / "m", model, recipe.train_config(steps=1, snapshots=(1,)), progress=False).name == "step-000001.pt"
    with pytest.raises(CheckpointError, match="already trained to step 3, past the 2 steps"):
        train(train_dir, tmp_path / "m", model, recipe.train_config(steps=2, snapshots=(1,)), progress=False)


def test_resuming_on_other_demonstrations_is_refused(cube, tmp_path):
    train_dir, test_dir = cube
    recipe = recipes.get("baseline")
    model = recipe.model_config("tiny")
    train(train_dir, tmp_path / "m", model, recipe.train_config(steps=1), progress=False)
    with pytest.raises(CheckpointError, match="trained on other demonstrations"):
        train(test_dir, tmp_path / "m", model, recipe.train_config(steps=2), progress=False)
    with pytest.raises(CheckpointError, match="trained on other demonstrations"):
        train(train_dir, tmp_path / "m", model, recipe.train_config(steps=2), episodes=1, progress=False)  # one of them gone
    # The same seeds rendered otherwise are other demonstrations.
    cameras = generate("block-insertion-cube", 2, "train", tmp_path / "cameras", render="cameras", progress=False)
    with pytest.raises(CheckpointError, match="cameras rendering"):
        train(cameras, tmp_path / "m", model, recipe.train_config(steps=2), progress=False)
    # The same demonstrations elsewhere resume; so do more of them (p3 teach adds one at a time).
    moved = tmp_path / "moved"
    train_dir.rename(moved)
    try:
        assert train(moved, tmp_path / "m", model, recipe.train_config(steps=2), progress=False).name == "step-000002.pt"
    finally:
        moved.rename(train_dir)
    train(train_dir, tmp_path / "grow", model, recipe.train_config(steps=1), episodes=1, progress=False)
    assert train(train_dir, tmp_path / "grow", model, recipe.train_config(steps=2), progress=False).name == "step-000002.pt"


def test_write_results_keeps_dots_and_drops_a_given_extension(tmp_path):
    result = {"steps": [{"seed": 1, "step": 0}]}
    assert [p.name for p in write_results(result, tmp_path / "m.v2")] == ["m.v2.json", "m.v2.csv"]
    assert [p.name for p in write_results(result, tmp_path / "n.json")] == ["n.json", "n.csv"]


def test_recipes_reject_unknown_settings():
    with pytest.raises(recipes.InvalidParameterError, match="unknown train settings"):
        recipes.Recipe("x", "", "cpu", train={"learning_rate": 1})


def test_subangle_refines_both_searches_and_survives_a_switch_of_method():
    from p3.cli import _describe

    _, _, _, inference = resolved("--subangle")
    assert inference.pick.refine and inference.place.refine and "sub-angle" in _describe(inference)
    assert inference.pick.iterations == 3 and inference.turned_view  # the rest is the recipe's
    _, _, _, inference = resolved("--subangle", "--inference", "discrete")
    assert inference.pick.method == inference.place.method == "discrete" and inference.pick.refine and inference.place.refine
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o", "--inference", "discrete"])
    refined = InferenceConfig.iterative(subangle=True)
    assert _inference(args, refined).place.refine  # a refined base keeps it when the method changes
    _, _, _, inference = resolved("--no-subangle")
    assert not inference.pick.refine and not inference.place.refine and "sub-angle" not in _describe(inference)
    assert not resolved()[3].place.refine  # off by default: no recipe refines

