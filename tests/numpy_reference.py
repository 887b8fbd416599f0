"""Plain vectorised numpy implementations of p3's geometry, written from the definitions in DESIGN.md.

They are the references the Rust core is checked against (tests) and compared with (benchmarks). The
arithmetic is written in the same order as the core's, so that results agree to the bit, not just
within a tolerance: a one-ulp difference could move a point across a cell boundary.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    r = np.mod(a, 2 * np.pi)
    return np.where((a > -np.pi) & (a <= np.pi), a, np.where(r > np.pi, r - 2 * np.pi, r))


def se2_compose(a, b):
    a, b = np.broadcast_arrays(np.atleast_2d(a), np.atleast_2d(b))
    s, c = np.sin(a[:, 2]), np.cos(a[:, 2])
    x = a[:, 0] + c * b[:, 0] - s * b[:, 1]
    y = a[:, 1] + s * b[:, 0] + c * b[:, 1]
    return np.stack([x, y, wrap_angle(a[:, 2] + b[:, 2])], axis=1)


def se2_transform_points(pose, points):
    s, c = np.sin(pose[2]), np.cos(pose[2])
    return np.stack([pose[0] + c * points[:, 0] - s * points[:, 1], pose[1] + s * points[:, 0] + c * points[:, 1]], 1)


def depth_to_points(depth, intrinsics):
    """(H, W) depth -> (H, W, 3) camera-frame points; NaN where depth is 0, negative, NaN or inf."""
    k = np.asarray(intrinsics, dtype=np.float64)
    d = np.asarray(depth).astype(np.float64)
    v, u = np.mgrid[0 : d.shape[0], 0 : d.shape[1]].astype(np.float64)
    yn = (v - k[1, 2]) / k[1, 1]
    xn = (u - k[0, 2] - k[0, 1] * yn) / k[0, 0]
    points = np.stack([xn * d, yn * d, d], axis=-1)
    points[~(np.isfinite(d) & (d > 0))] = np.nan
    return points


def transform_points3(pose, points):
    t = pose
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return np.stack(
        [
            t[0, 0] * x + t[0, 1] * y + t[0, 2] * z + t[0, 3],
            t[1, 0] * x + t[1, 1] * y + t[1, 2] * z + t[1, 3],
            t[2, 0] * x + t[2, 1] * y + t[2, 2] * z + t[2, 3],
        ],
        axis=-1,
    )


def heightmap(points, colors, bounds, pixel_size, shape):
    """Highest point per cell (ties: the later point), height above z_min, empty cells 0."""
    (x0, x1), (y0, y1), (z0, z1) = bounds
    rows, cols = shape
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    with np.errstate(invalid="ignore"):
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1) & (z >= z0) & (z < z1)
    idx = np.flatnonzero(inside)
    col = np.floor((x[idx] - x0) / pixel_size).astype(np.int64)
    row = np.floor((y[idx] - y0) / pixel_size).astype(np.int64)
    keep = (row < rows) & (col < cols)
    idx, cell = idx[keep], (row * cols + col)[keep]
    order = np.lexsort((idx, z[idx]))  # ascending height, then ascending point index
    cell_sorted = cell[order][::-1]
    _, first = np.unique(cell_sorted, return_index=True)  # first in reversed order = best point
    best = idx[order][::-1][first]
    best_cell = cell_sorted[first]
    height = np.zeros(rows * cols, np.float32)
    color = np.zeros((rows * cols, 3), np.uint8)
    height[best_cell] = (z[best] - z0).astype(np.float32)
    color[best_cell] = colors[best]
    return height.reshape(rows, cols), color.reshape(rows, cols, 3)


def fuse(cameras, colors, depths, bounds, pixel_size, shape):
    """Every camera's points in the world frame, in camera order, through one heightmap."""
    pts = [transform_points3(cam.pose, depth_to_points(d, cam.intrinsics)).reshape(-1, 3) for cam, d in zip(cameras, depths)]
    cols = [np.asarray(c).reshape(-1, 3) for c in colors]
    return heightmap(np.concatenate(pts), np.concatenate(cols), bounds, pixel_size, shape)
