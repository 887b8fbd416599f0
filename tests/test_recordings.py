"""`p3 import`: RGB-D recordings in the documented layout, written here from p3's own cameras with the
objects' names and poses left out, imported (fused exactly as the simulator fuses), trained on a
non-default workspace with the average's check, evaluated and acted on; every bad recording is named
and writes nothing."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import p3
from p3.cli import main
from p3.data import Demonstrations
from p3.recordings import RecordingError, import_recordings, record_simulator

SMALL = [[0.25, 0.75], [-0.375, 0.375], [0.0, 0.28]]  # 240 x 160 pixels of 3.125 mm


def record(root: Path, seeds, bounds=None, final: bool = True) -> Path:
    """Recordings of oracle cube episodes as a robot would write them, with an extra key or two."""
    record_simulator("block-insertion-cube", seeds, root, bounds=bounds, final=final)
    _json_edit(root / "cameras.json", lambda c: c.update(calibrated="today"))
    for folder in root.glob("episode_*"):
        _json_edit(folder / "actions.json", lambda actions: [a.update(note="by hand") for a in actions])
    return root


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    return record(tmp_path_factory.mktemp("rec") / "recordings", seeds=(0, 2))


def test_import_fuses_as_the_simulator_and_keeps_the_recorded_poses(recordings, tmp_path):
    out = import_recordings(recordings, tmp_path / "data", task="my-cube", progress=False)
    demos = Demonstrations(out)
    assert demos.task == "my-cube" and not demos.simulated and len(demos) == 2
    env = p3.make_env("block-insertion-cube", render="cameras")
    ep = demos[0]
    np.testing.assert_array_equal(ep.height[0], env.reset(0).height)  # the same fusion as the simulator's
    actions = json.loads((recordings / "episode_000" / "actions.json").read_text())
    np.testing.assert_allclose(ep.pick, [a["pick"] for a in actions])
    assert ep.scene is None and ep.symmetry.tolist() == [4] * ep.steps and len(ep.height) == ep.steps + 1
    # Importing again keeps what is there.
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    import_recordings(recordings, out, task="my-cube", progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    with pytest.raises(RecordingError, match="holds another task"):
        import_recordings(recordings, out, task="another", progress=False)


def test_recordings_on_a_small_workspace_train_evaluate_and_act(tmp_path):
    rec = record(tmp_path / "rec", seeds=(4,), bounds=SMALL, final=False)
    assert main(["import", str(rec), "--out", str(tmp_path / "data"), "--quiet"]) == 0
    demos = Demonstrations(tmp_path / "data")
    assert demos.workspace.shape == (240, 160) and demos[0].height.shape[1:] == (240, 160)
    argv = ["train", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "2", "--average-check-every", "2", "--quiet"]
    assert main(argv) == 0
    assert [c["step"] for c in json.loads((tmp_path / "m" / "average-checks.json").read_text())] == [2, 2]
    assert main(["eval", "--model", str(tmp_path / "m" / "step-000002.pt"), "--data", str(tmp_path / "data"), "--out", str(tmp_path / "e"), "--quiet"]) == 0
    assert np.isfinite(json.loads((tmp_path / "e.json").read_text())["summary"]["transport_mm"])
    policy = p3.Policy.load(tmp_path / "m" / "step-000002.pt", precision="fp32")
    action = policy.act(demos[0].height[0], demos[0].color[0])
    assert -0.375 <= action.place.y < 0.375
    with pytest.raises(p3.ShapeError, match=r"\(240, 160\)"):
        policy.act(np.zeros((320, 160), np.float32), np.zeros((320, 160, 3), np.uint8))


def _broken(recordings: Path, tmp_path: Path, change) -> Path:
    copy = tmp_path / "broken"
    shutil.copytree(recordings, copy)
    change(copy)
    return copy


def _json_edit(path: Path, edit) -> None:
    value = json.loads(path.read_text())
    edit(value)
    path.write_text(json.dumps(value))


def _look_away(cams):
    pose = np.array(cams["cameras"][0]["camera_to_world"])
    pose[:3, :3] = np.eye(3)  # the optical axis up, away from the table
    cams["cameras"][0]["camera_to_world"] = pose.tolist()
    cams["cameras"] = cams["cameras"][:1]


BAD = {
    "missing camera image": (lambda r: (r / "episode_001" / "step_000" / "depth_left.npy").unlink(), "depth_left.npy: missing"),
    "image of another size": (lambda r: Image.new("RGB", (64, 48)).save(r / "episode_000" / "step_001" / "color_front.png"), "declares 480x640"),
    "colour not RGB": (lambda r: Image.new("L", (640, 480)).save(r / "episode_000" / "step_000" / "color_right.png"), "expected an 8-bit RGB PNG"),
    "depth not finite where valid": (
        lambda r: np.save(r / "episode_000" / "step_000" / "depth_front.npy", np.full((480, 640), np.inf, np.float32)),
        "neither valid",
    ),
    "depth of another dtype": (lambda r: np.save(r / "episode_000" / "step_000" / "depth_front.npy", np.ones((480, 640))), "expected float32 depth"),
    "pose outside the workspace": (lambda r: _json_edit(r / "episode_001" / "actions.json", lambda a: a[0]["place"].__setitem__(0, 2.0)), "outside the workspace"),
    "steps and actions disagree": (lambda r: _json_edit(r / "episode_000" / "actions.json", lambda a: a.extend([a[0], a[0]])), "step folders for"),
    "bad symmetry": (lambda r: _json_edit(r / "episode_000" / "actions.json", lambda a: a[0].__setitem__("symmetry", -1)), "'symmetry' must be"),
    "corrupt actions": (lambda r: (r / "episode_000" / "actions.json").write_text("[{"), "unreadable JSON"),
    "unknown camera in the files": (lambda r: _json_edit(r / "cameras.json", lambda c: c["cameras"][1].__setitem__("name", "top")), "color_top.png: missing"),
    "cameras that miss the workspace": (lambda r: _json_edit(r / "cameras.json", _look_away), "saw only"),
    "bad intrinsics": (lambda r: _json_edit(r / "cameras.json", lambda c: c["cameras"][0].__setitem__("intrinsics", [[1, 0], [0, 1]])), "intrinsics"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_a_bad_recording_is_named_and_writes_no_episode(recordings, tmp_path, name):
    change, message = BAD[name]
    broken = _broken(recordings, tmp_path, change)
    with pytest.raises(RecordingError, match=message):
        import_recordings(broken, tmp_path / "data", progress=False)
    # Episodes before the bad one are written whole (an import resumes after the fix); none after it.
    written = sorted(p.name for p in (tmp_path / "data").glob("episode_*.npz"))
    later = name in ("pose outside the workspace", "missing camera image")  # episode_001 is the bad one
    assert written == (["episode_000000.npz"] if later else [])
    assert (tmp_path / "data" / "metadata.json").exists() == later  # nothing at all before a good episode
    assert not list((tmp_path / "data").glob("*.tmp*"))
    # the CLI says it in one line
    assert main(["import", str(broken), "--out", str(tmp_path / "cli"), "--quiet"]) == 2


def test_a_pose_inside_the_default_workspace_but_outside_the_declared_one_is_refused(tmp_path):
    rec = record(tmp_path / "rec", seeds=(4,), bounds=SMALL, final=False)
    _json_edit(rec / "episode_000" / "actions.json", lambda a: a[0]["place"].__setitem__(1, 0.45))  # y in [-0.375, 0.375) declared
    with pytest.raises(RecordingError, match=r"lies outside the workspace x in \[0.25, 0.75\), y in \[-0.375, 0.375\)"):
        import_recordings(rec, tmp_path / "data", progress=False)


def test_a_black_table_is_seen(recordings, tmp_path):
    # Black colour images with valid depth: the cameras see the workspace, whatever its colour.
    def blacken(root):
        for png in root.glob("episode_000/step_*/color_*.png"):
            Image.new("RGB", (640, 480)).save(png)

    broken = _broken(recordings, tmp_path, blacken)
    shutil.rmtree(broken / "episode_001")
    out = import_recordings(broken, tmp_path / "data", progress=False)
    assert Demonstrations(out)[0].color.max() == 0


def test_resuming_with_other_cameras_is_refused(recordings, tmp_path):
    import_recordings(recordings, tmp_path / "data", progress=False)
    moved = _broken(recordings, tmp_path, lambda r: _json_edit(r / "cameras.json", lambda c: c["cameras"][0]["intrinsics"][0].__setitem__(0, 451.0)))
    with pytest.raises(RecordingError, match="holds another cameras"):
        import_recordings(moved, tmp_path / "data", progress=False)
