"""The error metrics (mm and degrees), batched over predictions and computed in the Rust core.

- `attention_error(scene, picks)`: each predicted pick against every valid pick (grasp segment) of the
  scene. Among the segments within 10 mm, the one with the smallest rotation error counts (a hit);
  if none is that close, the nearest segment counts and it is a miss. Rotation uses the gripper's
  2-fold symmetry, so it never exceeds 90 degrees.
- `transport_error(scene, object_index, true_pick, places)`: each predicted place against every valid
  place pose of the true pick, over all free matching targets and the object's symmetric turns about
  its centre, by the same rule, with the rotation compared over the full turn: a place turned about
  the gripper by the object's period is not a symmetric turn (it moves an object held off its centre
  off its target). For a pick at the object's centre it never exceeds 180/k degrees (symmetry order k).
- `execution_error(scene, object_index, final_poses)`: each final object pose against the nearest free
  target of its shape: translation, symmetry-aware rotation, and whether it lies inside the slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._core import SE2, Scene, ShapeError
from ._validate import float_array

__all__ = ["HIT_RADIUS_MM", "LOOSE_DEG", "LOOSE_MM", "ErrorSummary", "attention_error", "execution_error", "loose_success", "summarize", "transport_error"]

HIT_RADIUS_MM = 10.0

Errors = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]


def _poses(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = float_array(x, name)
    if a.shape == (3,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3) of (x, y, theta), got {a.shape}")
    return a


def _pose(x: SE2 | ArrayLike, name: str) -> SE2:
    if isinstance(x, SE2):
        return x
    p = float_array(x, name, (3,))
    return SE2(*p)


def attention_error(scene: Scene, picks: ArrayLike) -> Errors:
    """`(translation_mm, rotation_deg, hit)` of `(N, 3)` predicted picks `(x, y, theta)`."""
    return _core.attention_error(scene, _poses(picks, "picks"))


def transport_error(scene: Scene, object_index: int, true_pick: SE2 | ArrayLike, places: ArrayLike) -> Errors:
    """`(translation_mm, rotation_deg, hit)` of `(N, 3)` predicted places of object `object_index`
    picked at `true_pick`, against every valid place (each free target and each symmetric turn of the
    object about its centre); the rotation is compared over the full turn with each valid place's
    own angle (a place turned about the gripper carries an object held off its centre elsewhere)."""
    return _core.transport_error(scene, int(object_index), _pose(true_pick, "true_pick"), _poses(places, "places"))


def execution_error(scene: Scene, object_index: int, final_poses: ArrayLike) -> Errors:
    """`(translation_mm, rotation_deg, inside)` of `(N, 3)` final poses of object `object_index`."""
    return _core.execution_error(scene, int(object_index), _poses(final_poses, "final_poses"))


# The success test of ravens (and of the Transporter papers that report on its tasks): an object is
# where it belongs when it lies within 1 cm of a target of its shape in the plane and within 15 degrees
# of its yaw, modulo the object's symmetry; a kit scores the fraction of its objects that do.
LOOSE_MM = 10.0
LOOSE_DEG = 15.0


def loose_success(scene: Scene, mm: float = LOOSE_MM, deg: float = LOOSE_DEG) -> float:
    """The fraction of the scene's objects within `mm` and `deg` of their nearest valid target
    (`execution_error`: targets of the object's shape, rotations modulo its symmetry), in [0, 1]; 1 or
    0 for one object. p3's own success test is physical and far stricter (flat inside the slot)."""
    if not scene.objects:
        return float("nan")
    inside = []
    for i, (_, pose) in enumerate(scene.objects):
        t, r, _ = execution_error(scene, i, [pose.as_array()])
        inside.append(bool(t[0] < mm and r[0] < deg))
    return float(np.mean(inside))


@dataclass(frozen=True)
class ErrorSummary:
    """Mean, median and 90th percentile of translation (mm) and rotation (degrees) errors."""

    count: int
    translation_mean: float
    translation_median: float
    translation_p90: float
    rotation_mean: float
    rotation_median: float
    rotation_p90: float
    hit_rate: float | None

    def row(self) -> str:
        hit = "" if self.hit_rate is None else f", hits {100 * self.hit_rate:.1f}%"
        return (
            f"translation {self.translation_mean:.2f} mm (median {self.translation_median:.2f}, p90 "
            f"{self.translation_p90:.2f}), rotation {self.rotation_mean:.2f} deg (median "
            f"{self.rotation_median:.2f}, p90 {self.rotation_p90:.2f}){hit}"
        )


def summarize(translation_mm: ArrayLike, rotation_deg: ArrayLike, hit: ArrayLike | None = None) -> ErrorSummary:
    """Summary statistics of one episode's (or one evaluation's) errors."""
    t = float_array(translation_mm, "translation_mm").reshape(-1)
    r = float_array(rotation_deg, "rotation_deg").reshape(-1)
    if len(t) == 0 or len(t) != len(r):
        raise ShapeError(f"translation_mm and rotation_deg: expected equal, non-zero lengths, got {len(t)} and {len(r)}")
    h = None if hit is None else np.asarray(hit, bool).reshape(-1)
    if h is not None and len(h) != len(t):
        raise ShapeError(f"hit: expected length {len(t)}, got {len(h)}")
    return ErrorSummary(
        count=len(t),
        translation_mean=float(t.mean()),
        translation_median=float(np.median(t)),
        translation_p90=float(np.percentile(t, 90)),
        rotation_mean=float(r.mean()),
        rotation_median=float(np.median(r)),
        rotation_p90=float(np.percentile(r, 90)),
        hit_rate=None if h is None else float(h.mean()),
    )
