"""Pictures: a task's first observation in the simulator (colour and height side by side, with the
oracle's grasp segments, one oracle pick and the target poses drawn on top), or one step of a recorded
episode (the observation with the recorded pick and place), which needs no simulator."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ._core import SE2, Oracle, Workspace
from .grid import to_continuous
from .sim import make_env

__all__ = ["render_episode_png", "render_png", "save_png"]

SCALE = 3  # screen pixels per heightmap pixel


def _to_px(ws: Workspace, x: float, y: float) -> tuple[float, float]:
    """World (x, y) to image (u, v): columns follow x, rows follow y; pixel centres at +0.5."""
    row, col = to_continuous(x, y, ws.bounds, ws.pixel_size)
    return col * SCALE, row * SCALE


def _height_image(height: np.ndarray) -> np.ndarray:
    """Heights as a blue-to-yellow ramp (0 to the top of the tallest thing), uint8 RGB."""
    top = max(float(height.max()), 1e-6)
    t = np.clip(height / top, 0.0, 1.0)[..., None]
    low, high = np.array([20, 30, 90], float), np.array([250, 230, 60], float)
    return (low + t * (high - low)).astype(np.uint8)


GAP = 8  # screen pixels between the colour and the height image


def _side_by_side(color: np.ndarray, height: np.ndarray):
    """Colour and height images next to each other, SCALE times enlarged: a PIL image and its drawer."""
    from PIL import Image, ImageDraw

    rows, cols = height.shape
    canvas = np.full((rows * SCALE, 2 * cols * SCALE + GAP, 3), 255, np.uint8)
    canvas[:, : cols * SCALE] = np.repeat(np.repeat(color, SCALE, 0), SCALE, 1)
    canvas[:, cols * SCALE + GAP :] = np.repeat(np.repeat(_height_image(height), SCALE, 0), SCALE, 1)
    image = Image.fromarray(canvas)
    return image, ImageDraw.Draw(image)


def render_episode_png(data, episode: int = 0, step: int = 0):
    """Step `step` of episode number `episode` (its position in the directory) of a demonstration
    directory, simulated or recorded: the observation before the step with its pick (red) and place
    (blue) drawn on it."""
    from ._core import P3Error
    from .data import Demonstrations

    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    if not 0 <= episode < len(demos):
        raise P3Error(f"{demos.root}: no episode {episode} (it has {len(demos)})")
    ep = demos[episode]
    if not 0 <= step < ep.steps:
        raise P3Error(f"{ep.path}: no step {step} (the episode has {ep.steps})")
    ws = demos.workspace
    image, draw = _side_by_side(ep.color[step], ep.height[step])
    for offset in (0, ws.shape[1] * SCALE + GAP):

        def px(x: float, y: float, offset: int = offset) -> tuple[float, float]:
            u, v = _to_px(ws, x, y)
            return (u + offset, v)

        _gripper(draw, px, SE2(*ep.pick[step]), (255, 40, 40))
        _gripper(draw, px, SE2(*ep.place[step]), (40, 160, 255))
    return image


def render_png(task: str, seed: int, render: str = "cameras"):
    """The picture as a PIL image."""
    env = make_env(task, render=render)
    obs = env.reset(seed)
    ws = env.workspace
    scene = env.scene
    cols = ws.shape[1]
    gap = GAP
    image, draw = _side_by_side(obs.color, obs.height)
    oracle = Oracle(scene, seed=seed)
    i, pick = oracle.sample_pick()
    place = oracle.sample_place(i, pick)
    for offset in (0, cols * SCALE + gap):

        def px(x: float, y: float, offset: int = offset) -> tuple[float, float]:
            u, v = _to_px(ws, x, y)
            return (u + offset, v)

        for seg in scene.grasp_segments():
            if seg.kind == "segment":
                draw.line([px(*seg.start), px(*seg.end)], fill=(0, 255, 0), width=2)
            else:
                c, r = seg.centre, seg.radius
                pts = [px(c[0] + r * math.cos(a), c[1] + r * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 90)]
                draw.line(pts, fill=(0, 255, 0), width=2)
        for _, target in scene.targets:
            _axes(draw, px, target, (255, 0, 255))
        _gripper(draw, px, pick, (255, 40, 40))
        _gripper(draw, px, place, (40, 160, 255))
    return image


def _axes(draw, px, pose: SE2, color) -> None:
    r = 0.02
    c = px(pose.x, pose.y)
    tip = px(pose.x + r * math.cos(pose.theta), pose.y + r * math.sin(pose.theta))
    draw.line([c, tip], fill=color, width=3)
    draw.ellipse([c[0] - 4, c[1] - 4, c[0] + 4, c[1] + 4], outline=color, width=2)


def _gripper(draw, px, pose: SE2, color) -> None:
    """The closing axis and the two pads of a gripper pose."""
    half = 0.03
    ax, ay = math.cos(pose.theta), math.sin(pose.theta)
    a = px(pose.x - half * ax, pose.y - half * ay)
    b = px(pose.x + half * ax, pose.y + half * ay)
    draw.line([a, b], fill=color, width=2)
    for s in (-1, 1):
        cx, cy = pose.x + s * half * ax, pose.y + s * half * ay
        p0 = px(cx - 0.01 * ay, cy + 0.01 * ax)
        p1 = px(cx + 0.01 * ay, cy - 0.01 * ax)
        draw.line([p0, p1], fill=color, width=4)


def save_png(image, out: str | os.PathLike) -> Path:
    """Writes a picture (`render_png`, `render_episode_png`) to `out` atomically; returns its path."""
    from .files import atomic_write

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: image.save(tmp, format="PNG"))
    return path
