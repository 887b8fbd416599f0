"""The continuous grid coordinates and rotations agree with the core's workspace and SE(2), for
numbers, numpy arrays and tensors alike."""

import math

import numpy as np
import torch
from hypothesis import example, given
from hypothesis import strategies as st

import p3
from p3.grid import from_continuous, off_workspace, rotate, to_continuous

WS = p3.Workspace()
xs = st.floats(0.25, 0.7499, allow_nan=False)
ys = st.floats(-0.5, 0.4999, allow_nan=False)


@given(xs, ys)
def test_floor_of_continuous_is_the_cores_pixel_and_the_round_trip_is_exact(x, y):
    row, col = to_continuous(x, y, WS.bounds, WS.pixel_size)
    assert [math.floor(row), math.floor(col)] == WS.world_to_pixel([[x, y]])[0].tolist()
    np.testing.assert_allclose(from_continuous(row, col, WS.bounds, WS.pixel_size), (x, y), atol=1e-12)


@given(st.floats(0.2, 0.8, allow_nan=False), st.floats(-0.55, 0.55, allow_nan=False))
@example(0.25, -0.5)  # the first corner is on it, the far edges are not (half-open)
@example(0.75, 0.0)
@example(0.5, 0.5)
@example(0.5, math.nextafter(0.5, 0))  # inside the bounds, but the core's floor puts it on row 320
def test_a_point_is_on_the_workspace_exactly_when_it_is_inside_its_bounds_and_on_one_of_the_cores_pixels(x, y):
    # The check every pose read from a robot, a recording or the browser goes through.
    row, col = WS.world_to_pixel([[x, y]])[0]
    on_a_pixel = 0 <= row < WS.shape[0] and 0 <= col < WS.shape[1]
    inside = 0.25 <= x < 0.75 and -0.5 <= y < 0.5
    problem = off_workspace(x, y, WS)
    assert (problem is None) == (on_a_pixel and inside)
    if problem:
        assert problem.startswith(f"({x:.4f}, {y:.4f}) m lies outside the workspace x in [0.25, 0.75), y in [-0.5, 0.5)")


def test_a_workspace_whose_pixels_overhang_its_bounds_still_refuses_points_past_them():
    ws = p3.Workspace([[0.0, 0.01], [0.0, 0.01], [0.0, 0.1]], 0.003)  # 4 x 4 pixels reaching 0.012
    assert ws.shape == (4, 4)
    assert off_workspace(0.0095, 0.0095, ws) is None
    assert off_workspace(0.0105, 0.005, ws) is not None and off_workspace(0.005, 0.0105, ws) is not None


def test_pixel_centres_are_the_cores_pixel_to_world():
    rc = np.array([[0, 0], [319, 159], [160, 3]])
    x, y = from_continuous(rc[:, 0] + 0.5, rc[:, 1] + 0.5, WS.bounds, WS.pixel_size)
    np.testing.assert_allclose(np.stack([x, y], 1), WS.pixel_to_world(rc), atol=1e-12)


@given(st.floats(-5, 5), st.floats(-1, 1), st.floats(-1, 1))
def test_rotate_is_the_rotation_of_se2_on_numbers_arrays_and_tensors(angle, dx, dy):
    expected = p3.se2.transform_points([0.0, 0.0, angle], [[dx, dy]])[0]
    np.testing.assert_allclose(rotate(dx, dy, angle), expected, atol=1e-12)
    np.testing.assert_allclose(np.stack(rotate(np.array([dx]), np.array([dy]), np.array([angle])), 1)[0], expected, atol=1e-12)
    t = rotate(torch.tensor([dx], dtype=torch.float64), torch.tensor([dy], dtype=torch.float64), torch.tensor([angle], dtype=torch.float64))
    np.testing.assert_allclose(torch.stack(t, 1)[0].numpy(), expected, atol=1e-12)
