"""`p3 benchmark`: tasks x demonstrations x recipes x seeds, trained, tested under both success tests,
one row a unit in a resumable store, and the table with the published anchors in rows of their own."""

from __future__ import annotations

import json
import re
import sqlite3

import pytest

from p3.benchmark import ANCHORS, BenchmarkError, load_benchmark, plot_success, read_rows, run_benchmark, table_compact, table_latex, table_markdown
from p3.cli import main


def grid_file(tmp_path, text: str):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


SMALL = 'tasks = ["block-insertion-cube"]\ndemos = [1]\nrecipes = ["baseline"]\nseeds = [0, 1]\nsteps = 1\ntest_episodes = 2\npreset = "tiny"\nrender = "ortho"\nprecision = "fp32"\n'


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    return run_benchmark(load_benchmark(grid_file(root, SMALL)), root / "out", workers=1, progress=False), root


def test_every_unit_gives_one_row_with_both_tests(store):
    path, _ = store
    rows = read_rows(path)
    assert [(r["task"], r["demos"], r["recipe"], r["seed"]) for r in rows] == [("block-insertion-cube", 1, "baseline", 0), ("block-insertion-cube", 1, "baseline", 1)]
    for r in rows:
        episodes = json.loads(r["episodes"])
        assert r["test_episodes"] == len(episodes) == 2 and {e["seed"] for e in episodes} == {1, 3}
        assert r["success"] == pytest.approx(sum(e["success"] for e in episodes) / 2)
        assert r["loose_success"] == pytest.approx(sum(e["loose"] for e in episodes) / 2)
        assert r["steps"] == 1 and r["preset"] == "tiny" and r["train_seconds"] > 0
        assert json.loads(r["inference"])["pick"]["method"] == "discrete"  # the baseline recipe's inference


def test_a_finished_benchmark_recomputes_nothing(store):
    path, root = store
    before = path.read_bytes()
    run_benchmark(load_benchmark(grid_file(root, SMALL)), root / "out", workers=1, progress=False)
    assert path.read_bytes() == before
    with pytest.raises(BenchmarkError, match="another grid"):
        run_benchmark(load_benchmark(grid_file(root, SMALL.replace("steps = 1", "steps = 2"))), root / "out", workers=1, progress=False)


def copy_of(store, tmp_path):
    """A copy of the module's finished benchmark directory that a test may change."""
    import shutil

    _, root = store
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)
    return out


def test_a_unit_stopped_after_its_test_before_its_row_was_stored_keeps_its_episodes(store, tmp_path):
    from dataclasses import asdict

    from p3.benchmark import _resume_file, run_unit

    out = copy_of(store, tmp_path)
    grid = load_benchmark(grid_file(tmp_path, SMALL))
    unit = grid.units()[0]
    db = sqlite3.connect(out / "benchmark.sqlite")
    with db:
        db.execute("DELETE FROM units WHERE unit = ?", (unit.key,))
        db.execute("DELETE FROM results WHERE unit = ?", (unit.key,))
    db.close()
    run_unit(json.loads(json.dumps(asdict(grid))), asdict(unit), str(out))  # a worker's part; the stop comes before the store's
    kept = _resume_file(out, unit)
    header, *episodes = [json.loads(line) for line in kept.read_text().splitlines()]
    assert len(episodes) == 2
    # Marked, so that the row shows where it came from: the next run takes the kept episodes, runs none.
    for e in episodes:
        e["outcome"]["success"] = not e["outcome"]["success"]
    kept.write_text("".join(json.dumps(line) + "\n" for line in [header, *episodes]))
    rows = {r["unit"]: r for r in read_rows(run_benchmark(grid, out, workers=1, progress=False))}
    assert [e["success"] for e in json.loads(rows[unit.key]["episodes"])] == [e["outcome"]["success"] for e in episodes]
    assert not kept.exists()  # removed once the row is stored


def test_a_unit_whose_recipe_changed_since_is_refused_then_retrained_on_request(store, tmp_path):
    out = copy_of(store, tmp_path)
    db_path = out / "benchmark.sqlite"
    rows = {r["unit"]: r for r in read_rows(db_path)}
    kept, changed = sorted(rows)  # seeds 0 and 1
    old = json.loads(rows[changed]["settings"])
    assert old["train"]["lr"] == 1e-4 and old["train"]["steps"] == 1 and old["preset"] == "tiny"  # the baseline recipe as the grid resolves it
    old["train"]["lr"] = 0.5  # as if the recipe had another learning rate when this unit ran
    older = json.loads(rows[kept]["settings"])
    del older["inference"]["pick"]["refine"]  # a row from before a setting existed: not a change
    with sqlite3.connect(db_path) as db:
        db.execute("UPDATE results SET settings = ? WHERE unit = ?", (json.dumps(old), changed))
        db.execute("UPDATE results SET settings = ? WHERE unit = ?", (json.dumps(older), kept))
    rows = {r["unit"]: r for r in read_rows(db_path)}
    marker = out / "units" / changed / "left-from-the-old-run"
    marker.write_text("")
    before = db_path.read_bytes()
    grid = load_benchmark(grid_file(tmp_path, SMALL))
    (tmp_path / "seed-0").mkdir()
    only_seed_0 = load_benchmark(grid_file(tmp_path / "seed-0", SMALL.replace("seeds = [0, 1]", "seeds = [0]")))
    for g in (grid, only_seed_0):  # the store's rows count, also those of units the grid does not list
        with pytest.raises(BenchmarkError, match=rf"1 done unit\(s\).*: {changed} \(train.lr: 0.5 -> 0.0001\)\. Rerun them with --rerun-changed"):
            run_benchmark(g, out, workers=1, progress=False)
    assert db_path.read_bytes() == before  # nothing ran, nothing was written
    run_benchmark(grid, out, workers=1, progress=False, rerun_changed=True)
    after = {r["unit"]: r for r in read_rows(db_path)}
    assert json.loads(after[changed]["settings"])["train"]["lr"] == 1e-4  # trained again with today's recipe
    assert not marker.exists()  # from step 0, in a new run directory
    assert after[kept] == rows[kept]  # the unchanged unit was not touched
    run_benchmark(grid, out, workers=1, progress=False)  # nothing changed any more


def test_a_unit_whose_inference_alone_changed_is_evaluated_again_not_trained_again(store, tmp_path):
    out = copy_of(store, tmp_path)
    db_path = out / "benchmark.sqlite"
    rows = {r["unit"]: r for r in read_rows(db_path)}
    both, key = sorted(rows)  # seed 0: its inference and its training changed; seed 1: its inference alone
    for unit, lr in ((key, None), (both, 0.5)):
        old = json.loads(rows[unit]["settings"])
        old["inference"]["subpixel"] = True  # as if the recipe had read the place's peak below a pixel when this unit ran
        if lr is not None:
            old["train"]["lr"] = lr
        with sqlite3.connect(db_path) as db:
            db.execute("UPDATE results SET settings = ?, inference = ? WHERE unit = ?", (json.dumps(old), json.dumps(old["inference"]), unit))
    run_dir = out / "units" / key
    snapshot = run_dir / "step-000001.pt"
    written = snapshot.stat().st_mtime_ns
    marker = run_dir / "left-from-the-old-run"
    marker.write_text("")
    retrained = out / "units" / both / "left-from-the-old-run"
    retrained.write_text("")
    grid = load_benchmark(grid_file(tmp_path, SMALL))
    with pytest.raises(BenchmarkError, match=rf"{key} \(inference.subpixel: True -> False\)"):
        run_benchmark(grid, out, workers=1, progress=False)
    run_benchmark(grid, out, workers=1, progress=False, rerun_changed=True)
    assert not retrained.exists()  # a training setting changed too: trained again in a new run directory
    after = {r["unit"]: r for r in read_rows(db_path)}[key]
    assert marker.exists() and snapshot.stat().st_mtime_ns == written  # the run directory was kept, the model not trained again
    assert json.loads(after["settings"]) == json.loads(rows[key]["settings"])  # the row holds today's recipe
    assert json.loads(after["inference"])["subpixel"] is False
    assert after["train_seconds"] == rows[key]["train_seconds"]  # the training's time, not the evaluation's
    run_benchmark(grid, out, workers=1, progress=False)  # nothing changed any more


def test_a_kept_snapshot_of_an_older_p3_has_an_unknown_training_time_not_its_evaluation_time(store, tmp_path):
    import torch

    out = copy_of(store, tmp_path)
    db_path = out / "benchmark.sqlite"
    rows = {r["unit"]: r for r in read_rows(db_path)}
    timed, untimed = sorted(rows)
    for key in (timed, untimed):  # the inference changed since: both are evaluated again from their snapshots
        old = json.loads(rows[key]["settings"])
        old["inference"]["subpixel"] = True
        with sqlite3.connect(db_path) as db:
            db.execute("UPDATE results SET settings = ? WHERE unit = ?", (json.dumps(old), key))
        (out / "units" / key / "train-seconds.json").unlink()  # lost to a crash right after training
    snapshot = out / "units" / untimed / "step-000001.pt"
    state = torch.load(snapshot, weights_only=True)
    del state["train_seconds"]  # written by a p3 that did not record it
    torch.save(state, snapshot)
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL)), out, workers=1, progress=False, rerun_changed=True)
    after = {r["unit"]: r for r in read_rows(db_path)}
    assert after[timed]["train_seconds"] == pytest.approx(torch.load(out / "units" / timed / "step-000001.pt", weights_only=True)["train_seconds"])
    assert after[untimed]["train_seconds"] is None
    assert " | 1 | - |" in table_markdown(list(after.values()))  # the seeds' mean time is unknown


def test_units_copied_into_a_benchmark_with_other_test_episodes_are_evaluated_not_trained_again(store, tmp_path):
    """How a table on more or other test episodes reuses trained units (examples/benchmarks/cpu.toml):
    their run directories copied over, each unit only loads its final snapshot."""
    import shutil

    _, root = store
    old = read_rows(root / "out" / "benchmark.sqlite")
    out = tmp_path / "more-episodes"
    shutil.copytree(root / "out" / "units", out / "units")
    snapshots = {p: p.stat().st_mtime_ns for p in (out / "units").glob("*/step-*.pt")}
    grid = SMALL.replace("test_episodes = 2", "test_episodes = 3\ntest_seed_start = 100")
    rows = read_rows(run_benchmark(load_benchmark(grid_file(tmp_path, grid)), out, workers=1, progress=False))
    assert {p: p.stat().st_mtime_ns for p in snapshots} == snapshots and len(snapshots) == 2  # not trained again
    assert [r["unit"] for r in rows] == [r["unit"] for r in old]
    for before, after in zip(old, rows):
        assert {e["seed"] for e in json.loads(after["episodes"])} == {101, 103, 105}
        assert after["train_seconds"] == before["train_seconds"]  # the training's time travels with its directory


def test_a_copied_unit_trained_on_adds_its_time_to_the_snapshots_and_one_of_an_older_p3_has_none(store, tmp_path):
    import shutil

    import torch

    _, root = store
    out = tmp_path / "longer"
    shutil.copytree(root / "out" / "units", out / "units")
    timed, untimed = sorted(p.name for p in (out / "units").iterdir())
    (out / "units" / untimed / "train-seconds.json").unlink()
    (out / "units" / timed / "train-seconds.json").write_text('{"2": 12345.0}')  # stale: the snapshot's own record wins
    first = torch.load(out / "units" / timed / "step-000001.pt", weights_only=True)["train_seconds"]
    old = out / "units" / untimed / "step-000001.pt"
    state = torch.load(old, weights_only=True)
    del state["train_seconds"]  # written by a p3 that did not record it
    torch.save(state, old)
    grid = SMALL.replace("steps = 1", "steps = 2")  # trained on from the copied snapshots
    rows = {r["unit"]: r for r in read_rows(run_benchmark(load_benchmark(grid_file(tmp_path, grid)), out, workers=1, progress=False))}
    assert rows[timed]["steps"] == 2 and rows[timed]["train_seconds"] > first
    assert rows[timed]["train_seconds"] == torch.load(out / "units" / timed / "step-000002.pt", weights_only=True)["train_seconds"]
    assert rows[untimed]["train_seconds"] is None  # its first step's time is not known: not the second step's alone


def test_a_rerun_of_a_changed_unit_the_grid_does_not_list_empties_its_cell(store, tmp_path):
    out = copy_of(store, tmp_path)
    with sqlite3.connect(out / "benchmark.sqlite") as db:
        db.execute("UPDATE results SET settings = json_set(settings, '$.train.lr', 0.5) WHERE unit LIKE '%-s1'")
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL.replace("seeds = [0, 1]", "seeds = [0]"))), out, workers=1, progress=False, rerun_changed=True)
    assert [r["seed"] for r in read_rows(out)] == [0]  # no stale row left in the table


def test_a_grid_with_more_seeds_adds_its_units_to_the_same_store(store, tmp_path):
    out = copy_of(store, tmp_path)
    before = {r["unit"]: r for r in read_rows(out)}
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))), out, workers=1, progress=False)
    after = {r["unit"]: r for r in read_rows(out)}
    assert sorted(after) == sorted([*before, "block-insertion-cube-n1-baseline-s2"])
    assert all(after[k] == before[k] for k in before)  # the units done are kept, not run again
    with pytest.raises(BenchmarkError, match=r"test_episodes 2 \(this grid: 3\)"):
        run_benchmark(load_benchmark(grid_file(tmp_path, SMALL.replace("test_episodes = 2", "test_episodes = 3"))), out, workers=1, progress=False)



def test_the_test_episodes_start_where_the_grid_says_and_a_directory_keeps_its_start(store, tmp_path):
    out = copy_of(store, tmp_path)
    grid_json = out / "grid.json"
    held = json.loads(grid_json.read_text())
    del held["test_seed_start"]  # a directory written before the key existed: its tests began at seed 0
    grid_json.write_text(json.dumps(held))
    with pytest.raises(BenchmarkError, match=r"test_seed_start 0 \(this grid: 100\)"):
        run_benchmark(load_benchmark(grid_file(tmp_path, SMALL + "test_seed_start = 100\n")), out, workers=1, progress=False)
    assert json.loads(grid_json.read_text()) == held  # refused before anything was written
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL + "test_seed_start = 0\n")), out, workers=1, progress=False)  # the same start
    fresh = tmp_path / "fresh"
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL.replace("seeds = [0, 1]", "seeds = [0]") + "test_seed_start = 100\n")), fresh, workers=1, progress=False)
    (row,) = read_rows(fresh)
    assert {e["seed"] for e in json.loads(row["episodes"])} == {101, 103}
    from p3 import P3Error
    from p3.benchmark import BenchmarkGrid

    with pytest.raises(P3Error, match="invalid test_seed_start: expected an integer >= 0, got -1"):
        run_benchmark(BenchmarkGrid(tasks=("block-insertion-cube",), test_seed_start=-1), tmp_path / "never", workers=1, progress=False)
    assert not (tmp_path / "never").exists()


def test_each_finished_unit_prints_its_cell_and_quiet_prints_none(tmp_path, capsys):
    grid = load_benchmark(grid_file(tmp_path, SMALL.replace("seeds = [0, 1]", "seeds = [0]")))
    run_benchmark(grid, tmp_path / "loud", workers=1, progress=True)
    (row,) = read_rows(tmp_path / "loud")
    err = capsys.readouterr().err
    line = f"block-insertion-cube-n1-baseline-s0: strict {100 * row['success']:.0f}%, loose {100 * row['loose_success']:.0f}% on 2 test episodes, execution "
    assert line in err and " 1 steps, " in err
    run_benchmark(grid, tmp_path / "quiet", workers=1, progress=False)
    assert "block-insertion-cube-n1-baseline-s0:" not in capsys.readouterr().err

def test_units_run_seed_by_seed_and_recipe_by_recipe_over_the_tasks():
    from p3.benchmark import BenchmarkGrid

    grid = BenchmarkGrid(tasks=("a", "b"), demos=(10, 1), recipes=("p3-fast", "baseline"), seeds=(0, 1))
    keys = [(u.seed, u.demos, u.recipe, u.task) for u in grid.units()]
    assert keys[:4] == [(0, 10, "p3-fast", "a"), (0, 10, "p3-fast", "b"), (0, 10, "baseline", "a"), (0, 10, "baseline", "b")]
    assert keys[4] == (0, 1, "p3-fast", "a") and keys[8] == (1, 10, "p3-fast", "a") and len(set(keys)) == len(keys) == 16


def test_a_store_of_an_older_p3_without_settings_is_read_and_extended(store, tmp_path):
    out = copy_of(store, tmp_path)
    with sqlite3.connect(out / "benchmark.sqlite") as db:
        db.execute("ALTER TABLE results DROP COLUMN settings")
    before = read_rows(out)
    assert "settings" not in before[0]
    # Rows that cannot be checked count as unchanged; the new seed's row lands with its settings.
    run_benchmark(load_benchmark(grid_file(tmp_path, SMALL.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))), out, workers=1, progress=False)
    after = read_rows(out)
    assert [r["seed"] for r in after] == [0, 1, 2] and [r["success"] for r in after[:2]] == [r["success"] for r in before]
    assert after[0]["settings"] is after[1]["settings"] is None and json.loads(after[2]["settings"])["train"]["seed"] == 2


KITS = SMALL.replace('tasks = ["block-insertion-cube"]', 'tasks = ["assembling-kits", "assembling-kits-unseen"]').replace("seeds = [0, 1]", "seeds = [0]").replace("test_episodes = 2", "test_episodes = 1")


def test_the_kits_of_held_out_shapes_test_the_model_of_the_training_shapes(tmp_path):
    out = tmp_path / "out"
    rows = {r["task"]: r for r in read_rows(run_benchmark(load_benchmark(grid_file(tmp_path, KITS)), out, workers=2, progress=False))}
    assert set(rows) == {"assembling-kits", "assembling-kits-unseen"}
    # One model, trained once on the training shapes (the two units ran at once and shared it), tested on both.
    assert sorted(p.name for p in (out / "units").iterdir() if p.is_dir()) == ["assembling-kits-n1-baseline-s0"]
    assert json.loads((out / "units" / "assembling-kits-n1-baseline-s0" / "config.json").read_text())["data"]["task"] == "assembling-kits"
    assert sorted(p.name for p in (out / "data").iterdir()) == ["assembling-kits-test", "assembling-kits-train", "assembling-kits-unseen-test"]
    assert rows["assembling-kits-unseen"]["train_seconds"] == rows["assembling-kits"]["train_seconds"]
    assert [json.loads(rows[t]["settings"])["trained_on"] for t in rows] == ["assembling-kits", "assembling-kits"]
    # A row from before, when the held-out kits trained on their own shapes, is a changed unit.
    with sqlite3.connect(out / "benchmark.sqlite") as db:
        for task, row in rows.items():
            old = json.loads(row["settings"])
            del old["trained_on"]
            db.execute("UPDATE results SET settings = ? WHERE unit = ?", (json.dumps(old), row["unit"]))
    with pytest.raises(BenchmarkError, match=r"1 done unit\(s\).*assembling-kits-unseen-n1-baseline-s0 \(trained_on: 'assembling-kits-unseen' -> 'assembling-kits'\)"):
        run_benchmark(load_benchmark(grid_file(tmp_path, KITS)), out, workers=1, progress=False)


def test_the_table_gives_mean_and_sample_sd_over_seeds_and_the_anchors():
    rows = [
        {"task": task, "demos": 10, "recipe": "p3", "seed": s, "success": v, "loose_success": l, "execution_mm": 1.0, "execution_deg": 2.0, "steps": 5000, "train_seconds": 60.0 * m, "test_episodes": 100}
        for task in ("assembling-kits", "assembling-kits-unseen")
        for s, v, l, m in ((0, 0.2, 0.9, 30), (1, 0.4, 0.7, 40))
    ]
    table = table_markdown(rows)
    assert "| assembling-kits | p3 | 30 ± 14% (n = 2) / 80 ± 14% (n = 2) | 1.00 / 2.00 | 5000 | 35 |" in table
    # The papers' kits numbers are of shapes unseen in training: beside the unseen kits only.
    assert f"| assembling-kits-unseen | Equivariant Transporter (published, loose) | - / {ANCHORS['Equivariant Transporter']['assembling-kits-unseen'][1]:g}% (published) |" in table
    assert "| assembling-kits-unseen | Transporter Networks (published, loose) | - / 78.6% (published)" in table
    assert "| assembling-kits | Transporter Networks" not in table and "| assembling-kits | Equivariant" not in table


def kits_rows():
    """Two seeds at 1 and 10 demonstrations: at 1, 30 ± 14% strict and 80 ± 14% loose; at 10, 50 ± 0%
    strict and 95 ± 7% loose."""
    return [
        {"task": "assembling-kits-unseen", "demos": n, "recipe": "p3", "seed": s, "success": v, "loose_success": l, "execution_mm": 1.0, "execution_deg": 2.0, "steps": 5000, "train_seconds": 60.0 * m, "test_episodes": 100}
        for n, seeds in ((1, ((0, 0.2, 0.9, 30), (1, 0.4, 0.7, 40))), (10, ((0, 0.5, 1.0, 30), (1, 0.5, 0.9, 40))))
        for s, v, l, m in seeds
    ]


def test_the_compact_table_has_a_row_a_task_and_each_recipe_over_the_demo_counts():
    rows = kits_rows() + [
        {"task": "block-insertion-cube", "demos": 1, "recipe": "baseline", "seed": 0, "success": 0.25, "loose_success": 1.0, "execution_mm": 1.0,
         "execution_deg": 2.0, "steps": 1000, "train_seconds": 60.0, "test_episodes": 100}
    ]
    table = table_compact(rows)
    lines = table.splitlines()
    assert lines[0] == "| task | `p3`: strict | `p3`: loose | `baseline`: strict | `baseline`: loose | published, loose: Transporter Networks ; Equivariant Transporter |"
    # Means ± sample sd over the two seeds at 1 and 10 demonstrations; a recipe not run on a task: "-".
    assert "| assembling-kits-unseen | 30 ± 14% / 50 ± 0% | 80 ± 14% / 95 ± 7% | - | - | 28.4% / 78.6% ; 63.8% / 90.6% |" in lines
    assert "| block-insertion-cube | - | - | 25% / - | 100% / - | 100% / 100% ; 100% / 100% |" in lines
    assert "Each cell: 1 / 10 demonstrations; 1/2 training seed(s) a cell, 100 test episodes a unit" in table


def test_the_latex_table_has_a_strict_and_a_loose_column_per_demo_count_and_the_anchors():
    tex = table_latex(kits_rows())
    assert tex.startswith("\\begin{tabular}{llrrrrrrr}") and "\\bottomrule\n\\end{tabular}" in tex
    assert "Task & Model & \\multicolumn{2}{c}{1 demos} & \\multicolumn{2}{c}{10 demos} & Execution & Steps & Training \\\\" in tex
    row = next(line for line in tex.splitlines() if line.startswith("assembling-kits-unseen & p3 &"))
    assert row == "assembling-kits-unseen & p3 & 30 $\\pm$ 14\\% (n = 2) & 80 $\\pm$ 14\\% (n = 2) & 50 $\\pm$ 0\\% (n = 2) & 95 $\\pm$ 7\\% (n = 2) & 1.00 / 2.00 & 5000 & 35 \\\\"
    published = ANCHORS["Equivariant Transporter"]["assembling-kits-unseen"]
    assert f"\\textit{{Equivariant Transporter}} (published) & -- & \\textit{{{published[0]:g}\\%}} & -- & \\textit{{{published[1]:g}\\%}} " in tex
    odd = table_latex([dict(r, task="kits_&_100%", recipe="p3") for r in kits_rows()])
    assert "kits\\_\\&\\_100\\% & p3 &" in odd  # names escaped as the cells are
    # the second header row and every body row have 2 + 2 per demo count + 3 cells
    lines = tex.splitlines()
    for line in lines[3:4] + lines[lines.index("\\midrule") + 1 :]:
        if line.endswith("\\\\"):
            assert line.count("&") == 2 + 2 * 2 + 3 - 1, line


def test_the_plot_draws_one_panel_per_task_with_both_tests_and_the_anchors(tmp_path):
    import matplotlib.pyplot as plt
    from PIL import Image

    rows = kits_rows() + [dict(r, task="block-insertion-cube") for r in kits_rows()]
    seen = {}
    real_savefig = plt.Figure.savefig

    def data(handle):  # (x, y, error-bar half-lengths) of a plotted line or an error-bar container
        line = handle if hasattr(handle, "get_ydata") else handle.lines[0]
        bars = [] if line is handle else [float(seg[1, 1] - seg[0, 1]) / 2 for seg in handle.lines[2][0].get_segments()]
        rounded = lambda values: tuple(round(float(v), 6) for v in values)  # noqa: E731
        return rounded(line.get_xdata()), rounded(line.get_ydata()), rounded(bars)

    def spy(fig, *args, **kwargs):  # the figure's own artists, as drawn
        drawn = [(ax.get_title(), ax.get_legend_handles_labels()) for ax in fig.axes if ax.axison]
        seen["panels"] = [(title, sorted(labels)) for title, (_, labels) in drawn]
        seen["points"] = {title: {label: data(h) for h, label in zip(handles, labels)} for title, (handles, labels) in drawn}
        return real_savefig(fig, *args, **kwargs)

    plt.Figure.savefig = spy
    try:
        path = plot_success(rows, tmp_path / "success.png")
    finally:
        plt.Figure.savefig = real_savefig
    with Image.open(path) as image:
        assert image.format == "PNG" and not list(tmp_path.glob(".*.tmp"))
    titles = [t for t, _ in seen["panels"]]
    assert titles == ["assembling-kits-unseen", "block-insertion-cube"]
    for _, labels in seen["panels"]:
        assert {"p3, strict", "p3, loose", "Equivariant Transporter (published, loose)", "Transporter Networks (published, loose)"} <= set(labels)
    kits = seen["points"]["assembling-kits-unseen"]
    sd = lambda a, b: round(abs(a - b) / 2**0.5, 6)  # noqa: E731  (the sample sd of two values)
    assert kits["p3, strict"] == ((1.0, 10.0), (30.0, 50.0), (sd(20, 40), 0.0))  # at the demonstration counts, mean ± sample sd
    assert kits["p3, loose"] == ((1.0, 10.0), (80.0, 95.0), (sd(90, 70), sd(100, 90)))
    assert kits["Equivariant Transporter (published, loose)"] == ((1.0, 10.0), ANCHORS["Equivariant Transporter"]["assembling-kits-unseen"][:2], ())
    with pytest.raises(BenchmarkError, match="no benchmark rows"):
        plot_success([], tmp_path / "none.png")


@pytest.mark.parametrize(
    "text, match",
    [("demos = [1]\n", "missing key 'tasks'"), ('tasks = ["no-such-task"]\n', "key 'tasks'"), ('tasks = ["block-insertion-l"]\nrecipes = ["fast"]\n', "key 'recipes'"),
     ('tasks = ["block-insertion-l"]\nsteps = 0\n', "key 'steps'"), ('tasks = ["block-insertion-l"]\ntest_seed_start = -1\n', "key 'test_seed_start'"), ('tasks = ["block-insertion-l"]\nwho = 1\n', "unknown key")],
)
def test_bad_grids_name_the_key(tmp_path, text, match):
    with pytest.raises(BenchmarkError, match=match):
        load_benchmark(grid_file(tmp_path, text))


def test_the_cli_prints_and_writes_the_table_of_what_is_done(store, tmp_path, capsys):
    path, root = store
    args = ["--table-only", "--markdown", str(tmp_path / "t.md"), "--latex", str(tmp_path / "t.tex"), "--plot", str(tmp_path / "t.png"), "--episodes", str(tmp_path / "e.csv"),
            "--compact", str(tmp_path / "c.md")]
    assert main(["benchmark", str(grid_file(root, SMALL)), "--out", str(root / "out"), *args]) == 0
    out = capsys.readouterr().out
    assert "| block-insertion-cube | baseline |" in out and "(n = 2)" in out and (tmp_path / "t.md").read_text().startswith("| task | model |")
    assert "% of objects" not in out  # one object: the strict cell alone
    assert "block-insertion-cube & baseline &" in (tmp_path / "t.tex").read_text() and (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "c.md").read_text().splitlines()[2].startswith("| block-insertion-cube | ") and "2 training seed(s) a cell" in (tmp_path / "c.md").read_text()
    episodes = (tmp_path / "e.csv").read_text().splitlines()
    assert episodes[0] == "unit,task,demos,recipe,seed,episode_seed,steps,success,loose,placed" and len(episodes) == 1 + 2 * 2  # two units, two episodes each
    stored = {(r["unit"], e["seed"]): e for r in read_rows(path) for e in json.loads(r["episodes"])}
    for line in episodes[1:]:
        unit, _, _, _, seed, episode_seed, _, success, loose, placed = line.split(",")
        e = stored[unit, int(episode_seed)]
        assert unit.endswith(f"-s{seed}") and int(success) == e["success"] and float(loose) == pytest.approx(e["loose"], abs=1e-4)
        assert float(placed) == e["placed"] == float(e["success"])  # one object: placed is the success
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT COUNT(*) FROM units WHERE status = 'done'").fetchone() == (2,)


def test_stores_of_other_grids_on_the_same_episodes_share_one_table(store, tmp_path, capsys):
    _, root = store
    other = SMALL.replace('recipes = ["baseline"]', 'recipes = ["p3-fast"]').replace("seeds = [0, 1]", "seeds = [0]")
    run_benchmark(load_benchmark(grid_file(tmp_path, other)), tmp_path / "fast", workers=1, progress=False)
    table = tmp_path / "t.md"

    def tabulate(*also):
        return main(["benchmark", str(grid_file(root, SMALL)), "--out", str(root / "out"), *(a for d in also for a in ("--also", str(d))), "--table-only", "--markdown", str(table), "--quiet"])

    assert tabulate(tmp_path / "fast") == 0
    assert "| block-insertion-cube | baseline |" in table.read_text() and "| block-insertion-cube | p3-fast |" in table.read_text()
    capsys.readouterr()
    written = table.read_text()
    (tmp_path / "later").mkdir()
    run_benchmark(load_benchmark(grid_file(tmp_path / "later", other + "test_seed_start = 100\n")), tmp_path / "later-episodes", workers=1, progress=False)
    for also, refusal in (
        (root / "out", r"unit block-insertion-cube-n1-baseline-s0 is in two stores"),
        (tmp_path / "later-episodes", r"block-insertion-cube: .*later-episodes tested unit block-insertion-cube-n1-p3-fast-s0 on other episodes"),
        (tmp_path / "nothing", "no benchmark store"),
    ):
        assert tabulate(also) == 2
        assert re.search(refusal, capsys.readouterr().err)
        assert table.read_text() == written  # nothing written


def test_stores_of_other_tasks_are_merged_and_sorted(monkeypatch):
    from p3 import benchmark

    def row(task, recipe, demos, seeds):
        return {"unit": f"{task}-n{demos}-{recipe}-s0", "task": task, "recipe": recipe, "demos": demos, "seed": 0,
                "episodes": json.dumps([{"seed": s} for s in seeds])}

    stores = {
        "a": [row("block-insertion-l", "p3-fast", 10, [1, 3]), row("block-insertion-cube", "p3-fast", 10, [1, 3])],
        "b": [row("block-insertion-t", "c4-fast", 1, [5, 7]), row("block-insertion-cube", "c4-fast", 1, [3, 1])],
    }
    monkeypatch.setattr(benchmark, "read_rows", lambda path: stores[path])
    merged = benchmark.read_stores(["a", "b"])  # another task on other episodes is no conflict; the same episodes in any order are the same
    assert [(r["task"], r["recipe"]) for r in merged] == [
        ("block-insertion-cube", "c4-fast"), ("block-insertion-cube", "p3-fast"), ("block-insertion-l", "p3-fast"), ("block-insertion-t", "c4-fast")
    ]


def test_the_example_grids_load():
    from pathlib import Path

    for path in sorted((Path(__file__).parents[1] / "examples" / "benchmarks").glob("*.toml")):
        assert load_benchmark(path).units(), path


def test_an_empty_store_says_so_and_writes_nothing(tmp_path, capsys):
    from p3.benchmark import SCHEMA

    out = tmp_path / "out"
    out.mkdir()
    with sqlite3.connect(out / "benchmark.sqlite") as db:
        db.executescript(SCHEMA)
    grid = grid_file(tmp_path, SMALL)
    assert main(["benchmark", str(grid), "--out", str(out), "--table-only", "--markdown", str(tmp_path / "t.md"), "--plot", str(tmp_path / "t.png")]) == 0
    assert "no unit is done yet" in capsys.readouterr().out
    assert not (tmp_path / "t.md").exists() and not (tmp_path / "t.png").exists()


def test_a_setting_a_row_does_not_have_counts_as_its_default():
    """A row written before a setting existed ran with the setting's default: it is a change only where
    the recipe now sets it otherwise (a recipe that turned the quarter views on would retrain it)."""
    from p3.benchmark import _changes

    stored = {"inference": {"turned_view": True, "pick": {"n": 6}}}
    now = {"inference": {"turned_view": True, "quarter_views": True, "pick": {"n": 6, "refine": False}}}
    assert _changes(stored, now) == ["inference.quarter_views: absent (default False) -> True"]
    now["inference"]["quarter_views"] = False
    assert _changes(stored, now) == []
    now["inference"]["pick"]["refine"] = True
    assert _changes(stored, now) == ["inference.pick.refine: absent (default False) -> True"]


def test_a_unit_that_finds_its_shared_model_locked_for_a_moment_waits_and_one_locked_for_long_is_put_back(tmp_path):
    # Two units sharing a model (TRAINED_ON) started together: one holds the lock while it finds the
    # final snapshot (a moment), the other must wait for it, not go behind every other unit; a lock
    # held by a training (minutes) puts it back at once after its patience.
    import threading
    import time

    from p3.benchmark import _locked, _ModelBusy

    lock = tmp_path / ".training.lock"
    held, release = threading.Event(), threading.Event()

    def hold():
        with _locked(lock):
            held.set()
            release.wait(10)

    holder = threading.Thread(target=hold)
    holder.start()
    held.wait(5)
    threading.Timer(0.3, release.set).start()  # a moment: released within the patience
    start = time.monotonic()
    with _locked(lock, wait=False, patience_s=5.0):
        waited = time.monotonic() - start
    holder.join()
    assert 0.2 < waited < 5.0

    held.clear(); release.clear()
    holder = threading.Thread(target=hold)
    holder.start()
    held.wait(5)
    try:
        with pytest.raises(_ModelBusy):
            with _locked(lock, wait=False, patience_s=0.3):
                pass
    finally:
        release.set()
        holder.join()
