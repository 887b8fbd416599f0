"""Scenes for the tests: objects on a spread-out grid at random yaws, each with a target."""

from __future__ import annotations

import numpy as np

import p3


def grid_scene(rng: np.random.Generator, names: list[str], fixtures: bool = False) -> p3.Scene:
    """Objects in a column at x = 0.33, targets in a column at x = 0.63, 0.19 m apart, random yaws."""
    ys = -0.38 + 0.19 * np.arange(len(names))
    objects = [(n, p3.SE2(0.33, float(y), float(rng.uniform(-np.pi, np.pi)))) for n, y in zip(names, ys)]
    targets = [(n, p3.SE2(0.63, float(y), float(rng.uniform(-np.pi, np.pi)))) for n, y in zip(names, ys)]
    return p3.Scene(objects=objects, targets=targets, fixtures=fixtures)


def picks_near(rng: np.random.Generator, scene: p3.Scene, n: int, spread: float = 0.03) -> np.ndarray:
    """Predicted poses scattered around the objects and targets."""
    anchors = np.array([p.as_array() for _, p in scene.objects + scene.targets])
    k = rng.integers(0, len(anchors), n)
    return np.c_[anchors[k, :2] + rng.normal(0, spread, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
