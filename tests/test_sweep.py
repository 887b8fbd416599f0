"""Sweeps end to end on a tiny grid: the local pool, the results store, a killed sweep resumed, a failing
unit recorded, and bad grid files."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # four sweeps of the tiny grid, one of them killed and resumed

from p3.sweep import COMBINED_INFERENCE, Grid, GridError, load_grid, run_sweep

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "examples" / "grids" / "tiny.toml"


def rows(db_path: Path) -> list[tuple]:
    with sqlite3.connect(db_path) as db:
        return db.execute(
            "SELECT unit, steps, inference || ' ' || split, error_mm, error_deg, hit_rate, eval_steps FROM results ORDER BY unit, steps, inference, split"
        ).fetchall()


def numbers(row: tuple) -> list[float]:
    """A row's measured values, NULL (not measured for this kind of unit) as NaN."""
    return [math.nan if v is None else v for v in row[3:]]


def statuses(db_path: Path) -> dict[str, str]:
    with sqlite3.connect(db_path) as db:
        return dict(db.execute("SELECT unit, status FROM units"))


@pytest.fixture(scope="module")
def grid() -> Grid:
    return load_grid(TINY)


@pytest.fixture(scope="module")
def uninterrupted(grid, tmp_path_factory) -> Path:
    return run_sweep(grid, tmp_path_factory.mktemp("sweep"), workers=2, progress=False)


def test_every_unit_gives_a_row_per_snapshot_and_inference_setting(grid, uninterrupted):
    units = grid.units()
    # 2 demo counts x 2 methods x (1 attention + 2 transport variants + 2 combined models)
    assert len(units) == 20 and sum(u.module == "combined" for u in units) == 8
    got = rows(uninterrupted)
    per_unit = {"attention": 2, "transport": 1, "combined": 2}  # inference settings: the grid's, and discrete + iterative
    # ... each on the validation and on the test episodes
    assert len(got) == sum(per_unit[u.module] * len(grid.snapshots) * 2 for u in units) == 128
    with sqlite3.connect(uninterrupted) as db:
        splits = db.execute("SELECT split, COUNT(*), SUM(eval_steps) FROM results GROUP BY split ORDER BY split").fetchall()
        combined = db.execute("SELECT inference, inference_config FROM results WHERE module = 'combined'").fetchall()
    assert [(s, n) for s, n, _ in splits] == [("test", 64), ("validation", 64)]
    # Each combined row records the whole search it ran: the recipes' as p3 eval runs them.
    assert {name: json.loads(config) for name, config in combined} == {name: cfg.to_dict() for name, cfg in COMBINED_INFERENCE.items()}
    # Validation episodes are seeds no unit trained on and no test episode has.
    from p3.data import Demonstrations

    seeds = {split: {ep.seed for ep in Demonstrations(uninterrupted.parent / "data" / f"block-insertion-cube-{split}")} for split in ("train", "validation", "test")}
    assert len(seeds["validation"]) == grid.validation_episodes and len(seeds["train"]) == max(grid.demos)
    assert not seeds["validation"] & seeds["train"] and not seeds["validation"] & seeds["test"] and not seeds["train"] & seeds["test"]
    assert set(statuses(uninterrupted).values()) == {"done"}
    for unit, steps, inference, mm, deg, hit, n in got:
        assert steps in grid.snapshots and n > 0
        assert math.isfinite(mm) and mm >= 0 and math.isfinite(deg) and 0 <= deg <= 180
        assert (hit is None) == ("combined" in unit) and (hit is None or 0 <= hit <= 1)
    with sqlite3.connect(uninterrupted) as db:
        success = db.execute("SELECT success FROM results WHERE module = 'combined'").fetchall()
    assert success and all(0 <= s <= 1 for (s,) in success)


def test_the_store_reads_as_a_table_with_every_hyperparameter(uninterrupted):
    with sqlite3.connect(uninterrupted) as db:
        cols = [c[1] for c in db.execute("PRAGMA table_info(results)")]
        modules = {m for (m,) in db.execute("SELECT DISTINCT module FROM results")}
    for c in ("task", "demos", "seed", "module", "variant", "method", "preset", "steps", "inference_method", "inference_scale", "error_mm", "error_deg", "hit_rate"):
        assert c in cols
    assert modules == {"attention", "transport", "combined"}


def files(root: Path) -> dict[str, tuple[int, int, int]]:
    """Every file under `root`: its (inode, mtime in ns, size), which any rewrite changes."""
    return {str(p.relative_to(root)): (p.stat().st_ino, p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_finished_sweep_recomputes_nothing(grid, uninterrupted):
    out = uninterrupted.parent
    before, store, grid_text = files(out), uninterrupted.read_bytes(), (out / "grid.json").read_text()
    assert any(k.startswith("units/") and k.endswith(".pt") for k in before) and any(k.startswith("data/") for k in before)
    start = time.perf_counter()
    run_sweep(grid, out, workers=2, progress=False)
    assert time.perf_counter() - start < 30  # data and units are found done; no training, no evaluation
    # Nothing generated, trained, evaluated or recorded: every file is the very same one, untouched (but
    # grid.json, which each run writes anew with the same text), and the store holds the same bytes.
    after = files(out)
    assert (out / "grid.json").read_text() == grid_text
    before.pop("grid.json"), after.pop("grid.json")
    assert after == before
    assert uninterrupted.read_bytes() == store


def test_a_killed_sweep_resumes_to_the_same_results(grid, uninterrupted, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "p3.cli", "sweep", str(TINY), "--out", str(out), "--workers", "2", "--quiet"]
    total = len(grid.units())
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:
        if (out / "results.sqlite").exists():
            try:
                if 1 <= len(statuses(out / "results.sqlite")) < total:
                    break
            except sqlite3.OperationalError:
                pass  # the store is being created
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    assert proc.poll() is None, f"the sweep ended (exit {proc.returncode}) before it could be killed mid-run"
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    proc.wait()
    # Killed, not finished: the signal ended it, after some units and before the last.
    assert proc.returncode == -signal.SIGKILL, proc.returncode
    with sqlite3.connect(out / "results.sqlite") as db:
        recorded = {unit: (status, seconds) for unit, status, seconds in db.execute("SELECT unit, status, seconds FROM units")}
    assert 1 <= len(recorded) < total, (len(recorded), total)
    run_sweep(grid, out, workers=2, progress=False)
    finished = statuses(out / "results.sqlite")
    assert len(finished) == total and set(finished.values()) == {"done"}
    with sqlite3.connect(out / "results.sqlite") as db:
        kept = {unit: (status, seconds) for unit, status, seconds in db.execute("SELECT unit, status, seconds FROM units")}
    assert {u: kept[u] for u in recorded} == recorded  # the units done before the kill were not run again
    resumed, reference = rows(out / "results.sqlite"), rows(uninterrupted)
    assert [r[:3] for r in resumed] == [r[:3] for r in reference]
    for a, b in zip(resumed, reference):
        assert numbers(a) == pytest.approx(numbers(b), rel=1e-6, abs=1e-9, nan_ok=True), a[0]



def live_children(pid: int) -> set[int]:
    """The processes whose parent is `pid`, zombies (dead, not yet reaped) left out."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, IndexError):
            continue  # it ended while being read
        if int(ppid) == pid and state != "Z":
            found.add(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_workers_end_when_the_sweep_is_killed_alone(tmp_path):
    out = tmp_path / "orphans"
    cmd = [sys.executable, "-m", "p3.cli", "sweep", str(TINY), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300
        while time.time() < deadline and proc.poll() is None and not (out / "units").is_dir():
            time.sleep(0.05)
        time.sleep(1.0)  # the workers are training their first units
        workers = live_children(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, "the sweep ended before its workers could be seen"
        os.kill(proc.pid, signal.SIGKILL)  # the sweep alone, as an out-of-memory kill or `kill -9 PID` does
        proc.wait()
        deadline = time.time() + 30
        while time.time() < deadline and any(alive(w) for w in workers):
            time.sleep(0.1)
        assert not [w for w in workers if alive(w)], "workers kept running after their sweep was killed"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left, so that a failure leaves no load behind
        except ProcessLookupError:
            pass

def test_a_failing_unit_is_recorded_and_the_others_finish(grid, tmp_path):
    out = tmp_path / "failing"
    broken = grid.units()[0]
    (out / "units" / broken.key).mkdir(parents=True)
    (out / "units" / broken.key / "resume.pt").write_bytes(b"not a checkpoint")
    db = run_sweep(grid, out, workers=2, progress=False)
    status = statuses(db)
    assert status.pop(broken.key) == "failed" and set(status.values()) == {"done"}
    with sqlite3.connect(db) as con:
        (error,) = con.execute("SELECT error FROM units WHERE unit = ?", (broken.key,)).fetchone()
    assert "resume.pt" in error


def test_another_grid_in_the_same_directory_is_refused(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text(TINY.read_text())
    b = tmp_path / "b.toml"
    b.write_text(TINY.read_text().replace("demos = [1, 2]", "demos = [1]"))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "grid.json").write_text("{}")
    with pytest.raises(GridError, match="another grid"):
        run_sweep(load_grid(b), tmp_path / "out", progress=False)


def test_a_store_written_before_a_grid_key_existed_resumes_while_the_key_is_unset():
    from p3.sweep.runner import same_grid

    now = json.loads(json.dumps(dataclasses.asdict(load_grid(TINY))))
    older = {k: v for k, v in now.items() if k not in ("near_negatives", "backbone")}
    assert same_grid(older, now) and same_grid(now, now)
    assert not same_grid(older, {**now, "backbone": "c4"})  # set now: not what the store's units used
    assert not same_grid({**now, "backbone": "c4"}, now)  # set in the store, unset now
    assert not same_grid({**older, "demos": [1]}, now)


BAD_GRIDS = [
    ("tasks = [\n", "not valid TOML"),
    ("demos = [1]\nsnapshots = [2]\n", "missing key 'tasks'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\nsnapshot = [3]\n', "unknown key"),
    ('tasks = ["no-such-task"]\ndemos = [1]\nsnapshots = [2]\n', "key 'tasks'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [0]\nsnapshots = [2]\n', "key 'demos'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = "2"\n', "key 'snapshots'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\nattention = ["xx"]\n', "key 'attention'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\nlr = -1\n', "key 'lr'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\npreset = "huge"\n', "key 'preset'"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\n[inference]\nattention = [{ method = "iterative", n = 6, scale = 0.5 }]\n', "inference.attention"),
    ('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\n[inference]\nplacing = []\n', "key 'inference'"),
]


@pytest.mark.parametrize("text,match", BAD_GRIDS)
def test_bad_grid_files_name_the_key(tmp_path, text, match):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    with pytest.raises(GridError, match=match):
        load_grid(path)


def test_a_missing_grid_file_is_named(tmp_path):
    with pytest.raises(GridError, match="cannot read"):
        load_grid(tmp_path / "nope.toml")


def test_the_example_grids_load():
    for path in sorted((ROOT / "examples" / "grids").glob("*.toml")):
        g = load_grid(path)
        assert g.units(), path


def test_the_same_sweep_on_a_local_ray_gives_the_same_rows(grid, uninterrupted, tmp_path):
    pytest.importorskip("ray", reason="Ray is in the dev extras; this machine lacks it")
    db = run_sweep(grid, tmp_path / "ray", use_ray=True, progress=False)
    assert set(statuses(db).values()) == {"done"}
    ray_rows, pool_rows = rows(db), rows(uninterrupted)
    assert [r[:3] for r in ray_rows] == [r[:3] for r in pool_rows]
    for a, b in zip(ray_rows, pool_rows):
        assert numbers(a) == pytest.approx(numbers(b), rel=1e-6, abs=1e-9, nan_ok=True), a[0]


def test_pandas_reads_the_store(uninterrupted):
    from p3.sweep import read_results

    frame = read_results(uninterrupted.parent)
    assert len(frame) == 128 and {"module", "variant", "method", "steps", "split", "error_mm", "success"} <= set(frame.columns)
    assert frame.groupby("module")["error_deg"].mean().notna().all()


def test_the_dry_run_lists_every_unit_with_an_estimate(capsys):
    from p3.cli import main

    assert main(["sweep", str(TINY), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("20 units (2 snapshots each, 128 result rows over the validation and test episodes):")
    assert out.count("s of training (") == 20 and "CPU-process hours" in out


def test_tables_and_analysis_run_on_the_tiny_grid(uninterrupted, capsys):
    from p3.cli import main

    assert main(["tables", str(uninterrupted.parent)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Table I") and "| insertion, 4 symmetries | attention |" in out and "| insertion, 4 symmetries | transport |" in out and "Table II" in out
    assert "chosen on the validation episodes" in out
    assert main(["analyze", str(uninterrupted.parent), "--metric", "transport_deg"]) == 0
    assert "selected:" in capsys.readouterr().out
