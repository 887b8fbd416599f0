import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import numpy_metrics as ref
import p3
from p3 import SE2
from scenes import grid_scene, picks_near

KIT_SETS = [
    ["cube", "long-cuboid", "t", "cross", "u"],
    ["double-l", "parallelogram", "cube", "cube", "t"],
    ["cuboid", "l", "ring", "hexagon", "ring"],
]


@pytest.mark.parametrize("names", KIT_SETS, ids=["kit-train-a", "kit-train-b", "kit-unseen"])
@pytest.mark.parametrize("seed", [0, 1])
def test_attention_error_matches_numpy_reference(names, seed):
    rng = np.random.default_rng(seed)
    scene = grid_scene(rng, names)
    picks = picks_near(rng, scene, 3000)
    got = p3.metrics.attention_error(scene, picks)
    want = ref.attention_error(scene.grasp_segments(), picks)
    np.testing.assert_allclose(got[0], want[0], atol=1e-7)
    np.testing.assert_allclose(got[1], want[1], atol=1e-7)
    np.testing.assert_array_equal(got[2], want[2])
    assert 0.05 < got[2].mean() < 0.95, "the sample should have hits and misses"


@pytest.mark.parametrize("names", KIT_SETS[:2], ids=["kit-train-a", "kit-train-b"])
def test_transport_error_matches_numpy_reference(names):
    rng = np.random.default_rng(7)
    scene = grid_scene(rng, names)
    oracle = p3.Oracle(scene, seed=3)
    for _ in range(5):
        i, pick = oracle.sample_pick()
        name = scene.objects[i][0]
        order = p3.shapes.get(name).symmetry_order
        valid = np.array([p.as_array() for p in scene.place_poses(i, pick)])
        places = np.c_[valid[rng.integers(0, len(valid), 500), :2] + rng.normal(0, 0.01, (500, 2)), rng.uniform(-4, 4, 500)]
        got = p3.metrics.transport_error(scene, i, pick, places)
        want = ref.transport_error(valid, places)
        np.testing.assert_allclose(got[0], want[0], atol=1e-7)
        np.testing.assert_allclose(got[1], want[1], atol=1e-7)
        np.testing.assert_array_equal(got[2], want[2])
        assert len(valid) % order == 0  # every symmetric turn is a valid place of its own


def test_units_are_mm_and_degrees():
    scene = p3.Scene(objects=[("cube", SE2(0.5, 0.0, 0.0))])
    # The cube's segment closing along x runs along y at x = 0.5; move 3 mm in x and turn 10 degrees.
    t, r, hit = p3.metrics.attention_error(scene, [[0.503, 0.004, math.radians(10)]])
    np.testing.assert_allclose([t[0], r[0]], [3.0, 10.0], atol=1e-9)
    assert hit[0]
    # 12 mm away is a miss, measured to the nearest segment.
    t, r, hit = p3.metrics.attention_error(scene, [[0.5, 0.022, 0.0]])
    assert not hit[0] and abs(t[0] - 12.0) < 1e-9


def test_pick_rotation_uses_the_gripper_symmetry():
    scene = p3.Scene(objects=[("cube", SE2(0.5, 0.0, 0.0))])
    _, r, _ = p3.metrics.attention_error(scene, [[0.5, 0.0, math.pi], [0.5, 0.0, math.radians(100)]])
    np.testing.assert_allclose(r, [0.0, 10.0], atol=1e-9)


def test_execution_error_against_nearest_target_and_inside_flag():
    scene = p3.Scene(
        objects=[("cuboid", SE2(0.35, 0.0, 0.0))],
        targets=[("cuboid", SE2(0.6, 0.2, 0.5)), ("cuboid", SE2(0.6, -0.2, -0.5))],
    )
    finals = [[0.601, -0.2, -0.5 + math.pi + 0.01], [0.605, 0.2, 0.5], [0.6, 0.2, 1.0]]
    t, r, inside = p3.metrics.execution_error(scene, 0, finals)
    np.testing.assert_allclose(t, [1.0, 5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(r, [math.degrees(0.01), 0.0, math.degrees(0.5)], atol=1e-9)
    np.testing.assert_array_equal(inside, [True, False, False])


def test_summary_statistics():
    s = p3.metrics.summarize([1.0, 2.0, 3.0, 10.0], [0.0, 1.0, 2.0, 3.0], [True, True, False, True])
    assert s.count == 4 and s.translation_mean == 4.0 and s.translation_median == 2.5
    assert s.rotation_p90 == pytest.approx(2.7) and s.hit_rate == 0.75
    assert "translation 4.00 mm" in s.row()
    with pytest.raises(p3.ShapeError):
        p3.metrics.summarize([], [])


@settings(max_examples=25)
@given(st.integers(0, 10_000), st.floats(-1, 1), st.floats(-1, 1), st.floats(-math.pi, math.pi))
def test_errors_do_not_change_when_the_whole_scene_moves(seed, mx, my, mt):
    rng = np.random.default_rng(seed)
    names = list(rng.choice(p3.shapes.names(), 3))
    scene = grid_scene(rng, names)
    motion = SE2(mx, my, mt)
    moved = p3.Scene(
        objects=[(n, motion @ p) for n, p in scene.objects],
        targets=[(n, motion @ p) for n, p in scene.targets],
    )
    picks = picks_near(rng, scene, 50)
    a = p3.metrics.attention_error(scene, picks)
    b = p3.metrics.attention_error(moved, p3.se2.compose(motion, picks))
    np.testing.assert_allclose(a[0], b[0], atol=1e-6)
    np.testing.assert_allclose(a[1], b[1], atol=1e-6)
    np.testing.assert_array_equal(a[2], b[2])
