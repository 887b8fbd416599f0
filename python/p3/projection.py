"""RGB-D camera data to the networks' input: back-projection, heightmaps, multi-camera fusion.

Conventions (see `p3.Workspace` and the Rust `projection` module): image pixel `(v, u)` is row `v`,
column `u`; the camera frame is optical (z forward, x right, y down); a camera's pose maps camera-frame
points to the world. Depth is in metres; 0, negative, NaN or inf marks an invalid pixel. A heightmap cell
holds the height above `z_min` of the highest point in it (empty cells 0) and the colour of that point.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._core import Camera, DTypeError, ShapeError, Workspace
from ._validate import float_array, uint8_array

__all__ = ["depth_to_points", "fuse", "heightmap"]


def _depth(x: object, name: str, dtype: type) -> np.ndarray:
    a = np.asarray(x)
    if not np.issubdtype(a.dtype, np.floating):
        raise DTypeError(
            f"{name}: expected a floating-point depth image in metres, got dtype {a.dtype} "
            "(integer depth from a sensor is usually in millimetres: convert it first)"
        )
    return float_array(a, name, (None, None), dtype=dtype)


def depth_to_points(depth: ArrayLike, intrinsics: ArrayLike) -> NDArray[np.float64]:
    """`(H, W)` depth (metres) to `(H, W, 3)` float64 camera-frame points, NaN where depth is invalid."""
    return _core.depth_to_points(_depth(depth, "depth", np.float64), float_array(intrinsics, "intrinsics", (3, 3)))


def heightmap(
    points: ArrayLike, colors: ArrayLike, workspace: Workspace | None = None
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """World points `(N, 3)` and uint8 colours `(N, 3)` to `(height (rows, cols) float32, color (rows,
    cols, 3) uint8)`. Points outside the half-open workspace bounds, and NaN points, are dropped."""
    ws = workspace if workspace is not None else Workspace()
    p = float_array(points, "points", (None, 3))
    c = uint8_array(colors, "colors", (None, 3))
    if len(c) != len(p):
        raise ShapeError(f"colors: expected shape ({len(p)}, 3) like the points, got {c.shape}")
    return _core.heightmap(p, c, ws)


def fuse(
    cameras: Sequence[Camera],
    colors: Sequence[ArrayLike],
    depths: Sequence[ArrayLike],
    workspace: Workspace | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Several cameras' `(H, W, 3)` uint8 colour and `(H, W)` depth images (metres) to one
    `(height, color)`: the highest point over all cameras wins a cell."""
    ws = workspace if workspace is not None else Workspace()
    cams = list(cameras)
    for i, cam in enumerate(cams):
        if not isinstance(cam, Camera):
            raise TypeError(f"cameras[{i}]: expected a p3.Camera, got {type(cam).__name__}")
    col = [uint8_array(c, f"colors[{i}]", (None, None, 3)) for i, c in enumerate(colors)]
    dep = [_depth(d, f"depths[{i}]", np.float32) for i, d in enumerate(depths)]
    return _core.fuse(cams, col, dep, ws)
