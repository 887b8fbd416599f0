import math

import numpy as np
import pytest

import p3
from p3 import SE2
from scenes import grid_scene


def test_oracle_is_deterministic_for_a_seed():
    scene = grid_scene(np.random.default_rng(0), ["cube", "t", "cross"])
    a = [p3.Oracle(scene, seed=4).sample() for _ in range(3)]
    b = [p3.Oracle(scene, seed=4).sample() for _ in range(3)]
    assert a == b
    assert p3.Oracle(scene, seed=5).sample() != a[0]


@pytest.mark.parametrize("name", p3.shapes.names())
def test_oracle_samples_are_exact_for_every_shape(name):
    scene = grid_scene(np.random.default_rng(1), [name], fixtures=True)
    oracle = p3.Oracle(scene, seed=0)
    for _ in range(10):
        i, pick = oracle.sample_pick()
        place = oracle.sample_place(i, pick)
        t, r, hit = p3.metrics.attention_error(scene, [pick.as_array()])
        assert hit[0] and t[0] < 1e-6 and r[0] < 1e-6
        t, r, hit = p3.metrics.transport_error(scene, i, pick, [place.as_array()])
        assert hit[0] and t[0] < 1e-6 and r[0] < 1e-6
        # The object carried from pick to place lands exactly on its target (up to symmetry).
        obj = scene.objects[i][1]
        final = place @ (obj.inverse() @ pick).inverse()
        t, r, inside = p3.metrics.execution_error(scene, i, [final.as_array()])
        assert t[0] < 1e-6 and r[0] < 1e-6 and inside[0]


def test_place_poses_cover_every_symmetric_turn_of_every_target():
    scene = p3.Scene(
        objects=[("cube", SE2(0.35, 0.0, 0.2))],
        targets=[("cube", SE2(0.6, 0.2, 0.0)), ("cube", SE2(0.6, -0.2, 0.4)), ("t", SE2(0.5, 0.4, 0.0))],
    )
    pick = scene.grasp_segments()[0].pose_at(0.5)
    poses = scene.place_poses(0, pick)
    assert len(poses) == 8  # 4 turns x 2 cube targets; the T target does not match
    ring = p3.Scene(objects=[("ring", SE2(0.35, 0.0, 0.0))], targets=[("ring", SE2(0.6, 0.0, 0.0))])
    wall = next(s for s in ring.grasp_segments() if s.radius and s.radius > 0)
    assert len(ring.place_poses(0, wall.pose_at(0.1))) == 360


def test_grasp_segments_are_in_the_world_frame():
    yaw = 0.7
    scene = p3.Scene(objects=[("cuboid", SE2(0.5, 0.1, yaw))])
    segs = scene.grasp_segments()
    assert {s.object_index for s in segs} == {0}
    long = max(segs, key=lambda s: s.length)
    assert long.length == pytest.approx(0.04)
    # Along the cuboid's long axis, with the jaws closing across it.
    d = np.subtract(long.end, long.start)
    assert abs(math.atan2(d[1], d[0]) % math.pi - yaw) < 1e-9
    assert abs(p3.se2.angle_distance(long.angle, yaw + math.pi / 2, 2)) < 1e-9
    assert "GraspSegment(object_index=0" in repr(long)


def test_objects_in_their_targets_are_not_picked():
    t0 = SE2(0.6, 0.2, 0.3)
    scene = p3.Scene(
        objects=[("cube", t0 @ SE2(0.0005, 0.0, math.pi / 2)), ("cube", SE2(0.35, 0.0, 0.0))],
        targets=[("cube", t0), ("cube", SE2(0.6, -0.2, 0.0))],
    )
    assert scene.placed(0) == 0 and scene.placed(1) is None
    assert scene.pending() == [1]
    assert {s.object_index for s in scene.grasp_segments()} == {1}
    oracle = p3.Oracle(scene, seed=0)
    assert all(oracle.sample_pick()[0] == 1 for _ in range(10))


def test_nothing_left_to_do_is_an_error():
    t0 = SE2(0.6, 0.2, 0.3)
    scene = p3.Scene(objects=[("cube", t0)], targets=[("cube", t0)])
    with pytest.raises(p3.InvalidParameterError, match="no object left"):
        p3.Oracle(scene).sample()
    with pytest.raises(p3.InvalidParameterError, match="no valid pick"):
        p3.metrics.attention_error(scene, [[0.5, 0.0, 0.0]])
