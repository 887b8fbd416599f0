import math
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import numpy_reference as ref
import p3
from p3 import SE2

coord = st.floats(-10, 10)
angle = st.floats(-20, 20)
poses = st.builds(SE2, coord, coord, angle)


def close(a: SE2, b: SE2, tol: float = 1e-9) -> bool:
    return abs(a.x - b.x) < tol and abs(a.y - b.y) < tol and float(p3.se2.angle_distance(a.theta, b.theta)) < tol


@given(poses, poses, poses)
def test_matmul_is_associative(a, b, c):
    assert close((a @ b) @ c, a @ (b @ c))


@given(poses)
def test_inverse_and_identity(a):
    assert close(a @ a.inverse(), SE2())
    assert close(SE2() @ a, a)


@given(poses, st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_transform_points_matches_matrix(a, pts):
    pts = np.array(pts)
    homogeneous = np.c_[pts, np.ones(len(pts))] @ a.as_matrix().T
    np.testing.assert_allclose(a.transform_points(pts), homogeneous[:, :2], atol=1e-9)
    np.testing.assert_allclose(a.inverse_transform_points(a.transform_points(pts)), pts, atol=1e-9)


def test_theta_is_wrapped_to_half_open_range():
    assert SE2(0, 0, math.pi).theta == math.pi
    assert SE2(0, 0, -math.pi).theta == math.pi
    assert abs(SE2(0, 0, 3 * math.pi / 2).theta + math.pi / 2) < 1e-12


def test_positive_theta_turns_counter_clockwise():
    np.testing.assert_allclose(SE2(0, 0, math.pi / 2).transform_points([[1.0, 0.0]]), [[0.0, 1.0]], atol=1e-12)


def test_matrix_round_trip_and_value_semantics():
    a = SE2(0.1, -0.2, 0.3)
    b = SE2.from_matrix(a.as_matrix())
    assert close(a, b)
    assert a == SE2(0.1, -0.2, 0.3) and hash(a) == hash(SE2(0.1, -0.2, 0.3))
    assert a != SE2(0.1, -0.2, 0.31) and a != (0.1, -0.2, 0.3)
    assert pickle.loads(pickle.dumps(a)) == a
    assert repr(a) == "SE2(x=0.1, y=-0.2, theta=0.3)"
    np.testing.assert_array_equal(a.as_array(), [0.1, -0.2, 0.3])


def test_relative_and_interpolate():
    a, b = SE2(1, 2, 3.0), SE2(-1, 0.5, -3.0)
    assert close(a @ a.relative(b), b)
    mid = a.interpolate(b, 0.5)
    # The shortest arc from 3.0 to -3.0 passes through pi, not through 0.
    assert abs(abs(mid.theta) - math.pi) < 1e-9
    np.testing.assert_allclose([mid.x, mid.y], [0.0, 1.25])


def test_batched_functions_match_the_numpy_reference():
    rng = np.random.default_rng(0)
    a = rng.uniform(-5, 5, (1000, 3))
    b = rng.uniform(-5, 5, (1000, 3))
    np.testing.assert_allclose(p3.se2.compose(a, b), ref.se2_compose(a, b), atol=1e-12)
    np.testing.assert_allclose(p3.se2.compose(a[0], b), ref.se2_compose(a[:1], b), atol=1e-12)
    np.testing.assert_allclose(p3.se2.compose(p3.se2.inverse(a), a), np.zeros((1000, 3)), atol=1e-12)
    np.testing.assert_allclose(p3.se2.compose(a, p3.se2.relative(a, b)), ref.se2_compose(b, np.zeros(3)), atol=1e-9)
    pts = rng.uniform(-1, 1, (50, 2))
    np.testing.assert_allclose(p3.se2.transform_points(a[3], pts), ref.se2_transform_points(a[3], pts), atol=1e-12)
    np.testing.assert_allclose(p3.se2.inverse_transform_points(SE2(*a[3]), p3.se2.transform_points(a[3], pts)), pts, atol=1e-12)


def test_single_poses_give_single_results():
    assert p3.se2.compose([1, 0, 0], [0, 1, 0]).shape == (3,)
    assert p3.se2.inverse(SE2(1, 2, 3)).shape == (3,)
    assert p3.se2.compose([[1, 0, 0]], [0, 1, 0]).shape == (1, 3)


def test_large_batches_agree_with_small_ones():
    rng = np.random.default_rng(1)
    a = rng.uniform(-5, 5, (50_000, 3))  # past the parallel threshold
    np.testing.assert_array_equal(p3.se2.inverse(a)[:100], p3.se2.inverse(a[:100]))


@pytest.mark.parametrize(
    ("a", "b", "order", "expected"),
    [
        (0.0, math.pi, 1, math.pi),
        (0.0, math.pi, 2, 0.0),
        (0.1, math.pi + 0.1, 2, 0.0),
        (0.0, math.pi / 4, 4, math.pi / 4),
        (0.0, 0.3 * math.pi, 4, 0.2 * math.pi),
        (3.1, -3.1, 1, 2 * math.pi - 6.2),
    ],
)
def test_angle_distance_table(a, b, order, expected):
    assert abs(float(p3.se2.angle_distance(a, b, order)) - expected) < 1e-12


@given(st.lists(st.floats(-50, 50), min_size=1, max_size=30), st.floats(-50, 50), st.integers(1, 8))
def test_angle_distance_broadcasts_symmetric_and_bounded(a, b, order):
    d = p3.se2.angle_distance(np.array(a), b, order)
    assert d.shape == (len(a),)
    np.testing.assert_allclose(d, p3.se2.angle_distance(b, np.array(a), order), atol=1e-9)
    assert np.all(d >= 0) and np.all(d <= math.pi / order + 1e-12)


def test_wrap_angle_keeps_shape():
    w = p3.se2.wrap_angle(np.linspace(-20, 20, 24).reshape(2, 3, 4))
    assert w.shape == (2, 3, 4)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(w, ref.wrap_angle(np.linspace(-20, 20, 24).reshape(2, 3, 4)), atol=1e-12)


def test_fortran_ordered_pose_arrays():
    rng = np.random.default_rng(2)
    a = rng.uniform(-3, 3, (7, 3))
    b = rng.uniform(-3, 3, (7, 3))
    np.testing.assert_array_equal(p3.se2.compose(np.asfortranarray(a), b.T.copy().T), p3.se2.compose(a, b))
    pose = SE2(0.1, 0.2, 0.3)
    pts = rng.uniform(-1, 1, (5, 2))
    np.testing.assert_array_equal(pose.transform_points(np.asfortranarray(pts)), pose.transform_points(pts))
