"""Training samples and their labels: `LabelledSteps` (every step of some demonstrations at the model's
resolution, in memory) gives `Batch`es of observations with pick and place labels, continuous and
per pixel, and the places equivalent under the object's symmetry; the position labels (one-hot or
soft) and the crop anchor's label shift."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .._core import shape_info, shape_names
from ..config import ModelConfig
from ..data import Demonstrations
from ..grid import rotate, to_continuous
from ..model import Transporter, prepare_observations
from ..networks import pixels_of

TAU = 2 * math.pi


@dataclass
class Batch:
    """Observations (B, 4, H, W) and labels: pick and place pixels (B, 2) (row, col) and angles (B,).

    Optionally `pick_rc` and `place_rc` (B, 2): the labels' continuous pixel coordinates (row, col),
    pixel (i, j) spanning [i, i + 1) x [j, j + 1), for labels between pixel centres (None: the centres);
    and the places equivalent to the demonstrated one under the object's rotational symmetry:
    `equivalent_px` (B, J, 2) gripper pixels of the object turned about its centre by
    `equivalent_rotations` (B, J) radians, where `equivalent_valid` (B, J) (objects of lower order, or
    outside the image, have invalid rows). `object_radius` (B,): the radius in pixels, about the pick, of a
    disc that holds the whole picked object (for `turn_objects`). `pick_set_rc` (B, K, 2) and
    `pick_set_valid` (B, K): continuous pixel coordinates of the picked object's valid grasp centres
    (its grasp segments, sampled), for `TrainConfig.pick_labels = "grasp-set"`."""

    obs: torch.Tensor
    pick_px: torch.Tensor
    place_px: torch.Tensor
    pick_theta: torch.Tensor
    place_theta: torch.Tensor
    equivalent_px: torch.Tensor | None = None
    equivalent_rotations: torch.Tensor | None = None
    equivalent_valid: torch.Tensor | None = None
    pick_rc: torch.Tensor | None = None
    place_rc: torch.Tensor | None = None
    object_radius: torch.Tensor | None = None
    pick_set_rc: torch.Tensor | None = None
    pick_set_valid: torch.Tensor | None = None

    def to(self, device: torch.device) -> Batch:
        return Batch(*(None if t is None else t.to(device) for t in self.tensors()))

    def tensors(self) -> tuple:
        return (
            self.obs,
            self.pick_px,
            self.place_px,
            self.pick_theta,
            self.place_theta,
            self.equivalent_px,
            self.equivalent_rotations,
            self.equivalent_valid,
            self.pick_rc,
            self.place_rc,
            self.object_radius,
            self.pick_set_rc,
            self.pick_set_valid,
        )

    def select(self, index: torch.Tensor) -> Batch:
        """The samples at `index` (B',)."""
        return Batch(*(None if t is None else t[index] for t in self.tensors()))

    def continuous(self, which: str) -> torch.Tensor:
        """The continuous (row, col) of the "pick" or "place" label (pixel centres where not given)."""
        rc = self.pick_rc if which == "pick" else self.place_rc
        px = self.pick_px if which == "pick" else self.place_px
        return rc if rc is not None else px.to(torch.float32) + 0.5


GRASP_SET_SPACING = 0.5  # pixels between the samples of a grasp segment


def grasp_set(shape: str, pose: np.ndarray, pixel_size: float) -> np.ndarray:
    """(K, 2) world (x, y) of the valid grasp centres of one object alone at `pose` (x, y, theta): its
    grasp segments sampled every `GRASP_SET_SPACING` pixels, ends included (arcs, the ring's, are not
    sampled: empty for an object with none)."""
    from .._core import SE2, Scene

    points = []
    for g in Scene([(shape, SE2(*map(float, pose)))]).grasp_segments():
        if g.kind != "segment":
            continue
        start, end = np.array(g.start), np.array(g.end)
        n = max(2, int(math.ceil(np.linalg.norm(end - start) / (GRASP_SET_SPACING * pixel_size))) + 1)
        points.append(start + np.linspace(0.0, 1.0, n)[:, None] * (end - start))
    return np.concatenate(points) if points else np.zeros((0, 2))


def equivalent_places(objects: np.ndarray, picks: np.ndarray, places: np.ndarray, orders: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gripper poses that put the object where the demonstrated place does, up to its symmetry: for
    each step, the object centre `objects` (N, 2) (world, at the pick), the pick and place (N, 3) and
    the order k (N,), the place turned about the object's centre at the place by 2*pi*j/k for
    j = 1 .. k - 1. Returns positions (N, J, 2), rotations (N, J) and validity (N, J), J = max k - 1
    (continuous symmetry, order 0, counts as none)."""
    k = np.where(orders > 0, orders, 1)
    n, j_max = len(k), int(k.max()) - 1
    pos = np.zeros((n, max(j_max, 0), 2))
    rot = np.zeros((n, max(j_max, 0)))
    valid = np.zeros((n, max(j_max, 0)), bool)
    d = objects - picks[:, :2]
    in_gripper = rotate(d[:, 0], d[:, 1], -picks[:, 2])  # the object's centre in the gripper's frame
    centre = places[:, :2] + np.stack(rotate(*in_gripper, places[:, 2]), axis=1)
    arm = places[:, :2] - centre
    for j in range(1, j_max + 1):
        a = 2 * np.pi * j / k
        pos[:, j - 1] = centre + np.stack(rotate(arm[:, 0], arm[:, 1], a), axis=1)
        rot[:, j - 1] = a
        valid[:, j - 1] = j < k
    return pos, rot, valid


class LabelledSteps:
    """Every step of some demonstrations as the trainer needs it: observations at the model's
    resolution, in memory, with the labels `batch` builds (continuous and per pixel, the places
    equivalent under symmetry, the picked object's extent). `p3.data.StepDataset` is the other view:
    a torch Dataset of the raw steps at full resolution, for training loops of one's own."""

    def __init__(self, demos: Demonstrations, cfg: ModelConfig, episodes: int | None = None) -> None:
        chosen = list(range(len(demos)))[: episodes if episodes is not None else len(demos)]
        heights, colors, picks, places, centres, orders, circumradii = [], [], [], [], [], [], []
        for i in chosen:
            ep = demos[i]
            heights.append(ep.height[: ep.steps])
            colors.append(ep.color[: ep.steps])
            picks.append(ep.pick)
            places.append(ep.place)
            if ep.scene is not None:
                # The object's pose before the step where recorded (episodes with slips: `record_episode`'s
                # perturb), else when the episode began: until it is picked, only pushes move it.
                centres.append(ep.object_pose[:, :2] if ep.object_pose is not None else np.array([ep.scene["objects"][int(o)][1][:2] for o in ep.object_index]))
                circumradii.append(np.array([shape_info(ep.scene["objects"][int(o)][0]).circumradius for o in ep.object_index]))
            else:
                # A recording knows the object's pose where it says so, else a symmetric object is
                # taken as held at its centre of symmetry (equivalent places turn about the gripper);
                # its extent is unknown.
                centres.append(ep.object_pose[:, :2] if ep.object_pose is not None else ep.pick[:, :2])
                circumradii.append(np.full(ep.steps, np.nan))
            orders.append(ep.symmetry)
        self.obs = prepare_observations(np.concatenate(heights), np.concatenate(colors), cfg.downsample)
        self.pick = torch.as_tensor(np.concatenate(picks), dtype=torch.float64)
        self.place = torch.as_tensor(np.concatenate(places), dtype=torch.float64)
        pos, rot, valid = equivalent_places(np.concatenate(centres), self.pick.numpy(), self.place.numpy(), np.concatenate(orders))
        self.equivalent_xy = torch.as_tensor(pos)  # (N, J, 2) world
        self.equivalent_rotations = torch.as_tensor(rot, dtype=torch.float32)
        self.equivalent_valid = torch.as_tensor(valid)
        # The picked object lies within its circumradius of its centre, so within this of the pick.
        reach = np.linalg.norm(np.concatenate(centres) - self.pick.numpy()[:, :2], axis=1) + np.concatenate(circumradii)
        self.object_radius = torch.as_tensor(reach / cfg.pixel_size + 1.5, dtype=torch.float32)  # + a margin of 1.5 px; NaN: unknown
        self.cfg = cfg
        self.episodes = len(chosen)
        self.pick_set_xy = self.pick_set_valid = None
        known = set(shape_names())  # the library's shapes: the only ones the core has grasp segments of
        if all(demos[i].scene is not None and all(o[0] in known for o in demos[i].scene["objects"]) for i in chosen):
            sets = []
            for i in chosen:
                ep = demos[i]
                for t, o in enumerate(ep.object_index):
                    name, pose = ep.scene["objects"][int(o)]
                    sets.append(grasp_set(name, ep.object_pose[t] if ep.object_pose is not None else np.asarray(pose), cfg.pixel_size))
            k = max(1, max(len(g) for g in sets))
            self.pick_set_xy = torch.zeros(len(sets), k, 2, dtype=torch.float64)
            self.pick_set_valid = torch.zeros(len(sets), k, dtype=torch.bool)
            for n, g in enumerate(sets):
                self.pick_set_xy[n, : len(g)] = torch.as_tensor(g)
                self.pick_set_valid[n, : len(g)] = True

    def __len__(self) -> int:
        return len(self.obs)

    def batch(self, index: torch.Tensor) -> Batch:
        shape = self.cfg.image_shape
        grid = self.cfg.workspace
        b, j = len(index), self.equivalent_xy.shape[1]
        xy = self.equivalent_xy[index].reshape(b * j, 2)
        (x0, x1), (y0, y1), _ = grid.bounds
        inside = (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
        equivalent_px = pixels_of(torch.cat([xy, torch.zeros(b * j, 1, dtype=xy.dtype)], 1), grid.bounds, grid.pixel_size, shape)
        def continuous(poses: torch.Tensor) -> torch.Tensor:
            return torch.stack(to_continuous(poses[:, 0], poses[:, 1], grid.bounds, grid.pixel_size), dim=1).float()

        return Batch(
            obs=self.obs[index],
            pick_px=pixels_of(self.pick[index], grid.bounds, grid.pixel_size, shape),
            place_px=pixels_of(self.place[index], grid.bounds, grid.pixel_size, shape),
            pick_theta=self.pick[index, 2].float(),
            place_theta=self.place[index, 2].float(),
            equivalent_px=equivalent_px.view(b, j, 2),
            equivalent_rotations=self.equivalent_rotations[index],
            equivalent_valid=self.equivalent_valid[index] & inside.view(b, j),
            pick_rc=continuous(self.pick[index]),
            place_rc=continuous(self.place[index]),
            object_radius=self.object_radius[index],
            **self._pick_set(index),
        )

    def _pick_set(self, index: torch.Tensor) -> dict:
        """The picked objects' grasp sets as continuous pixel coordinates, where the scene is known."""
        if self.pick_set_xy is None:
            return {}
        grid = self.cfg.workspace
        xy = self.pick_set_xy[index]
        rc = torch.stack(to_continuous(xy[..., 0], xy[..., 1], grid.bounds, grid.pixel_size), dim=-1).float()
        h, w = self.cfg.image_shape
        inside = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        return {"pick_set_rc": rc, "pick_set_valid": self.pick_set_valid[index] & inside}


def _pixel_targets(px: torch.Tensor, w: int) -> torch.Tensor:
    return px[:, 0] * w + px[:, 1]


def set_targets(rc: torch.Tensor, valid: torch.Tensor, h: int, w: int, sigma: float) -> torch.Tensor:
    """Soft position labels (B, H * W) of point sets: the mean over each sample's valid points `rc`
    (B, K, 2) of their `position_targets`. A sample with no valid point gets zeros (no label)."""
    b, k, _ = rc.shape
    each = position_targets(rc.reshape(b * k, 2), h, w, sigma).view(b, k, h * w)
    weights = valid.to(each.dtype)
    return (each * weights[..., None]).sum(1) / weights.sum(1).clamp(min=1)[:, None]


def position_targets(rc: torch.Tensor, h: int, w: int, sigma: float) -> torch.Tensor:
    """Soft position labels (B, H * W): a Gaussian of `sigma` pixels around the continuous label
    positions `rc` (B, 2), sampled at the pixel centres and normalised. Its logarithm is quadratic, so
    a network that fits it has logits whose parabola vertex (`p3.inference.refine_peak`) is the label."""
    rows = torch.arange(h, device=rc.device, dtype=torch.float32) + 0.5
    cols = torch.arange(w, device=rc.device, dtype=torch.float32) + 0.5
    d2 = (rows[None, :, None] - rc[:, 0, None, None]) ** 2 + (cols[None, None, :] - rc[:, 1, None, None]) ** 2  # (B, H, W)
    return torch.softmax(-d2.reshape(len(rc), h * w) / (2 * sigma**2), dim=1)


def crop_centre_offset(batch: Batch, turn: torch.Tensor) -> torch.Tensor:
    """Where the centre of the query crop goes relative to the gripper, in pixels (..., 2) as (row, col),
    when the object turns by `turn` (B,) or (B, J) radians from pick to place: R(turn) (c - p), with c
    the centre of the pick's pixel (where the crop is cut) and p the pick (`ModelConfig.place_anchor`
    "crop": the transport's label is the place plus this)."""
    d = batch.pick_px.to(torch.float32) + 0.5 - batch.continuous("pick")  # (B, 2) (row = y, col = x)
    shape = (-1,) + (1,) * (turn.dim() - 1)
    x, y = rotate(d[:, 1].view(shape), d[:, 0].view(shape), turn)
    return torch.stack([y, x], dim=-1)


def _floor_pixels(rc: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """The pixels (..., 2) of continuous (row, col) positions (..., 2), clamped to the image."""
    return torch.stack([torch.floor(rc[..., 0]).clamp(0, h - 1), torch.floor(rc[..., 1]).clamp(0, w - 1)], dim=-1).long()


def _place_label(model: Transporter, batch: Batch, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The transport's position label for a turn `delta` (B,) from pick to place: its continuous (row,
    col) (B, 2) and its pixel (B, 2), for the model's `place_anchor`."""
    if model.cfg.place_anchor == "pick":
        return batch.continuous("place"), batch.place_px
    rc = batch.continuous("place") + crop_centre_offset(batch, delta)
    return rc, _floor_pixels(rc, *model.cfg.image_shape)

