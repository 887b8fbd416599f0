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

import contextlib
import itertools
import json
import os
import shutil
import sqlite3
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import recipes
from ._core import P3Error
from ._validate import int_at_least
from .config import PRESETS
from .files import atomic_write, read_grid_file
from .progress import bar

__all__ = ["ANCHORS", "BenchmarkError", "BenchmarkGrid", "BenchmarkUnit", "episodes_csv", "load_benchmark", "plot_success", "read_rows", "read_stores", "run_benchmark", "unit_settings", "table_compact", "table_latex", "table_markdown"]

# Published success rates (%) at 1 / 10 / 100 demonstrations, all under ravens' loose test (kits: the
# mean fraction of objects matched): Transporter Networks (Zeng et al., CoRL 2020) and Equivariant
# Transporter Networks (Huang et al., RSS 2022). Block insertion is ravens' L-shaped block.
# The published kits numbers stand beside `assembling-kits-unseen`, whose units learn from the
# training shapes' demonstrations and are tested on the held-out shapes (TRAINED_ON), as ravens does:
# its demonstrations come from shapes 0-13, and ravens/test.py sets the task's mode to "test", whose
# objects are shapes 14-19.
ANCHORS = {
    "Transporter Networks": {"block-insertion": (100.0, 100.0, 100.0), "assembling-kits-unseen": (28.4, 78.6, 90.4)},
    "Equivariant Transporter": {"block-insertion": (100.0, 100.0, 100.0), "assembling-kits-unseen": (63.8, 90.6, 98.6)},
}
ANCHOR_DEMOS = (1, 10, 100)

# Tasks whose units learn from another task's demonstrations: the kits of held-out shapes are a test
# of the policy trained on the training shapes, not a task to train on.
TRAINED_ON = {"assembling-kits-unseen": "assembling-kits"}


def training_task(task: str) -> str:
    """The task whose training demonstrations a unit of `task` learns from."""
    return TRAINED_ON.get(task, task)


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
    test_seed_start: int = 0  # the test episodes are the first odd seeds from here on
    preset: str | None = None  # None: each recipe's
    render: str = "cameras"
    precision: str = "auto"

    def units(self) -> list[BenchmarkUnit]:
        """Every unit, in the order that fills the table soonest: the first seed of every cell before
        the next seed, the demonstration counts and recipes in the grid's order, and each recipe over
        all tasks before the next recipe."""
        return [BenchmarkUnit(task, demos, recipe, seed) for seed, demos, recipe, task in itertools.product(self.seeds, self.demos, self.recipes, self.tasks)]

    def unit_settings(self) -> dict:
        """What every unit of the grid shares (steps, test episodes and their seeds, preset, render,
        precision): what a benchmark directory holds one of. The lists (tasks, demos, recipes, seeds) may grow between
        runs in one directory: more seeds or demonstration counts add units to the same store."""
        d = asdict(self)
        return {k: d[k] for k in ("steps", "test_episodes", "test_seed_start", "preset", "render", "precision")}


@dataclass(frozen=True)
class BenchmarkUnit:
    task: str
    demos: int
    recipe: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}-n{self.demos}-{self.recipe}-s{self.seed}"

    @property
    def model_key(self) -> str:
        """The run directory of the unit's model: its own, or, for a task tested on held-out shapes,
        the one of the unit of the task it learns from (TRAINED_ON), which both units share."""
        return f"{training_task(self.task)}-n{self.demos}-{self.recipe}-s{self.seed}"


KEYS = {
    "tasks": "a non-empty list of task names",
    "demos": "a non-empty list of demonstration counts >= 1",
    "recipes": f"a non-empty list of recipes ({', '.join(recipes.RECIPES)})",
    "seeds": "a non-empty list of training seeds >= 0",
    "steps": "an integer >= 1 (default: each recipe's)",
    "test_episodes": "an integer >= 1",
    "test_seed_start": "an integer >= 0 (the test episodes: the first odd seeds from it on)",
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
    for key, least in (("steps", 1), ("test_episodes", 1), ("test_seed_start", 0)):
        if key in raw:
            if isinstance(raw[key], bool) or not isinstance(raw[key], int) or raw[key] < least:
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
    execution_mm REAL, execution_deg REAL, inference TEXT, episodes TEXT, settings TEXT
);
"""


def unit_settings(grid: BenchmarkGrid, unit: BenchmarkUnit) -> dict:
    """What a unit's row was trained and tested with: its recipe's preset, model, training and
    inference settings as the grid resolves them, less the workspace (the grid's data's, which the grid
    fixes). A store keeps it per row, so that a recipe changed since (p3-fast gained symmetric
    labels) is not mixed into a table with rows of its older self."""
    recipe = recipes.get(unit.recipe)
    preset = grid.preset or recipe.preset
    model = recipe.model_config(preset).to_dict()
    for key in ("bounds", "data_pixel_size"):  # the data's, not the recipe's
        model.pop(key, None)
    settings = {
        "trained_on": training_task(unit.task),
        "preset": preset,
        "model": model,
        "train": recipe.train_config(seed=unit.seed, **({"steps": grid.steps} if grid.steps else {})).to_dict(),
        "inference": recipe.inference.to_dict(),
    }
    return json.loads(json.dumps(settings))  # as the store holds it (tuples as lists), so that the two compare


def _setting_defaults() -> dict:
    """The defaults of every model, training and inference setting, shaped as `unit_settings`: what a
    row written before a setting existed ran with (a setting is added with the old behaviour as its
    default)."""
    from .config import InferenceConfig, ModelConfig, TrainConfig

    return json.loads(json.dumps({"model": ModelConfig().to_dict(), "train": TrainConfig().to_dict(), "inference": InferenceConfig().to_dict()}))


def _changes(stored: dict, now: dict, defaults: dict | None = None, prefix: str = "") -> list[str]:
    """The settings whose values differ, as 'section.key: old -> new', at any depth. A setting the
    stored row does not have (added to p3 since) ran with its default: it is a change only where the
    recipe now sets it otherwise. Settings the recipe no longer has are not changes."""
    if defaults is None:
        defaults = _setting_defaults()
    changed = []
    for key in sorted(now):
        new, default = now[key], defaults.get(key) if isinstance(defaults, dict) else None
        if key not in stored:
            if not isinstance(new, dict) and default is not None and new != default:
                changed.append(f"{prefix}{key}: absent (default {default!r}) -> {new!r}")
            continue
        old = stored[key]
        if isinstance(old, dict) and isinstance(new, dict):
            changed += _changes(old, new, default if isinstance(default, dict) else {}, f"{prefix}{key}.")
        elif old != new:
            changed.append(f"{prefix}{key}: {old!r} -> {new!r}")
    return changed


def _data_dirs(grid: BenchmarkGrid, out: Path, task: str) -> tuple[Path, Path]:
    return out / "data" / f"{task}-train", out / "data" / f"{task}-test"


class _ModelBusy(Exception):
    """Another unit is training the model this unit shares (TRAINED_ON) right now."""


_BUSY = "model busy"  # what _run_unit_safely returns for a unit to run again after the others


def run_unit(grid_dict: dict, unit_dict: dict, out: str, threads: int = 1, wait: bool = True) -> dict:
    """One unit: train (resuming), evaluate the last snapshot; its row. Runs in a worker or a Ray task.
    A unit whose shared model another unit is training waits for it, or with `wait` False raises
    _ModelBusy at once."""
    import torch

    from .data import Demonstrations
    from .evaluation import evaluate
    from .model import load_checkpoint
    from .training import train

    torch.set_num_threads(threads)
    grid = BenchmarkGrid(**{k: tuple(v) if isinstance(v, list) else v for k, v in grid_dict.items()})
    unit = BenchmarkUnit(**unit_dict)
    root = Path(out)
    train_dir, _ = _data_dirs(grid, root, training_task(unit.task))
    _, test_dir = _data_dirs(grid, root, unit.task)
    recipe = recipes.get(unit.recipe)
    model_cfg = recipe.model_config(grid.preset, Demonstrations(train_dir).workspace)
    train_cfg = recipe.train_config(seed=unit.seed, **({"steps": grid.steps} if grid.steps else {}))
    run_dir = root / "units" / unit.model_key
    run_dir.mkdir(parents=True, exist_ok=True)
    # Two units sharing one model (TRAINED_ON) may run at once: one trains, the other is put back
    # (run_benchmark runs it after the others) or waits, then finds the final snapshot and evaluates.
    with _locked(run_dir / ".training.lock", wait):
        ckpt = train(train_dir, run_dir, model_cfg, train_cfg, episodes=unit.demos, precision=grid.precision, progress=False, recipe=recipe.name, inference=recipe.inference)
    model, state = load_checkpoint(ckpt)
    # The training time is the snapshot's own record of its steps' time, over every resumed part. A
    # snapshot of an older p3 has none: then what train-seconds.json held for it, else unknown (None),
    # never this call's time, which was the evaluation's load or a resumed run's last part.
    timing = run_dir / "train-seconds.json"
    done = json.loads(timing.read_text()) if timing.exists() else {}
    recorded = state.get("train_seconds")
    if recorded is not None or str(train_cfg.steps) not in done:
        done[str(train_cfg.steps)] = recorded
        atomic_write(timing, lambda p: p.write_text(json.dumps(done)))
    # A stopped evaluation (100 episodes of kits take an hour or more) goes on from its finished
    # episodes, kept beside the model under the unit's name (a TRAINED_ON unit shares the directory).
    # The table has no use for the transport's error from the oracle's pick: left out, the test costs
    # about half of what it did (one place of two a step; BENCHMARKS.md, "The closed-loop test without the transport's error").
    # The file stays until run_benchmark has stored the row: a stop between the two keeps the episodes.
    result = evaluate(
        model, test_dir, recipe.inference, episodes=grid.test_episodes, progress=False, resume_file=_resume_file(root, unit),
        transport_errors=False, keep_resume_file=True,
    )
    s = result["summary"]
    config = json.loads((run_dir / "config.json").read_text())
    return {
        "unit": unit.key, **asdict(unit), "preset": grid.preset or recipe.preset, "steps": train_cfg.steps, "precision": config["precision"],
        "train_seconds": done[str(train_cfg.steps)], "test_episodes": len(result["episodes"]), "success": s["success_rate"],
        "loose_success": s["loose_success_rate"], "execution_mm": s["execution_mm"], "execution_deg": s["execution_deg"],
        "inference": json.dumps(recipe.inference.to_dict()), "episodes": json.dumps(result["episodes"]),
        "settings": json.dumps(unit_settings(grid, unit)),
    }


def _resume_file(root: Path, unit: BenchmarkUnit) -> Path:
    """Where a unit's evaluation keeps its finished episodes, beside the model it tests."""
    return root / "units" / unit.model_key / f"evaluating-{unit.key}.jsonl"


BUSY_PATIENCE_S = 10.0  # how long a unit waits for a lock before it is put back; training holds it far longer


@contextlib.contextmanager
def _locked(path: Path, wait: bool = True, patience_s: float = BUSY_PATIENCE_S):
    """An exclusive lock on `path` (created if missing) for the block, across processes; one held by
    another process is waited for, or with `wait` False for `patience_s` at most, then raises
    _ModelBusy. (A unit that finds its model trained holds the lock only while it checks so; without
    the patience a unit started beside it at that moment would be put back behind every other unit.)"""
    import fcntl

    with open(path, "a") as handle:
        deadline = time.monotonic() + patience_s
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise _ModelBusy(path) from None
                time.sleep(0.1)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _run_unit_safely(grid_dict: dict, unit_dict: dict, out: str, threads: int, wait: bool = False) -> tuple[dict | None, str | None, float]:
    start = time.perf_counter()
    try:
        return run_unit(grid_dict, unit_dict, out, threads, wait), None, time.perf_counter() - start
    except _ModelBusy:
        return None, _BUSY, time.perf_counter() - start
    except Exception as e:  # a failing unit is recorded and does not stop the others
        return None, f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}", time.perf_counter() - start


def _open_store(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, timeout=60)
    db.executescript(SCHEMA)
    if "settings" not in {row[1] for row in db.execute("PRAGMA table_info(results)")}:  # a store of an older p3
        db.execute("ALTER TABLE results ADD COLUMN settings TEXT")
    return db


def changed_units(grid: BenchmarkGrid, db: sqlite3.Connection) -> dict[str, list[str]]:
    """Done units of the store whose recipe has changed since their row was written: key -> the
    changes. Every row counts, also those of units the grid does not list (a directory holds one set
    of unit settings, so the grid resolves them all, and the table shows them all). Rows of an older
    p3 that recorded no settings, and rows of recipes p3 no longer has, cannot be checked and count as
    unchanged."""
    changed = {}
    for key, task, demos, recipe, seed, settings in db.execute("SELECT unit, task, demos, recipe, seed, settings FROM results"):
        if settings and recipe in recipes.RECIPES:
            stored = {"trained_on": task, **json.loads(settings)}  # a row from before TRAINED_ON learnt from its own task
            diff = _changes(stored, unit_settings(grid, BenchmarkUnit(task, demos, recipe, seed)))
            if diff:
                changed[key] = diff
    return changed


def inference_only(changes: list[str]) -> bool:
    """Whether the changes `_changes` lists touch the inference alone: the trained model still holds,
    only its evaluation is stale."""
    return all(change.startswith("inference.") for change in changes)


def run_benchmark(
    grid: BenchmarkGrid, out: str | os.PathLike, workers: int | None = None, use_ray: bool = False, ray_address: str | None = None,
    progress: bool = True, rerun_changed: bool = False, threads: int | None = None,
) -> Path:
    """Runs every unit not yet done (failed ones again); returns the store's path. A done unit whose
    recipe has changed since raises a BenchmarkError naming the changes, before anything runs; with
    `rerun_changed` such units lose their rows and are trained again from scratch, or, where only the
    recipe's inference changed, evaluated again from the final snapshot their run directory keeps (a
    changed unit the grid does not list loses its row and stays empty until a grid that lists it runs). `threads`:
    torch threads per local worker (default: the cores split between the workers)."""
    from .data import generate
    from .sweep.executors import check_pool, usable_cores

    check_pool(workers, threads)
    int_at_least(grid.test_seed_start, "test_seed_start", 0)  # a grid made in Python skips load_benchmark's checks
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid_dict = json.loads(json.dumps(asdict(grid)))
    grid_file = out / "grid.json"
    if grid_file.exists():
        held = json.loads(grid_file.read_text())
        defaults = asdict(BenchmarkGrid(tasks=()))  # a key added to p3 since: its default, the old behaviour
        differ = {k: (held.get(k, defaults[k]), v) for k, v in grid.unit_settings().items() if held.get(k, defaults[k]) != v}
        if differ:
            listed = ", ".join(f"{k} {old!r} (this grid: {new!r})" for k, (old, new) in differ.items())
            raise BenchmarkError(f"{out}: holds a benchmark of another grid ({grid_file}: {listed}); use another directory")
    db_path = out / "benchmark.sqlite"
    db = _open_store(db_path)
    changed = changed_units(grid, db)
    if changed and not rerun_changed:
        db.close()
        listed = "; ".join(f"{key} ({', '.join(diff)})" for key, diff in changed.items())
        raise BenchmarkError(f"{out}: {len(changed)} done unit(s) ran with other settings of their recipe: {listed}. Rerun them with --rerun-changed (their rows are replaced; a unit whose inference alone changed is evaluated again from its kept snapshot, the others are trained again) or use another directory")
    for key, diff in changed.items():
        # A unit whose inference alone changed keeps its run directory: training returns its final
        # snapshot at once and only the evaluation runs again. Any other change trains again from step
        # 0, since the old run directory would resume the old settings. (A unit that now learns from
        # another task's model leaves its own old directory unused; that model's unit decides on it.)
        if not inference_only(diff):
            shutil.rmtree(out / "units" / key, ignore_errors=True)
        with db:  # the old row goes too: a rerun that fails leaves the cell empty, not stale
            db.execute("DELETE FROM units WHERE unit = ?", (key,))
            db.execute("DELETE FROM results WHERE unit = ?", (key,))
    atomic_write(grid_file, lambda p: p.write_text(json.dumps(grid_dict, indent=2)))
    for task in dict.fromkeys(training_task(t) for t in grid.tasks):
        generate(task, max(grid.demos), "train", _data_dirs(grid, out, task)[0], render=grid.render, progress=progress)
    for task in grid.tasks:
        generate(task, grid.test_episodes, "test", _data_dirs(grid, out, task)[1], render=grid.render, progress=progress, seed_start=grid.test_seed_start)
    done = {k for (k,) in db.execute("SELECT unit FROM units WHERE status = 'done'")}
    units = grid.units()
    todo = [u for u in units if u.key not in done]
    shown = bar(len(units), "benchmark", "unit", progress, initial=len(units) - len(todo))
    for unit, (row, error, seconds) in _run_units(todo, grid_dict, out, use_ray, ray_address, workers or usable_cores(), threads):
        with db:  # a unit's row and status in one transaction
            if row is not None:
                cols = list(row)
                db.execute(f"INSERT OR REPLACE INTO results ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", [row[c] for c in cols])
            db.execute("INSERT OR REPLACE INTO units VALUES (?, ?, ?, ?)", (unit.key, "done" if error is None else "failed", error, seconds))
        if row is not None:  # stored: its episodes are no longer needed (on Ray a worker's own disk may keep them, unused)
            _resume_file(out, unit).unlink(missing_ok=True)
        shown.update(1)
        if error is not None:
            shown.write(f"unit {unit.key} failed: {error.splitlines()[0]}", file=sys.stderr)
        elif progress:  # hours apart on a CPU: each cell as it lands, not only a count
            shown.write(f"{unit.key}: {_unit_line(row, seconds)}", file=sys.stderr)
    shown.close()
    db.close()
    return db_path


def _run_unit_waiting(grid_dict: dict, unit_dict: dict, out: str, threads: int) -> tuple[dict | None, str | None, float]:
    return _run_unit_safely(grid_dict, unit_dict, out, threads, wait=True)


def _run_units(todo: list[BenchmarkUnit], grid_dict: dict, out: Path, use_ray: bool, ray_address: str | None, workers: int, threads: int | None):
    """Yields (unit, (row, error, seconds)) as the units finish. A unit whose shared model another
    unit was training is not waited for (a worker would idle for that training): it runs again once
    every other unit has finished, waiting then if it must."""
    from .sweep.executors import _run_pool, _run_ray

    run = _run_unit_safely
    while todo:
        runs = _run_ray(run, grid_dict, todo, out, ray_address) if use_ray else _run_pool(run, grid_dict, todo, out, workers, threads)
        deferred = []
        for unit, result in runs:
            if result[1] == _BUSY:
                deferred.append(unit)
            else:
                yield unit, result
        todo, run = deferred, _run_unit_waiting


def _unit_line(row: dict, seconds: float) -> str:
    """One landed unit: both tests, execution error, steps, its training's time (from its checkpoint,
    over every session it ran in; unknown for units of an older p3) and this run's time for it
    (training and testing, or testing alone for a unit trained before)."""
    trained = "unknown" if row.get("train_seconds") is None else f"{row['train_seconds'] / 60:.1f} min"
    return (f"strict {100 * row['success']:.0f}%, loose {100 * row['loose_success']:.0f}% on {row['test_episodes']} test episodes, "
            f"execution {row['execution_mm']:.2f} mm / {row['execution_deg']:.2f} deg, {row['steps']} steps, training {trained}, "
            f"{seconds / 60:.1f} min in this run")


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


def read_stores(paths: list[str | os.PathLike]) -> list[dict]:
    """The rows of several stores in one table (e.g. a grid of another recipe beside cpu.toml's), each
    unit once, each task tested on the same episodes in every store: a unit in two stores, or a task
    whose stores hold other test episodes, raises a BenchmarkError naming it."""
    rows, where, seeds = [], {}, {}
    for path in paths:
        for row in read_rows(path):
            if row["unit"] in where:
                raise BenchmarkError(f"unit {row['unit']} is in two stores ({where[row['unit']]} and {path}); keep it in one")
            where[row["unit"]] = path
            tested = sorted(e["seed"] for e in json.loads(row["episodes"]))
            first = seeds.setdefault(row["task"], (tested, path))
            if first[0] != tested:
                raise BenchmarkError(
                    f"{row['task']}: {path} tested unit {row['unit']} on other episodes than {first[1]} did "
                    f"(seeds {tested[0]}-{tested[-1]}, {len(tested)} episodes, against {first[0][0]}-{first[0][-1]}, {len(first[0])}); their cells would not compare"
                )
            rows.append(row)
    return sorted(rows, key=lambda r: (r["task"], r["recipe"], r["demos"], r["seed"]))


def episodes_csv(rows: list[dict]) -> str:
    """Every test episode behind the table, one CSV line each: the unit, its episode's seed, how many
    pick-and-places it took, both success tests, and the fraction of objects flat in their slots (empty
    for an episode tested before it was recorded)."""
    out = ["unit,task,demos,recipe,seed,episode_seed,steps,success,loose,placed"]
    for r in rows:
        for e in json.loads(r["episodes"]):
            placed = "" if e.get("placed") is None else f"{float(e['placed']):.4g}"
            out.append(f"{r['unit']},{r['task']},{r['demos']},{r['recipe']},{r['seed']},{e['seed']},{e['steps']},{int(e['success'])},{float(e['loose']):.4g},{placed}")
    return "\n".join(out) + "\n"


def _cell(values: list[float], percent: str = "%") -> str:
    """Mean ± sample standard deviation in percent, with the number of seeds."""
    if not values:
        return "-"
    v = 100 * np.array(values)
    return f"{v.mean():.0f}{percent} (n = 1)" if len(v) == 1 else f"{v.mean():.0f} ± {v.std(ddof=1):.0f}{percent} (n = {len(v)})"


def _mean_minutes(seconds: list[float | None]) -> float | None:
    """The mean training time in minutes; None where any seed's time is unknown."""
    return None if any(s is None for s in seconds) else float(np.mean(seconds)) / 60


def _minutes(line: _Line) -> str:
    return "-" if line.minutes is None else f"{line.minutes:.0f}"


def _anchor_family(task: str) -> str:
    """The key of ANCHORS whose published numbers stand beside `task` (none for the kits with the
    training shapes, which the papers did not test)."""
    return "block-insertion" if task.startswith("block-insertion") else task


@dataclass(frozen=True)
class _Line:
    """One line of the table: a measured recipe (cells of strict and loose success per number of
    demonstrations, None where not measured) or a published anchor (loose cells only)."""

    task: str
    model: str
    cells: list[tuple[list[float], ...] | None]  # (strict, loose[, objects placed]) over seeds
    published: bool = False
    execution: tuple[float, float] | None = None
    steps: int | None = None
    minutes: float | None = None


def _lines(rows: list[dict]) -> tuple[list[int], list[_Line]]:
    demos = sorted({r["demos"] for r in rows}) or list(ANCHOR_DEMOS)
    lines = []
    for task in sorted({r["task"] for r in rows}):
        for recipe in [r for r in recipes.RECIPES if any(x["task"] == task and x["recipe"] == r for x in rows)]:
            mine = [r for r in rows if r["task"] == task and r["recipe"] == recipe]
            cells = []
            for n in demos:
                at = [r for r in mine if r["demos"] == n]
                cells.append(([r["success"] for r in at], [r["loose_success"] for r in at], [_objects_placed(r) for r in at]) if at else None)
            last = [r for r in mine if r["demos"] == max(r2["demos"] for r2 in mine)]
            execution = (float(np.nanmean([r["execution_mm"] for r in last])), float(np.nanmean([r["execution_deg"] for r in last])))
            lines.append(_Line(task, recipe, cells, execution=execution, steps=last[0]["steps"], minutes=_mean_minutes([r["train_seconds"] for r in last])))
        family = _anchor_family(task)
        for name, published in ANCHORS.items():
            if family in published:
                cells = [([], [published[family][ANCHOR_DEMOS.index(n)] / 100]) if n in ANCHOR_DEMOS else None for n in demos]
                lines.append(_Line(task, name, cells, published=True))
    return demos, lines


def _objects_placed(row: dict) -> float | None:
    """The mean over a unit's episodes of the fraction of objects flat in their slots; None for a
    unit tested before the episodes recorded it."""
    placed = [e.get("placed") for e in json.loads(row.get("episodes") or "[]")]
    return None if not placed or None in placed else float(np.mean(placed))


def _strict(cell: tuple, task: str) -> str:
    """A cell's strict success; for the kits (five objects) with the fraction of objects flat in their
    slots beside it, the strict counterpart of the loose test's fraction, where every seed recorded it."""
    text = _cell(cell[0])
    objects = cell[2] if len(cell) > 2 else []
    if task.startswith("assembling-kits") and objects and None not in objects:
        text += f", {100 * np.mean(objects):.0f}% of objects"
    return text


def _caption(rows: list[dict]) -> str:
    episodes = sorted({r["test_episodes"] for r in rows})
    return (
        f"Strict: p3's physical test (every object flat in its slot); loose: ravens' test (within 1 cm and 15 degrees of a target, "
        f"modulo the object's symmetry; kits: the fraction of objects, beside the strict test's own fraction where recorded). {'/'.join(map(str, episodes))} test episodes per unit; mean ± sample "
        "standard deviation over training seeds. Published rows are the papers' numbers under the loose test (block insertion there: "
        "ravens' L block; kits: shapes held out of training, as in assembling-kits-unseen, whose units are the assembling-kits models "
        "tested on those shapes), not measured here. Execution error and training time at the largest number of demonstrations."
    )


def table_markdown(rows: list[dict]) -> str:
    """Per task and recipe, success at each number of demonstrations under both tests (mean ± sample
    standard deviation over seeds), execution error, steps and training time; the published anchors
    in their own rows (loose test, marked)."""
    demos, lines = _lines(rows)
    head = "| task | model | " + " | ".join(f"{n} demos: strict / loose" for n in demos) + " | execution mm / deg | steps | training (min) |"
    out = [head, "|" + "---|" * (5 + len(demos))]
    for line in lines:
        if line.published:
            cells = [f"- / {100 * c[1][0]:g}% (published)" if c else "-" for c in line.cells]
            out.append(f"| {line.task} | {line.model} (published, loose) | " + " | ".join(cells) + " | - | - | - |")
        else:
            cells = [f"{_strict(c, line.task)} / {_cell(c[1])}" if c else "-" for c in line.cells]
            mm, deg = line.execution
            out.append(f"| {line.task} | {line.model} | " + " | ".join(cells) + f" | {mm:.2f} / {deg:.2f} | {line.steps} | {_minutes(line)} |")
    return "\n".join(out) + "\n\n" + _caption(rows) + "\n"


def _series(cells: list, test: int, published: bool = False) -> str:
    """One recipe's means at each number of demonstrations, "66% / 93% / 78%" (± the sample standard
    deviation where several seeds; "-" where not measured); published numbers as published (28.4%)."""
    parts = []
    for c in cells:
        v = 100 * np.array(c[test]) if c and len(c[test]) else None
        if v is None:
            parts.append("-")
        elif published:
            parts.append(f"{v.mean():.3g}%")
        else:
            parts.append(f"{v.mean():.0f}%" if len(v) == 1 else f"{v.mean():.0f} ± {v.std(ddof=1):.0f}%")
    return " / ".join(parts)


def table_compact(rows: list[dict]) -> str:
    """The table at a glance: one row a task, each recipe's strict and loose success at every number of
    demonstrations in one cell ("1 / 10 / 100 demos"), the published anchors' loose numbers in the
    last column; the seeds per cell in the caption."""
    demos, lines = _lines(rows)
    measured = [r for r in recipes.RECIPES if any(x["recipe"] == r for x in rows)]
    shown = " / ".join(map(str, demos))
    head = "| task | " + " | ".join(f"`{r}`: strict | `{r}`: loose" for r in measured) + " | published, loose: " + " ; ".join(ANCHORS) + " |"
    out = [head, "|" + "---|" * (2 + 2 * len(measured))]
    for task in sorted({r["task"] for r in rows}):
        mine = {line.model: line for line in lines if line.task == task}
        cells = []
        for recipe in measured:
            line = mine.get(recipe)
            cells += [_series(line.cells, 0), _series(line.cells, 1)] if line else ["-", "-"]
        published = [_series(mine[name].cells, 1, published=True) for name in ANCHORS if name in mine]
        out.append(f"| {task} | " + " | ".join(cells) + f" | {' ; '.join(published) if published else 'not published'} |")
    seeds = sorted({len([x for x in rows if (x["task"], x["demos"], x["recipe"]) == (r["task"], r["demos"], r["recipe"])]) for r in rows})
    episodes = "/".join(map(str, sorted({r["test_episodes"] for r in rows})))
    return (
        "\n".join(out) + f"\n\nEach cell: {shown} demonstrations; {'/'.join(map(str, seeds))} training seed(s) a cell, {episodes} test episodes a unit; "
        "strict: p3's physical test (kits: all five objects flat), loose: ravens' test (kits: the fraction of objects matched).\n"
    )


def table_latex(rows: list[dict]) -> str:
    """The table of `table_markdown` as a LaTeX tabular (booktabs): one strict and one loose column
    per number of demonstrations, published rows in italics, the caption as a comment."""
    demos, lines = _lines(rows)
    special = {"\\": "\\textbackslash{}", "&": "\\&", "%": "\\%", "$": "\\$", "#": "\\#", "_": "\\_", "{": "\\{", "}": "\\}", "~": "\\textasciitilde{}", "^": "\\textasciicircum{}"}
    tex = lambda s: "".join(special.get(c, c) for c in s).replace("±", "$\\pm$")  # noqa: E731
    out = [
        "\\begin{tabular}{ll" + "rr" * len(demos) + "rrr}",
        "\\toprule",
        "Task & Model & " + " & ".join(f"\\multicolumn{{2}}{{c}}{{{n} demos}}" for n in demos) + " & Execution & Steps & Training \\\\",
        " & & " + " & ".join(["strict & loose"] * len(demos)) + " & mm / deg & & min \\\\",
        "\\midrule",
    ]
    for line in lines:
        if line.published:
            cells = [f"-- & \\textit{{{100 * c[1][0]:g}\\%}}" if c else "-- & --" for c in line.cells]
            out.append(f"{tex(line.task)} & \\textit{{{tex(line.model)}}} (published) & " + " & ".join(cells) + " & -- & -- & -- \\\\")
        else:
            cells = [f"{tex(_strict(c, line.task))} & {tex(_cell(c[1]))}" if c else "-- & --" for c in line.cells]
            mm, deg = line.execution
            out.append(f"{tex(line.task)} & {tex(line.model)} & " + " & ".join(cells) + f" & {mm:.2f} / {deg:.2f} & {line.steps} & {_minutes(line)} \\\\")
    out += ["\\bottomrule", "\\end{tabular}", "% " + _caption(rows)]
    return "\n".join(out) + "\n"


def plot_success(rows: list[dict], path: str | os.PathLike) -> Path:
    """Success against demonstrations, one panel per task: each recipe's strict (solid) and loose
    (dashed) success, mean with the seeds' sample standard deviation as bars, and the published
    anchors (loose, hollow markers). Written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos, lines = _lines(rows)
    tasks = sorted({line.task for line in lines})
    if not tasks:
        raise BenchmarkError("no benchmark rows to plot (no unit is done yet)")
    cols = min(3, len(tasks))
    fig, axes = plt.subplots((len(tasks) + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.2 * ((len(tasks) + cols - 1) // cols)), squeeze=False, sharey=True)
    colours = {name: f"C{i}" for i, name in enumerate([*recipes.RECIPES, *ANCHORS])}
    for ax, task in zip(axes.flat, tasks):
        for line in (x for x in lines if x.task == task):
            for test, style in ((0, "-"), (1, "--")):
                points = [(n, 100 * np.mean(c[test]), 100 * np.std(c[test], ddof=1) if len(c[test]) > 1 else 0.0) for n, c in zip(demos, line.cells) if c and c[test]]
                if not points:
                    continue
                x, y, e = map(np.array, zip(*points))
                if line.published:
                    ax.plot(x, y, "o" + style, color=colours[line.model], mfc="none", label=f"{line.model} (published, loose)")
                else:
                    ax.errorbar(x, y, yerr=e, fmt=("o", "s")[test] + style, color=colours[line.model], capsize=3, label=f"{line.model}, {('strict', 'loose')[test]}")
        ax.set_xscale("log")
        ax.set_xticks(demos, [str(n) for n in demos])
        ax.set_xlim(min(demos) / 1.6, max(demos) * 1.6)
        ax.set_ylim(-4, 104)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("demonstrations")
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("success (%)")
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    handles = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, h)
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.03 * ((len(handles) + 2) // 3), 1, 1))
    out = atomic_write(Path(path), lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return out
