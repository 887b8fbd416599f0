"""Running a sweep: the shared demonstrations, one unit's training and evaluation (`run_unit`, the
same function on the local pool and on Ray), and `run_sweep`, which runs what is not done yet."""

from __future__ import annotations

import itertools
import json
import os
import sys
import time
import traceback
from dataclasses import asdict
from pathlib import Path

from .. import recipes
from ..progress import bar
from .executors import _run_pool, _run_ray, check_pool, usable_cores
from .grid import COMBINED_INFERENCE, Grid, GridError, Unit, _inference, _model_config
from .store import SPLITS, _connect, _record


def _data_dirs(grid: Grid, out: Path, task: str) -> dict[str, Path]:
    """The task's training demonstrations and its two evaluation sets."""
    return {"train": out / "data" / f"{task}-train", "validation": out / "data" / f"{task}-validation", "test": out / "data" / f"{task}-test"}



def run_unit(grid_dict: dict, unit_dict: dict, out: str, threads: int = 1) -> list[dict]:
    """Trains one unit (resuming what a killed sweep left) and evaluates every snapshot with every
    inference setting; returns the result rows. Runs in a worker process or a Ray task."""
    import torch

    from ..evaluation import evaluate, evaluate_module
    from ..model import load_checkpoint
    from ..training import train

    torch.set_num_threads(threads)
    grid = Grid(**{k: tuple(v) if isinstance(v, list) else v for k, v in grid_dict.items()})
    unit = Unit(**unit_dict)
    root = Path(out)
    data = _data_dirs(grid, root, unit.task)
    model_cfg, modules = _model_config(grid, unit)
    run_dir = root / "units" / unit.key
    # Recorded in the checkpoints, for `p3 eval` on a unit: the baseline units are the baseline recipe's.
    recipe = recipes.get("baseline" if unit.is_baseline else grid.recipe)
    train(
        data["train"], run_dir, model_cfg, grid.train_config(unit, modules), episodes=unit.demos, precision=grid.precision, progress=False,
        recipe=recipe.name, inference=recipe.inference_config(model_cfg),
    )
    rows = []
    for steps in grid.snapshots:
        model, _ = load_checkpoint(run_dir / f"step-{steps:06d}.pt")
        if unit.module == "combined":
            settings = [(name, cfg, {"method": name, "n": cfg.pick.n, "iterations": cfg.pick.iterations, "scale": cfg.pick.scale}) for name, cfg in COMBINED_INFERENCE.items()]
        else:
            settings = [(*_inference(unit.module, search), search) for search in grid.inference[unit.module]]
        for (name, inference, search), split in itertools.product(settings, SPLITS):
            episodes = grid.test_episodes if split == "test" else grid.validation_episodes
            if unit.module == "combined":
                s = evaluate(model, data[split], inference, episodes=episodes, progress=False)["summary"]
                errors = (s["execution_mm"], s["execution_deg"], float("nan"), s["success_rate"], s["steps"])
            else:
                s = evaluate_module(model, data[split], unit.module, inference, episodes=episodes)["summary"]
                errors = (s[f"{unit.module}_mm"], s[f"{unit.module}_deg"], s["hit_rate"], float("nan"), s["steps"])
            rows.append(
                {
                    "unit": unit.key,
                    **asdict(unit),
                    "preset": grid.preset,
                    "place_anchor": model_cfg.place_anchor,
                    "steps": steps,
                    "split": split,
                    "inference": name,
                    "inference_method": search["method"],
                    "inference_n": search["n"],
                    "inference_iterations": search.get("iterations", 1),
                    "inference_scale": float(search.get("scale", 1.0)),
                    "inference_config": json.dumps(inference.to_dict()),  # both searches, sub-pixel, turned view
                    **dict(zip(("error_mm", "error_deg", "hit_rate", "success", "eval_steps"), errors)),
                }
            )
    return rows


def _run_unit_safely(grid_dict: dict, unit_dict: dict, out: str, threads: int) -> tuple[list[dict], str | None, float]:
    start = time.perf_counter()
    try:
        return run_unit(grid_dict, unit_dict, out, threads), None, time.perf_counter() - start
    except Exception as e:  # a failing unit is recorded and does not stop the others
        return [], f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}", time.perf_counter() - start


def prepare_data(grid: Grid, out: Path, progress: bool = True) -> None:
    """The demonstrations of every task, generated once and shared by the units."""
    from ..data import generate

    for task in grid.tasks:
        dirs = _data_dirs(grid, out, task)
        generate(task, max(grid.demos), "train", dirs["train"], render=grid.render, progress=progress)
        # Validation: the training stream's next seeds, which no unit trains on (units take the first n).
        generate(task, grid.validation_episodes, "train", dirs["validation"], render=grid.render, progress=progress, seed_start=2 * max(grid.demos))
        generate(task, grid.test_episodes, "test", dirs["test"], render=grid.render, progress=progress)


def same_grid(stored: dict, grid_dict: dict) -> bool:
    """Whether a store's `grid.json` holds the grid `grid_dict`. A key added to grids since the store
    was written matches while it is unset (None: the recipe's setting, what the store's units used)."""
    return {**{k: None for k, v in grid_dict.items() if v is None}, **stored} == grid_dict


def run_sweep(grid: Grid, out: str | os.PathLike, workers: int | None = None, ray_address: str | None = None, progress: bool = True, use_ray: bool = False, threads: int | None = None) -> Path:
    """Runs every unit not yet done (failed ones are retried) and returns the results store's path.
    `threads`: torch threads per local worker (default: the cores split between the workers)."""
    check_pool(workers, threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid_file = out / "grid.json"
    grid_dict = json.loads(json.dumps(asdict(grid)))
    if grid_file.exists() and not same_grid(json.loads(grid_file.read_text()), grid_dict):
        raise GridError(f"{out}: holds a sweep of another grid ({grid_file}); use another directory")
    from ..files import atomic_write

    atomic_write(grid_file, lambda p: p.write_text(json.dumps(grid_dict, indent=2)))
    prepare_data(grid, out, progress)
    db_path = out / "results.sqlite"
    db = _connect(db_path)
    done_keys = {k for (k,) in db.execute("SELECT unit FROM units WHERE status = 'done'")}
    units = grid.units()
    todo = [u for u in units if u.key not in done_keys]
    failed = 0
    shown = bar(len(units), "sweep", "unit", progress, initial=len(units) - len(todo))
    if use_ray:
        results = _run_ray(_run_unit_safely, grid_dict, todo, out, ray_address)
    else:
        results = _run_pool(_run_unit_safely, grid_dict, todo, out, workers or usable_cores(), threads)
    for unit, (rows, error, seconds) in results:
        _record(db, unit, rows, error, seconds)
        shown.update(1)
        if error is not None:
            failed += 1
            shown.set_postfix_str(f"{failed} failed")
            shown.write(f"unit {unit.key} failed: {error.splitlines()[0]}", file=sys.stderr)
        elif progress and rows:
            shown.write(f"{unit.key}: {_unit_line(rows, seconds)}", file=sys.stderr)
    shown.close()
    db.close()
    return db_path


def _unit_line(rows: list[dict], seconds: float) -> str:
    """A finished unit in one line: its lowest test error at its last snapshot, over the inference
    settings (what a long sweep's log shows as units land; the choice itself is `p3 tables`')."""
    last = max(r["steps"] for r in rows)
    test = [r for r in rows if r["steps"] == last and r.get("split") == "test" and r.get("error_deg") is not None and r.get("error_mm") is not None]
    if not test:
        return f"{len(rows)} rows, {seconds / 60:.1f} min"
    best = min(test, key=lambda r: (r["error_deg"], r["error_mm"]))
    return f"at step {last}, test error {best['error_mm']:.2f} mm / {best['error_deg']:.2f} deg at best ({best['inference']}), {seconds / 60:.1f} min"

