"""What a sweep's units train and evaluate with: the grid's recipe and settings, the baseline's pick
anchor, the combined models' searches as `p3 eval` runs them; every example grid has its baseline."""

from __future__ import annotations

from pathlib import Path

import pytest

from p3 import recipes
from p3.sweep import COMBINED_INFERENCE, TRAIN_KEYS, GridError, Unit, load_grid
from p3.sweep.grid import _model_config

ROOT = Path(__file__).resolve().parents[1]
GRIDS = sorted((ROOT / "examples" / "grids").glob("*.toml"))


def grid_file(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "grid.toml"
    path.write_text('tasks = ["block-insertion-cube"]\ndemos = [1]\nsnapshots = [2]\n' + extra)
    return path


@pytest.mark.parametrize("module, variant", [("transport", "cr"), ("combined", "ic-cr")])
def test_baseline_units_read_the_place_as_the_gripper_whatever_the_grid_says(tmp_path, module, variant):
    grid = load_grid(grid_file(tmp_path, 'place_anchor = "crop"\n'))
    baseline = Unit("block-insertion-cube", 1, 0, module, variant, "discrete")
    ours = Unit("block-insertion-cube", 1, 0, module, variant, "exact")
    assert baseline.is_baseline and not ours.is_baseline
    assert _model_config(grid, baseline)[0].place_anchor == "pick"
    assert _model_config(grid, ours)[0].place_anchor == "crop"


def test_units_start_from_the_grids_recipe_and_take_its_settings(tmp_path):
    unit = Unit("block-insertion-cube", 1, 3, "transport", "qr", "exact")
    paper = load_grid(grid_file(tmp_path))  # the default recipe of a sweep: the paper's
    assert paper.train_config(unit, ("transport",)) == recipes.get("paper").train_config(
        method="exact", steps=2, snapshots=(2,), seed=3, modules=("transport",)
    )
    assert _model_config(paper, unit)[0].place_anchor == "pick"
    grid = load_grid(grid_file(tmp_path, 'recipe = "p3"\nema = 0.99\nposition_sigma = 1.0\nturn_objects = true\nlr = 5e-4\n'))
    cfg = grid.train_config(unit, ("transport",))
    assert (cfg.ema, cfg.position_sigma, cfg.turn_objects, cfg.lr, cfg.batch_size) == (0.99, 1.0, True, 5e-4, 1)
    assert _model_config(grid, unit)[0].place_anchor == "crop"  # the p3 recipe's


def test_settings_that_clash_fail_when_the_grid_is_read(tmp_path):
    with pytest.raises(GridError, match="near_negatives"):
        load_grid(grid_file(tmp_path, "near_negatives = 20\nsymmetric_labels = true\n"))
    with pytest.raises(GridError, match="near_negatives"):
        load_grid(grid_file(tmp_path, "near_negatives = 20\n"))  # more than the pick's 17 negatives
    for bad in ("0.5", "1", "90.5", "true", '"5"'):
        with pytest.raises(GridError, match="near_negative_deg"):
            load_grid(grid_file(tmp_path, f"near_negatives = 4\nnear_negative_deg = {bad}\n"))
    with pytest.raises(GridError, match="near_negative_deg"):  # without near negatives it would change nothing
        load_grid(grid_file(tmp_path, "near_negative_deg = 5.0\n"))


@pytest.mark.parametrize(
    "extra, match",
    [('recipe = "fast"\n', "key 'recipe'"), ("ema = 1.0\n", "key 'ema'"), ('place_anchor = "centre"\n', "key 'place_anchor'"), ('augment = "yes"\n', "key 'augment'"), ("validation_episodes = 0\n", "key 'validation_episodes'")],
)
def test_bad_recipe_settings_name_the_key(tmp_path, extra, match):
    with pytest.raises(GridError, match=match):
        load_grid(grid_file(tmp_path, extra))


def test_combined_models_are_searched_as_p3_eval_searches_the_recipes():
    # The baseline recipe's plain discrete bins, and the paper's iterative search with sub-pixel peaks and one view.
    assert COMBINED_INFERENCE["discrete"].to_dict() == {
        "pick": {"method": "discrete", "n": 18, "iterations": 1, "scale": 1.0, "refine": False},
        "place": {"method": "discrete", "n": 36, "iterations": 1, "scale": 1.0, "refine": False},
        "subpixel": False,
        "turned_view": False,
        "quarter_views": False,
        "pick_candidates": 1,
        "repeat_radius_mm": 0.0,
    }
    assert COMBINED_INFERENCE["iterative"].to_dict() == {
        "pick": {"method": "iterative", "n": 6, "iterations": 3, "scale": 4, "refine": False},
        "place": {"method": "iterative", "n": 12, "iterations": 3, "scale": 4, "refine": False},
        "subpixel": True,
        "turned_view": False,
        "quarter_views": False,
        "pick_candidates": 1,
        "repeat_radius_mm": 0.0,
    }


SETTINGS = [
    ("batch_size", "3", 3), ("lr", "5e-4", 5e-4), ("position_sigma", "1.0", 1.0), ("ema", "0.99", 0.99), ("average_check_every", "7", 7),
    ("augment", "false", False), ("turn_objects", "true", True), ("symmetric_labels", "true", True), ("lr_schedule", '"cosine"', "cosine"),
    ("warmup_steps", "5", 5), ("place_negatives", "11", 11), ("near_negatives", "4", 4),
    ("near_negative_deg", "5.0\nnear_negatives = 4", 5.0),  # only with near negatives
]


def test_every_training_key_is_checked_below():
    assert {key for key, _, _ in SETTINGS} == set(TRAIN_KEYS)


@pytest.mark.parametrize("key, text, value", SETTINGS)
def test_every_training_setting_of_a_grid_reaches_the_units(tmp_path, key, text, value):
    grid = load_grid(grid_file(tmp_path, f"{key} = {text}\n"))
    for unit in grid.units():
        assert getattr(grid.train_config(unit, ("attention",)), key) == value


def test_the_backbone_reaches_every_unit_and_a_bad_one_names_the_key(tmp_path):
    grid = load_grid(grid_file(tmp_path, 'backbone = "c4"\n'))
    assert {_model_config(grid, unit)[0].backbone for unit in grid.units()} == {"c4"}
    assert {_model_config(load_grid(grid_file(tmp_path)), unit)[0].backbone for unit in grid.units()} == {"resnet43"}
    combined = load_grid(grid_file(tmp_path, 'backbone = "c4"\nmodules = []\ncombined = ["ic-qr"]\n'))
    assert [_model_config(combined, unit)[0].backbone for unit in combined.units()] == ["c4"] * len(combined.units()) and combined.units()
    with pytest.raises(GridError, match="key 'backbone'"):
        load_grid(grid_file(tmp_path, 'backbone = "c8"\n'))


@pytest.mark.parametrize("path", GRIDS, ids=lambda p: p.stem)
def test_every_example_grid_has_its_baseline(path):
    grid = load_grid(path)
    units = grid.units()
    for module in {u.module for u in units}:
        assert any(u.is_baseline for u in units if u.module == module), f"{path.name}: no baseline {module} unit, p3 tables would fail"
        if module != "combined":  # Table I's baseline is evaluated with discrete inference
            assert any(s["method"] == "discrete" for s in grid.inference[module]), f"{path.name}: no discrete {module} search"


def _threads_given(grid_dict, unit_dict, out, threads):
    """A pool job that reports the torch threads its worker was told to use."""
    return threads


def test_the_pool_gives_each_worker_the_threads_asked_for_else_the_usable_cores_split(tmp_path):
    from p3.sweep.executors import _run_pool, usable_cores

    cores = usable_cores()
    units = [Unit("block-insertion-cube", 1, s, "transport", "qr", "exact") for s in range(2)]
    threads = lambda todo, **kw: [t for _, t in _run_pool(_threads_given, {}, todo, tmp_path, **kw)]  # noqa: E731
    assert threads(units, workers=2, threads=1) == [1, 1]
    assert threads(units[:1], workers=1, threads=cores + 1) == [cores + 1]  # asked for: more than the cores
    assert threads(units, workers=2) == [max(1, cores // 2)] * 2
    assert threads(units[:1], workers=4) == [cores]  # no more workers than units, so no smaller split


def test_usable_cores_are_the_affinitys_not_the_hosts():
    import os

    from p3.processes import usable_cores

    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no CPU affinity on this platform")
    assert usable_cores() == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("value", [0, -1, 1.0, "2", True, None])
def test_pool_sizes_must_be_whole_numbers_of_at_least_one(value):
    import numpy as np

    from p3 import P3Error
    from p3.sweep.executors import check_pool

    check_pool(np.int64(2), 1)  # numpy integers are whole numbers too
    if value is None:  # the default
        check_pool(None, None)
        return
    for workers, threads, name in ((value, None, "workers"), (None, value, "threads per worker")):
        with pytest.raises(P3Error, match=f"invalid {name}: expected an integer >= 1, got {value!r}"):
            check_pool(workers, threads)


@pytest.mark.parametrize("command", ["sweep", "benchmark"])
@pytest.mark.parametrize("flag, value, name", [("--threads", "0", "threads per worker"), ("--workers", "0", "workers"), ("--threads", "-2", "threads per worker")])
def test_worker_and_thread_counts_below_one_are_refused_before_anything_runs(tmp_path, command, flag, value, name):
    import os
    import signal
    import subprocess
    import sys

    grid = ROOT / "examples" / ("grids/tiny.toml" if command == "sweep" else "benchmarks/ten-demos.toml")
    out = tmp_path / "out"
    # Its own process group, so that a run that wrongly starts is stopped with its data workers.
    proc = subprocess.Popen([sys.executable, "-m", "p3.cli", command, str(grid), "--out", str(out), flag, value, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"p3 {command} {flag} {value} was not refused: it started running")
    assert proc.returncode == 2, stderr
    assert f"invalid {name}: expected an integer >= 1, got {value}" in stderr
    assert not out.exists()  # refused before the directory or its demonstrations were made



def test_a_finished_unit_prints_its_best_test_error_and_quiet_prints_none(tmp_path, capsys):
    from p3.sweep import read_results, run_sweep

    grid = load_grid(grid_file(tmp_path, 'preset = "tiny"\nmodules = ["attention"]\nattention = ["ic"]\nmethods = ["discrete"]\n'
                               'combined = []\ntest_episodes = 1\nvalidation_episodes = 1\nrender = "ortho"\nprecision = "fp32"\n'))
    (unit,) = grid.units()
    run_sweep(grid, tmp_path / "loud", workers=1, progress=True)
    rows = read_results(tmp_path / "loud")
    test = rows[rows["split"] == "test"]
    best = test.sort_values(["error_deg", "error_mm"]).iloc[0]
    tied = test[(test["error_deg"] == best["error_deg"]) & (test["error_mm"] == best["error_mm"])]["inference"]
    err = capsys.readouterr().err
    assert any(f"{unit.key}: at step 2, test error {best['error_mm']:.2f} mm / {best['error_deg']:.2f} deg at best ({name})" in err for name in tied)
    run_sweep(grid, tmp_path / "quiet", workers=1, progress=False)
    assert f"{unit.key}:" not in capsys.readouterr().err
