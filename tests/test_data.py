import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import p3
from p3.data import DataError, Demonstrations, StepDataset, generate


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return generate("block-insertion-cube", 3, "train", tmp_path_factory.mktemp("demos"), render="ortho", progress=False)


def test_episodes_hold_every_step(demos):
    d = Demonstrations(demos)
    assert len(d) == 3 and d.task == "block-insertion-cube"
    assert d.metadata["workspace"]["pixel_size"] == 0.003125 and d.metadata["p3_version"] == p3.__version__
    ep = d[0]
    assert ep.seed == 0 and ep.steps == 1
    assert ep.height.shape == (2, 320, 160) and ep.color.shape == (2, 320, 160, 3)
    assert ep.scene["objects"][0][0] == "cube"
    # The stored pick is an oracle pick of the stored scene.
    scene = p3.Scene(objects=[(n, p3.SE2(*p)) for n, p in ep.scene["objects"]], targets=[(n, p3.SE2(*p)) for n, p in ep.scene["targets"]])
    t, r, hit = p3.metrics.attention_error(scene, ep.pick)
    assert hit[0] and t[0] < 1e-6
    assert [e.seed for e in d] == [0, 2, 4]


def test_files_are_small(demos):
    sizes = [os.path.getsize(p) for p in Demonstrations(demos).paths]
    assert max(sizes) < 50_000  # ravens stores about 12.9 MB per insertion episode


def test_generation_resumes_without_rewriting(demos):
    first = Demonstrations(demos).paths[0]
    stamp = first.stat().st_mtime_ns
    generate("block-insertion-cube", 4, "train", demos, render="ortho", progress=False)
    d = Demonstrations(demos)
    assert len(d) == 4 and first.stat().st_mtime_ns == stamp
    with pytest.raises(DataError, match="task"):
        generate("block-insertion-l", 1, "train", demos, render="ortho", progress=False)


def test_half_written_files_are_never_read(demos, tmp_path):
    (demos / ".episode_000006.npz.abc.tmp").write_bytes(b"partial")
    assert len(Demonstrations(demos)) == 4


def test_corrupt_and_foreign_files_name_the_file(tmp_path, demos):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "metadata.json").write_text((demos / "metadata.json").read_text())
    (bad / "episode_000000.npz").write_bytes(b"not a zip file")
    with pytest.raises(DataError, match="episode_000000.npz"):
        Demonstrations(bad)[0]
    np.savez_compressed(bad / "episode_000002.npz", something=np.zeros(3))
    with pytest.raises(DataError, match="not a p3 episode"):
        Demonstrations(bad)[1]
    (bad / "metadata.json").write_text(json.dumps({"format": "ravens"}))
    with pytest.raises(DataError, match="metadata.json"):
        Demonstrations(bad)
    with pytest.raises(DataError, match="no such"):
        Demonstrations(tmp_path / "missing")


def test_step_dataset_gives_network_inputs(demos):
    import torch

    ds = StepDataset(Demonstrations(demos))
    assert len(ds) == 4
    item = ds[0]
    assert item["obs"].shape == (320, 160, 4) and item["obs"].dtype == torch.float32
    assert 0.0 <= float(item["obs"][..., :3].min()) and float(item["obs"][..., :3].max()) <= 1.0
    assert item["pick"].shape == (3,) and item["place"].shape == (3,)
    loader = torch.utils.data.DataLoader(ds, batch_size=2)
    batch = next(iter(loader))
    assert batch["obs"].shape == (2, 320, 160, 4)


def test_cli_demos_and_show(tmp_path):
    out = tmp_path / "kits"
    r = subprocess.run(
        [sys.executable, "-m", "p3.cli", "demos", "--task", "assembling-kits", "--n", "1", "--split", "test", "--out", str(out), "--render", "ortho"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "1/1 [" in r.stderr and "episode/s" in r.stderr  # the progress bar reached the end
    d = Demonstrations(out)
    assert d[0].seed == 1 and d[0].steps == 5
    png = tmp_path / "show.png"
    r = subprocess.run([sys.executable, "-m", "p3.cli", "show", "--task", "block-insertion-l", "--seed", "2", "--out", str(png)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from PIL import Image

    with Image.open(png) as im:
        assert im.size == (2 * 160 * 3 + 8, 320 * 3)
    r = subprocess.run([sys.executable, "-m", "p3.cli", "demos", "--task", "nope", "--n", "1", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2 and "known: block-insertion-l" in r.stderr


@pytest.mark.parametrize(("split", "start", "seeds"), [("test", 1001, [1001, 1003]), ("test", 1000, [1001, 1003]), ("train", 7, [8, 10]), ("train", 0, [0, 2])])
def test_seed_start_keeps_the_split_parity(tmp_path, split, start, seeds):
    d = Demonstrations(generate("block-insertion-cube", 2, split, tmp_path, render="ortho", progress=False, seed_start=start))
    assert [e.seed for e in d] == seeds
    # The same episodes as generating from the split's beginning would give at those seeds.
    env = p3.make_env("block-insertion-cube", render="ortho")
    env.reset(seeds[0])
    np.testing.assert_allclose(d[0].scene["objects"][0][1], env.scene.objects[0][1].as_array())


def test_episodes_record_the_symmetry_of_each_moved_object(tmp_path):
    kits = Demonstrations(generate("assembling-kits", 1, "train", tmp_path / "kits", render="ortho", progress=False))
    ep = kits[0]
    names = [ep.scene["objects"][i][0] for i in ep.object_index]
    assert ep.symmetry.tolist() == [p3.shapes.shape_info(n).symmetry_order or 0 for n in names]
    # Files from before the field existed: it follows from the scene.
    path = ep.path
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "symmetry"}
    np.savez_compressed(path, **arrays)
    assert Demonstrations(tmp_path / "kits")[0].symmetry.tolist() == ep.symmetry.tolist()


def test_cli_demos_seed_start(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3.cli", "demos", "--task", "block-insertion-l", "--n", "1", "--split", "test", "--seed-start", "501", "--out", str(tmp_path), "--render", "ortho", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert Demonstrations(tmp_path)[0].seed == 501
    r = subprocess.run([sys.executable, "-m", "p3.cli", "demos", "--task", "block-insertion-l", "--n", "1", "--seed-start", "-3", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid seed_start" in r.stderr


def test_parallel_generation_writes_the_same_files_as_serial(tmp_path):
    # 64 episodes: enough for the pool to start two workers (smaller jobs stay in one process).
    serial = generate("block-insertion-cube", 64, "train", tmp_path / "serial", render="ortho", progress=False, workers=1)
    parallel = generate("block-insertion-cube", 64, "train", tmp_path / "parallel", render="ortho", progress=False, workers=2)
    names = sorted(p.name for p in serial.glob("episode_*.npz"))
    assert len(names) == 64 and names == sorted(p.name for p in parallel.glob("episode_*.npz"))
    for name in names:
        assert (serial / name).read_bytes() == (parallel / name).read_bytes(), name
    # No temporary file is left behind by the workers.
    assert not list(parallel.glob(".*.tmp"))


def test_episode_files_do_not_depend_on_when_they_were_written(tmp_path):
    arrays = {"a": np.arange(5), "b": np.zeros((2, 3), np.float32)}
    first = p3.data.write_episode(tmp_path / "one.npz", arrays).read_bytes()
    second = p3.data.write_episode(tmp_path / "two.npz", arrays).read_bytes()
    assert first == second
    # The entries carry a fixed timestamp, not the time of writing (np.savez_compressed's).
    with zipfile.ZipFile(tmp_path / "two.npz") as z:
        assert {i.date_time for i in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    with np.load(tmp_path / "two.npz") as z:
        np.testing.assert_array_equal(z["a"], arrays["a"])
        assert z["b"].dtype == np.float32 and z["b"].shape == (2, 3)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_worker_counts_are_named(tmp_path, workers):
    with pytest.raises(p3.P3Error, match="workers"):
        generate("block-insertion-cube", 1, "train", tmp_path, render="ortho", progress=False, workers=workers)


def test_atomic_writes_get_the_umask_mode_or_keep_the_replaced_files(tmp_path):
    """Atomic writes go through a private temporary file; what lands has the mode a plain write would
    give it (the umask's for a new file, the old file's for a replaced one), and a failed write
    leaves the old file and no temporary file."""
    import os
    import stat

    from p3.files import atomic_write

    plain = tmp_path / "plain.txt"
    plain.write_text("a")
    new = atomic_write(tmp_path / "new.txt", lambda p: p.write_text("a"))
    assert stat.S_IMODE(new.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
    os.chmod(new, 0o640)
    atomic_write(new, lambda p: p.write_text("b"))
    assert stat.S_IMODE(new.stat().st_mode) == 0o640 and new.read_text() == "b"

    def fail(p):
        p.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(new, fail)
    assert new.read_text() == "b" and not list(tmp_path.glob(".*.tmp"))
