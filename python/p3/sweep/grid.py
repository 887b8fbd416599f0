"""A sweep's grid: the TOML file's keys, checked (`load_grid`), and the units of work it makes: one
module's (or a combined model's) training with its snapshots, with the settings it trains with."""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path

from .. import recipes
from .._core import InvalidParameterError, P3Error
from ..files import read_grid_file
from ..config import (
    ATTENTION_VARIANTS,
    BACKBONES,
    LR_SCHEDULES,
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
    "recipe": f"a recipe name ({', '.join(recipes.RECIPES)}): the settings every unit starts from",
    "batch_size": "an integer >= 1",
    "lr": "a positive number",
    "position_sigma": "a number >= 0 (pixels)",
    "ema": "a decay in [0, 1)",
    "average_check_every": "an integer >= 0",
    "lr_schedule": "'constant' or 'cosine'",
    "warmup_steps": "an integer >= 0",
    "place_negatives": "an integer >= 1 (exact training)",
    "near_negatives": "an integer >= 0 (exact training; at most the pick and place negatives)",
    "near_negative_deg": "degrees in (1, 90]: how far from a label the near negatives go (exact training, with near_negatives)",
    "backbone": "'resnet43' or 'c4' (C4-equivariant networks)",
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
# Closed-loop settings of combined models: the baseline's discrete bins (plain argmax) and the paper's
# iterative search (3 x 6 / 3 x 12, s = 4) with sub-pixel peaks, one view and argmax picks (the paper
# has none of the views or candidates that p3's recipes add).
COMBINED_INFERENCE = {
    "discrete": recipes.get("baseline").inference,
    "iterative": InferenceConfig.iterative(4, 4),
}
# The TrainConfig settings a grid may set over its recipe (variant and method come from the units).
TRAIN_KEYS = ("batch_size", "lr", "lr_schedule", "warmup_steps", "place_negatives", "near_negatives", "near_negative_deg", "position_sigma", "ema", "average_check_every", "augment", "turn_objects", "symmetric_labels")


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
    lr_schedule: str | None = None
    warmup_steps: int | None = None
    place_negatives: int | None = None
    near_negatives: int | None = None
    near_negative_deg: float | None = None
    place_anchor: str | None = None
    backbone: str | None = None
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
    raw = read_grid_file(path, KEYS, GridError)
    for key in ("tasks", "demos", "snapshots"):
        if key not in raw:
            raise GridError(f"{path}: missing key {key!r} ({KEYS[key]})")
    from ..sim import task_names  # the registry of the core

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
    for key, low in (("test_episodes", 1), ("validation_episodes", 1), ("batch_size", 1), ("average_check_every", 0), ("warmup_steps", 0), ("place_negatives", 1), ("near_negatives", 0)):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                _fail(path, key, KEYS[key], v)
            kw[key] = v
    for key, ok in (("lr", lambda v: v > 0), ("position_sigma", lambda v: v >= 0), ("ema", lambda v: 0 <= v < 1), ("near_negative_deg", lambda v: 1 < v <= 90)):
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
        ("lr_schedule", LR_SCHEDULES),
        ("backbone", BACKBONES),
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
    grid = Grid(**kw)
    # Settings that are each valid may not be together (more near negatives than negatives): every
    # unit's configuration is built now, so that the grid fails here and not unit by unit.
    for unit in grid.units():
        try:
            grid.train_config(unit, _model_config(grid, unit)[1])
        except InvalidParameterError as e:
            raise GridError(f"{path}: {e}") from None
    return grid


def _inference(module: str, search: dict) -> tuple[str, InferenceConfig]:
    """A readable name and the InferenceConfig that applies `search` to `module` (the other module's
    search is irrelevant to a module's own evaluation)."""
    s = RotationSearch(**search)
    name = f"{s.method} {s.n}" if s.method == "discrete" else f"iterative {s.iterations}x{s.n} s={s.scale:g}"
    cfg = InferenceConfig(pick=s) if module == "attention" else InferenceConfig(place=s)
    return name, cfg



def _model_config(grid: Grid, unit: Unit) -> tuple[ModelConfig, tuple[str, ...]]:
    """The unit's model and the modules it trains (both for a combined model). The baseline units read
    the place as the baseline recipe does (the gripper's, Transporter Networks' pick anchor); the
    others as the grid or its recipe says."""
    recipe = recipes.get(grid.recipe)
    anchor = recipes.get("baseline").model_config().place_anchor if unit.is_baseline else grid.place_anchor or recipe.model_config().place_anchor
    backbone = {} if grid.backbone is None else {"backbone": grid.backbone}
    if unit.module == "combined":
        attention, transport = unit.variant.split("-")
        return recipe.model_config(grid.preset, attention=attention, transport=transport, place_anchor=anchor, **backbone), MODULES
    return recipe.model_config(grid.preset, **{unit.module: unit.variant, "place_anchor": anchor}, **backbone), (unit.module,)

