"""Inference: the pick (position, then rotation) and the place (position and rotation together) of a
trained model, with discrete rotation bins or the iterative search of the paper, and the argmax of the
position logits refined between pixel centres (and, with `RotationSearch.refine`, the best angle
between the last round's candidates). Inference does not need the training method that made
the weights; every tensor it builds follows the model's device."""

from __future__ import annotations

import math

import torch

from ._core import SE2
from .config import InferenceConfig, RotationSearch
from .grid import from_continuous, rotate
from .model import Transporter
from .networks import pixels_of
from .networks.transport import correlate

__all__ = ["candidate_angles", "predict", "predict_pick", "predict_place", "refine_angle", "refine_peak"]


def _round_step(search: RotationSearch, span: float, iteration: int) -> float:
    """The spacing of a round's candidates: the first round's `span / n`, divided by `scale` each round."""
    return span / search.n / search.scale**iteration


def candidate_angles(search: RotationSearch, span: float, iteration: int, best: float) -> list[float]:
    """Angles of one round: the first spans `[0, span)` in `n` steps; each next one has the step divided
    by `scale` and is centred on the last round's best angle."""
    n, step = search.n, _round_step(search, span, iteration)
    if iteration == 0:
        return [k * step for k in range(n)]
    return [best + (k - (n - 1) / 2) * step for k in range(n)]


def _rounds(search: RotationSearch) -> int:
    return search.iterations if search.method == "iterative" else 1


def _vertex(a: float, b: float, c: float) -> float:
    """The offset in [-0.5, 0.5] (in sample steps) of the vertex of the parabola through three equally
    spaced samples whose middle one `b` is the largest; 0 where it is flat or a neighbour is not finite."""
    curvature = a - 2 * b + c
    if not (math.isfinite(a) and math.isfinite(c)) or curvature >= 0:
        return 0.0
    return min(max(0.5 * (a - c) / curvature, -0.5), 0.5)


def refine_angle(scores: torch.Tensor, k: int, step: float, cyclic: bool) -> float:
    """The offset (radians, at most half a `step`) of the best angle from candidate `k` of a round of
    equally spaced candidates `step` apart with `scores` (n,): the parabola's vertex through k and its
    neighbours. `cyclic` rounds (the first, which spans the whole range) wrap around; the others have
    no neighbour beyond their ends, where the offset is 0."""
    n = scores.shape[0]
    if n < 3 or (not cyclic and not 0 < k < n - 1):
        return 0.0
    return step * _vertex(float(scores[(k - 1) % n]), float(scores[k]), float(scores[(k + 1) % n]))


def refine_peak(logits: torch.Tensor, row: int, col: int) -> tuple[float, float]:
    """Sub-pixel offsets (d_row, d_col), each in [-0.5, 0.5], of the maximum of a logit map (H, W) near
    its argmax pixel (row, col): a parabola through the peak and its two neighbours along each axis
    (exact for logits that are quadratic near the peak, i.e. a Gaussian probability). At the border or
    on a flat or non-finite neighbourhood the offset is 0."""
    h, w = logits.shape
    d_row = _vertex(float(logits[row - 1, col]), float(logits[row, col]), float(logits[row + 1, col])) if 0 < row < h - 1 else 0.0
    d_col = _vertex(float(logits[row, col - 1]), float(logits[row, col]), float(logits[row, col + 1])) if 0 < col < w - 1 else 0.0
    return d_row, d_col


def _world(model: Transporter, row: float, col: float) -> tuple[float, float]:
    """World (x, y) of a fractional network pixel (row, col); integer values are pixel corners."""
    return from_continuous(row, col, model.workspace.bounds, model.workspace.pixel_size)


def _position(model: Transporter, logits: torch.Tensor, row: int, col: int, subpixel: bool) -> tuple[float, float]:
    d_row, d_col = refine_peak(logits, row, col) if subpixel else (0.0, 0.0)
    return _world(model, row + 0.5 + d_row, col + 0.5 + d_col)


def _turned(obs: torch.Tensor) -> torch.Tensor:
    """The scene turned by pi about the workspace centre: both image axes reversed, exactly (pixel
    (r, c) goes to (H - 1 - r, W - 1 - c)). A map of the turned scene is turned back the same way."""
    return torch.flip(obs, dims=(-2, -1))


def _turned_pixels(px: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    h, w = shape
    return torch.stack([h - 1 - px[:, 0], w - 1 - px[:, 1]], dim=1)


@torch.no_grad()
def predict_pick(
    model: Transporter, obs: torch.Tensor, search: RotationSearch, subpixel: bool = True, turned_view: bool = False
) -> tuple[SE2, torch.Tensor]:
    """The pick of one observation (1, 4, H, W): its gripper pose and the position logits (H, W).
    `subpixel=False` keeps the plain argmax (the pixel centre). `turned_view`: the logits are the sum of
    those of the scene and of the scene turned by pi (turned back), positions and rotations alike; a
    grasp is the same turned by pi, so the rotation candidates need no change."""
    logits, maps = model.attention.features(obs)
    logits = logits.float()
    if turned_view:
        turned_logits, turned_maps = model.attention.features(_turned(obs))
        logits = logits + _turned(turned_logits.float())
    h, w = logits.shape[-2:]
    flat = int(torch.argmax(logits.reshape(-1)))
    row, col = flat // w, flat % w
    px = torch.tensor([[row, col]], device=obs.device)
    best = 0.0
    for i in range(_rounds(search)):
        angles = torch.tensor([candidate_angles(search, math.pi, i, best)], dtype=torch.float32, device=obs.device)
        scores = model.attention.rotation_logits(maps, px, angles)[0]
        if turned_view:
            scores = scores + model.attention.rotation_logits(turned_maps, _turned_pixels(px, (h, w)), angles)[0]
        k = int(torch.argmax(scores))
        best = float(angles[0, k])
    if search.refine:
        best += refine_angle(scores, k, _round_step(search, math.pi, i), cyclic=i == 0)
    x, y = _position(model, logits[0], row, col, subpixel)
    return SE2(x, y, math.remainder(best, math.pi)), logits[0]


@torch.no_grad()
def predict_place(
    model: Transporter, obs: torch.Tensor, pick: SE2, search: RotationSearch, subpixel: bool = True, turned_view: bool = False
) -> tuple[SE2, torch.Tensor]:
    """The place of one observation (1, 4, H, W) for the gripper at `pick`: its pose and the last
    round's logits (R, H, W). Every round re-estimates position and rotation together; the position is
    refined on the logits of the best rotation. `turned_view`: the logits are the sum of those of the
    scene and of the scene turned by pi with the pick turned alike (turned back); the rotation from
    pick to place is the same in both. With `place_anchor` "crop" the logits locate the crop's centre
    (the centre of the pick's pixel), and the place is moved by the pick's offset from it, turned."""
    ws = model.workspace
    pose = torch.from_numpy(pick.as_array()[None, :])
    pick_px = pixels_of(pose, ws.bounds, ws.pixel_size, model.cfg.image_shape).to(obs.device)
    keys, base = model.transport.encode(obs, pick_px)
    if turned_view:
        turned_px = _turned_pixels(pick_px, model.cfg.image_shape)
        turned_keys, turned_base = model.transport.encode(_turned(obs), turned_px)
    best, row, col, logits = 0.0, 0, 0, None
    for i in range(_rounds(search)):
        rotations = torch.tensor([candidate_angles(search, 2 * math.pi, i, best)], dtype=torch.float32, device=obs.device)
        logits = correlate(keys, model.transport.queries(base, pick_px, rotations))[0]  # (R, H, W)
        if turned_view:
            logits = logits + _turned(correlate(turned_keys, model.transport.queries(turned_base, turned_px, rotations))[0])
        r, h, w = logits.shape
        flat = int(torch.argmax(logits.reshape(-1)))
        k = flat // (h * w)
        best = float(rotations[0, k])
        row, col = (flat % (h * w)) // w, flat % w
    if search.refine:  # the rotation's scores at the best position
        best += refine_angle(logits[:, row, col].float(), k, _round_step(search, 2 * math.pi, i), cyclic=i == 0)
    x, y = _position(model, logits[k], row, col, subpixel)
    if model.cfg.place_anchor == "crop":
        # (x, y) is where the crop's centre goes; the gripper is the pick's offset from it, turned.
        cx, cy = _world(model, float(pick_px[0, 0]) + 0.5, float(pick_px[0, 1]) + 0.5)
        dx, dy = rotate(pick.x - cx, pick.y - cy, best)
        x, y = x + float(dx), y + float(dy)
    return SE2(x, y, pick.theta + best), logits


def predict(model: Transporter, obs: torch.Tensor, cfg: InferenceConfig) -> tuple[SE2, SE2]:
    """Pick and place of one observation (1, 4, H, W)."""
    pick, _ = predict_pick(model, obs, cfg.pick, cfg.subpixel, cfg.turned_view)
    place, _ = predict_place(model, obs, pick, cfg.place, cfg.subpixel, cfg.turned_view)
    return pick, place
