"""Typed, validated configurations of the networks, their training and their inference.

Every config is a frozen dataclass that checks itself on construction and names the bad field and
value. `ModelConfig.preset(name)` gives:

- `paper`: the paper's resolution and width (3.125 mm pixels, 320 x 160, 65 px crops, full width);
- `cpu`: the paper's resolution at a quarter of the width, what a CPU user trains with (bf16 on CPUs
  with AMX / AVX-512 BF16; step times in BENCHMARKS.md);
- `fast`: 12.5 mm pixels, 80 x 40, 17 px crops, 1/8 width: quick runs and tests (a 40 mm cube is 3 px
  wide, too coarse to learn rotations well);
- `tiny`: 15.6 mm pixels, 64 x 32, for unit tests in seconds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from ._core import InvalidParameterError, P3Error, Workspace

__all__ = ["ATTENTION_VARIANTS", "PRESETS", "WorkspaceMismatchError", "InferenceConfig", "ModelConfig", "TRANSPORT_VARIANTS", "TrainConfig"]

ATTENTION_VARIANTS = ("ic", "fc")  # input crop / feature crop
TRANSPORT_VARIANTS = ("cr", "qr")  # crop rotated / query rotated
PLACE_ANCHORS = ("crop", "pick")
BACKBONES = ("resnet43", "c4")  # the plain ResNet43-8s, or its C4-equivariant version
TRAINING_METHODS = ("discrete", "exact")
PICK_LABELS = ("demonstrated", "grasp-set")
LR_SCHEDULES = ("constant", "cosine")
MODULES = ("attention", "transport")
INFERENCE_METHODS = ("discrete", "iterative")

# Resolution and width by name (the module docstring says what each is for); `cpu` first, the default.
PRESETS = {
    "cpu": dict(downsample=1, crop_size=65, width=0.25),
    "paper": dict(downsample=1, crop_size=65, width=1.0),
    "fast": dict(downsample=4, crop_size=17, width=0.125),
    "tiny": dict(downsample=5, crop_size=13, width=0.0625),
}

# The default grid of the demonstrations (the core's default workspace): 3.125 mm pixels, 320 x 160.
BASE_WORKSPACE = Workspace()
BASE_PIXEL_SIZE = BASE_WORKSPACE.pixel_size
DEFAULT_BOUNDS = BASE_WORKSPACE.bounds


def _bounds(value: object) -> tuple[tuple[float, float], ...]:
    """Bounds as ((x0, x1), (y0, y1), (z0, z1)) of floats, each finite and increasing, or a failure."""
    try:
        out = tuple((float(lo), float(hi)) for lo, hi in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        out = ()
    if len(out) != 3 or not all(math.isfinite(lo) and math.isfinite(hi) and lo < hi for lo, hi in out):
        _fail("bounds", "((x0, x1), (y0, y1), (z0, z1)) in metres, each finite with x0 < x1", value)
    return out


class WorkspaceMismatchError(P3Error, ValueError):
    """Observations, data or a robot on another workspace than the model's."""


def _fail(name: str, expected: str, value: object) -> None:
    raise InvalidParameterError(f"invalid {name}: expected {expected}, got {value!r}")


def _int_at_least(name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        _fail(name, f"an integer >= {low}", value)


def _choice(name: str, value: object, options: tuple[str, ...]) -> None:
    if value not in options:
        _fail(name, " or ".join(repr(o) for o in options), value)


@dataclass(frozen=True)
class ModelConfig:
    """Network architecture and resolution.

    - `downsample`: how many data pixels make one network pixel (at the default 3.125 mm workspace, 1:
      320 x 160 images, 2: 160 x 80).
    - `crop_size`: side of the crops in network pixels (odd, so that a crop is centred on a pixel).
    - `width`: multiplier of the ResNet43-8s channel counts (1.0 as in Transporter Networks).
    - `fc_channels`: channels of the attention network's output that the feature-crop variant crops.
    - `skips`: encoder-to-decoder skip connections in every ResNet43 (without them the transport does
      not learn place rotations; `False` is Transporter Networks' plain hourglass).
    - `backbone`: "resnet43", the plain ResNet43-8s of Transporter Networks, or "c4", the same
      network made of C4 group convolutions (`p3.networks.equivariant`): the attention's position
      network, the transport's key and query networks turn their outputs with a quarter turn of their
      input by construction (Equivariant Transporter Networks' idea, with the paper's exact training
      and iterative inference between the group's angles), exactly, on every image side (see
      `p3.networks.ResNet43`); same tensor widths, a quarter of the weights. Its turned views at
      inference repeat its own view, to float rounding.
    - `bounds`, `data_pixel_size`: the workspace of the observations the model works on (its training
      data's, `p3.data.Demonstrations.workspace`; stored in the checkpoint and checked where an
      observation meets the model). The extents must be whole multiples of `data_pixel_size`, and the
      grid's sides multiples of 8 network pixels.
    - `place_anchor`: what the transport's peak locates. "crop": where the centre of the query crop
      goes; the crop is cut at the pick's pixel, and the gripper's place follows from the pick's offset
      from that pixel's centre, turned with the object (exact for picks between pixel centres, whose
      offset the crop cannot show). "pick": the gripper's place itself, as in Transporter Networks (the
      pick's offset within its pixel is ignored, an error of up to half a pixel per axis).
    """

    attention: str = "ic"
    transport: str = "cr"
    downsample: int = 1
    crop_size: int = 65
    width: float = 1.0
    fc_channels: int = 4
    key_channels: int = 3
    skips: bool = True
    backbone: str = "resnet43"
    place_anchor: str = "crop"
    bounds: tuple = DEFAULT_BOUNDS
    data_pixel_size: float = BASE_PIXEL_SIZE

    def __post_init__(self) -> None:
        _choice("attention", self.attention, ATTENTION_VARIANTS)
        _choice("place_anchor", self.place_anchor, PLACE_ANCHORS)
        _choice("backbone", self.backbone, BACKBONES)
        _choice("transport", self.transport, TRANSPORT_VARIANTS)
        _int_at_least("downsample", self.downsample, 1)
        object.__setattr__(self, "bounds", _bounds(self.bounds))  # lists from JSON become tuples
        ps = self.data_pixel_size
        if isinstance(ps, bool) or not (isinstance(ps, (int, float)) and math.isfinite(ps) and ps > 0):
            _fail("data_pixel_size", "a positive size in metres", ps)
        for axis, (lo, hi) in zip("xy", self.bounds[:2]):
            cells = (hi - lo) / ps
            if abs(cells - round(cells)) > 1e-6:
                _fail("bounds", f"{axis} extents that are whole multiples of the pixel size {ps} m ({axis}: {hi - lo:.6g} m is {cells:.4f} pixels)", self.bounds)
        rows, cols = self.data_workspace.shape
        if rows % (8 * self.downsample) or cols % (8 * self.downsample):
            _fail("downsample", f"a divisor of the grid's sides {rows} x {cols} that leaves them divisible by 8", self.downsample)
        _int_at_least("crop_size", self.crop_size, 3)
        if self.crop_size % 2 == 0:
            _fail("crop_size", "an odd number of pixels (crops are centred on a pixel)", self.crop_size)
        if self.crop_size > min(self.image_shape):
            _fail("crop_size", f"at most the image's smaller side {min(self.image_shape)}", self.crop_size)
        if not (isinstance(self.width, (int, float)) and math.isfinite(self.width) and self.width > 0):
            _fail("width", "a positive multiplier", self.width)
        _int_at_least("fc_channels", self.fc_channels, 1)
        _int_at_least("key_channels", self.key_channels, 1)
        if not isinstance(self.skips, bool):
            _fail("skips", "True or False", self.skips)

    @property
    def group(self) -> int:
        """The backbone's rotation group order: 1 (plain) or 4 (C4)."""
        return 4 if self.backbone == "c4" else 1

    @property
    def pixel_size(self) -> float:
        return self.data_pixel_size * self.downsample

    @property
    def data_workspace(self) -> Workspace:
        """The grid the model's observations come on (its training data's)."""
        return Workspace(self.bounds, self.data_pixel_size)

    @property
    def workspace(self) -> Workspace:
        """The networks' grid: the data's workspace with `downsample` times larger pixels."""
        return Workspace(self.bounds, self.pixel_size)

    @property
    def image_shape(self) -> tuple[int, int]:
        rows, cols = self.data_workspace.shape
        return (rows // self.downsample, cols // self.downsample)

    def check_workspace(self, workspace: Workspace, what: str) -> None:
        """Raises a `WorkspaceMismatchError` naming `what` where `workspace` is not the model's."""
        if workspace.bounds != self.data_workspace.bounds or abs(workspace.pixel_size - self.data_pixel_size) > 1e-12:
            raise WorkspaceMismatchError(
                f"{what} is on the workspace {workspace.bounds} m with {workspace.pixel_size * 1000:g} mm pixels, the model on "
                f"{self.bounds} m with {self.data_pixel_size * 1000:g} mm pixels: observations of another grid would put every pose at the wrong place"
            )

    @staticmethod
    def preset(name: str, **overrides) -> ModelConfig:
        if name not in PRESETS:
            _fail("preset", " or ".join(repr(p) for p in PRESETS), name)
        return ModelConfig(**{**PRESETS[name], **overrides})

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class TrainConfig:
    """How a model is trained. Rotation bins and negatives default to the paper's: 18 bins over pi
    (or 17 negatives) for picking, 36 bins over 2*pi (or 35 negatives) for placing.
    `symmetric_labels`: places equivalent under the object's rotational symmetry (a cube turned by 90
    degrees about its centre) are correct answers of the transport, not negatives. Picks need nothing
    more than their angles mod pi: a grasp turned about the object's centre moves off the pick pixel.
    `modules`: which modules are trained (the paper trains and evaluates attention and transport
    independently; the others keep their initial weights).
    `position_sigma`: position labels are a Gaussian of this many pixels around the label's exact
    position, so that positions can be read between pixel centres (0: one-hot at the label's pixel, as
    in Transporter Networks).
    `ema`: decay of an exponential moving average of the weights, kept beside them and used by the
    trained model (0: none, the last iterate is the model). Batch-1 training at a large learning rate
    ends wherever its last noisy steps took it; the average is the centre of where it has been. The
    decay is warmed up as min(ema, (1 + t) / (10 + t)) at step t, so that early snapshots do not lean
    on the initial weights.
    `average_check_every`: every this many steps (0: never), compare the averaged weights with the last
    iterate on the training demonstrations and restart a module's average where it has broken
    (`p3.training.check_average`; RESULTS.md: a sudden move of the weights can break the average). On a
    fixed schedule, not at the snapshots, so that the average does not depend on where a run stopped.
    `turn_objects`: turn each sample's picked object in place by a random angle, its pick label with it
    (`p3.training.turn_objects`; not in the paper): new object-to-slot arrangements for the transport.
    `lr_schedule`: "constant" keeps `lr`; "cosine" decays it along half a cosine to 0 at `steps` (a
    run continued to more steps than it was started with jumps back up the curve). `warmup_steps`:
    the learning rate rises linearly from lr / warmup_steps over the first this many steps (0: none;
    at most a tenth of `steps`, so that a recipe's warm-up shrinks with a shortened run).
    `near_negatives`: exact training: how many of the pick's and of the place's random negatives are
    drawn near the label's rotation instead of anywhere, between 1 degree and `near_negative_deg`
    to either side, so that the rotation scores learn to tell small turns apart (not in the paper).
    With symmetric labels, whose other negatives keep 5 degrees from every positive, the place's near
    ones are drawn about a random positive, inside that margin.
    `pick_labels`: the pick's position label. "demonstrated": the demonstration's pick (as in the
    paper). "grasp-set": every valid grasp centre of the picked object (its grasp segments, sampled
    every half pixel, equal weights), from the simulator's scene (not in the paper): the attention
    learns the whole set where ten scattered demonstrated picks teach a blur over the object, whose
    peak on a T or a double L lies off every segment. On the T (one seed) it removed the turned picks
    but not the strict failures, whose picks still fall between segments (RESULTS.md). The pick's
    rotation label stays the demonstrated one. Needs demonstrations with a scene (recordings have none)."""

    method: str = "discrete"
    steps: int = 1000
    batch_size: int = 4
    lr: float = 1e-4
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    pick_bins: int = 18
    place_bins: int = 36
    pick_negatives: int = 17
    place_negatives: int = 35
    near_negatives: int = 0
    near_negative_deg: float = 10.0
    augment: bool = True
    turn_objects: bool = False
    symmetric_labels: bool = False
    position_sigma: float = 0.0
    pick_labels: str = "demonstrated"
    ema: float = 0.0
    average_check_every: int = 500
    snapshots: tuple[int, ...] = ()
    seed: int = 0
    modules: tuple[str, ...] = MODULES

    def __post_init__(self) -> None:
        _choice("method", self.method, TRAINING_METHODS)
        _choice("pick_labels", self.pick_labels, PICK_LABELS)
        if isinstance(self.modules, str) or not self.modules or any(m not in MODULES for m in self.modules) or len(set(self.modules)) != len(self.modules):
            _fail("modules", f"a non-empty selection of {MODULES}", self.modules)
        _int_at_least("steps", self.steps, 1)
        _int_at_least("batch_size", self.batch_size, 1)
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            _fail("lr", "a positive learning rate", self.lr)
        _choice("lr_schedule", self.lr_schedule, LR_SCHEDULES)
        _int_at_least("warmup_steps", self.warmup_steps, 0)
        _int_at_least("near_negatives", self.near_negatives, 0)
        if self.near_negatives > min(self.pick_negatives, self.place_negatives):
            _fail("near_negatives", f"at most the pick and place negatives ({self.pick_negatives}, {self.place_negatives})", self.near_negatives)
        if isinstance(self.near_negative_deg, bool) or not (isinstance(self.near_negative_deg, (int, float)) and 1 < self.near_negative_deg <= 90):
            _fail("near_negative_deg", "degrees in (1, 90]", self.near_negative_deg)
        if self.near_negative_deg != TrainConfig.near_negative_deg and self.near_negatives == 0:  # it would change nothing
            _fail("near_negative_deg", "the default 10 without near negatives (set near_negatives too)", self.near_negative_deg)
        for name in ("pick_bins", "place_bins", "pick_negatives", "place_negatives"):
            _int_at_least(name, getattr(self, name), 1)
        if isinstance(self.position_sigma, bool) or not (isinstance(self.position_sigma, (int, float)) and math.isfinite(self.position_sigma) and self.position_sigma >= 0):
            _fail("position_sigma", "a standard deviation >= 0 pixels", self.position_sigma)
        if isinstance(self.ema, bool) or not (isinstance(self.ema, (int, float)) and 0 <= self.ema < 1):
            _fail("ema", "a decay in [0, 1) (0: no weight average)", self.ema)
        for flag in ("augment", "turn_objects", "symmetric_labels"):
            if not isinstance(getattr(self, flag), bool):
                _fail(flag, "True or False", getattr(self, flag))
        _int_at_least("average_check_every", self.average_check_every, 0)
        for s in self.snapshots:
            _int_at_least("snapshots", s, 1)
        _int_at_least("seed", self.seed, 0)

    def lr_at(self, step: int) -> float:
        """The learning rate of the update that follows `step` finished steps."""
        rate = self.lr
        warmup = min(self.warmup_steps, self.steps // 10)  # a shortened run shortens its warm-up
        if warmup and step < warmup:
            rate *= (step + 1) / warmup
        if self.lr_schedule == "cosine":
            rate *= 0.5 * (1 + math.cos(math.pi * min(step, self.steps) / self.steps))
        return rate

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RotationSearch:
    """One module's rotation search: `discrete` tries `n` angles spread over the whole range; `iterative`
    runs `iterations` rounds of `n` angles, each round's step the last one's divided by `scale`,
    centred on the last round's best angle. `refine` (not in the paper) moves the best angle of the last
    round between the candidates, to the vertex of the parabola through its score and its two
    neighbours' (the rotation's counterpart of sub-pixel peaks; at most half a step, no extra forward
    pass)."""

    method: str = "discrete"
    n: int = 18
    iterations: int = 1
    scale: float = 1.0
    refine: bool = False

    def __post_init__(self) -> None:
        _choice("method", self.method, INFERENCE_METHODS)
        if not isinstance(self.refine, bool):
            _fail("refine", "True or False", self.refine)
        _int_at_least("n", self.n, 1)
        _int_at_least("iterations", self.iterations, 1)
        if self.method == "iterative" and not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 1):
            _fail("scale", "a step scaling factor > 1", self.scale)


@dataclass(frozen=True)
class InferenceConfig:
    """Rotation searches of picking (over pi) and placing (over 2*pi), whether positions are refined
    between pixel centres (`subpixel`; False gives the paper's plain argmax), and whether the logits
    of the scene turned by pi are added to the scene's own (`turned_view`, not in the paper: an exact
    second look at twice the cost, since a 180-degree turn of the image needs no resampling), and
    those of the scene turned by +-pi/2 (`quarter_views`, not in the paper: two more exact looks, on
    the image with its sides swapped; with `turned_view`, which they need, the four turns of the
    scene). Several views' logits are averaged. The four views' prediction turns exactly with the
    scene where each search's first round holds the quarter turn among its candidates (an even
    number of pick candidates, a multiple of 4 of place candidates, as in every recipe).
    `pick_candidates` (not in the paper): the pick pixel is chosen among that many highest pixels of
    the position logits by the joint score log sum_theta exp(position + rotation score) over 36 grasp
    angles, so that the rotation estimator can move a pick that the position's blur put between two
    grasps onto one of them; 1 (the paper's) takes the position's argmax.
    `repeat_radius_mm` (not in the paper; 10 in p3's recipes, 0, off, in the paper's): asked again for a pick on an
    observation identical to the one it last picked on (the attempt moved nothing: the jaws met the
    object on their way down, or closed on nothing), the policy keeps this far from its earlier picks
    on it, instead of repeating the attempt that failed; a deterministic policy otherwise repeats it
    until the episode's attempts run out."""

    pick: RotationSearch = field(default_factory=lambda: RotationSearch("discrete", 18))
    place: RotationSearch = field(default_factory=lambda: RotationSearch("discrete", 36))
    subpixel: bool = True
    turned_view: bool = False
    quarter_views: bool = False
    pick_candidates: int = 1
    repeat_radius_mm: float = 0.0

    def __post_init__(self) -> None:
        for flag in ("subpixel", "turned_view", "quarter_views"):
            if not isinstance(getattr(self, flag), bool):
                _fail(flag, "True or False", getattr(self, flag))
        if isinstance(self.pick_candidates, bool) or not isinstance(self.pick_candidates, int) or self.pick_candidates < 1:
            _fail("pick_candidates", "an integer >= 1 (1: the position logits' argmax)", self.pick_candidates)
        r = self.repeat_radius_mm
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r < 0:
            _fail("repeat_radius_mm", "a finite distance >= 0 in mm (0: off)", r)
        if self.quarter_views and not self.turned_view:
            _fail("quarter_views", "False without the turned view (the quarter views and the turned view are the four turns of the scene; three are no group)", True)

    @staticmethod
    def discrete(
        pick_bins: int = 18,
        place_bins: int = 36,
        subpixel: bool = True,
        turned_view: bool = False,
        subangle: bool = False,
        quarter_views: bool = False,
        pick_candidates: int = 1,
    ) -> InferenceConfig:
        return InferenceConfig(
            RotationSearch("discrete", pick_bins, refine=subangle),
            RotationSearch("discrete", place_bins, refine=subangle),
            subpixel,
            turned_view,
            quarter_views,
            pick_candidates,
        )

    @staticmethod
    def iterative(
        pick_scale: float = 4,
        place_scale: float = 4,
        iterations: int = 3,
        pick_n: int = 6,
        place_n: int = 12,
        subpixel: bool = True,
        turned_view: bool = False,
        subangle: bool = False,
        quarter_views: bool = False,
        pick_candidates: int = 1,
    ) -> InferenceConfig:
        """The paper's settings: picking 3 x 6 with s in {6, 4, 2}; placing 3 x 12 with s in {12, 8, 4}.
        `subangle` refines both searches' last angle (`RotationSearch.refine`)."""
        return InferenceConfig(
            RotationSearch("iterative", pick_n, iterations, pick_scale, subangle),
            RotationSearch("iterative", place_n, iterations, place_scale, subangle),
            subpixel,
            turned_view,
            quarter_views,
            pick_candidates,
        )

    @staticmethod
    def from_dict(d: dict) -> InferenceConfig:
        """The inverse of `to_dict`."""
        return InferenceConfig(
            RotationSearch(**d["pick"]),
            RotationSearch(**d["place"]),
            d.get("subpixel", True),
            d.get("turned_view", False),
            d.get("quarter_views", False),
            d.get("pick_candidates", 1),
            d.get("repeat_radius_mm", 0.0),
        )

    def to_dict(self) -> dict:
        return asdict(self)
