import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import p3


def test_default_is_ravens_grid():
    ws = p3.Workspace()
    assert ws.shape == (320, 160)
    assert ws.pixel_size == 0.003125
    assert ws.bounds == ((0.25, 0.75), (-0.5, 0.5), (0.0, 0.28))
    assert pickle.loads(pickle.dumps(ws)) == ws


def test_floor_and_pixel_centres():
    ws = p3.Workspace()
    rc = ws.world_to_pixel([[0.25, -0.5], [0.7499999, 0.4999999], [0.26, 0.0]])
    assert rc.dtype == np.int64
    np.testing.assert_array_equal(rc, [[0, 0], [319, 159], [160, 3]])
    np.testing.assert_allclose(ws.pixel_to_world([[0, 0]]), [[0.25 + 0.0015625, -0.5 + 0.0015625]])


def test_outside_points_map_outside_the_grid():
    ws = p3.Workspace()
    np.testing.assert_array_equal(ws.world_to_pixel([[0.2, -0.6]]), [[-32, -16]])


@given(st.integers(0, 319), st.integers(0, 159))
def test_pixel_world_pixel_round_trip(row, col):
    ws = p3.Workspace()
    np.testing.assert_array_equal(ws.world_to_pixel(ws.pixel_to_world([[row, col]])), [[row, col]])


@given(st.floats(0.25, 0.75, exclude_max=True), st.floats(-0.5, 0.5, exclude_max=True))
def test_world_pixel_world_stays_within_half_a_pixel(x, y):
    ws = p3.Workspace()
    back = ws.pixel_to_world(ws.world_to_pixel([[x, y]]))
    assert np.all(np.abs(back - [[x, y]]) <= ws.pixel_size / 2 + 1e-12)


def test_custom_workspace():
    ws = p3.Workspace(bounds=((0, 0.4), (0, 0.2), (0, 0.1)), pixel_size=0.005)
    assert ws.shape == (40, 80)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"pixel_size": -0.003}, "pixel_size"),
        ({"pixel_size": 0.0}, "pixel_size"),
        ({"pixel_size": float("nan")}, "pixel_size"),
        ({"bounds": ((0.75, 0.25), (-0.5, 0.5), (0, 0.28))}, "x_min must be < x_max"),
        ({"bounds": ((0.25, 0.75), (-0.5, 0.5))}, "bounds"),
        ({"bounds": ((0.25, 0.75), (-0.5, 0.5), (0, float("inf")))}, "bounds"),
    ],
)
def test_invalid_workspaces(kwargs, match):
    with pytest.raises(p3.P3Error, match=match):
        p3.Workspace(**kwargs)


def test_fortran_ordered_and_strided_inputs_are_read_in_logical_order():
    ws = p3.Workspace()
    rc = np.argwhere(np.ones((3, 4), bool))  # np.argwhere returns a Fortran-ordered array
    assert not rc.flags.c_contiguous
    expected = ws.pixel_to_world(np.ascontiguousarray(rc))
    np.testing.assert_array_equal(ws.pixel_to_world(rc), expected)
    np.testing.assert_array_equal(ws.pixel_to_world(np.asfortranarray(rc.astype(float))), expected)
    xy = np.asfortranarray(expected)
    np.testing.assert_array_equal(ws.world_to_pixel(xy), rc)
    np.testing.assert_array_equal(ws.world_to_pixel(np.repeat(expected, 2, axis=0)[::2]), rc)
