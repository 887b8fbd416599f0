"""Batched SE(2) operations on float64 arrays of poses `(x, y, theta)` (metres, radians).

A pose array has shape `(N, 3)` or `(3,)`; where two are combined, a single pose is broadcast against
`N`. Results have shape `(N, 3)`, or `(3,)` when every input was a single `(3,)` pose. The `p3.SE2`
class is the one-pose counterpart. All of it is computed in the Rust core, in parallel for large batches.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._core import SE2, ShapeError
from ._validate import float_array, positive_int

__all__ = [
    "SE2",
    "angle_distance",
    "compose",
    "interpolate",
    "inverse",
    "inverse_transform_points",
    "relative",
    "transform_points",
    "wrap_angle",
]


def _poses(x: ArrayLike, name: str) -> tuple[NDArray[np.float64], bool]:
    if isinstance(x, SE2):
        return x.as_array()[None, :], True
    a = float_array(x, name)
    if a.shape == (3,):
        return a[None, :], True
    return float_array(a, name, (None, 3)), False


def _result(out: NDArray[np.float64], single: bool) -> NDArray[np.float64]:
    return out[0] if single else out


def compose(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """`a @ b` pose by pose: first `b`, then `a`."""
    (a2, sa), (b2, sb) = _poses(a, "a"), _poses(b, "b")
    return _result(_core.se2_compose(a2, b2), sa and sb)


def inverse(a: ArrayLike) -> NDArray[np.float64]:
    """The inverse of every pose."""
    a2, single = _poses(a, "a")
    return _result(_core.se2_inverse(a2), single)


def relative(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """`inverse(a) @ b`: each pose of `b` expressed in the frame of `a`."""
    (a2, sa), (b2, sb) = _poses(a, "a"), _poses(b, "b")
    return _result(_core.se2_relative(a2, b2), sa and sb)


def interpolate(a: ArrayLike, b: ArrayLike, t: float) -> NDArray[np.float64]:
    """Straight-line translation and shortest-arc rotation from `a` (t = 0) to `b` (t = 1)."""
    (a2, sa), (b2, sb) = _poses(a, "a"), _poses(b, "b")
    return _result(_core.se2_interpolate(a2, b2, float(t)), sa and sb)


def _pose(pose: SE2 | ArrayLike) -> SE2:
    if isinstance(pose, SE2):
        return pose
    p = float_array(pose, "pose", (3,))
    return SE2(*p)


def transform_points(pose: SE2 | ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """`(N, 2)` points from the pose's frame to the parent frame; `pose` is an `SE2` or a `(3,)` array."""
    return _core.se2_transform_points(_pose(pose), float_array(points, "points", (None, 2)), False)


def inverse_transform_points(pose: SE2 | ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """`(N, 2)` points from the parent frame into the pose's frame."""
    return _core.se2_transform_points(_pose(pose), float_array(points, "points", (None, 2)), True)


def wrap_angle(angles: ArrayLike) -> NDArray[np.float64]:
    """Angles (radians, any shape) wrapped to (-pi, pi]."""
    a = float_array(angles, "angles")
    return _core.wrap_angles(a.reshape(-1)).reshape(a.shape)


def angle_distance(a: ArrayLike, b: ArrayLike, order: int = 1) -> NDArray[np.float64]:
    """`min_j |wrap(a - b - 2*pi*j/order)|` elementwise (numpy broadcasting), in [0, pi/order].

    `order` is the rotational symmetry order: 1 for none, 2 for the 2-jaw gripper or a cuboid, 4 for a
    cube.
    """
    k = positive_int(order, "order")
    try:
        fa, fb = np.broadcast_arrays(float_array(a, "a"), float_array(b, "b"))
    except ValueError as e:
        raise ShapeError(f"a and b: shapes do not broadcast ({e})") from None
    out = _core.angle_distance(np.ascontiguousarray(fa).reshape(-1), np.ascontiguousarray(fb).reshape(-1), k)
    return out.reshape(fa.shape)
