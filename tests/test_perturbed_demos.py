"""Demonstrations with recoveries (`generate(perturb=P)`, `p3 demos --perturb P`): a place knocked off
the oracle's is executed but never recorded, the oracle recovers from where the object landed, and
the recorded steps say where each moved object was (so that labels centre on it). Pins that every
recorded step is the oracle's own, that slips happen and are followed by their recovery, that the
labels use the recorded poses, that a directory keeps one perturbation, and the setting's checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import p3
from p3._core import shape_info
from p3.config import ModelConfig
from p3.data import DataError, Demonstrations, generate, record_episode
from p3.training.labels import LabelledSteps, grasp_set


class StepLog:
    """The real simulator, every executed step noted (pick, place, success) on its way through."""

    def __init__(self, env):
        self.env, self.steps = env, []

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, pick, place):
        result = self.env.step(pick, place)
        self.steps.append((pick.as_array(), place.as_array(), result.success))
        return result


@pytest.fixture(scope="module")
def kits(tmp_path_factory):
    return generate("assembling-kits", 3, "train", tmp_path_factory.mktemp("kits"), render="ortho", progress=False, workers=1, perturb=0.4)


def test_slips_are_executed_not_recorded_and_the_oracle_recovers(kits):
    demos = Demonstrations(kits)
    assert demos.metadata["perturb"] == 0.4
    slipped = recovered = 0
    for ep in demos:
        log = StepLog(p3.make_env("assembling-kits", render="ortho"))
        again = record_episode(log, ep.seed, perturb=0.4)
        np.testing.assert_array_equal(again["pick"], ep.pick)  # deterministic: the same episode again
        executed = [(pick, place) for pick, place, _ in log.steps]
        # Every recorded step is an executed one whose place was the oracle's (it landed flat in a
        # slot); the others are the slips, none of which landed there.
        recorded = [(pick.tolist(), place.tolist()) for pick, place in zip(ep.pick, ep.place)]
        oracle_steps = [(pick.tolist(), place.tolist()) for pick, place, success in log.steps if success]
        assert recorded == oracle_steps
        slipped += len(executed) - ep.steps
        # The moved object's recorded pose: its first one, unless a slip had moved it (a recovery).
        first = np.array([ep.scene["objects"][int(o)][1] for o in ep.object_index])
        assert ep.object_pose.shape == (ep.steps, 3)
        moved = np.abs(ep.object_pose - first).max(axis=1) > 1e-9
        recovered += int(moved.sum())
        for t in np.nonzero(moved)[0]:
            assert ep.height[t].max() > 0.041  # the frame before a recovery shows the object tilted or on another
    assert slipped > 0 and recovered > 0


def test_without_perturbation_the_episode_is_the_oracles_alone(tmp_path):
    env = StepLog(p3.make_env("assembling-kits", render="ortho"))
    arrays = record_episode(env, 0)
    assert "object_pose" not in arrays and len(env.steps) == len(arrays["pick"])
    with_zero = record_episode(p3.make_env("assembling-kits", render="ortho"), 0, perturb=0.0)
    assert set(with_zero) == set(arrays) and all(np.array_equal(with_zero[k], arrays[k]) for k in arrays)


def test_labels_centre_on_the_recorded_pose_of_a_recovered_object(kits):
    demos = Demonstrations(kits)
    cfg = ModelConfig.preset("tiny")
    steps = LabelledSteps(demos, cfg)
    poses = np.concatenate([ep.object_pose for ep in demos])
    picks = np.concatenate([ep.pick for ep in demos])
    radii = np.concatenate([[shape_info(ep.scene["objects"][int(o)][0]).circumradius for o in ep.object_index] for ep in demos])
    expected = (np.linalg.norm(poses[:, :2] - picks[:, :2], axis=1) + radii) / cfg.pixel_size + 1.5
    np.testing.assert_allclose(steps.object_radius.numpy(), expected, rtol=1e-5)
    # The grasp-set labels too: every valid grasp centre of the object where it lay before the step.
    names = [ep.scene["objects"][int(o)][0] for ep in demos for o in ep.object_index]
    for n, (name, pose) in enumerate(zip(names, poses)):
        centres = grasp_set(name, pose, cfg.pixel_size)
        np.testing.assert_allclose(steps.pick_set_xy[n, : len(centres)].numpy(), centres)


def test_a_directory_keeps_one_perturbation(kits, tmp_path):
    with pytest.raises(DataError, match="perturb 0.4"):
        generate("assembling-kits", 4, "train", kits, render="ortho", progress=False, workers=1, perturb=0.2)
    plain = generate("assembling-kits", 1, "train", tmp_path / "plain", render="ortho", progress=False, workers=1)
    assert "perturb" not in Demonstrations(plain).metadata
    with pytest.raises(DataError, match="perturb 0.0"):
        generate("assembling-kits", 1, "train", plain, render="ortho", progress=False, workers=1, perturb=0.3)


@pytest.mark.parametrize("bad", [-0.1, 1.0, math.nan, True, "0.3"])
def test_a_bad_probability_is_refused_by_name(tmp_path, bad):
    with pytest.raises(p3.P3Error, match="invalid perturb"):
        generate("assembling-kits", 1, "train", tmp_path, render="ortho", progress=False, workers=1, perturb=bad)


def test_the_cli_writes_and_refuses_it(tmp_path):
    from p3.cli import main

    assert main(["demos", "--task", "assembling-kits", "--n", "1", "--out", str(tmp_path / "d"), "--render", "ortho", "--perturb", "0.3", "--quiet", "--workers", "1"]) == 0
    assert Demonstrations(tmp_path / "d").metadata["perturb"] == 0.3
    assert main(["demos", "--task", "assembling-kits", "--n", "1", "--out", str(tmp_path / "e"), "--perturb", "1.5", "--quiet"]) == 2


class FrameLog(StepLog):
    """The real simulator, with the observation and the objects' poses each executed step was taken from."""

    def reset(self, seed):
        self.steps, self.obs = [], self.env.reset(seed)
        return self.obs

    def step(self, pick, place):
        before, poses = self.obs, [p.as_array() for _, p in self.env.scene.objects]
        result = self.env.step(pick, place)
        self.obs = result.observation
        self.steps.append((result.success, before, poses))
        return result


def test_each_recorded_step_is_stored_with_the_frame_it_was_taken_from():
    first_slipped = 0
    for seed in (0, 2, 4):
        log = FrameLog(p3.make_env("assembling-kits", render="ortho"))
        arrays = record_episode(log, seed, perturb=0.4)
        taken = [(before, poses) for success, before, poses in log.steps if success]
        first_slipped += not log.steps[0][0]
        assert len(taken) == len(arrays["pick"])
        for t, (before, poses) in enumerate(taken):
            np.testing.assert_array_equal(arrays["height"][t], before.height)
            np.testing.assert_array_equal(arrays["color"][t], before.color)
            np.testing.assert_allclose(arrays["object_pose"][t], poses[arrays["object_index"][t]])
        np.testing.assert_array_equal(arrays["height"][-1], log.obs.height)
        np.testing.assert_array_equal(arrays["color"][-1], log.obs.color)
    assert first_slipped > 0  # a slip on the very first step is among them


def test_unperturbed_episodes_draw_the_oracle_of_each_step():
    from p3 import Oracle

    arrays = record_episode(p3.make_env("assembling-kits", render="ortho"), 2)
    env = p3.make_env("assembling-kits", render="ortho")
    env.reset(2)
    for t, (pick, place, index) in enumerate(zip(arrays["pick"], arrays["place"], arrays["object_index"])):
        oracle = Oracle(env.scene, seed=2 * 1000 + t)
        i, p = oracle.sample_pick()
        q = oracle.sample_place(i, p)
        assert i == index and p.as_array().tolist() == pick.tolist() and q.as_array().tolist() == place.tolist()
        env.step(p, q)


def test_an_insertion_slip_that_leaves_nothing_to_grasp_records_the_plain_episode():
    env = p3.make_env("block-insertion-l", render="ortho")
    plain = 0
    for seed in range(0, 20, 2):
        arrays = record_episode(env, seed, perturb=0.9)
        if "object_pose" not in arrays:
            plain += 1
            unperturbed = record_episode(env, seed)
            assert set(arrays) == set(unperturbed) and all(np.array_equal(arrays[k], unperturbed[k]) for k in unperturbed)
    assert plain > 0


def test_test_episodes_are_not_perturbed(tmp_path):
    with pytest.raises(p3.P3Error, match="perturb the training demonstrations only"):
        generate("assembling-kits", 1, "test", tmp_path, render="ortho", progress=False, workers=1, perturb=0.3)


def test_a_resumed_training_refuses_demonstrations_perturbed_otherwise(kits, tmp_path):
    from p3.training.state import data_fingerprint

    fingerprint = data_fingerprint(Demonstrations(kits))
    assert fingerprint["perturb"] == 0.4
    plain = generate("assembling-kits", 1, "train", tmp_path / "plain", render="ortho", progress=False, workers=1)
    assert "perturb" not in data_fingerprint(Demonstrations(plain))  # every other directory's as before
    # The same episode files where the metadata says they were not perturbed: training does not go on.
    import json
    import shutil

    from p3.cli import main

    assert main(["train", "--data", str(kits), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "1", "--quiet"]) == 0
    relabelled = shutil.copytree(kits, tmp_path / "relabelled")
    meta = json.loads((relabelled / "metadata.json").read_text())
    del meta["perturb"]
    (relabelled / "metadata.json").write_text(json.dumps(meta))
    assert main(["train", "--data", str(relabelled), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "2", "--quiet"]) == 2
    assert main(["train", "--data", str(kits), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "2", "--quiet"]) == 0
