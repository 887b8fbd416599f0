"""Garbage in, a clear exception out: never a panic (pyo3's PanicException derives from BaseException,
so `pytest.raises(Exception)` would not catch it) and never a crash."""

import numpy as np
import pytest

import p3
from p3 import SE2, Camera, Workspace

K = np.array([[450.0, 0, 320], [0, 450.0, 240], [0, 0, 1]])
NAN = float("nan")


def good_camera(size=(4, 5)):
    return Camera(K, np.eye(4), size)


CASES = [
    # (description, call, exception type, fragment of the message)
    ("NaN pose", lambda: SE2(NAN, 0, 0), p3.NonFiniteError, "finite"),
    ("inf theta", lambda: SE2(0, 0, float("inf")), p3.NonFiniteError, "finite"),
    ("string pose", lambda: SE2("a", 0, 0), TypeError, "must be real number"),
    ("ragged poses", lambda: p3.se2.compose(np.zeros((4, 2)), np.zeros((4, 3))), p3.ShapeError, "expected shape (N, 3)"),
    ("3-D poses", lambda: p3.se2.inverse(np.zeros((2, 3, 3))), p3.ShapeError, "(N, 3)"),
    ("mismatched batch", lambda: p3.se2.compose(np.zeros((4, 3)), np.zeros((5, 3))), p3.ShapeError, "expected shape 4 rows (as a)"),
    ("NaN in batch", lambda: p3.se2.inverse([[0, NAN, 0]]), p3.NonFiniteError, "finite"),
    ("string poses", lambda: p3.se2.compose(["a", "b", "c"], [0, 0, 0]), p3.DTypeError, "dtype"),
    ("complex poses", lambda: p3.se2.inverse(np.zeros(3, complex)), p3.DTypeError, "dtype"),
    ("nested ragged list", lambda: p3.se2.inverse([[0, 0, 0], [0, 0]]), p3.ShapeError, "could not read an array"),
    ("points not (N, 2)", lambda: SE2().transform_points(np.zeros((3, 3))), p3.ShapeError, "(N, 2)"),
    ("NaN points", lambda: SE2().transform_points([[NAN, 0]]), p3.NonFiniteError, "points"),
    ("pose of wrong length", lambda: p3.se2.transform_points([0, 0], [[0, 0]]), p3.ShapeError, "pose: expected shape (3,)"),
    ("symmetry order 0", lambda: p3.se2.angle_distance(0.0, 1.0, 0), p3.InvalidParameterError, "order"),
    ("symmetry order float", lambda: p3.se2.angle_distance(0.0, 1.0, 2.5), p3.InvalidParameterError, "order"),
    ("angle NaN", lambda: p3.se2.angle_distance(NAN, 1.0, 1), p3.NonFiniteError, "finite"),
    ("not broadcastable", lambda: p3.se2.angle_distance(np.zeros(3), np.zeros(4)), p3.ShapeError, "broadcast"),
    ("shear matrix", lambda: SE2.from_matrix([[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), p3.InvalidParameterError, "rotation"),
    ("matrix 2x2", lambda: SE2.from_matrix(np.eye(2)), p3.ShapeError, "(3, 3)"),
    ("negative pixel size", lambda: Workspace(pixel_size=-1e-3), p3.InvalidParameterError, "pixel_size"),
    ("inverted bounds", lambda: Workspace(bounds=((1, 0), (0, 1), (0, 1))), p3.InvalidParameterError, "x_min"),
    ("bounds not pairs", lambda: Workspace(bounds=((0, 1, 2), (0, 1), (0, 1))), p3.InvalidParameterError, "bounds"),
    ("tiny pixel size", lambda: Workspace(pixel_size=1e-9), p3.InvalidParameterError, "metres"),
    ("xy not (N, 2)", lambda: Workspace().world_to_pixel(np.zeros(5)), p3.ShapeError, "xy: expected shape (N, 2)"),
    ("NaN xy", lambda: Workspace().world_to_pixel([[NAN, 0]]), p3.NonFiniteError, "xy must be finite"),
    ("singular intrinsics", lambda: Camera(np.zeros((3, 3)), np.eye(4), (4, 4)), p3.InvalidParameterError, "intrinsics"),
    ("zero focal length", lambda: Camera([[0, 0, 1], [0, 450, 1], [0, 0, 1]], np.eye(4), (4, 4)), p3.InvalidParameterError, "singular"),
    ("intrinsics 4x4", lambda: Camera(np.eye(4), np.eye(4), (4, 4)), p3.ShapeError, "intrinsics"),
    ("pose not rigid", lambda: Camera(K, np.diag([2.0, 1, 1, 1]), (4, 4)), p3.InvalidParameterError, "rotation"),
    ("pose NaN", lambda: Camera(K, np.full((4, 4), NAN), (4, 4)), p3.NonFiniteError, "pose must be finite"),
    ("negative image size", lambda: Camera(K, np.eye(4), (-4, 4)), p3.InvalidParameterError, "image_size"),
    ("empty image size", lambda: Camera(K, np.eye(4), (0, 4)), p3.InvalidParameterError, "image_size"),
    ("integer depth", lambda: p3.projection.depth_to_points(np.ones((4, 4), np.uint16), K), p3.DTypeError, "millimetres"),
    ("depth 3-D", lambda: p3.projection.depth_to_points(np.ones((4, 4, 1)), K), p3.ShapeError, "depth"),
    ("float colours", lambda: p3.projection.heightmap(np.zeros((2, 3)), np.zeros((2, 3))), p3.DTypeError, "uint8"),
    ("colour count", lambda: p3.projection.heightmap(np.zeros((2, 3)), np.zeros((3, 3), np.uint8)), p3.ShapeError, "colors"),
    ("points (N, 2)", lambda: p3.projection.heightmap(np.zeros((2, 2)), np.zeros((2, 3), np.uint8)), p3.ShapeError, "points"),
    (
        "image count",
        lambda: p3.projection.fuse([good_camera()], [], [np.zeros((4, 5), np.float32)]),
        p3.ShapeError,
        "per camera",
    ),
    (
        "depth size vs camera",
        lambda: p3.projection.fuse([good_camera()], [np.zeros((4, 5, 3), np.uint8)], [np.zeros((4, 6), np.float32)]),
        p3.ShapeError,
        "depths[0]",
    ),
    (
        "colour size vs camera",
        lambda: p3.projection.fuse([good_camera()], [np.zeros((5, 4, 3), np.uint8)], [np.zeros((4, 5), np.float32)]),
        p3.ShapeError,
        "colors[0]",
    ),
    (
        "not a camera",
        lambda: p3.projection.fuse(["cam"], [np.zeros((4, 5, 3), np.uint8)], [np.zeros((4, 5), np.float32)]),
        TypeError,
        "cameras[0]",
    ),
]


@pytest.mark.parametrize(("description", "call", "exc", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_a_clear_exception(description, call, exc, fragment):
    assert len(fragment) >= 4, f"{description}: match words that name the problem"
    with pytest.raises(exc) as info:
        call()
    assert fragment in str(info.value), f"{description}: {info.value}"


def test_p3_errors_are_value_errors():
    for cls in (p3.ShapeError, p3.DTypeError, p3.NonFiniteError, p3.InvalidParameterError):
        assert issubclass(cls, p3.P3Error) and issubclass(cls, ValueError)


def test_the_binding_checks_shapes_itself():
    """Calls that skip the Python wrappers still get errors, not panics."""
    from p3 import _core

    with pytest.raises(p3.ShapeError):
        _core.se2_compose(np.zeros((2, 4)), np.zeros((2, 3)))
    with pytest.raises(p3.ShapeError):
        _core.heightmap(np.zeros((2, 3)), np.zeros((1, 3), np.uint8), Workspace())
    with pytest.raises(TypeError):
        _core.heightmap(np.zeros((2, 3)), np.zeros((2, 3)), Workspace())
    with pytest.raises(p3.ShapeError):
        _core.fuse([good_camera()], [np.zeros((4, 5, 3), np.uint8)], [np.zeros(20, np.float32)], Workspace())


SCENE_CASES = [
    ("empty scene", lambda: p3.Scene(objects=[]), p3.InvalidParameterError, "at least one object"),
    ("unknown shape", lambda: p3.Scene(objects=[("blob", SE2())]), p3.UnknownNameError, "known"),
    ("bad gripper", lambda: p3.Gripper(pad_width=-0.01), p3.InvalidParameterError, "pad_width"),
    ("gripper clearance", lambda: p3.Gripper(approach_clearance=0.06), p3.InvalidParameterError, "approach_clearance"),
    ("picks (N, 2)", lambda: p3.metrics.attention_error(_cube_scene(), np.zeros((3, 2))), p3.ShapeError, "(N, 3)"),
    ("NaN pick", lambda: p3.metrics.attention_error(_cube_scene(), [[NAN, 0, 0]]), p3.NonFiniteError, "finite"),
    ("string picks", lambda: p3.metrics.attention_error(_cube_scene(), "abc"), p3.DTypeError, "dtype"),
    ("object index", lambda: p3.metrics.transport_error(_cube_scene(), 5, SE2(), [[0, 0, 0]]), p3.InvalidParameterError, "index 5"),
    ("no target", lambda: p3.metrics.execution_error(_cube_scene(targets=False), 0, [[0, 0, 0]]), p3.InvalidParameterError, "no free target"),
    ("true pick shape", lambda: p3.metrics.transport_error(_cube_scene(), 0, [0, 0], [[0, 0, 0]]), p3.ShapeError, "true_pick"),
    ("place poses index", lambda: _cube_scene().place_poses(3, SE2()), p3.InvalidParameterError, "index 3"),
    ("oracle place index", lambda: p3.Oracle(_cube_scene()).sample_place(2, SE2()), p3.InvalidParameterError, "index 2"),
]


def _cube_scene(targets=True):
    return p3.Scene(objects=[("cube", SE2(0.4, 0.0, 0.0))], targets=[("cube", SE2(0.6, 0.0, 0.0))] if targets else [])


@pytest.mark.parametrize(("description", "call", "exc", "fragment"), SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_bad_scene_input_raises_a_clear_exception(description, call, exc, fragment):
    assert len(fragment) >= 4, f"{description}: match words that name the problem"
    with pytest.raises(exc) as info:
        call()
    assert fragment in str(info.value), f"{description}: {info.value}"
