"""The grasp physics: oracle grasps do not disturb the object, misaligned grasps are pulled into the
jaws, and rapier (p3) agrees with pymunk (an independent engine) on the outcome."""

import math

import numpy as np
import pytest

import p3
import pymunk_grasp
from p3 import SE2

OBJECT = SE2(0.5, 0.0, 0.4)


@pytest.mark.parametrize("shape", p3.shapes.names())
def test_oracle_grasps_anywhere_on_any_segment_leave_the_object_in_place(shape):
    scene = p3.Scene(objects=[(shape, OBJECT)])
    for seg in scene.grasp_segments():
        for u in np.linspace(0.0, 1.0, 5):
            pick = seg.pose_at(float(u))
            r = p3.sim.simulate_grasp(shape, OBJECT, pick)
            assert r.held, f"{shape}: oracle grasp at {pick} does not hold"
            expected = pick.relative(OBJECT)  # the object in the gripper frame, untouched
            moved = math.hypot(r.object_in_gripper.x - expected.x, r.object_in_gripper.y - expected.y)
            turned = abs(p3.se2.angle_distance(r.object_in_gripper.theta, expected.theta))
            assert moved < 1e-3 and turned < math.radians(1), f"{shape} moved {moved * 1e3:.2f} mm, {math.degrees(turned):.2f} deg"


def test_an_off_centre_grasp_pushes_the_object_into_the_jaws():
    # 6 mm off along the closing axis: one jaw touches first and pushes the cube 6 mm to the centre.
    pick = OBJECT @ SE2(0.006, 0.0, 0.0)
    r = p3.sim.simulate_grasp("cube", OBJECT, pick)
    assert r.held
    assert abs(r.object_in_gripper.x) < 5e-4 and abs(r.gap - 0.04) < 2e-4


def test_a_turned_off_centre_grasp_turns_the_object_flush_with_the_pads():
    # Gripped across its 30 mm width, turned 6 degrees and 10 mm off along the closing axis: the first
    # jaw pushes one corner and turns the cuboid until its face lies flat on the pad.
    pick = OBJECT @ SE2(0.0, 0.0, math.pi / 2) @ SE2(0.01, 0.0, math.radians(6))
    r = p3.sim.simulate_grasp("cuboid", OBJECT, pick)
    assert r.held
    assert p3.se2.angle_distance(r.object_in_gripper.theta, math.pi / 2, 2) < math.radians(0.5)
    assert abs(r.gap - 0.03) < 2e-4


def test_nothing_between_the_jaws_is_not_held():
    r = p3.sim.simulate_grasp("cube", OBJECT, SE2(0.5, 0.06, 0.0))
    assert not r.held


@pytest.mark.parametrize("shape", ["cube", "cuboid"])
def test_rapier_and_pymunk_agree_on_misaligned_grasps(shape):
    disagreements = []
    for dx, dy, dtheta in pymunk_grasp.misalignment_grid():
        # The cuboid is gripped across its 30 mm width: its closing axis is the object's y axis.
        base = SE2(0.0, 0.0, 0.0) if shape == "cube" else SE2(0.0, 0.0, math.pi / 2)
        pick = OBJECT @ base @ SE2(dx, dy, dtheta)
        ours = p3.sim.simulate_grasp(shape, OBJECT, pick)
        held, theirs, _ = pymunk_grasp.close_jaws(shape, pick.relative(OBJECT), ours.half_opening)
        angle = math.degrees(p3.se2.angle_distance(ours.object_in_gripper.theta, theirs.theta, 1))
        offset = 1e3 * math.hypot(ours.object_in_gripper.x - theirs.x, ours.object_in_gripper.y - theirs.y)
        if held != ours.held or angle > 2.0 or offset > 2.0:
            disagreements.append(f"({dx * 1e3:+.0f} mm, {dy * 1e3:+.0f} mm, {math.degrees(dtheta):+.0f} deg): held {ours.held}/{held}, angle {angle:.2f} deg, offset {offset:.2f} mm")
    assert not disagreements, "\n".join(disagreements)
