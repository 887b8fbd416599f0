"""Generated array arguments for the Python API: random shapes, dtypes, strides and values (NaN, inf,
huge, negative zero). Every call either returns arrays of the documented shape (finite where the
input was) or raises a P3Error (or TypeError) that names the argument: never another exception, a
panic or a crash."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import p3

DTYPES = [np.float64, np.float32, np.int64, np.int8, np.uint8, np.bool_, np.complex128, np.float16]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 5e-324, 0.5, 3.0]),
)


@st.composite
def arrays(draw, min_dims=0, max_dims=3, max_side=5):
    """An array of any dtype and shape, sometimes a strided or transposed view of a larger one."""
    dtype = draw(st.sampled_from(DTYPES))
    shape = draw(hnp.array_shapes(min_dims=min_dims, max_dims=max_dims, min_side=0, max_side=max_side))
    # Float elements of the dtype's own width (wider ones would overflow while being stored).
    kind, bits = np.dtype(dtype).kind, 8 * np.dtype(dtype).itemsize
    elements = VALUES if dtype == np.float64 else st.floats(width=bits) if kind == "f" else None
    a = draw(hnp.arrays(dtype, shape, elements=elements))
    view = draw(st.sampled_from(["plain", "strided", "transposed", "fortran"]))
    if view == "strided" and a.ndim >= 1:
        a = np.repeat(a, 2, axis=0)[::2]
    elif view == "transposed":
        a = a.T
    elif view == "fortran":
        a = np.asfortranarray(a)
    return a


def rows_like(width: int):
    """Arrays that are mostly `(N, width)` floats, sometimes anything else."""
    good = st.integers(0, 6).flatmap(lambda n: hnp.arrays(np.float64, (n, width), elements=VALUES))
    return st.one_of(good, good.map(lambda a: a.T.copy().T), arrays())


def check_call(fn, *args, rows: int | None = None):
    """Calls `fn`; an exception must be a P3Error or TypeError whose message is not empty."""
    try:
        out = fn(*args)
    except (p3.P3Error, TypeError) as e:
        assert str(e), f"{type(e).__name__} without a message"
        return None
    if rows is not None:
        for o in out if isinstance(out, tuple) else (out,):
            assert len(o) == rows
    return out


SCENE = p3.Scene(
    objects=[("cube", p3.SE2(0.5, 0.0, 0.3)), ("l", p3.SE2(0.4, 0.2, -1.0))],
    targets=[("cube", p3.SE2(0.6, -0.2, 0.0)), ("l", p3.SE2(0.6, 0.25, 1.0))],
)
PICK = next(s for s in SCENE.grasp_segments() if s.object_index == 0).pose_at(0.5)

MAX_POSE_VALUE = 1e6  # metres and radians: the metrics' range (p3-core's metrics::MAX_POSE_VALUE)
fuzz = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def finite_rows(a, limit: float = np.inf) -> bool:
    """Whether `a` is `(N, 3)` (or one `(3,)` row of) real numbers, finite and within `limit`."""
    a = np.asarray(a)
    if a.dtype.kind not in "fiu" or a.shape[-1:] != (3,) or a.ndim not in (1, 2):
        return False
    a = a.astype(np.float64)
    return bool(np.isfinite(a).all() and (np.abs(a) <= limit).all())


@fuzz
@given(rows_like(3))
def test_metrics_take_any_array(picks):
    for fn, args in [
        (p3.metrics.attention_error, (SCENE, picks)),
        (p3.metrics.transport_error, (SCENE, 0, PICK, picks)),
        (p3.metrics.execution_error, (SCENE, 0, picks)),
    ]:
        out = check_call(fn, *args)
        if out is not None:
            assert finite_rows(picks, MAX_POSE_VALUE), f"{fn.__name__} accepted {picks.dtype} {picks.shape}"
            t, r, flag = out
            assert len(t) == len(np.atleast_2d(picks)) and np.isfinite(t).all() and np.isfinite(r).all() and flag.dtype == bool


@fuzz
@given(rows_like(3), rows_like(3))
def test_se2_batches_take_any_array(a, b):
    for fn, args in [
        (p3.se2.compose, (a, b)),
        (p3.se2.relative, (a, b)),
        (p3.se2.inverse, (a,)),
        (p3.se2.interpolate, (a, b, 0.25)),
    ]:
        out = check_call(fn, *args)
        if out is not None and finite_rows(a):
            assert out.shape[-1] == 3 and np.isfinite(out).all()


@fuzz
@given(arrays(), arrays(), st.integers(-2, 8))
def test_angle_functions_take_any_array(a, b, order):
    out = check_call(p3.se2.wrap_angle, a)
    if out is not None and np.asarray(a).dtype.kind in "fiub" and np.isfinite(np.asarray(a, dtype=np.float64)).all():
        assert (np.abs(out) <= math.pi).all()
    check_call(p3.se2.angle_distance, a, b, order)


@fuzz
@given(rows_like(2), arrays(max_dims=2))
def test_points_and_pixels_take_any_array(points, matrix):
    pose = p3.SE2(0.1, -0.2, 0.7)
    check_call(p3.se2.transform_points, pose, points)
    check_call(p3.se2.inverse_transform_points, pose, points)
    check_call(p3.SE2.from_matrix, matrix)
    ws = p3.Workspace()
    check_call(ws.world_to_pixel, points)
    check_call(ws.pixel_to_world, points)


@fuzz
@given(arrays(min_dims=0, max_dims=3, max_side=6), arrays(max_dims=2, max_side=4))
def test_projection_takes_any_array(depth, intrinsics):
    k = np.array([[40.0, 0, 3], [0, 40.0, 2], [0, 0, 1]])
    out = check_call(p3.projection.depth_to_points, depth, k)
    if out is not None:
        assert out.shape == (*np.shape(depth), 3)
    check_call(p3.projection.depth_to_points, np.ones((2, 3)), intrinsics)
    colors = np.zeros((len(depth) if np.ndim(depth) else 0, 3), np.uint8)
    out = check_call(p3.projection.heightmap, depth, colors)
    if out is not None:
        assert np.isfinite(out[0]).all()


@pytest.mark.parametrize("bad", [np.zeros((2, 3), dtype=object), np.array([["a", "b", "c"]]), [[1, 2, None]]])
def test_non_numeric_arrays_are_named_errors(bad):
    with pytest.raises((p3.P3Error, TypeError), match="picks"):
        p3.metrics.attention_error(SCENE, bad)


# Regressions of what the generators above found.


def test_complex_arrays_are_refused_not_cast():
    # numpy's cast used to drop the imaginary part with only a warning.
    with pytest.raises(p3.DTypeError, match="matrix"):
        p3.SE2.from_matrix(np.eye(3, dtype=complex))
    with pytest.raises(p3.DTypeError, match="points"):
        p3.SE2(0, 0, 0).transform_points(np.zeros((2, 2), dtype=complex))
    with pytest.raises(p3.DTypeError, match="xy"):
        p3.Workspace().world_to_pixel(np.zeros((1, 2), dtype=bool))


def test_overflowing_poses_are_errors_not_infinities():
    with pytest.raises(p3.NonFiniteError, match="overflow"):
        p3.se2.inverse([[1.5e308, 1.5e308, 1.5e308]])
    with pytest.raises(p3.InvalidParameterError, match="row 0"):
        p3.metrics.attention_error(SCENE, [[9.48e153, 9.48e153, 9.48e153]])
