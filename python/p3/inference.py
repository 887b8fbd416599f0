"""Inference: the pick (position, then rotation) and the place (position and rotation together) of a
trained model, with discrete rotation bins or the iterative search of the paper, and the argmax of the
position logits refined between pixel centres (and, with `RotationSearch.refine`, the best angle
between the last round's candidates), on the scene alone or averaged over its exact turns (the
turned view: by pi; the quarter views: by +-pi/2 too). Inference does not need the training method
that made the weights; every tensor it builds follows the model's device."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from ._core import SE2
from .config import InferenceConfig, RotationSearch
from .grid import from_continuous, rotate
from .model import Transporter
from .networks import pixels_of
from .networks.transport import correlate

__all__ = ["CANDIDATE_ANGLES", "candidate_angles", "infer_pick", "infer_place", "predict", "predict_pick", "predict_place", "refine_angle", "refine_peak"]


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


def _turned(x: torch.Tensor, k: int) -> torch.Tensor:
    """The scene (or a map of it) turned by k quarter turns counter-clockwise in the world about the
    workspace centre, exactly: a pixel permutation (H x W becomes W x H for odd k; k = 2 reverses both
    axes). Rows run along world y, so a counter-clockwise turn is torch's clockwise one. A map of the
    turned scene is turned back by -k. A channels_last input stays channels_last (rot90 of one is neither)."""
    if not k % 4:
        return x
    turned = torch.rot90(x, -k, dims=(-2, -1))
    if x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
        turned = turned.contiguous(memory_format=torch.channels_last)
    return turned


def _turned_pixels(px: torch.Tensor, shape: tuple[int, int], k: int) -> torch.Tensor:
    """Where the pixels `px` (B, 2) of an H x W image go in `_turned(image, k)`."""
    h, w = shape
    r, c = px[:, 0], px[:, 1]
    k %= 4
    if k == 1:
        r, c = c, h - 1 - r
    elif k == 2:
        r, c = h - 1 - r, w - 1 - c
    elif k == 3:
        r, c = w - 1 - c, r
    return torch.stack([r, c], dim=1)


def view_turns(turned_view: bool, quarter_views: bool) -> tuple[int, ...]:
    """The quarter turns of the scene whose logits are averaged: the scene itself, the scene turned by
    pi (`turned_view`), and the two turned by +-pi/2 (`quarter_views`, which needs the turned view:
    three views would be no group of turns, and `InferenceConfig` refuses them)."""
    if quarter_views and not turned_view:
        raise ValueError("the quarter views need the turned view: the four turns of the scene, not three")
    return (0,) + ((2,) if turned_view else ()) + ((1, 3) if quarter_views else ())


def _pick_scores(model: Transporter, maps: torch.Tensor, px: torch.Tensor, angles: torch.Tensor, k: int, quarter_views: bool) -> torch.Tensor:
    """The rotation scores (B, n) of the grasps at `angles` (B, n) at the pick pixels `px` (B, 2), read
    in the view turned by k quarter turns (its `maps`, of batch 1, and pixels). The turned view alone
    scores the turned scene's crops at the same angles: a grasp is the same turned by pi. With the
    quarter views, the grasp at yaw phi is the view's at phi + k pi/2, and each view scores both of its
    crops, at phi + k pi/2 and that plus pi: the mean over the four turns is then the same for a scene
    and its quarter turn, exactly (a search over [0, pi) cannot follow a shift by pi of a score that is
    not pi-periodic)."""
    if not quarter_views:
        return model.attention.rotation_logits(maps, px, angles).float()
    turn = k * math.pi / 2
    both = torch.cat([angles + turn, angles + turn + math.pi], dim=1)
    return model.attention.rotation_logits(maps, px, both).float().view(px.shape[0], 2, -1).mean(1)


CANDIDATE_ANGLES = 36  # 5 degrees apart over [0, pi): the grid a candidate's grasp scores are summed over (even: it holds the quarter turn)


def _joint_scorer(model: Transporter, logits: torch.Tensor, views: list, quarter_views: bool):
    """The joint score of pick pixels (B, 2) of the scene, as a function: log sum over the
    CANDIDATE_ANGLES grasp angles phi of exp(position logit + rotation score), each the mean over the
    views; the position logits `logits` (H, W) and every view's (turn, maps) as `predict_pick` has
    them. The rotation scores are `_pick_scores`'s, read through `Attention.rotation_kernels` (one
    kernel per angle, made once, not one crop per pixel and angle). With the quarter views, view k's
    grasp at phi is its crops at phi + k pi/2 and that plus pi, both on the grid of 2n angles over 2 pi."""
    n = CANDIDATE_ANGLES
    h, w = logits.shape
    device = logits.device
    kernels = model.attention.rotation_kernels(torch.arange(2 * n if quarter_views else n, device=device) * (math.pi / n))
    j = torch.arange(n, device=device)

    def joint(pixels: torch.Tensor) -> torch.Tensor:
        rotation = 0
        for turn, maps in views:
            scores = model.attention.window_logits(maps, _turned_pixels(pixels, (h, w), turn), kernels).float()
            if quarter_views:
                first = (j + turn * n // 2) % (2 * n)
                scores = (scores[:, first] + scores[:, (first + n) % (2 * n)]) / 2
            rotation = rotation + scores
        return logits[pixels[:, 0], pixels[:, 1]].float() + torch.logsumexp(rotation / len(views), dim=1)

    return joint


def _best_candidate(
    model: Transporter, logits: torch.Tensor, views: list, candidates: int, subpixel: bool, quarter_views: bool, allowed: torch.Tensor | None = None
) -> tuple[int, int, float, float]:
    """The pick pixel (row, col) among the `candidates` highest pixels of the position logits (H, W)
    that maximises the joint score of position and rotation (`_joint_scorer`), and its sub-pixel
    offsets: the vertex of the parabola through the joint scores of the pixel and its two neighbours
    along each axis (0 along an axis where the pixel is at the border, or without `subpixel`). Why: where demonstrations spread over
    several short grasp segments (the T's), the position logits blur into one peak between them,
    while the rotation estimator, a template over the crop, scores a crop centred on a valid grasp far
    above one that is not."""
    h, w = logits.shape
    joint = _joint_scorer(model, logits, views, quarter_views)
    eligible = logits if allowed is None else logits.masked_fill(~allowed, -math.inf)  # the candidates only; scores and sub-pixel refinement see every pixel
    top = torch.topk(eligible.reshape(-1), min(candidates, int(allowed.sum()) if allowed is not None else h * w)).indices
    pixels = torch.stack([top // w, top % w], dim=1)
    row, col = (int(v) for v in pixels[int(torch.argmax(joint(pixels)))])
    if not subpixel:
        return row, col, 0.0, 0.0
    # The pixel and its neighbours, clamped into the image: a clamped neighbour is the pixel itself,
    # and the axis it lies on is then left unrefined.
    around = torch.tensor([[row, col], [max(row - 1, 0), col], [min(row + 1, h - 1), col], [row, max(col - 1, 0)], [row, min(col + 1, w - 1)]], device=logits.device)
    mid, up, down, left, right = (float(v) for v in joint(around))
    d_row = _vertex(up, mid, down) if 0 < row < h - 1 else 0.0
    d_col = _vertex(left, mid, right) if 0 < col < w - 1 else 0.0
    return row, col, d_row, d_col


@torch.no_grad()
def predict_pick(
    model: Transporter,
    obs: torch.Tensor,
    search: RotationSearch,
    subpixel: bool = True,
    turned_view: bool = False,
    quarter_views: bool = False,
    candidates: int = 1,
    avoid: Sequence[SE2] = (),
    avoid_mm: float = 0.0,
) -> tuple[SE2, torch.Tensor]:
    """The pick of one observation (1, 4, H, W): its gripper pose and the position logits (H, W).
    `subpixel=False` keeps the plain argmax (the pixel centre). `turned_view` and `quarter_views`: the
    logits are the mean of those of the scene and of the scene turned by pi (and by +-pi/2), turned
    back, positions and rotations alike (see `_pick_scores`); a mean, so that their softmax reads as
    one view's would. `candidates` > 1: the pick pixel is the best of that many highest position
    pixels by position and rotation scores together (`_best_candidate`); 1 is the position's argmax.
    `avoid`, `avoid_mm`: the pick pixel is chosen among those whose centres lie more than `avoid_mm`
    from every pose in `avoid` (all pixels where none is left)."""
    turns = view_turns(turned_view, quarter_views)
    h, w = obs.shape[-2:]
    allowed = _away_from(model, avoid, avoid_mm, (h, w), obs.device)
    views = []
    logits = None
    for turn in turns:
        view_logits, maps = model.attention.features(_turned(obs, turn))
        views.append((turn, maps))
        view_logits = _turned(view_logits.float(), -turn)
        logits = view_logits if logits is None else logits + view_logits
    logits = logits / len(turns)
    if candidates > 1:
        row, col, d_row, d_col = _best_candidate(model, logits[0], views, candidates, subpixel, quarter_views, allowed)
    else:
        eligible = logits[0] if allowed is None else logits[0].masked_fill(~allowed, -math.inf)
        flat = int(torch.argmax(eligible.reshape(-1)))
        row, col = flat // w, flat % w
        d_row, d_col = refine_peak(logits[0], row, col) if subpixel else (0.0, 0.0)
    px = torch.tensor([[row, col]], device=obs.device)
    best = 0.0
    for i in range(_rounds(search)):
        angles = torch.tensor([candidate_angles(search, math.pi, i, best)], dtype=torch.float32, device=obs.device)
        scores = sum(_pick_scores(model, maps, _turned_pixels(px, (h, w), turn), angles, turn, quarter_views)[0] for turn, maps in views) / len(views)
        k_best = int(torch.argmax(scores))
        best = float(angles[0, k_best])
    if search.refine:
        best += refine_angle(scores, k_best, _round_step(search, math.pi, i), cyclic=i == 0)
    x, y = _world(model, row + 0.5 + d_row, col + 0.5 + d_col)
    return SE2(x, y, math.remainder(best, math.pi)), logits[0]


def _away_from(model: Transporter, avoid: Sequence[SE2], mm: float, shape: tuple[int, int], device) -> torch.Tensor | None:
    """The pixels (H, W) whose centres lie more than `mm` from every pose of `avoid`; None where that
    is every pixel, or where it would be none (then nothing is excluded)."""
    if not avoid or mm <= 0:
        return None
    h, w = shape
    rows = torch.arange(h, device=device, dtype=torch.float64)[:, None] + 0.5
    cols = torch.arange(w, device=device, dtype=torch.float64)[None, :] + 0.5
    x, y = _world(model, rows, cols)
    allowed = torch.ones((h, w), dtype=torch.bool, device=device)
    for pose in avoid:
        allowed &= (x - pose.x) ** 2 + (y - pose.y) ** 2 > (mm / 1000) ** 2
    return allowed if bool(allowed.any()) and not bool(allowed.all()) else None


class RepeatedPicks:
    """The picks a policy made on the observation it last picked on. Asked again on an identical one
    (the attempt in between moved nothing), `before` returns them, for `infer_pick` to keep away from;
    on any other observation, none. The arrays are copied: a caller may refill its buffers in place."""

    def __init__(self) -> None:
        self._seen: tuple[np.ndarray, np.ndarray] | None = None
        self._picks: list[SE2] = []

    def before(self, height: np.ndarray, color: np.ndarray) -> list[SE2]:
        seen = self._seen
        if seen is None or not (np.array_equal(seen[0], height) and np.array_equal(seen[1], color)):
            self._seen, self._picks = (np.array(height, copy=True), np.array(color, copy=True)), []
        return list(self._picks)

    def picked(self, pick: SE2) -> None:
        self._picks.append(pick)


def infer_pick(model: Transporter, obs: torch.Tensor, inference: InferenceConfig, avoid: Sequence[SE2] = ()) -> tuple[SE2, torch.Tensor]:
    """`predict_pick` with every setting of `inference`; `avoid`: earlier picks on this observation
    to keep `inference.repeat_radius_mm` away from (none while it is 0)."""
    return predict_pick(
        model, obs, inference.pick, subpixel=inference.subpixel, turned_view=inference.turned_view, quarter_views=inference.quarter_views,
        candidates=inference.pick_candidates, avoid=avoid, avoid_mm=inference.repeat_radius_mm,
    )


def infer_place(model: Transporter, obs: torch.Tensor, pick: SE2, inference: InferenceConfig) -> tuple[SE2, torch.Tensor]:
    """`predict_place` with every setting of `inference`."""
    return predict_place(model, obs, pick, inference.place, subpixel=inference.subpixel, turned_view=inference.turned_view, quarter_views=inference.quarter_views)


@torch.no_grad()
def predict_place(
    model: Transporter, obs: torch.Tensor, pick: SE2, search: RotationSearch, subpixel: bool = True, turned_view: bool = False, quarter_views: bool = False
) -> tuple[SE2, torch.Tensor]:
    """The place of one observation (1, 4, H, W) for the gripper at `pick`: its pose and the last
    round's logits (R, H, W). Every round re-estimates position and rotation together; the position is
    refined on the logits of the best rotation. `turned_view` and `quarter_views`: the logits are the
    mean of those of the scene and of the scene turned by pi (and by +-pi/2) with the pick turned alike
    (turned back); the rotation from pick to place is the same in every view. With `place_anchor`
    "crop" the logits locate the crop's centre (the centre of the pick's pixel), and the place is moved
    by the pick's offset from it, turned."""
    ws = model.workspace
    pose = torch.from_numpy(pick.as_array()[None, :])
    pick_px = pixels_of(pose, ws.bounds, ws.pixel_size, model.cfg.image_shape).to(obs.device)
    views = []
    for turn in view_turns(turned_view, quarter_views):
        view_px = _turned_pixels(pick_px, model.cfg.image_shape, turn)
        keys, base = model.transport.encode(_turned(obs, turn), view_px)
        views.append((turn, view_px, keys, base))
    best, row, col, logits = 0.0, 0, 0, None
    for i in range(_rounds(search)):
        rotations = torch.tensor([candidate_angles(search, 2 * math.pi, i, best)], dtype=torch.float32, device=obs.device)
        logits = None
        for turn, view_px, keys, base in views:
            view_logits = _turned(correlate(keys, model.transport.queries(base, view_px, rotations))[0], -turn)  # (R, H, W)
            logits = view_logits if logits is None else logits + view_logits
        logits = logits / len(views)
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
    pick, _ = infer_pick(model, obs, cfg)
    place, _ = infer_place(model, obs, pick, cfg)
    return pick, place
