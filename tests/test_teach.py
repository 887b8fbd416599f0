"""Interactive teaching with the simulated operator: corrections land on valid poses, the loop stores
samples that `p3 train` and `p3 eval` read, trains in the background, resumes an interrupted session,
and refuses a directory started with other settings. The web app's answers to bad requests too."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import p3
from p3 import metrics
from p3.cli import main
from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.data import Demonstrations
from p3.model import load_checkpoint
from p3.teach import (
    Correction,
    Heightmap,
    Proposal,
    Robot,
    SimRobot,
    SimulatedOperator,
    TeachConfig,
    TeachError,
    corrections_summary,
    read_log,
    read_session,
    teach,
)
from p3.training import LabelledSteps

TASK = "block-insertion-cube"
MODEL = ModelConfig.preset("tiny", transport="qr")
TRAIN = TrainConfig(batch_size=1)
FAST = InferenceConfig.discrete(4, 8)


def run(out, demos=2, steps=3, operator=None, robot=None, **kw):
    robot = robot or SimRobot(TASK, render="ortho")
    operator = operator or SimulatedOperator(lambda: robot.scene)
    return teach(TASK, robot, operator, out, MODEL, TRAIN, TeachConfig(demos=demos, steps_per_demo=steps), FAST, progress=False, **kw)


def test_the_simulator_is_a_robot_and_observes_through_the_camera_projection():
    robot = SimRobot(TASK, render="cameras")
    assert isinstance(robot, Robot)
    robot.set_up(3)
    view = robot.observe()
    obs = robot.env.observe()  # the simulator's own fused observation
    np.testing.assert_array_equal(view.height, obs.height)
    np.testing.assert_array_equal(view.color, obs.color)
    with pytest.raises(p3.P3Error, match="set_up"):
        SimRobot(TASK).observe()


@pytest.mark.parametrize("seed", [1, 7, 12])
def test_the_simulated_operator_corrects_to_poses_the_metrics_count_as_exact(seed):
    robot = SimRobot(TASK, render="ortho")
    robot.set_up(seed)
    scene = robot.scene
    view = Heightmap(np.zeros((2, 2), np.float32), np.zeros((2, 2, 3), np.uint8))
    op = SimulatedOperator(lambda: robot.scene)
    obj = scene.objects[0][1]
    proposal = p3.SE2(obj.x + 0.004, obj.y - 0.003, obj.theta + 0.4)
    fix = op.correct(Proposal("pick", proposal, view, 0, 0))
    t, r, hit = metrics.attention_error(scene, [fix.pose.as_array()])
    assert not fix.accepted and hit[0] and t[0] < 1e-6 and r[0] < 1e-6
    # The correction's size is the proposal's attention error.
    t0, r0, _ = metrics.attention_error(scene, [proposal.as_array()])
    assert math.isclose(1000 * math.hypot(fix.pose.x - proposal.x, fix.pose.y - proposal.y), t0[0], abs_tol=1e-6)
    # A proposal within the tolerance is accepted as it is.
    near = p3.SE2(fix.pose.x + 0.0005, fix.pose.y, fix.pose.theta + math.radians(0.5))
    assert op.correct(Proposal("pick", near, view, 0, 0)).accepted
    # The place, for the corrected pick: a valid place of that pick.
    place = op.correct(Proposal("place", p3.SE2(0.5, 0.0, 0.0), view, 0, 0, pick=fix.pose)).pose
    t, r, hit = metrics.transport_error(scene, 0, fix.pose, [place.as_array()])
    assert hit[0] and t[0] < 1e-6 and r[0] < 1e-6
    # Noise moves the correction off the valid pose, repeatably for a seed.
    noisy = [SimulatedOperator(lambda: robot.scene, noise_mm=2.0, noise_deg=2.0, seed=5).correct(Proposal("pick", proposal, view, 0, 0)).pose for _ in range(2)]
    assert noisy[0] == noisy[1] and noisy[0] != fix.pose
    with pytest.raises(p3.P3Error, match="noise_mm"):
        SimulatedOperator(lambda: robot.scene, noise_mm=float("nan"))
    with pytest.raises(p3.P3Error, match="kind"):
        op.correct(Proposal("push", proposal, view, 0, 0))


def test_the_loop_stores_corrected_samples_that_training_reads_and_trains_on_them(tmp_path):
    last = run(tmp_path, demos=2, steps=3)
    model, ckpt = load_checkpoint(last)
    assert ckpt["step"] == 6  # 3 steps after each of the 2 demonstrations
    log = read_log(tmp_path)
    assert [d["demo"] for d in log] == [0, 1] and all(d["stored"] >= 1 for d in log)
    assert log[0]["steps"][0]["weights_step"] == 0 and log[1]["steps"][0]["weights_step"] == 3  # the newest weights
    demos = Demonstrations(tmp_path / "samples")
    assert len(demos) == 2 and demos.task == TASK
    for ep, entry in zip(demos, log):
        stored = [s for s in entry["steps"] if s["stored"]]
        np.testing.assert_allclose(ep.pick, [s["pick"]["corrected"] for s in stored])
        np.testing.assert_allclose(ep.place, [s["place"]["corrected"] for s in stored])
        assert ep.seed == entry["seed"] and ep.height.shape[0] == ep.steps + 1 and list(ep.symmetry) == [4] * ep.steps
    assert len(LabelledSteps(demos, MODEL)) == sum(d["stored"] for d in log)
    summary = corrections_summary(log)
    assert summary["pick"]["proposals"] == sum(len(d["steps"]) for d in log)
    session = read_session(tmp_path)
    assert session["finished"] is True and session["wall_s"] > 0
    status = json.loads((tmp_path / "training.json").read_text())
    assert status["step"] == 6 and status["running"] is False and status["samples"] == 2


def test_without_waiting_proposals_come_at_once_and_the_training_still_reaches_every_step(tmp_path):
    robot = SimRobot(TASK, render="ortho")
    op = SimulatedOperator(lambda: robot.scene)
    last = teach(TASK, robot, op, tmp_path, MODEL, TRAIN, TeachConfig(demos=3, steps_per_demo=2, wait=False), FAST, progress=False)
    assert load_checkpoint(last)[1]["step"] == 6
    log = read_log(tmp_path)
    weights = [d["steps"][0]["weights_step"] for d in log]
    assert weights == sorted(weights) and weights[-1] <= 4  # the newest weights on disk, never ahead of the data
    assert json.loads((tmp_path / "training.json").read_text())["samples"] == 3


class Interrupting(SimulatedOperator):
    """Stops the session (like Ctrl-C) at the first proposal of demonstration `at`."""

    def __init__(self, scene, at):
        super().__init__(scene)
        self.at = at

    def correct(self, proposal):
        if proposal.demo == self.at:
            raise KeyboardInterrupt
        return super().correct(proposal)


def test_an_interrupted_session_resumes_after_its_last_finished_demonstration(tmp_path):
    robot = SimRobot(TASK, render="ortho")
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path, demos=3, steps=2, robot=robot, operator=Interrupting(lambda: robot.scene, at=1))
    elapsed = time.perf_counter() - t0
    first = read_log(tmp_path)
    assert len(first) == 1 and len(Demonstrations(tmp_path / "samples")) == 1
    # The stopped part's wall time counts whole, the wait for demonstration 0's training included
    # (most of it: a training process starting), not just up to the last finished demonstration.
    stopped = read_session(tmp_path)
    assert stopped["finished"] is False and stopped["wall_s"] >= 0.8 * elapsed
    last = run(tmp_path, demos=3, steps=2)
    log = read_log(tmp_path)
    assert [d["demo"] for d in log] == [0, 1, 2] and log[0] == first[0]
    assert load_checkpoint(last)[1]["step"] == 6
    resumed = read_session(tmp_path)
    assert resumed["finished"] is True and resumed["wall_s"] > stopped["wall_s"]
    # A session that is done does nothing more.
    assert run(tmp_path, demos=3, steps=2) == last and read_log(tmp_path) == log


def test_weights_that_stay_unreadable_are_an_error_not_the_older_policy(tmp_path, monkeypatch):
    from p3.model import CheckpointError
    from p3.teach.background import _Weights

    from p3.teach import background

    run(tmp_path, demos=1, steps=2)
    weights = _Weights(tmp_path / "model", MODEL, TRAIN, "cpu")
    assert weights.newest() is not None and weights.step == 2
    (tmp_path / "model" / "step-000003.pt").write_bytes(b"not a checkpoint")  # newer than any snapshot
    reads = []

    def counted(path, **kw):
        reads.append(path)
        return load_checkpoint(path, **kw)

    monkeypatch.setattr(background, "load_checkpoint", counted)
    with pytest.raises(CheckpointError, match="step-000003.pt"):
        weights.newest()
    assert len(reads) == 2  # read again once (it might have been replaced meanwhile), then given up


def test_weights_replaced_while_being_read_are_read_again(tmp_path, monkeypatch):
    from p3.model import CheckpointError
    from p3.teach import background
    from p3.teach.background import _Weights

    run(tmp_path, demos=1, steps=2)
    model_dir = tmp_path / "model"
    weights = _Weights(model_dir, MODEL, TRAIN, "cpu")
    newer = model_dir / "step-000003.pt"
    newer.write_bytes(b"half written")
    reads = []

    def replaced_after_the_first_read(path, **kw):
        reads.append(path)
        if len(reads) == 1:  # the training replaces the file with a complete one (os.replace) meanwhile
            (model_dir / "step-000002.pt").replace(newer)
            raise CheckpointError(f"{path}: unreadable checkpoint")
        return load_checkpoint(path, **kw)

    monkeypatch.setattr(background, "load_checkpoint", replaced_after_the_first_read)
    weights.newest()
    assert weights.step == 2 and len(reads) == 2  # the replacement's weights (trained to step 2), not an error


class MissesFirst(SimulatedOperator):
    """Puts the first pick on empty table, then corrects as the simulated operator does."""

    def __init__(self, scene):
        super().__init__(scene)
        self.calls = 0

    def correct(self, proposal):
        self.calls += 1
        if self.calls == 1:
            return Correction(p3.SE2(0.26, 0.49, 0.0), accepted=False)
        return super().correct(proposal)


def test_a_grasp_that_holds_nothing_is_logged_not_stored_and_proposed_again(tmp_path):
    robot = SimRobot(TASK, render="ortho")
    run(tmp_path, demos=1, steps=1, robot=robot, operator=MissesFirst(lambda: robot.scene))
    (demo,) = read_log(tmp_path)
    first, second = demo["steps"][:2]
    assert first["held"] is None and not first["stored"] and first["failure"] == "nothing held" and first["place"] is None
    assert second["held"] == 0 and second["stored"]
    (episode,) = list(Demonstrations(tmp_path / "samples"))
    assert episode.steps == demo["stored"] == sum(s["stored"] for s in demo["steps"])
    np.testing.assert_allclose(episode.pick[0], second["pick"]["corrected"])


class PlacesFirstBeside(SimulatedOperator):
    """Corrects the first place to 60 mm beside the slot (the cube lands on the table), then as the
    simulated operator does; notes where the object lies at each pick."""

    def __init__(self, scene):
        super().__init__(scene)
        self.places = 0
        self.lying = []

    def correct(self, proposal):
        fix = super().correct(proposal)
        if proposal.kind == "pick":
            self.lying.append(self._scene().objects[0][1].as_array())
        else:
            self.places += 1
            if self.places == 1:
                return Correction(p3.SE2(fix.pose.x, fix.pose.y - 0.06, fix.pose.theta), accepted=False)
        return fix


def test_a_step_on_an_object_an_earlier_attempt_moved_records_where_it_lay(tmp_path):
    # The set-up's poses are the scene's first ones; after a place beside the slot the cube lies
    # elsewhere, and the next step's labels must be centred there (the sample's object_pose).
    robot = SimRobot(TASK, render="ortho")
    operator = PlacesFirstBeside(lambda: robot.scene)
    run(tmp_path, demos=1, steps=1, robot=robot, operator=operator)
    (demo,) = read_log(tmp_path)
    (episode,) = list(Demonstrations(tmp_path / "samples"))
    assert episode.steps >= 2 and demo["steps"][1]["stored"]
    first = np.array(json.loads(str(np.load(tmp_path / "samples" / f"episode_{demo['seed']:06d}.npz")["scene"]))["objects"][0][1])
    moved = operator.lying[1]
    assert np.hypot(*(moved[:2] - first[:2])) > 0.03  # the first place did move the cube
    np.testing.assert_allclose(episode.object_pose[0], first)
    np.testing.assert_allclose(episode.object_pose[1], moved)
    assert demo["steps"][1]["held_from"] == pytest.approx(list(moved))
    assert robot.held_object_pose() is None  # released: the jaws hold nothing


class PoseFromTheCameras(SimRobot):
    """Answers held_object_pose as a robot estimating it from its cameras would: where the held
    object is now (after a place, the place), so the loop must ask between grasp and place; it
    logs the order of its calls. `unknown_at`: the calls answered None."""

    def __init__(self, *args, unknown_at=(), **kw):
        super().__init__(*args, **kw)
        self.calls, self.unknown_at, self.asked = [], set(unknown_at), 0

    def grasp(self):
        self.calls.append("grasp")
        return super().grasp()

    def place(self):
        self.calls.append("place")
        super().place()

    def held_object_pose(self):
        self.calls.append("held_object_pose")
        self.asked += 1
        if self.asked in self.unknown_at or self._held is None:
            return None
        return self._place if self._place is not None else self.scene.objects[self._held][1]


def test_the_held_object_pose_is_asked_after_the_grasp_and_before_the_place(tmp_path):
    robot = PoseFromTheCameras(TASK, render="ortho")
    run(tmp_path, demos=1, steps=1, robot=robot, operator=PlacesFirstBeside(lambda: robot.scene))
    asked = [i for i, c in enumerate(robot.calls) if c == "held_object_pose"]
    assert asked and all(robot.calls[i - 1] == "grasp" and robot.calls[i + 1] == "place" for i in asked)
    (episode,) = list(Demonstrations(tmp_path / "samples"))
    assert not np.allclose(episode.object_pose[0], episode.place[0])  # where the cube lay, not where it was put


def test_an_episode_whose_robot_knew_only_some_object_poses_stores_none_and_says_so(tmp_path, capsys):
    robot = PoseFromTheCameras(TASK, render="ortho", unknown_at={2})
    operator = PlacesFirstBeside(lambda: robot.scene)
    teach(TASK, robot, operator, tmp_path, MODEL, TRAIN, TeachConfig(demos=1, steps_per_demo=1), FAST, progress=True)
    (demo,) = read_log(tmp_path)
    (episode,) = list(Demonstrations(tmp_path / "samples"))
    assert episode.steps >= 2 and episode.object_pose is None
    assert isinstance(demo["steps"][0]["held_from"], list) and demo["steps"][1]["held_from"] is None  # the log keeps what was given
    assert f"the robot gave the held object's pose for {episode.steps - 1} of {episode.steps} steps; none stored" in capsys.readouterr().err


class SaysNonsense(SimRobot):
    def held_object_pose(self):
        return (0.1, 0.2, 0.0)


class SaysMillimetres(SimRobot):
    def held_object_pose(self):
        pose = self.scene.objects[self._held][1]
        return p3.SE2(pose.x * 1000, pose.y * 1000, pose.theta)


class HasAProperty(SimRobot):
    @property
    def held_object_pose(self):
        return self.scene.objects[0][1]


@pytest.mark.parametrize(
    "robot_type, message",
    [
        (SaysNonsense, r"held_object_pose\(\): expected a p3.SE2 or None, got tuple"),
        (SaysMillimetres, r"held_object_pose\(\): \(.*\) m lies outside the workspace"),
        (HasAProperty, r"held_object_pose must be a method, got a SE2"),
    ],
)
def test_a_robot_whose_held_object_pose_is_no_pose_on_its_workspace_is_refused(tmp_path, robot_type, message):
    robot = robot_type(TASK, render="ortho")
    with pytest.raises(TeachError, match=message):
        run(tmp_path, demos=1, steps=1, robot=robot)


def test_a_directory_started_with_other_settings_is_refused(tmp_path):
    run(tmp_path, demos=1, steps=1)
    with pytest.raises(TeachError, match="steps_per_demo"):
        run(tmp_path, demos=1, steps=2)
    robot = SimRobot(TASK, render="ortho")
    with pytest.raises(TeachError, match="model"):
        teach(TASK, robot, SimulatedOperator(lambda: robot.scene), tmp_path, ModelConfig.preset("tiny"), TRAIN, TeachConfig(demos=1, steps_per_demo=1), FAST, progress=False)
    with pytest.raises(p3.P3Error, match="demos"):
        TeachConfig(demos=0)


def test_a_session_begun_before_a_training_setting_existed_resumes(tmp_path):
    """A settings file without a training setting added later (here the weight average) reads as
    that setting's default; a session that asks for another value is still refused."""
    run(tmp_path, demos=1, steps=1)
    path = tmp_path / "teach.json"
    settings = json.loads(path.read_text())
    del settings["train"]["ema"]
    path.write_text(json.dumps(settings))
    run(tmp_path, demos=2, steps=1)
    robot = SimRobot(TASK, render="ortho")
    with pytest.raises(TeachError, match="train"):
        teach(TASK, robot, SimulatedOperator(lambda: robot.scene), tmp_path, MODEL, TrainConfig(batch_size=1, ema=0.5), TeachConfig(demos=2, steps_per_demo=1), FAST, progress=False)


def test_p3_teach_runs_the_loop_and_evaluates(tmp_path, capsys):
    out = tmp_path / "teach"
    argv = ["teach", "--task", TASK, "--out", str(out), "--demos", "1", "--steps-per-demo", "2", "--preset", "tiny", "--transport", "qr",
            "--render", "ortho", "--inference", "discrete", "--pick-n", "4", "--place-n", "8", "--test", "2", "--quiet"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "checkpoint:" in printed and "success over 2 set-ups" in printed and "| all |" in printed
    result = json.loads((out / "eval.json").read_text())
    assert result["checkpoint"]["step"] == 2 and result["corrections"]["demonstrations"] == 1
    session = result["inference"]
    assert session["pick"] == {"method": "discrete", "n": 4, "iterations": 1, "scale": 1.0, "refine": False} and session["turned_view"] is True  # the recipe's view
    # --evaluate alone tests with the session's inference, not the default recipe's; a flag overrides one setting.
    assert main(["teach", "--task", TASK, "--out", str(out), "--evaluate", "--test", "1", "--quiet"]) == 0
    assert json.loads((out / "eval.json").read_text())["inference"] == session
    assert main(["teach", "--task", TASK, "--out", str(out), "--evaluate", "--test", "1", "--no-turned-view", "--quiet"]) == 0
    assert session["quarter_views"] is True  # the recipe's four turns of the scene, which need the turned view
    assert json.loads((out / "eval.json").read_text())["inference"] == {**session, "turned_view": False, "quarter_views": False}
    # The checkpoints record the recipe and the session's inference (what p3 eval then uses).
    ckpt = torch.load(out / "model" / "step-000002.pt", map_location="cpu", weights_only=True)
    assert ckpt["recipe"] == "p3" and ckpt["inference"] == session
    capsys.readouterr()
    assert main(["teach", "--task", "no-such-task", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "no-such-task" in capsys.readouterr().err


class Client:
    """Real HTTP requests to the operator's server (the standard library's urllib)."""

    def __init__(self, url: str) -> None:
        self.url = url.rstrip("/")

    def request(self, method: str, path: str, body: bytes | None = None, json_body=None):
        import urllib.error
        import urllib.request

        if json_body is not None:
            body = json.dumps(json_body).encode()
        req = urllib.request.Request(self.url + path, data=body, method=method, headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    def get(self, path: str):
        return self.request("GET", path)

    def post(self, path: str, content: bytes | None = None, json=None):
        return self.request("POST", path, content, json)


def test_the_web_app_answers_bad_requests_with_4xx_and_keeps_waiting(tmp_path):
    pytest.importorskip("fastapi")
    from p3.teach.web import BrowserOperator

    robot = SimRobot(TASK, render="ortho")
    robot.set_up(1)
    view = robot.observe()
    operator = BrowserOperator(robot.workspace, port=0, status=lambda: {"dataset": 3})
    answers = []
    proposal = p3.SE2(0.5, 0.1, 0.3)
    waiting = threading.Thread(target=lambda: answers.append(operator.correct(Proposal("pick", proposal, view, 0, 0))))
    waiting.start()
    try:
        client = Client(operator.url)
        for _ in range(100):
            state = json.loads(client.get("/api/state")[1])
            if state["request"] is not None:
                break
            threading.Event().wait(0.05)
        assert state["kind"] == "pick" and state["proposal"] == {"x": 0.5, "y": 0.1, "theta": 0.3} and state["status"] == {"dataset": 3}
        request = state["request"]
        code, page = client.get("/")
        assert code == 200 and page.startswith(b"<!doctype html>")
        code, png = client.get(f"/api/image/{request}/color.png")
        assert code == 200 and png[:4] == b"\x89PNG"
        bad = [
            (client.get(f"/api/image/{request}/depth.png"), 404),
            (client.get(f"/api/image/{request + 5}/color.png"), 404),
            (client.post("/api/correction", content=b"{not json"), 422),
            (client.post("/api/correction", json={"request": request, "x": 0.5}), 422),
            (client.post("/api/correction", json={"request": request, "x": "a", "y": 0.0, "theta": 0.0}), 422),
            (client.post("/api/correction", content=b'{"request": 1, "x": NaN, "y": 0, "theta": 0}'), 422),
            (client.post("/api/correction", json={"request": request, "x": 0.5, "y": 0.0, "theta": 0.0, "extra": 1}), 422),
            (client.post("/api/correction", json={"request": request, "x": 5.0, "y": 0.0, "theta": 0.0}), 400),
            (client.post("/api/correction", json={"request": request, "x": 0.5, "y": 0.0, "theta": 1e9}), 400),
            (client.post("/api/correction", json={"request": request + 1, "x": 0.5, "y": 0.0, "theta": 0.0}), 409),
        ]
        for (got, body), code in bad:
            assert got == code, body
            assert json.loads(body)["detail"]  # a message, not an empty error
        assert waiting.is_alive() and not answers  # nothing bad reached the loop
        code, body = client.post("/api/correction", json={"request": request, "x": 0.51, "y": 0.1, "theta": 0.3})
        assert code == 200 and json.loads(body)["accepted"] is False
        waiting.join(timeout=10)
        assert answers and answers[0].pose == p3.SE2(0.51, 0.1, 0.3)
        # The answered proposal cannot be answered again.
        code, _ = client.post("/api/correction", json={"request": request, "x": 0.5, "y": 0.1, "theta": 0.3})
        assert code == 409 and json.loads(client.get("/api/state")[1])["request"] is None
    finally:
        operator.close()
        waiting.join(timeout=10)


@pytest.mark.parametrize("seed", [1, 3, 5, 7])
def test_a_corrected_place_puts_a_cube_held_off_its_centre_into_its_slot(seed):
    # The operator's place for a pick off the cube's centre: a proposal at the right place turned by
    # the cube's 90 degrees about the gripper (not about the cube) carries the cube 14 mm away; its
    # correction must put the cube into its slot, as a real operator's would.
    env = p3.make_env("block-insertion-cube", render="ortho")
    env.reset(seed)
    scene = env.scene
    segment = max((s for s in scene.grasp_segments() if s.object_index == 0), key=lambda s: math.dist(s.pose_at(0).as_array()[:2], s.pose_at(1).as_array()[:2]))
    pick = segment.pose_at(0.1)  # near one end of the segment: far from the cube's centre
    centre = scene.objects[0][1]
    assert math.hypot(pick.x - centre.x, pick.y - centre.y) > 0.005
    place = p3.Oracle(scene, seed=seed).sample_place(0, pick)
    proposal = place @ p3.SE2(0.0, 0.0, math.pi / 2)
    op = SimulatedOperator(lambda: scene)
    fix = op.correct(Proposal("place", proposal, None, 0, 0, pick=pick))
    assert not fix.accepted
    assert env.step(pick, fix.pose).success


def test_p3_teach_runs_a_robot_adapter_from_a_file(tmp_path, capsys):
    # The example adapter replays recordings of the simulator; p3 teach loads it and its operator from the file.
    from p3.recordings import record_simulator

    adapter = Path(__file__).parents[1] / "examples" / "robot_adapter.py"
    recordings = record_simulator(TASK, (0, 2), tmp_path / "recordings")
    # The first episode says where each step's object lay (the optional "object"; here a pose near
    # its pick), the second does not: the adapter's held_object_pose passes it on to the samples.
    actions_file = recordings / "episode_000" / "actions.json"
    actions = json.loads(actions_file.read_text())
    lay = [[a["pick"][0] + 0.004, a["pick"][1] - 0.003, 0.25] for a in actions]
    actions_file.write_text(json.dumps([{**a, "object": o} for a, o in zip(actions, lay)]))
    out = tmp_path / "teach"
    argv = ["teach", "--task", "recorded", "--out", str(out), "--robot", f"{adapter}:RecordedRobot", "--robot-arg", str(recordings),
            "--operator", f"{adapter}:ReplayOperator", "--demos", "2", "--steps-per-demo", "1", "--preset", "tiny", "--quiet"]
    assert main(argv) == 0
    assert "checkpoint:" in capsys.readouterr().out
    samples = Demonstrations(out / "samples")
    assert len(samples) == 2 and not samples.simulated  # the recordings' poses, without the simulator's scene
    assert not (out / "eval.json").exists()  # no simulator test of a robot's task
    # The simulator's operator needs the simulator's scene; a spec that names nothing is refused by name.
    for operator, message in (("oracle", "operator oracle"), (f"{adapter}:NoSuchOperator", "NoSuchOperator")):
        assert main([*argv[:9], "--operator", operator, "--out", str(tmp_path / "y"), "--quiet"]) == 2
        assert message in capsys.readouterr().err
    assert main([*argv[:5], "--robot", "no_such_module:Robot", "--quiet"]) == 2
    assert "no_such_module" in capsys.readouterr().err
    # The poses stored are the recorded ones (the replay operator's corrections).
    from p3.recordings import read_cameras, read_episode

    workspace, names, cameras = read_cameras(recordings)
    recorded = read_episode(sorted(recordings.glob("episode_*"))[0], workspace, names, cameras)
    np.testing.assert_allclose(samples[0].pick, recorded["pick"], atol=1e-9)
    np.testing.assert_allclose(samples[0].place, recorded["place"], atol=1e-9)
    np.testing.assert_allclose(samples[0].object_pose, lay, atol=1e-9)
    assert samples[1].object_pose is None
    # A broken adapter file, a wrong argument count, something that is no robot, a test the simulator cannot run: one line each.
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('no arm connected')\n")
    for robot, extra, message in (
        (f"{broken}:Robot", [], "no arm connected"),
        (f"{adapter}:RecordedRobot", [], "argument"),
        (f"{adapter}:ReplayOperator", ["--robot-arg", "x"], "lacks"),
        (f"{adapter}:RecordedRobot", ["--robot-arg", str(recordings), "--test", "2"], "--test"),
    ):
        assert main([*argv[:5], "--robot", robot, *extra, "--quiet"]) == 2
        assert message in capsys.readouterr().err
