"""The benchmark table every Transporter implementation opens with: success per task at 1, 10 and 100
demonstrations, for named recipes and training seeds, under p3's physical test and ravens' loose one,
beside the published numbers of Transporter Networks and Equivariant Transporter (loose, marked).

A grid (TOML, `examples/grids/benchmark.toml`) lists tasks, demonstration counts, recipes and seeds; a
unit is one (task, demonstrations, recipe, seed): the recipe's training (resumable), then the closed-loop
evaluation of its last snapshot with the recipe's inference on `test_episodes` fresh test episodes. Rows
land in one SQLite store a unit at a time; units run on the local process pool or as Ray tasks, as
sweeps do.

    p3 benchmark examples/grids/benchmark.toml --out runs/benchmark              # resumable
    p3 benchmark examples/grids/benchmark.toml --out runs/benchmark --table-only # what is done so far
"""

from __future__ import annotations

import itertools
import json
import os
import sqlite3
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import recipes
from ._core import P3Error
from .config import PRESETS
from .files import atomic_write, read_grid_file
from .progress import bar

__all__ = ["ANCHORS", "BenchmarkError", "BenchmarkGrid", "BenchmarkUnit", "load_benchmark", "read_rows", "run_benchmark", "table_markdown"]

# Published success rates (%) at 1 / 10 / 100 demonstrations, all under ravens' loose test (kits: the
# mean fraction of objects matched): Transporter Networks (Zeng et al., CoRL 2020) and Equivariant
# Transporter Networks (Huang et al., RSS 2022). Block insertion is ravens' L-shaped block.
ANCHORS = {
    "Transporter Networks": {"block-insertion": (100.0, 100.0, 100.0), "assembling-kits": (28.4, 78.6, 90.4)},
    "Equivariant Transporter": {"block-insertion": (100.0, 100.0, 100.0), "assembling-kits": (63.8, 90.6, 98.6)},
}
ANCHOR_DEMOS = (1, 10, 100)


class BenchmarkError(P3Error):
    """A benchmark grid that is missing, unreadable or has a bad key."""


@dataclass(frozen=True)
class BenchmarkGrid:
    tasks: tuple[str, ...]
    demos: tuple[int, ...] = (1, 10, 100)
    recipes: tuple[str, ...] = ("p3", "paper", "baseline")
    seeds: tuple[int, ...] = (0,)
    steps: int | None = None  # None: each recipe's
    test_episodes: int = 100
    preset: str | None = None  # None: each recipe's
    render: str = "cameras"
    precision: str = "auto"

    def units(self) -> list[BenchmarkUnit]:
        return [BenchmarkUnit(*key) for key in itertools.product(self.tasks, self.demos, self.recipes, self.seeds)]


@dataclass(frozen=True)
class BenchmarkUnit:
    task: str
    demos: int
    recipe: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}-n{self.demos}-{self.recipe}-s{self.seed}"


KEYS = {
    "tasks": "a non-empty list of task names",
    "demos": "a non-empty list of demonstration counts >= 1",
    "recipes": f"a non-empty list of recipes ({', '.join(recipes.RECIPES)})",
    "seeds": "a non-empty list of training seeds >= 0",
    "steps": "an integer >= 1 (default: each recipe's)",
    "test_episodes": "an integer >= 1",
    "preset": f"a preset ({', '.join(PRESETS)}; default: each recipe's)",
    "render": "'cameras' or 'ortho'",
    "precision": "'auto', 'fp32' or 'bf16'",
}


def load_benchmark(path: str | os.PathLike) -> BenchmarkGrid:
    """Reads and checks a benchmark grid; a bad one raises a BenchmarkError naming the key."""
    from .sim import task_names

    path = Path(path)
    raw = read_grid_file(path, KEYS, BenchmarkError)
    if "tasks" not in raw:
        raise BenchmarkError(f"{path}: missing key 'tasks' ({KEYS['tasks']})")

    def bad(key: str) -> None:
        raise BenchmarkError(f"{path}: key {key!r}: expected {KEYS[key]}, got {raw[key]!r}")

    kw: dict = {}
    for key, ok in (
        ("tasks", lambda v: isinstance(v, str) and v in task_names()),
        ("recipes", lambda v: v in recipes.RECIPES),
        ("demos", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1),
        ("seeds", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
    ):
        if key in raw:
            v = raw[key]
            if not isinstance(v, list) or not v or not all(ok(x) for x in v) or len(set(v)) != len(v):
                bad(key)
            kw[key] = tuple(v)
    for key in ("steps", "test_episodes"):
        if key in raw:
            if isinstance(raw[key], bool) or not isinstance(raw[key], int) or raw[key] < 1:
                bad(key)
            kw[key] = raw[key]
    for key, options in (("preset", tuple(PRESETS)), ("render", ("cameras", "ortho")), ("precision", ("auto", "fp32", "bf16"))):
        if key in raw:
            if raw[key] not in options:
                bad(key)
            kw[key] = raw[key]
    return BenchmarkGrid(**kw)


SCHEMA = """
CREATE TABLE IF NOT EXISTS units (unit TEXT PRIMARY KEY, status TEXT NOT NULL, error TEXT, seconds REAL);
CREATE TABLE IF NOT EXISTS results (
    unit TEXT PRIMARY KEY, task TEXT, demos INTEGER, recipe TEXT, seed INTEGER, preset TEXT, steps INTEGER,
    precision TEXT, train_seconds REAL, test_episodes INTEGER, success REAL, loose_success REAL,
    execution_mm REAL, execution_deg REAL, inference TEXT, episodes TEXT
);
"""


def _data_dirs(grid: BenchmarkGrid, out: Path, task: str) -> tuple[Path, Path]:
    return out / "data" / f"{task}-train", out / "data" / f"{task}-test"


def run_unit(grid_dict: dict, unit_dict: dict, out: str, threads: int = 1) -> dict:
    """One unit: train (resuming), evaluate the last snapshot; its row. Runs in a worker or a Ray task."""
    import torch

    from .data import Demonstrations
    from .evaluation import evaluate
    from .model import load_checkpoint
    from .training import train

    torch.set_num_threads(threads)
    grid = BenchmarkGrid(**{k: tuple(v) if isinstance(v, list) else v for k, v in grid_dict.items()})
    unit = BenchmarkUnit(**unit_dict)
    root = Path(out)
    train_dir, test_dir = _data_dirs(grid, root, unit.task)
    recipe = recipes.get(unit.recipe)
    model_cfg = recipe.model_config(grid.preset, Demonstrations(train_dir).workspace)
    train_cfg = recipe.train_config(seed=unit.seed, **({"steps": grid.steps} if grid.steps else {}))
    run_dir = root / "units" / unit.key
    t0 = time.perf_counter()
    ckpt = train(train_dir, run_dir, model_cfg, train_cfg, episodes=unit.demos, precision=grid.precision, progress=False, recipe=recipe.name, inference=recipe.inference)
    seconds = time.perf_counter() - t0  # of this call: a resumed unit counts its last part only
    timing = run_dir / "train-seconds.json"
    done = json.loads(timing.read_text()) if timing.exists() else {}
    done[str(train_cfg.steps)] = done.get(str(train_cfg.steps), 0.0) + seconds
    atomic_write(timing, lambda p: p.write_text(json.dumps(done)))
    model, _ = load_checkpoint(ckpt)
    result = evaluate(model, test_dir, recipe.inference, episodes=grid.test_episodes, progress=False)
    s = result["summary"]
    config = json.loads((run_dir / "config.json").read_text())
    return {
        "unit": unit.key, **asdict(unit), "preset": grid.preset or recipe.preset, "steps": train_cfg.steps, "precision": config["precision"],
        "train_seconds": done[str(train_cfg.steps)], "test_episodes": len(result["episodes"]), "success": s["success_rate"],
        "loose_success": s["loose_success_rate"], "execution_mm": s["execution_mm"], "execution_deg": s["execution_deg"],
        "inference": json.dumps(recipe.inference.to_dict()), "episodes": json.dumps(result["episodes"]),
    }


def _run_unit_safely(grid_dict: dict, unit_dict: dict, out: str, threads: int) -> tuple[dict | None, str | None, float]:
    start = time.perf_counter()
    try:
        return run_unit(grid_dict, unit_dict, out, threads), None, time.perf_counter() - start
    except Exception as e:  # a failing unit is recorded and does not stop the others
        return None, f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}", time.perf_counter() - start


def run_benchmark(grid: BenchmarkGrid, out: str | os.PathLike, workers: int | None = None, use_ray: bool = False, ray_address: str | None = None, progress: bool = True) -> Path:
    """Runs every unit not yet done (failed ones again); returns the store's path."""
    from .data import generate
    from .sweep.executors import _run_pool, _run_ray

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid_dict = json.loads(json.dumps(asdict(grid)))
    grid_file = out / "grid.json"
    if grid_file.exists() and json.loads(grid_file.read_text()) != grid_dict:
        raise BenchmarkError(f"{out}: holds a benchmark of another grid ({grid_file}); use another directory")
    atomic_write(grid_file, lambda p: p.write_text(json.dumps(grid_dict, indent=2)))
    for task in grid.tasks:
        train_dir, test_dir = _data_dirs(grid, out, task)
        generate(task, max(grid.demos), "train", train_dir, render=grid.render, progress=progress)
        generate(task, grid.test_episodes, "test", test_dir, render=grid.render, progress=progress)
    db_path = out / "benchmark.sqlite"
    db = sqlite3.connect(db_path, timeout=60)
    db.executescript(SCHEMA)
    done = {k for (k,) in db.execute("SELECT unit FROM units WHERE status = 'done'")}
    units = grid.units()
    todo = [u for u in units if u.key not in done]
    shown = bar(len(units), "benchmark", "unit", progress, initial=len(units) - len(todo))
    runs = _run_ray(_run_unit_safely, grid_dict, todo, out, ray_address) if use_ray else _run_pool(_run_unit_safely, grid_dict, todo, out, workers or os.cpu_count() or 1)
    for unit, (row, error, seconds) in runs:
        with db:  # a unit's row and status in one transaction
            if row is not None:
                cols = list(row)
                db.execute(f"INSERT OR REPLACE INTO results ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", [row[c] for c in cols])
            db.execute("INSERT OR REPLACE INTO units VALUES (?, ?, ?, ?)", (unit.key, "done" if error is None else "failed", error, seconds))
        shown.update(1)
        if error is not None:
            shown.write(f"unit {unit.key} failed: {error.splitlines()[0]}", file=sys.stderr)
    shown.close()
    db.close()
    return db_path


def read_rows(path: str | os.PathLike) -> list[dict]:
    """The store's rows (a benchmark directory or its benchmark.sqlite), one dict per unit."""
    path = Path(path)
    if path.is_dir():
        path = path / "benchmark.sqlite"
    if not path.is_file():
        raise BenchmarkError(f"{path}: no benchmark store (run p3 benchmark first)")
    with sqlite3.connect(path) as db:
        db.row_factory = sqlite3.Row
        return [dict(r) for r in db.execute("SELECT * FROM results ORDER BY task, recipe, demos, seed")]


def _cell(values: list[float]) -> str:
    """Mean ± sample standard deviation in percent, with the number of seeds."""
    if not values:
        return "-"
    v = 100 * np.array(values)
    return f"{v.mean():.0f}% (n = 1)" if len(v) == 1 else f"{v.mean():.0f} ± {v.std(ddof=1):.0f}% (n = {len(v)})"


def _anchor_family(task: str) -> str | None:
    return "assembling-kits" if task.startswith("assembling-kits") else "block-insertion" if task.startswith("block-insertion") else None


def table_markdown(rows: list[dict]) -> str:
    """Per task and recipe, success at each number of demonstrations under both tests (mean ± sample
    standard deviation over seeds), execution error, steps and training time; the published anchors
    in their own rows (loose test, marked)."""
    demos = sorted({r["demos"] for r in rows}) or list(ANCHOR_DEMOS)
    head = "| task | model | " + " | ".join(f"{n} demos: strict / loose" for n in demos) + " | execution mm / deg | steps | training (min) |"
    lines = [head, "|" + "---|" * (5 + len(demos))]
    for task in sorted({r["task"] for r in rows}):
        for recipe in [r for r in recipes.RECIPES if any(x["task"] == task and x["recipe"] == r for x in rows)]:
            mine = [r for r in rows if r["task"] == task and r["recipe"] == recipe]
            cells = []
            for n in demos:
                at = [r for r in mine if r["demos"] == n]
                cells.append(f"{_cell([r['success'] for r in at])} / {_cell([r['loose_success'] for r in at])}" if at else "-")
            last = [r for r in mine if r["demos"] == max(r2["demos"] for r2 in mine)]
            mm = np.nanmean([r["execution_mm"] for r in last])
            deg = np.nanmean([r["execution_deg"] for r in last])
            minutes = np.mean([r["train_seconds"] for r in last]) / 60
            lines.append(f"| {task} | {recipe} | " + " | ".join(cells) + f" | {mm:.2f} / {deg:.2f} | {last[0]['steps']} | {minutes:.0f} |")
        family = _anchor_family(task)
        for name, published in ANCHORS.items():
            if family in published:
                cells = [f"- / {published[family][ANCHOR_DEMOS.index(n)]:g}% (published)" if n in ANCHOR_DEMOS else "-" for n in demos]
                lines.append(f"| {task} | {name} (published, loose) | " + " | ".join(cells) + " | - | - | - |")
    episodes = sorted({r["test_episodes"] for r in rows})
    lines += [
        "",
        f"Strict: p3's physical test (every object flat in its slot); loose: ravens' test (within 1 cm and 15 degrees of a target, "
        f"modulo the object's symmetry; kits: the fraction of objects). {'/'.join(map(str, episodes))} test episodes per unit; mean ± sample "
        "standard deviation over training seeds. Published rows are the papers' numbers under the loose test (block insertion there: "
        "ravens' L block), not measured here. Execution error and training time at the largest number of demonstrations.",
    ]
    return "\n".join(lines) + "\n"
