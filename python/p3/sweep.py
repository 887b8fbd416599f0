"""The paper's experiment as data: a grid of module trainings (a TOML file), run on a local process pool
(or as Ray tasks), each module snapshot evaluated with every inference setting, one row per (snapshot,
inference setting) in an SQLite results store that pandas reads directly.

A unit of work is one module's training with its snapshots, as in the paper, where attention and
transport are trained and evaluated independently: (task, demonstrations, seed, module, variant,
training method). Demonstrations are generated once per task and shared: a unit with n demonstrations
trains on the first n episodes of the task's training set.

    p3 sweep examples/grids/tiny.toml --out runs/sweep-tiny            # resumable
    p3 sweep examples/grids/cpu.toml --dry-run                         # units and estimated compute
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import multiprocessing
import os
import sqlite3
import sys
import tempfile
import time
import tomllib
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import recipes
from ._core import P3Error
from .config import (
    ATTENTION_VARIANTS,
    MODULES,
    PLACE_ANCHORS,
    PRESETS,
    TRAINING_METHODS,
    TRANSPORT_VARIANTS,
    InferenceConfig,
    ModelConfig,
    RotationSearch,
    TrainConfig,
)

__all__ = ["Grid", "GridError", "Unit", "load_grid", "run_sweep", "read_results"]


class GridError(P3Error):
    """A grid file is missing, unreadable, or has a key with a bad value."""


# The paper's inference settings: attention discrete 18 bins or iterative 3 x 6 with s = 6, 4, 2;
# transport discrete 36 bins or iterative 3 x 12 with s = 12, 8, 4.
PAPER_INFERENCE = {
    "attention": [
        {"method": "discrete", "n": 18},
        *({"method": "iterative", "n": 6, "iterations": 3, "scale": s} for s in (6, 4, 2)),
    ],
    "transport": [
        {"method": "discrete", "n": 36},
        *({"method": "iterative", "n": 12, "iterations": 3, "scale": s} for s in (12, 8, 4)),
    ],
}
VARIANTS = {"attention": ATTENTION_VARIANTS, "transport": TRANSPORT_VARIANTS}
KEYS = {
    "preset": "a model preset name (tiny, fast, cpu, paper)",
    "tasks": "a non-empty list of task names",
    "demos": "a non-empty list of demonstration counts >= 1",
    "snapshots": "a non-empty list of step counts >= 1 (the largest is the training length)",
    "seeds": "a non-empty list of training seeds >= 0",
    "modules": "a non-empty list of 'attention', 'transport' (empty only with combined models)",
    "attention": f"a non-empty list of attention variants {ATTENTION_VARIANTS}",
    "transport": f"a non-empty list of transport variants {TRANSPORT_VARIANTS}",
    "methods": f"a non-empty list of training methods {TRAINING_METHODS}",
    "test_episodes": "an integer >= 1",
    "validation_episodes": "an integer >= 1 (held-out training-stream seeds on which p3 tables chooses the best configuration)",
    "recipe": "a recipe name (p3, paper, baseline): the settings every unit starts from",
    "batch_size": "an integer >= 1",
    "lr": "a positive number",
    "position_sigma": "a number >= 0 (pixels)",
    "ema": "a decay in [0, 1)",
    "average_check_every": "an integer >= 0",
    "place_anchor": "'crop' or 'pick' (the baseline units always take the pick anchor)",
    "augment": "true or false",
    "turn_objects": "true or false",
    "symmetric_labels": "true or false",
    "render": "'ortho' or 'cameras'",
    "precision": "'auto', 'fp32' or 'bf16'",
    "inference": "a table with lists 'attention' and 'transport' of rotation searches",
    "combined": "a list of combined models such as 'ic-cr', 'fc-qr' (both modules trained together, evaluated closed loop)",
}
COMBINED = tuple(f"{a}-{t}" for a in ATTENTION_VARIANTS for t in TRANSPORT_VARIANTS)
# Closed-loop settings of combined models, as `p3 eval` runs the recipes: the baseline's discrete bins
# (plain argmax) and the p3 recipe's iterative search without its turned view (the paper has none).
COMBINED_INFERENCE = {
    "discrete": recipes.get("baseline").inference,
    "iterative": recipes.get("p3").inference_config(turned_view=False),
}
# The TrainConfig settings a grid may set over its recipe (variant and method come from the units).
TRAIN_KEYS = ("batch_size", "lr", "position_sigma", "ema", "average_check_every", "augment", "turn_objects", "symmetric_labels")


@dataclass(frozen=True)
class Grid:
    """A sweep's hyperparameters (see `examples/grids/*.toml` for every key, documented)."""

    tasks: tuple[str, ...]
    demos: tuple[int, ...]
    snapshots: tuple[int, ...]
    preset: str = "tiny"
    seeds: tuple[int, ...] = (0,)
    modules: tuple[str, ...] = MODULES
    attention: tuple[str, ...] = ATTENTION_VARIANTS
    transport: tuple[str, ...] = TRANSPORT_VARIANTS
    methods: tuple[str, ...] = TRAINING_METHODS
    test_episodes: int = 10
    validation_episodes: int = 10
    recipe: str = "paper"
    batch_size: int | None = None  # None: the recipe's (so for every TRAIN_KEYS entry and place_anchor)
    lr: float | None = None
    position_sigma: float | None = None
    ema: float | None = None
    average_check_every: int | None = None
    place_anchor: str | None = None
    augment: bool | None = None
    turn_objects: bool | None = None
    symmetric_labels: bool | None = None
    render: str = "ortho"
    precision: str = "auto"
    inference: dict = field(default_factory=lambda: PAPER_INFERENCE)
    combined: tuple[str, ...] = ()

    def train_config(self, unit: Unit, modules: tuple[str, ...]) -> TrainConfig:
        """The unit's training: the grid's recipe, the grid's settings over it, the unit's method and seed."""
        given = {k: getattr(self, k) for k in TRAIN_KEYS if getattr(self, k) is not None}
        return recipes.get(self.recipe).train_config(
            **given, method=unit.method, steps=max(self.snapshots), snapshots=self.snapshots, seed=unit.seed, modules=modules
        )

    def units(self) -> list[Unit]:
        """Every module training of the grid, then every combined model's, in a fixed order."""
        out = []
        for task, n, seed, module, method in itertools.product(self.tasks, self.demos, self.seeds, self.modules, self.methods):
            for variant in getattr(self, module):
                out.append(Unit(task, n, seed, module, variant, method))
        for task, n, seed, method, variant in itertools.product(self.tasks, self.demos, self.seeds, self.methods, self.combined):
            out.append(Unit(task, n, seed, "combined", variant, method))
        return out


@dataclass(frozen=True)
class Unit:
    """One module's training with its snapshots."""

    task: str
    demos: int
    seed: int
    module: str
    variant: str
    method: str

    @property
    def key(self) -> str:
        return f"{self.task}-n{self.demos}-s{self.seed}-{self.module}-{self.variant}-{self.method}"

    @property
    def is_baseline(self) -> bool:
        """The paper's baseline: discrete training of the input-crop attention, the crop-rotated
        transport, or both together."""
        return self.method == "discrete" and self.variant == {"attention": "ic", "transport": "cr", "combined": "ic-cr"}[self.module]


def _fail(path: Path, key: str, expected: str, value: object) -> None:
    raise GridError(f"{path}: key {key!r}: expected {expected}, got {value!r}")


def _int_list(path: Path, key: str, value: object, low: int) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or any(isinstance(v, bool) or not isinstance(v, int) or v < low for v in value):
        _fail(path, key, KEYS[key], value)
    return tuple(value)


def _choices(path: Path, key: str, value: object, options: tuple[str, ...] | None) -> tuple[str, ...]:
    ok = isinstance(value, list) and value and all(isinstance(v, str) for v in value)
    if not ok or (options is not None and any(v not in options for v in value)) or len(set(value)) != len(value):
        _fail(path, key, KEYS[key], value)
    return tuple(value)


def _searches(path: Path, module: str, value: object) -> list[dict]:
    key = f"inference.{module}"
    if not isinstance(value, list) or not value:
        _fail(path, key, "a non-empty list of rotation searches {method, n, iterations, scale}", value)
    for i, s in enumerate(value):
        if not isinstance(s, dict) or set(s) - {"method", "n", "iterations", "scale"}:
            _fail(path, f"{key}[{i}]", "a table with keys method, n and (iterative) iterations, scale", s)
        try:
            RotationSearch(**s)
        except P3Error as e:
            raise GridError(f"{path}: key {key}[{i}]: {e}") from None
    return value


def load_grid(path: str | os.PathLike) -> Grid:
    """Reads and checks a grid file; a bad one raises a GridError naming the key and what was expected."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise GridError(f"{path}: cannot read the grid file ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise GridError(f"{path}: not valid TOML ({e})") from None
    unknown = set(raw) - set(KEYS)
    if unknown:
        raise GridError(f"{path}: unknown key(s) {sorted(unknown)}; known: {sorted(KEYS)}")
    for key in ("tasks", "demos", "snapshots"):
        if key not in raw:
            raise GridError(f"{path}: missing key {key!r} ({KEYS[key]})")
    from .sim import task_names  # the registry of the core

    kw: dict = {}
    kw["tasks"] = _choices(path, "tasks", raw["tasks"], tuple(task_names()))
    kw["demos"] = _int_list(path, "demos", raw["demos"], 1)
    kw["snapshots"] = tuple(sorted(_int_list(path, "snapshots", raw["snapshots"], 1)))
    if "seeds" in raw:
        kw["seeds"] = _int_list(path, "seeds", raw["seeds"], 0)
    if "combined" in raw and raw["combined"] == []:
        kw["combined"] = ()
    if raw.get("modules") == [] and raw.get("combined"):
        kw["modules"] = ()  # combined models only
    for key, options in (("modules", MODULES), ("attention", ATTENTION_VARIANTS), ("transport", TRANSPORT_VARIANTS), ("methods", TRAINING_METHODS), ("combined", COMBINED)):
        if key in raw and key not in kw:
            kw[key] = _choices(path, key, raw[key], options)
    for key, low in (("test_episodes", 1), ("validation_episodes", 1), ("batch_size", 1), ("average_check_every", 0)):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                _fail(path, key, KEYS[key], v)
            kw[key] = v
    for key, ok in (("lr", lambda v: v > 0), ("position_sigma", lambda v: v >= 0), ("ema", lambda v: 0 <= v < 1)):
        if key in raw:
            if isinstance(raw[key], bool) or not isinstance(raw[key], (int, float)) or not ok(raw[key]):
                _fail(path, key, KEYS[key], raw[key])
            kw[key] = float(raw[key])
    for key in ("augment", "turn_objects", "symmetric_labels"):
        if key in raw:
            if not isinstance(raw[key], bool):
                _fail(path, key, KEYS[key], raw[key])
            kw[key] = raw[key]
    for key, options in (
        ("render", ("ortho", "cameras")),
        ("precision", ("auto", "fp32", "bf16")),
        ("preset", tuple(PRESETS)),
        ("recipe", tuple(recipes.RECIPES)),
        ("place_anchor", PLACE_ANCHORS),
    ):
        if key in raw:
            if raw[key] not in options:
                _fail(path, key, KEYS[key], raw[key])
            kw[key] = raw[key]
    if "inference" in raw:
        inf = raw["inference"]
        if not isinstance(inf, dict) or set(inf) - set(MODULES):
            _fail(path, "inference", KEYS["inference"], inf)
        kw["inference"] = {m: _searches(path, m, inf.get(m, PAPER_INFERENCE[m])) for m in MODULES}
    return Grid(**kw)


def _inference(module: str, search: dict) -> tuple[str, InferenceConfig]:
    """A readable name and the InferenceConfig that applies `search` to `module` (the other module's
    search is irrelevant to a module's own evaluation)."""
    s = RotationSearch(**search)
    name = f"{s.method} {s.n}" if s.method == "discrete" else f"iterative {s.iterations}x{s.n} s={s.scale:g}"
    cfg = InferenceConfig(pick=s) if module == "attention" else InferenceConfig(place=s)
    return name, cfg


# ----------------------------------------------------------------------------------------------------
# The results store


SCHEMA = """
CREATE TABLE IF NOT EXISTS units (
    unit TEXT PRIMARY KEY, status TEXT NOT NULL, error TEXT, seconds REAL
);
CREATE TABLE IF NOT EXISTS results (
    unit TEXT NOT NULL, task TEXT, demos INTEGER, seed INTEGER, module TEXT, variant TEXT, method TEXT,
    preset TEXT, place_anchor TEXT, steps INTEGER, split TEXT NOT NULL, inference TEXT, inference_method TEXT,
    inference_n INTEGER, inference_iterations INTEGER, inference_scale REAL, inference_config TEXT,
    error_mm REAL, error_deg REAL, hit_rate REAL, success REAL, eval_steps INTEGER,
    PRIMARY KEY (unit, steps, inference, split)
);
"""
# Evaluation splits: `validation` episodes are training-stream seeds no unit trained on (where p3 tables
# chooses), `test` episodes the odd seeds it reports on.
SPLITS = ("validation", "test")


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, timeout=60)
    db.executescript(SCHEMA)
    return db


def read_results(path: str | os.PathLike):
    """The results store as a pandas DataFrame (pandas is needed for this, not for sweeps)."""
    import pandas as pd

    path = Path(path)
    if path.is_dir():
        path = path / "results.sqlite"
    if not path.is_file():
        raise P3Error(f"{path}: no results store (run p3 sweep first)")
    with sqlite3.connect(path) as db:
        frame = pd.read_sql_query("SELECT * FROM results ORDER BY unit, steps, inference", db)
    if "split" not in frame.columns:  # a store written before validation splits: every row is a test row
        frame["split"] = "test"
    return frame


# ----------------------------------------------------------------------------------------------------
# Running units


def _data_dirs(grid: Grid, out: Path, task: str) -> dict[str, Path]:
    """The task's training demonstrations and its two evaluation sets."""
    return {"train": out / "data" / f"{task}-train", "validation": out / "data" / f"{task}-validation", "test": out / "data" / f"{task}-test"}


def _model_config(grid: Grid, unit: Unit) -> tuple[ModelConfig, tuple[str, ...]]:
    """The unit's model and the modules it trains (both for a combined model). The baseline units read
    the place as the baseline recipe does (the gripper's, Transporter Networks' pick anchor); the
    others as the grid or its recipe says."""
    recipe = recipes.get(grid.recipe)
    anchor = recipes.get("baseline").model_config().place_anchor if unit.is_baseline else grid.place_anchor or recipe.model_config().place_anchor
    if unit.module == "combined":
        attention, transport = unit.variant.split("-")
        return recipe.model_config(grid.preset, attention=attention, transport=transport, place_anchor=anchor), MODULES
    return recipe.model_config(grid.preset, **{unit.module: unit.variant, "place_anchor": anchor}), (unit.module,)


def run_unit(grid_dict: dict, unit_dict: dict, out: str, threads: int = 1) -> list[dict]:
    """Trains one unit (resuming what a killed sweep left) and evaluates every snapshot with every
    inference setting; returns the result rows. Runs in a worker process or a Ray task."""
    import torch

    from .evaluation import evaluate, evaluate_module
    from .model import load_checkpoint
    from .training import train

    torch.set_num_threads(threads)
    grid = Grid(**{k: tuple(v) if isinstance(v, list) else v for k, v in grid_dict.items()})
    unit = Unit(**unit_dict)
    root = Path(out)
    data = _data_dirs(grid, root, unit.task)
    model_cfg, modules = _model_config(grid, unit)
    run_dir = root / "units" / unit.key
    train(data["train"], run_dir, model_cfg, grid.train_config(unit, modules), episodes=unit.demos, precision=grid.precision, progress=False)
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


def _record(db: sqlite3.Connection, unit: Unit, rows: list[dict], error: str | None, seconds: float) -> None:
    """A unit's rows and status in one transaction: a unit is recorded whole or not at all."""
    with db:
        if error is None:
            cols = list(rows[0]) if rows else []
            for row in rows:
                db.execute(
                    f"INSERT OR REPLACE INTO results ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                    [row[c] for c in cols],
                )
        db.execute(
            "INSERT OR REPLACE INTO units (unit, status, error, seconds) VALUES (?, ?, ?, ?)",
            (unit.key, "done" if error is None else "failed", error, seconds),
        )


def _progress(done: int, failed: int, total: int, start: float, finished_now: int, stream=sys.stderr) -> None:
    elapsed = time.perf_counter() - start
    left = total - done - failed
    eta = f", about {elapsed / finished_now * left / 60:.0f} min left" if finished_now and left else ""
    stream.write(f"\rsweep: {done}/{total} units done, {failed} failed{eta} ")
    if left == 0:
        stream.write("\n")
    stream.flush()


def prepare_data(grid: Grid, out: Path, progress: bool = True) -> None:
    """The demonstrations of every task, generated once and shared by the units."""
    from .data import generate

    for task in grid.tasks:
        dirs = _data_dirs(grid, out, task)
        generate(task, max(grid.demos), "train", dirs["train"], render=grid.render, progress=progress)
        # Validation: the training stream's next seeds, which no unit trains on (units take the first n).
        generate(task, grid.validation_episodes, "train", dirs["validation"], render=grid.render, progress=progress, seed_start=2 * max(grid.demos))
        generate(task, grid.test_episodes, "test", dirs["test"], render=grid.render, progress=progress)


def run_sweep(grid: Grid, out: str | os.PathLike, workers: int | None = None, ray_address: str | None = None, progress: bool = True, use_ray: bool = False) -> Path:
    """Runs every unit not yet done (failed ones are retried) and returns the results store's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid_file = out / "grid.json"
    grid_dict = json.loads(json.dumps(asdict(grid)))
    if grid_file.exists() and json.loads(grid_file.read_text()) != grid_dict:
        raise GridError(f"{out}: holds a sweep of another grid ({grid_file}); use another directory")
    from .files import atomic_write

    atomic_write(grid_file, lambda p: p.write_text(json.dumps(grid_dict, indent=2)))
    prepare_data(grid, out, progress)
    db_path = out / "results.sqlite"
    db = _connect(db_path)
    done_keys = {k for (k,) in db.execute("SELECT unit FROM units WHERE status = 'done'")}
    units = grid.units()
    todo = [u for u in units if u.key not in done_keys]
    done, failed, start, finished_now = len(units) - len(todo), 0, time.perf_counter(), 0
    if progress:
        _progress(done, failed, len(units), start, finished_now)
    if use_ray:
        results = _run_ray(grid_dict, todo, out, ray_address)
    else:
        results = _run_pool(grid_dict, todo, out, workers or os.cpu_count() or 1)
    for unit, (rows, error, seconds) in results:
        _record(db, unit, rows, error, seconds)
        finished_now += 1
        if error is None:
            done += 1
        else:
            failed += 1
            sys.stderr.write(f"\nunit {unit.key} failed: {error.splitlines()[0]}\n")
        if progress:
            _progress(done, failed, len(units), start, finished_now)
    db.close()
    return db_path


def _run_pool(grid_dict: dict, todo: list[Unit], out: Path, workers: int):
    """Yields (unit, result) as the units finish on a local process pool (threads split between them)."""
    if not todo:
        return
    workers = min(workers, len(todo))
    threads = max(1, (os.cpu_count() or 1) // workers)
    context = multiprocessing.get_context("spawn")  # fresh interpreters: the parent holds torch's threads
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = {pool.submit(_run_unit_safely, grid_dict, asdict(u), str(out), threads): u for u in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                yield futures[f], f.result()


def _run_ray(grid_dict: dict, todo: list[Unit], out: Path, address: str | None):
    """Yields (unit, result) as Ray tasks finish, each declaring the CPUs (or GPU) it needs."""
    try:
        import ray
    except ImportError:
        raise P3Error("--ray needs Ray: pip install 'p3[sweep]'") from None
    if not todo:
        return
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        import torch

        gpus = 1 if torch.cuda.is_available() else 0
        task = ray.remote(num_cpus=1, num_gpus=gpus)(_run_unit_safely)
        refs = {task.remote(grid_dict, asdict(u), str(out.resolve()), 1): u for u in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                yield refs[r], ray.get(r)
    finally:
        ray.shutdown()


def estimate(grid: Grid, repeats: int = 3) -> list[tuple[Unit, float]]:
    """Seconds each unit would train on this machine: a few steps of each (module, variant, method)
    timed on one generated demonstration, times the unit's steps. Evaluation is not included."""
    import torch

    from .data import Demonstrations, generate
    from .training import StepData, TrainingState, resolve_precision, train_step
    from .model import Transporter

    # The step time depends on the module, variant, method and preset, not on the task (all share the
    # workspace's image size): one task is timed for all.
    per_step: dict[tuple, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        task = grid.tasks[0]
        demos = Demonstrations(generate(task, 1, "train", Path(tmp) / task, render=grid.render, progress=False))
        device = torch.device("cpu")
        precision = resolve_precision(grid.precision, device)
        for u in grid.units():
            key = (u.module, u.variant, u.method)
            if key in per_step:
                continue
            model_cfg, modules = _model_config(grid, u)
            cfg = dataclasses.replace(grid.train_config(u, modules), steps=repeats + 2, snapshots=())
            state = TrainingState.new(Transporter.new(model_cfg), cfg)
            if precision == "bf16":
                state.model.to_channels_last()
            data = StepData(demos, model_cfg)
            for _ in range(2):  # warm-up: the first steps build the kernels
                train_step(state, data, cfg, device, precision)
            t0 = time.perf_counter()
            for _ in range(repeats):
                train_step(state, data, cfg, device, precision)
            per_step[key] = (time.perf_counter() - t0) / repeats
    steps = max(grid.snapshots)
    return [(u, per_step[(u.module, u.variant, u.method)] * steps) for u in grid.units()]
