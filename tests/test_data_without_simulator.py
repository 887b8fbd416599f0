"""Demonstrations that are only observations and poses (a robot's recordings: no scene, no seeds, an
unknown task) train, pass the average's check, evaluate against their recorded poses and draw; the
simulator's episodes keep everything they have."""

from __future__ import annotations

import json

import numpy as np
import pytest

from p3 import recipes
from p3.cli import main
from p3.data import Demonstrations, demonstration_metadata, generate, write_episode
from p3.evaluation import evaluate_recorded
from p3.model import load_checkpoint
from p3.training import LabelledSteps, train

TASK = "my-robot-cube"  # unknown to the simulator


def recordings(source: Demonstrations, out, symmetry: int | None = 4):
    """`source`'s episodes as a robot would record them: observations and poses only (and the
    object's symmetry order, where given)."""
    out.mkdir()
    (out / "metadata.json").write_text(json.dumps(demonstration_metadata(TASK, "recorded", source.workspace, source="test")))
    for k, ep in enumerate(source):
        arrays = {"height": ep.height, "color": ep.color, "pick": ep.pick, "place": ep.place}
        if symmetry is not None:
            arrays["symmetry"] = np.full(ep.steps, symmetry, dtype=np.int64)
        write_episode(out / f"episode_{k:06d}.npz", arrays)
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    sim = Demonstrations(generate("block-insertion-cube", 2, "train", root / "sim", render="ortho", progress=False))
    return sim, Demonstrations(recordings(sim, root / "recorded"))


def test_recordings_load_without_scene_seed_or_task(recorded):
    sim, rec = recorded
    ep = rec[0]
    assert ep.scene is None and ep.seed is None and ep.object_index is None and ep.symmetry.tolist() == [4] * ep.steps
    assert sim.simulated and not rec.simulated
    # Symmetric labels where the order is known: the cube's three other places, turned about the pick
    # (no object pose is recorded), so at the place's position, a quarter turn apart.
    steps = LabelledSteps(rec, recipes.get("p3").model_config("tiny"))
    assert steps.equivalent_valid.sum(dim=1).tolist() == [3] * len(steps)
    np.testing.assert_allclose(steps.equivalent_xy, steps.place[:, None, :2].expand(-1, 3, -1).numpy(), atol=1e-12)
    np.testing.assert_allclose(steps.equivalent_rotations[0].numpy(), [np.pi / 2, np.pi, 3 * np.pi / 2], atol=1e-6)


def test_a_recorded_object_pose_is_the_centre_symmetric_places_turn_about(recorded, tmp_path):
    sim, _ = recorded
    out = recordings(sim, tmp_path / "with-objects")
    for path, ep in zip(sorted(out.glob("episode_*.npz")), sim):
        centres = np.array([ep.scene["objects"][int(o)][1] for o in ep.object_index])
        write_episode(path, {"height": ep.height, "color": ep.color, "pick": ep.pick, "place": ep.place, "symmetry": np.full(ep.steps, 4), "object_pose": centres})
    model = recipes.get("p3").model_config("tiny")
    # The same equivalent places as the simulator's episodes give, which know the scene.
    np.testing.assert_allclose(LabelledSteps(Demonstrations(out), model).equivalent_xy, LabelledSteps(sim, model).equivalent_xy, atol=1e-9)


def test_recordings_train_with_the_average_check_and_evaluate_against_their_poses(recorded, tmp_path):
    _, rec = recorded
    out = tmp_path / "m"
    argv = ["train", "--data", str(rec.root), "--out", str(out), "--preset", "tiny", "--steps", "2", "--average-check-every", "1", "--symmetric-labels", "--quiet"]
    assert main(argv) == 0
    checks = json.loads((out / "average-checks.json").read_text())
    assert [c["step"] for c in checks] == [1, 1, 2, 2] and all(np.isfinite(c["averaged_mm"]) for c in checks)
    model, _ = load_checkpoint(out / "step-000002.pt")
    result = evaluate_recorded(model, rec, "transport", recipes.get("p3").inference)
    assert result["summary"]["steps"] == sum(ep.steps for ep in rec)
    assert main(["eval", "--model", str(out / "step-000002.pt"), "--data", str(rec.root), "--out", str(tmp_path / "e"), "--quiet"]) == 0
    written = json.loads((tmp_path / "e.json").read_text())
    assert written["recorded"] is True and written["episodes"] == []
    assert np.isfinite(written["summary"]["attention_mm"]) and np.isnan(written["summary"]["execution_mm"])
    assert written["summary"]["transport_mm"] == pytest.approx(result["summary"]["transport_mm"])


def test_recorded_errors_are_zero_for_the_recorded_poses_and_respect_symmetry(recorded, monkeypatch):
    # A model that predicts exactly the recorded poses (the place turned by a quarter, which the
    # cube's symmetry makes the same place) has no error.
    from p3 import evaluation
    from p3._core import SE2
    from p3.model import Transporter

    _, rec = recorded
    ep = rec[0]
    monkeypatch.setattr(evaluation, "infer_pick", lambda *a, **k: (SE2(*ep.pick[0]), None))
    monkeypatch.setattr(evaluation, "infer_place", lambda *a, **k: (SE2(ep.place[0][0], ep.place[0][1], ep.place[0][2] + np.pi / 2), None))
    model = Transporter.new(recipes.get("p3").model_config("tiny"))
    for module in ("attention", "transport"):
        row = evaluate_recorded(model, rec, module, recipes.get("p3").inference, episodes=1)["steps"][0]
        assert row[f"{module}_mm"] == pytest.approx(0, abs=1e-9) and row[f"{module}_deg"] == pytest.approx(0, abs=1e-9)


def test_turning_objects_needs_their_shapes_and_says_so_before_training(recorded, tmp_path):
    from p3 import InvalidParameterError

    _, rec = recorded
    recipe = recipes.get("p3")
    with pytest.raises(InvalidParameterError, match="turn_objects needs the picked objects' shapes"):
        train(rec, tmp_path / "m", recipe.model_config("tiny"), recipe.train_config(steps=1, turn_objects=True), progress=False)
    assert not (tmp_path / "m" / "config.json").exists()


def test_grasp_set_labels_need_the_scene_and_say_so_before_training(recorded, tmp_path):
    from p3 import InvalidParameterError

    _, rec = recorded
    recipe = recipes.get("p3")
    with pytest.raises(InvalidParameterError, match="pick_labels='grasp-set' needs the picked objects' shapes"):
        train(rec, tmp_path / "m", recipe.model_config("tiny"), recipe.train_config(steps=1, pick_labels="grasp-set"), progress=False)
    assert not (tmp_path / "m" / "config.json").exists()


def test_recorded_errors_measure_offsets_and_know_continuous_symmetry(recorded, tmp_path, monkeypatch):
    # Predictions 10 mm and 45 degrees off the recorded poses; for a ring (order 0) no rotation is wrong.
    from p3 import evaluation
    from p3._core import SE2
    from p3.model import Transporter

    sim, _ = recorded
    ep = sim[0]

    def off(pose):
        return SE2(pose[0] + 0.006, pose[1] + 0.008, pose[2] + np.pi / 4), None

    monkeypatch.setattr(evaluation, "infer_pick", lambda *a, **k: off(ep.pick[0]))
    monkeypatch.setattr(evaluation, "infer_place", lambda *a, **k: off(ep.place[0]))
    model = Transporter.new(recipes.get("p3").model_config("tiny"))
    for order, place_deg in ((1, 45.0), (4, 45.0), (8, 0.0), (0, 0.0)):
        rec = Demonstrations(recordings(sim, tmp_path / f"order-{order}", symmetry=order))
        pick = evaluate_recorded(model, rec, "attention", recipes.get("p3").inference, episodes=1)["steps"][0]
        place = evaluate_recorded(model, rec, "transport", recipes.get("p3").inference, episodes=1)["steps"][0]
        assert pick["attention_mm"] == pytest.approx(10.0) and pick["attention_deg"] == pytest.approx(45.0)  # modulo the gripper's half turn
        assert place["transport_mm"] == pytest.approx(10.0) and place["transport_deg"] == pytest.approx(place_deg, abs=1e-9), order
        assert not place["hit"] or place["transport_mm"] < 10


def test_p3_show_draws_a_recorded_step(recorded, tmp_path):
    from PIL import Image

    _, rec = recorded
    assert main(["show", "--data", str(rec.root), "--episode", "1", "--out", str(tmp_path / "r.png")]) == 0
    image = np.asarray(Image.open(tmp_path / "r.png"))
    assert image.shape == (320 * 3, 2 * 160 * 3 + 8, 3)
    assert ((image == (255, 40, 40)).all(axis=-1)).any() and ((image == (40, 160, 255)).all(axis=-1)).any()  # pick and place drawn
    assert main(["show", "--data", str(rec.root), "--episode", "5", "--out", str(tmp_path / "x.png")]) == 2


def test_teaching_a_robot_that_knows_no_poses_stores_recordings_that_train(tmp_path):
    # A robot whose set-ups name objects outside the shape library without poses (a real one, told
    # only the symmetry): the samples are recordings, and the background training trains on them.
    from p3.teach import SetUp, SimRobot, SimulatedOperator, TeachConfig, teach

    class BlindRobot(SimRobot):
        def set_up(self, seed):
            known = super().set_up(seed)
            return SetUp(tuple(("widget", None) for _ in known.objects), tuple(("slot", None) for _ in known.targets), symmetries=(4,))

    robot = BlindRobot("block-insertion-cube", render="ortho")
    operator = SimulatedOperator(lambda: robot.scene)
    recipe = recipes.get("p3")
    last = teach("block-insertion-cube", robot, operator, tmp_path, recipe.model_config("tiny"), recipe.train_config(), TeachConfig(demos=1, steps_per_demo=2), progress=False)
    samples = Demonstrations(tmp_path / "samples")
    ep = samples[0]
    assert ep.scene is None and ep.object_index is None and ep.symmetry.tolist() == [4] * ep.steps
    assert last.name == "step-000002.pt"
