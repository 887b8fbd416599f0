"""Operators: who corrects the model's proposals. `SimulatedOperator` corrects to the nearest valid
pose of the simulator's scene; `p3.teach.web.BrowserOperator` lets a person do it in a browser."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .._core import SE2, P3Error
from ..se2 import angle_distance
from .robot import Heightmap

__all__ = ["Correction", "Operator", "Proposal", "SimulatedOperator", "correction_size"]


@dataclass(frozen=True)
class Proposal:
    """A pose the model proposes: `kind` "pick" or "place" (then `pick` is the corrected pick it
    was proposed for), on `observation`, in step `step` of demonstration `demo`."""

    kind: str
    pose: SE2
    observation: Heightmap
    demo: int
    step: int
    pick: SE2 | None = None


@dataclass(frozen=True)
class Correction:
    """The operator's answer: the pose to use, and whether the proposal was accepted as it was."""

    pose: SE2
    accepted: bool


@runtime_checkable
class Operator(Protocol):
    def correct(self, proposal: Proposal) -> Correction:
        """The corrected pose of `proposal` (blocks until the operator answers)."""
        ...


def correction_size(proposed: SE2, corrected: SE2, order: int) -> tuple[float, float]:
    """How far a correction moved the gripper: millimetres and degrees (rotation modulo 2*pi/`order`:
    the gripper's 2 for picks, 1 for places, whose symmetric turns about the object's centre are
    places of their own; 0: no rotation)."""
    mm = 1000 * math.hypot(corrected.x - proposed.x, corrected.y - proposed.y)
    deg = 0.0 if order == 0 else math.degrees(float(angle_distance(proposed.theta, corrected.theta, order=order)))
    return mm, deg


class SimulatedOperator:
    """Corrects a pick to the nearest valid pick (a point of a grasp segment) and a place to the
    nearest valid place for the corrected pick, by the rule the attention and transport errors use;
    accepts a proposal already within `tolerance_mm` and `tolerance_deg` of it. Optional Gaussian
    `noise_mm` (per axis) and `noise_deg` model a person's servoing; `seed` makes it repeatable.

    It sees the simulator's scene through `scene` (a callable, e.g. `lambda: robot.scene`)."""

    def __init__(
        self,
        scene,
        tolerance_mm: float = 1.0,
        tolerance_deg: float = 1.0,
        noise_mm: float = 0.0,
        noise_deg: float = 0.0,
        seed: int = 0,
    ) -> None:
        for name, value in (("tolerance_mm", tolerance_mm), ("tolerance_deg", tolerance_deg), ("noise_mm", noise_mm), ("noise_deg", noise_deg)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise P3Error(f"invalid {name}: expected a finite number >= 0, got {value!r}")
        self._scene = scene
        self.tolerance_mm, self.tolerance_deg = float(tolerance_mm), float(tolerance_deg)
        self.noise_mm, self.noise_deg = float(noise_mm), float(noise_deg)
        self._rng = np.random.default_rng(seed)

    def correct(self, proposal: Proposal) -> Correction:
        scene = self._scene()
        if proposal.kind == "pick":
            _, valid = scene.nearest_pick(proposal.pose)
            order = 2
        elif proposal.kind == "place":
            if proposal.pick is None:
                raise P3Error("a place proposal needs the pick it was proposed for")
            i, _ = scene.nearest_pick(proposal.pick)
            valid = scene.nearest_place(i, proposal.pick, proposal.pose)
            order = 1  # the object's symmetric turns are places of their own (about its centre, not the gripper's)
        else:
            raise P3Error(f"invalid proposal kind: expected 'pick' or 'place', got {proposal.kind!r}")
        mm, deg = correction_size(proposal.pose, valid, order)
        if mm <= self.tolerance_mm and deg <= self.tolerance_deg:
            return Correction(proposal.pose, accepted=True)
        dx, dy = self._rng.normal(0.0, self.noise_mm / 1000, 2) if self.noise_mm else (0.0, 0.0)
        dt = self._rng.normal(0.0, math.radians(self.noise_deg)) if self.noise_deg else 0.0
        return Correction(SE2(valid.x + dx, valid.y + dy, valid.theta + dt), accepted=False)
