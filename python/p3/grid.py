"""Continuous coordinates on a workspace's pixel grid, and planar rotations: one definition for plain
numbers, numpy arrays and torch tensors alike (labels, augmentation, inference and pictures use it).

Pixel (row, col) spans [row, row + 1) x [col, col + 1) in continuous coordinates, so its centre is at
(row + 0.5, col + 0.5); rows follow world y and columns world x (DESIGN.md, Conventions). The floor of
`to_continuous` is the core's `Workspace.world_to_pixel`, and `from_continuous` at a centre is its
`pixel_to_world` (tests pin both).
"""

from __future__ import annotations

import numpy as np

__all__ = ["from_continuous", "off_workspace", "rotate", "to_continuous"]


def to_continuous(x, y, bounds, pixel_size: float):
    """World (x, y) in metres to continuous (row, col) on the grid of `bounds` and `pixel_size`."""
    (x0, _), (y0, _), _ = bounds
    return (y - y0) / pixel_size, (x - x0) / pixel_size


def from_continuous(row, col, bounds, pixel_size: float):
    """Continuous (row, col) to world (x, y) in metres; integer values are pixel corners."""
    (x0, _), (y0, _), _ = bounds
    return x0 + col * pixel_size, y0 + row * pixel_size


def off_workspace(x: float, y: float, workspace) -> str | None:
    """None where world (x, y) lies on `workspace` (a `p3.Workspace`): inside its bounds, x0 <= x < x1
    and y0 <= y < y1, and on one of its pixels (a point within float rounding of a far edge can fall
    one pixel past the grid); else the problem in words, for the caller's own error."""
    (x0, x1), (y0, y1) = workspace.bounds[0], workspace.bounds[1]
    row, col = to_continuous(x, y, workspace.bounds, workspace.pixel_size)
    rows, cols = workspace.shape
    if x0 <= x < x1 and y0 <= y < y1 and 0 <= row < rows and 0 <= col < cols:
        return None
    return f"({x:.4f}, {y:.4f}) m lies outside the workspace x in [{x0}, {x1}), y in [{y0}, {y1})"


def rotate(dx, dy, angle):
    """The vector (dx, dy) turned counter-clockwise by `angle` radians (x along columns and y along
    rows turn the same way, since both frames keep x before y)."""
    c, s = (angle.cos(), angle.sin()) if hasattr(angle, "cos") else (np.cos(angle), np.sin(angle))
    return c * dx - s * dy, s * dx + c * dy
