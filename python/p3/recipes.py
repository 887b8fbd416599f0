"""Named sets of every model, training and inference setting: what `p3 train`, `p3 eval`, `p3 teach`,
the quickstart, the sweeps and the results scripts start from. Defined here once.

- `p3` (the default): what measured best. The paper's method (ic-qr, exact training, iterative
  inference) with p3's additions: lr 1e-3 at batch 1, soft position labels (sigma 0.5 px), a moving
  average of the weights (0.999), the crop anchor, sub-pixel peaks, and `p3-fast`'s inference (below:
  the four turns of the scene, the pick among 49 candidates, the place in 2 x 36 angles). The cube from
  10 demonstrations after 5000 steps: 70 +- 22% plain and 87 +- 3% with the turned view alone (mean
  and sample standard deviation over three training seeds, 20 test episodes; RESULTS.md). With
  `p3-fast`'s inference a 5000-step model (seed 0) went from 85% to 95% on 40 validation episodes
  and from 87% to 90% on 60 test episodes, against the turned view alone (RESULTS.md, "The default
  recipe at today's inference"); an action costs about 2.4 s on one CPU thread instead of 1.
- `p3-fast`: the `p3` recipe trained for 1000 steps with a cosine learning rate (warmed up over 100
  steps), 11 random place negatives instead of 35 (1.47x cheaper steps) and symmetric labels: what the
  quickstart trains. On the cube from 10 demonstrations about what the `p3` recipe has at 1000 steps,
  short of its 5000 (RESULTS.md, "Fewer steps"). Its inference adds the quarter views to the turned
  view (the four turns of the scene): on the validation episodes of 17 models of it and its near-negative
  variant (cube from 10 and from 1 demonstration, L) 4.4 points above the turned view on average (9
  higher, 5 level, 3 lower), the execution's position error lower in every group; it doubles the turned
  view's inference again. Checked on 60 fresh test episodes (seeds never used for a choice) of each
  of the seven insertion tasks' benchmark models: +9.0 points over the turned view pooled (79 episodes
  won, 41 lost, sign test p = 0.001), higher on five tasks, level on the cube, 5 lower on the double L
  (RESULTS.md, "The four turns of the scene on fresh episodes"). Its pick is chosen among the 49
  highest pixels of the position logits by position and rotation scores together
  (`InferenceConfig.pick_candidates`): chosen on validation episodes of the T, the double L, the L and
  the cube, then on 60 fresh test episodes of each insertion task's model (RESULTS.md, "The pick among
  candidates"), where it lifted the T and the double L most, whose position logits blur between short
  grasp segments. Its place's rotation search is 2 rounds of 36 angles (scale 6), not the paper's 3 of
  12: the first round 10 degrees apart instead of 30, twice the place's rotations. On the T's validation
  episodes it lifted ravens' loose success from 78% to 98% (the places turned by about 120 degrees
  went from 8 of 40 to 1), the strict one 42% to 45%; the L's level. Checked on 60 test episodes:
  the T 78% -> 97% loose and 55% -> 60% strict, the double L, the L and the cube within 2 points
  (RESULTS.md, "The place's first round"). It doubles the place's inference (2.0x).
- `c4-fast`: `p3-fast` on the C4 network (`backbone="c4"`: a quarter turn of the scene turns its
  logits exactly), from one view, since its turned views repeat its own. Meant for one or a few
  demonstrations of objects without a symmetry: from one demonstration it places the L the right way
  round in every seed (ravens' loose test 94 +- 8% over three seeds, `p3-fast` 78 +- 21%), not more
  precisely (strict 16 +- 6% against 32 +- 25%); on the benchmark's episodes the T 37% / 96% and the
  L 27% / 86% (strict / loose, one seed) against `p3-fast`'s 12% / 39% and 13% / 61%, the double L
  77% against 66%. Level with `p3-fast` on the cube (from 1 and from 10 demonstrations) and the long
  cuboid; behind it on the symmetric cuboid and cross from one (63% and 78% against 90% and 99%),
  where a turn is no error and the plain network's four views are four different looks, and on the
  L from 10 (47 +- 23% against 67 +- 12%; RESULTS.md, "The C4 backbone, exact").
- `paper`: the paper's method as published: ic-qr, exact training, iterative inference (3 x 6 for
  picking, 3 x 12 for placing, step scaling 4), Transporter Networks' Adam at lr 1e-4 and batch 1,
  one-hot labels, no average, plain argmax, the place read as the gripper's.
- `baseline`: the paper's baseline, Transporter Networks as the paper compares against: ic-cr,
  discrete training (18 / 36 bins) and inference, lr 1e-4, batch 1, one-hot labels, plain argmax, the
  paper's pick anchor.

Explicit settings override single entries: `get("p3").train_config(steps=1000)`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from ._core import InvalidParameterError, Workspace
from .config import PRESETS, InferenceConfig, ModelConfig, RotationSearch, TrainConfig

__all__ = ["DEFAULT", "MEASURED_INFERENCE", "RECIPES", "Recipe", "get", "one_view_for_c4"]


@dataclass(frozen=True)
class Recipe:
    """A preset, the `ModelConfig` and `TrainConfig` fields set over their dataclass defaults, and the
    inference the trained model is meant to be used with."""

    name: str
    summary: str
    preset: str
    model: Mapping = field(default_factory=dict)
    train: Mapping = field(default_factory=dict)
    inference: InferenceConfig = field(default_factory=InferenceConfig)

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise InvalidParameterError(f"recipe {self.name!r}: unknown preset {self.preset!r}")
        for what, cls, settings in (("model", ModelConfig, self.model), ("train", TrainConfig, self.train)):
            unknown = set(settings) - {f.name for f in dataclasses.fields(cls)}
            if unknown:
                raise InvalidParameterError(f"recipe {self.name!r}: unknown {what} settings {sorted(unknown)}")
        object.__setattr__(self, "model", MappingProxyType(dict(self.model)))
        object.__setattr__(self, "train", MappingProxyType(dict(self.train)))

    def model_config(self, preset: str | None = None, workspace: Workspace | None = None, **overrides) -> ModelConfig:
        """The recipe's architecture at `preset` (default: the recipe's) on `workspace` (the training
        data's; default: the default workspace), single fields overridden."""
        grid = {} if workspace is None else {"bounds": workspace.bounds, "data_pixel_size": workspace.pixel_size}
        return ModelConfig.preset(preset or self.preset, **{**self.model, **grid, **overrides})

    def train_config(self, **overrides) -> TrainConfig:
        return TrainConfig(**{**self.train, **overrides})

    def inference_config(self, model: ModelConfig | None = None, **overrides) -> InferenceConfig:
        """The recipe's inference, single fields overridden; for a C4 `model`, from one view unless
        `turned_view` or `quarter_views` is given (`one_view_for_c4`)."""
        views_given = {"turned_view", "quarter_views"} & overrides.keys()
        inference = self.inference if model is None or views_given else one_view_for_c4(self.inference, model)
        return dataclasses.replace(inference, **overrides)

    def settings(self) -> dict:
        """Every resolved setting, flat: the preset, the model's and the training's fields, and the
        inference as a dict."""
        return {"preset": self.preset, **self.model_config().to_dict(), **self.train_config().to_dict(), "inference": self.inference.to_dict()}


def one_view_for_c4(inference: InferenceConfig, model: ModelConfig) -> InferenceConfig:
    """`inference` without the turned and quarter views for a C4 model (`backbone="c4"`), whose turned
    views repeat its own view to float rounding (RESULTS.md, "The C4 backbone, exact"): a quarter of
    the inference of the four turns for the same actions. Other models' inference unchanged."""
    if model.backbone != "c4" or not (inference.turned_view or inference.quarter_views):
        return inference
    return dataclasses.replace(inference, turned_view=False, quarter_views=False)


def _recipes(*recipes: Recipe) -> Mapping[str, Recipe]:
    return MappingProxyType({r.name: r for r in recipes})


# The inference of the `p3` and `p3-fast` recipes. The place's search: 2 rounds of 36 angles (10 degrees
# apart over the turn, then 1.67 over +-30), not 3 of 12: a first round 30 degrees apart turned a fifth
# of the T's places by about 120 degrees (RESULTS.md, "The place's first round"). No pick repeated
# within 10 mm on an unchanged scene: the held-out kits 47% -> 71% loose on validation, 39% -> 78% on
# the benchmark's 100 test episodes; the insertions never meet an unchanged scene (RESULTS.md, "The kits
# object by object").
MEASURED_INFERENCE = dataclasses.replace(
    InferenceConfig.iterative(4, 4, turned_view=True, quarter_views=True, pick_candidates=49),
    place=RotationSearch("iterative", 36, iterations=2, scale=6),
    repeat_radius_mm=10.0,
)

# The training of `p3-fast` and `c4-fast`. Symmetric labels: a cube from one demonstration 41 +- 20%
# against 12-18% without (RESULTS.md, "Fewer steps"); objects without symmetry train as before.
FAST_TRAINING = MappingProxyType(dict(
    method="exact", steps=1000, batch_size=1, lr=1e-3, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True,
    position_sigma=0.5, ema=0.999,
))

RECIPES: Mapping[str, Recipe] = _recipes(
    Recipe(
        "p3",
        "what measured best: ic-qr, exact, lr 1e-3, batch 1, soft labels, weight average, 5000 steps, the four turns of the scene, the pick among 49 candidates, a place search of 2 x 36 angles",
        preset="cpu",
        model=dict(attention="ic", transport="qr", place_anchor="crop"),
        train=dict(method="exact", steps=5000, batch_size=1, lr=1e-3, position_sigma=0.5, ema=0.999),
        inference=MEASURED_INFERENCE,
    ),
    Recipe(
        "p3-fast",
        "the p3 recipe in a fifth of the steps: 1000, cosine learning rate, 11 place negatives, symmetric labels, the four turns of the scene, the pick among 49 candidates, a place search of 2 x 36 angles",
        preset="cpu",
        model=dict(attention="ic", transport="qr", place_anchor="crop"),
        train=FAST_TRAINING,
        inference=MEASURED_INFERENCE,
    ),
    Recipe(
        "c4-fast",
        "p3-fast on the C4 network, from one view: for one or a few demonstrations of objects without a symmetry",
        preset="cpu",
        model=dict(attention="ic", transport="qr", place_anchor="crop", backbone="c4"),
        train=FAST_TRAINING,
        inference=one_view_for_c4(MEASURED_INFERENCE, ModelConfig(backbone="c4")),
    ),
    Recipe(
        "paper",
        "the paper's method as published: ic-qr, exact training, iterative inference, lr 1e-4",
        preset="cpu",
        model=dict(attention="ic", transport="qr", place_anchor="pick"),
        train=dict(method="exact", steps=5000, batch_size=1, lr=1e-4, position_sigma=0.0, ema=0.0),
        inference=InferenceConfig.iterative(4, 4, subpixel=False),
    ),
    Recipe(
        "baseline",
        "the paper's baseline: ic-cr, discrete training and inference, lr 1e-4, the pick anchor",
        preset="cpu",
        model=dict(attention="ic", transport="cr", place_anchor="pick"),
        train=dict(method="discrete", steps=5000, batch_size=1, lr=1e-4, position_sigma=0.0, ema=0.0),
        inference=InferenceConfig.discrete(subpixel=False),
    ),
)
DEFAULT = "p3"


def get(name: str | None = None) -> Recipe:
    """The recipe called `name` (None: the default, `p3`)."""
    name = DEFAULT if name is None else name
    if name not in RECIPES:
        raise InvalidParameterError(f"unknown recipe {name!r}: expected one of {', '.join(map(repr, RECIPES))}")
    return RECIPES[name]
