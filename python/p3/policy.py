"""A trained model as a deployable policy: `Policy.load(checkpoint)` and `policy.act(height, color)`
give the pick and place for a top-down observation, with how sure the model is of each.

    policy = p3.Policy.load("runs/cube/step-005000.pt")        # the recipe's inference, CUDA if present
    action = policy.act(height, color)                          # (320, 160) float32 m, (320, 160, 3) uint8
    robot.pick(action.pick); robot.place(action.place)          # p3.SE2 gripper poses, world frame

Observations are checked before they meet the model: their shape must be the workspace grid the model
works on (a clear `ShapeError` otherwise: a heightmap of another grid would put every pose at the wrong
place), colours uint8, heights finite.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ._core import SE2, InvalidParameterError, NonFiniteError, ShapeError, Workspace
from ._validate import float_array, uint8_array
from .config import InferenceConfig
from .inference import RepeatedPicks, infer_pick, infer_place
from .model import Transporter, load_checkpoint, prepare_observations, training_device
from .training.precision import autocast, resolve_precision

__all__ = ["Action", "Policy"]

DEFAULT_AVOID_MM = 10.0  # `Policy.act(avoid=...)`'s radius where the inference sets none: the kits' measured one


@dataclass(frozen=True)
class Action:
    """One pick-and-place: gripper poses in the world frame (metres, radians), the softmax peak of each
    module's logits (`pick_confidence` over pixels; `place_confidence` over the last round's rotations
    and pixels), and where asked the logit maps (pick (H, W); place (R, H, W) of the last round)."""

    pick: SE2
    place: SE2
    pick_confidence: float
    place_confidence: float
    pick_logits: np.ndarray | None = None
    place_logits: np.ndarray | None = None


def _peak(logits: torch.Tensor) -> float:
    return float(torch.softmax(logits.reshape(-1).float(), 0).max())


class Policy:
    """A `Transporter` with the inference it acts with, on one device, in one precision."""

    def __init__(self, model: Transporter, inference: InferenceConfig, device: str | torch.device | None = None, precision: str = "auto") -> None:
        self.device = training_device(None if device is None else str(device))
        self.precision = resolve_precision(precision, self.device)
        self.model = model.to(self.device).eval()
        if self.precision == "bf16":
            self.model.to_channels_last()
        self.inference = inference
        self._repeats = RepeatedPicks()

    @staticmethod
    def load(checkpoint: str | os.PathLike, device: str | None = None, inference: InferenceConfig | None = None, precision: str = "auto") -> Policy:
        """The policy of a checkpoint (its averaged weights where it has them). `inference`: default
        the one recorded in the checkpoint (its recipe's), else the default recipe's; `device`: CUDA
        where present; `precision`: bf16 where the device supports it natively."""
        from . import recipes

        model, ckpt = load_checkpoint(checkpoint)
        if inference is None:
            stored = ckpt.get("inference")
            inference = InferenceConfig.from_dict(stored) if stored else recipes.get(ckpt.get("recipe")).inference_config(model.cfg)
        return Policy(model, inference, device, precision)

    @property
    def workspace(self) -> Workspace:
        """The grid observations come on (`shape` rows x cols of `pixel_size`): the training data's."""
        return self.model.cfg.data_workspace

    def act(
        self, height: np.ndarray, color: np.ndarray, maps: bool = False, avoid: Sequence[SE2] = (), avoid_mm: float | None = None
    ) -> Action | list[Action]:
        """The action for one observation, `height` (H, W) float metres above the table and `color`
        (H, W, 3) uint8 on the workspace grid; for a batch, (N, H, W) and (N, H, W, 3), a list.

        `avoid`: picks (world-frame `SE2`) that moved nothing, as the robot knows from its gripper (it
        closed on nothing, or stopped on the way down); the pick's pixel centre lies more than
        `avoid_mm` from each (the sub-pixel step then moves it within its pixel), default the
        inference's `repeat_radius_mm` where set, else 10 mm; with `avoid` that radius also keeps the
        pick from the policy's own earlier picks on an unchanged observation. A camera's noise keeps
        the policy from seeing for itself that nothing moved; with a batch, each observation avoids them."""
        if not isinstance(avoid, Sequence) or not all(isinstance(p, SE2) for p in avoid):
            raise InvalidParameterError(f"avoid: expected a sequence of p3.SE2 poses, got {avoid!r}")
        if avoid_mm is None:
            avoid_mm = self.inference.repeat_radius_mm or DEFAULT_AVOID_MM
        if isinstance(avoid_mm, bool) or not isinstance(avoid_mm, (int, float)) or not math.isfinite(avoid_mm) or avoid_mm < 0:
            raise InvalidParameterError(f"avoid_mm: expected a finite distance >= 0 in mm, got {avoid_mm!r}")
        rows, cols = self.workspace.shape
        h = float_array(height, "height", dtype=np.float32)
        batched = h.ndim == 3
        if h.ndim not in (2, 3) or h.shape[-2:] != (rows, cols):
            raise ShapeError(f"height: expected shape ({rows}, {cols}) or (N, {rows}, {cols}) on the policy's workspace grid, got {h.shape}")
        c = uint8_array(color, "color", (*h.shape, 3))
        if not np.isfinite(h).all():
            raise NonFiniteError(f"height: {int((~np.isfinite(h)).sum())} values are not finite (empty cells must be 0, not NaN)")
        h, c = (h, c) if batched else (h[None], c[None])
        actions = [self._act_one(h[i : i + 1], c[i : i + 1], maps, list(avoid), float(avoid_mm)) for i in range(len(h))]
        return actions if batched else actions[0]

    def act_from_cameras(self, cameras, colors, depths, maps: bool = False, avoid: Sequence[SE2] = (), avoid_mm: float | None = None) -> Action:
        """The action for RGB-D images of calibrated cameras, fused into the workspace first
        (`p3.projection.fuse`); `avoid`, `avoid_mm` as in `act`."""
        from .projection import fuse

        height, color = fuse(cameras, colors, depths, self.workspace)
        return self.act(height, color, maps, avoid, avoid_mm)

    @torch.no_grad()
    def _act_one(self, height: np.ndarray, color: np.ndarray, maps: bool, avoid: list[SE2], avoid_mm: float) -> Action:
        x = prepare_observations(height, color, self.model.cfg.downsample).to(self.device)
        if self.precision == "bf16":
            x = x.contiguous(memory_format=torch.channels_last)
        inf = self.inference
        # With inference.repeat_radius_mm, an observation identical to the last one (nothing moved since)
        # gets a pick away from those made on it; a camera's noise makes that rare outside a simulator.
        repeated = self._repeats.before(height, color) if inf.repeat_radius_mm else []
        if avoid:  # the caller's picks that moved nothing, at the caller's radius, beside the repeats
            repeated, inf = repeated + avoid, dataclasses.replace(inf, repeat_radius_mm=avoid_mm)
        with autocast(self.precision, self.device):
            pick, pick_logits = infer_pick(self.model, x, inf, avoid=repeated)
            place, place_logits = infer_place(self.model, x, pick, inf)
        if self.inference.repeat_radius_mm:
            self._repeats.picked(pick)
        return Action(
            pick,
            place,
            _peak(pick_logits),
            _peak(place_logits),
            pick_logits.float().cpu().numpy() if maps else None,
            place_logits.float().cpu().numpy() if maps else None,
        )
