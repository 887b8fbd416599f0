"""A model's workspace is its training data's: it is stored in the checkpoint and checked wherever an
observation, data or a robot meets the model."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import p3
from p3 import recipes
from p3.config import ModelConfig, WorkspaceMismatchError
from p3.data import Demonstrations, generate
from p3.evaluation import evaluate
from p3.model import Transporter, load_checkpoint
from p3.training import train

OTHER = ((0.3, 0.8), (-0.25, 0.5), (0.0, 0.3))  # 0.5 x 0.75 m: 240 x 160 pixels of 3.125 mm


def test_model_configs_take_any_bounds_on_whole_pixels():
    cfg = ModelConfig.preset("tiny", bounds=OTHER)
    assert cfg.data_workspace.shape == (240, 160) and cfg.image_shape == (48, 32)
    assert ModelConfig(**json.loads(json.dumps(cfg.to_dict()))) == cfg  # through a checkpoint's JSON
    with pytest.raises(p3.InvalidParameterError, match="whole multiples of the pixel size"):
        ModelConfig.preset("tiny", bounds=((0.3, 0.8001), (-0.25, 0.5), (0.0, 0.3)))
    with pytest.raises(p3.InvalidParameterError, match="invalid bounds"):
        ModelConfig.preset("tiny", bounds=((0.3, 0.2), (-0.25, 0.5), (0.0, 0.3)))
    with pytest.raises(p3.InvalidParameterError, match="divisible by 8"):
        ModelConfig.preset("tiny", bounds=((0.3, 0.6), (-0.25, 0.5), (0.0, 0.3)))  # 96 columns: not a multiple of 40


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return generate("block-insertion-cube", 1, "train", tmp_path_factory.mktemp("ws") / "d", render="ortho", progress=False)


def test_the_cli_trains_on_the_datas_workspace_and_the_checkpoint_keeps_it(demos, tmp_path):
    from p3.cli import main

    assert main(["train", "--data", str(demos), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "1", "--quiet"]) == 0
    _, ckpt = load_checkpoint(tmp_path / "m" / "step-000001.pt")
    ws = Demonstrations(demos).workspace
    assert tuple(map(tuple, ckpt["model"]["bounds"])) == ws.bounds and ckpt["model"]["data_pixel_size"] == ws.pixel_size


def test_demonstrations_of_another_workspace_are_refused(demos, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(demos, other)
    meta = json.loads((other / "metadata.json").read_text())
    meta["workspace"] = {"bounds": [list(b) for b in OTHER], "pixel_size": 0.003125}
    (other / "metadata.json").write_text(json.dumps(meta))
    recipe = recipes.get("baseline")
    with pytest.raises(WorkspaceMismatchError, match="the training demonstrations"):
        train(other, tmp_path / "m", recipe.model_config("tiny"), recipe.train_config(steps=1), progress=False)
    assert not (tmp_path / "m" / "step-000001.pt").exists()


def test_a_model_of_another_workspace_meets_the_simulator_and_a_robot_with_a_clear_error(demos, tmp_path):
    model = Transporter.new(ModelConfig.preset("tiny", bounds=OTHER))
    with pytest.raises(WorkspaceMismatchError, match="the simulator of block-insertion-cube"):
        evaluate(model, demos, p3.config.InferenceConfig.discrete(), progress=False)
    from p3.teach import SimRobot, SimulatedOperator, teach

    robot = SimRobot("block-insertion-cube", render="ortho")
    operator = SimulatedOperator(lambda: robot.scene)
    with pytest.raises(WorkspaceMismatchError, match="the robot"):
        teach("block-insertion-cube", robot, operator, tmp_path / "t", model.cfg, recipes.get("p3").train_config())
    assert not (tmp_path / "t").exists()  # nothing written


FAR = ((1.0, 1.5), (2.0, 2.75), (0.0, 0.3))  # nowhere near the default workspace: 240 x 160 pixels


def test_a_policy_takes_observations_on_its_own_grid_only():
    policy = p3.Policy(Transporter.new(ModelConfig.preset("tiny", bounds=FAR)), recipes.get("baseline").inference, precision="fp32")
    assert policy.workspace.shape == (240, 160)
    action = policy.act(np.zeros((240, 160), np.float32), np.zeros((240, 160, 3), np.uint8))
    (x0, x1), (y0, y1), _ = FAR
    for pose in (action.pick, action.place):
        assert x0 <= pose.x < x1 and y0 <= pose.y < y1, pose  # on its workspace, in metres of the world
    with pytest.raises(p3.ShapeError, match=r"expected shape \(240, 160\)"):
        policy.act(np.zeros((320, 160), np.float32), np.zeros((320, 160, 3), np.uint8))


def test_episodes_of_another_grid_than_their_directory_says_are_refused(demos, tmp_path):
    from p3.data import DataError, write_episode

    other = tmp_path / "other"
    shutil.copytree(demos, other)
    ep = Demonstrations(other)[0]
    write_episode(ep.path, {"height": ep.height[:, :240], "color": ep.color[:, :240], "pick": ep.pick, "place": ep.place})
    with pytest.raises(DataError, match="observations of 240 x 160 cells, the directory's workspace has 320 x 160"):
        Demonstrations(other)[0]


def test_a_robot_that_observes_another_grid_is_refused_before_anything_is_stored(tmp_path):
    from p3.teach import Heightmap, SimRobot, SimulatedOperator, TeachConfig, teach

    class WrongGrid(SimRobot):
        def observe(self):
            view = super().observe()
            return Heightmap(view.height[::2, ::2], view.color[::2, ::2])  # fused without the robot's workspace

    robot = WrongGrid("block-insertion-cube", render="ortho")
    recipe = recipes.get("p3")
    with pytest.raises(p3.ShapeError, match="robot.observe"):
        teach("block-insertion-cube", robot, SimulatedOperator(lambda: robot.scene), tmp_path, recipe.model_config("tiny"), recipe.train_config(), TeachConfig(demos=1, steps_per_demo=1), progress=False)
    assert not list((tmp_path / "samples").glob("episode_*.npz"))
