import math

import numpy as np
import pytest

import numpy_reference as ref
import p3
from p3 import Camera, Workspace


def look_at(position, target, size=(60, 80), f=70.0):
    """A camera at `position` whose optical axis points at `target` (optical frame: x right, y down)."""
    position, target = np.asarray(position, float), np.asarray(target, float)
    z = target - position
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = position
    h, w = size
    k = [[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]]
    return Camera(k, pose, size)


def box_scene_depth(cam, box_min, box_max, box_height):
    """Depth of a table (z = 0) with the top face of a box, ray-cast analytically in numpy."""
    h, w = cam.image_size
    k, pose = cam.intrinsics, cam.pose
    v, u = np.mgrid[0:h, 0:w].astype(float)
    yn = (v - k[1, 2]) / k[1, 1]
    xn = (u - k[0, 2]) / k[0, 0]
    dirs = np.stack([xn, yn, np.ones_like(xn)], -1) @ pose[:3, :3].T  # world direction per unit depth
    origin = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (box_height - origin[2]) / dirs[..., 2]
        t_table = -origin[2] / dirs[..., 2]
    hit = origin[:2] + t_top[..., None] * dirs[..., :2]
    on_top = np.all((hit >= box_min) & (hit <= box_max), axis=-1) & (t_top > 0)
    depth = np.where(on_top, t_top, t_table)
    return np.where(depth > 0, depth, 0.0).astype(np.float32)


def test_depth_to_points_matches_reference():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 2.0, (48, 64))
    depth[rng.random(depth.shape) < 0.1] = 0.0
    depth[0, 0], depth[0, 1], depth[0, 2] = np.nan, np.inf, -1.0
    k = np.array([[50.0, 0.5, 31.5], [0.0, 52.0, 23.5], [0.0, 0.0, 1.0]])
    got = p3.projection.depth_to_points(depth, k)
    assert got.shape == (48, 64, 3) and got.dtype == np.float64
    np.testing.assert_array_equal(got, ref.depth_to_points(depth, k))
    assert np.isnan(got[0, :3]).all()


def test_depth_to_points_accepts_float32_and_strided_input():
    depth = np.ones((40, 60), np.float32)[::2, ::3]  # not contiguous
    k = [[30.0, 0, 10], [0, 30.0, 10], [0, 0, 1]]
    np.testing.assert_array_equal(p3.projection.depth_to_points(depth, k), ref.depth_to_points(depth, k))


@pytest.mark.parametrize("seed", range(5))
def test_heightmap_matches_reference_on_random_points(seed):
    rng = np.random.default_rng(seed)
    ws = Workspace()
    n = 20_000
    points = np.c_[rng.uniform(0.2, 0.8, n), rng.uniform(-0.55, 0.55, n), rng.uniform(-0.05, 0.3, n)]
    points[rng.random(n) < 0.01] = np.nan
    # Exact duplicates exercise the tie rule.
    points[n // 2 :: 97] = points[n // 2]
    colors = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    height, color = p3.projection.heightmap(points, colors, ws)
    h_ref, c_ref = ref.heightmap(points, colors, ws.bounds, ws.pixel_size, ws.shape)
    assert height.dtype == np.float32 and color.dtype == np.uint8
    np.testing.assert_array_equal(height, h_ref)
    np.testing.assert_array_equal(color, c_ref)


def test_heightmap_keeps_highest_point_and_bounds_are_half_open():
    ws = Workspace()
    x, y = ws.pixel_to_world([[10, 20]])[0]
    points = [[x, y, 0.01], [x, y, 0.05], [x, y, 0.03], [0.75, 0.0, 0.1], [0.5, 0.5, 0.1], [0.5, 0.0, 0.28]]
    colors = np.array([[1] * 3, [2] * 3, [3] * 3, [4] * 3, [5] * 3, [6] * 3], np.uint8)
    height, color = p3.projection.heightmap(points, colors, ws)
    assert height[10, 20] == np.float32(0.05) and tuple(color[10, 20]) == (2, 2, 2)
    assert np.count_nonzero(height) == 1


@pytest.mark.parametrize("seed", range(4))
def test_fuse_matches_reference_on_random_cameras(seed):
    rng = np.random.default_rng(100 + seed)
    ws = Workspace()
    cams, colors, depths = [], [], []
    for _ in range(3):
        position = [rng.uniform(0.0, 1.0), rng.uniform(-0.6, 0.6), rng.uniform(0.5, 1.0)]
        target = [rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4), 0.0]
        cam = look_at(position, target)
        depth = box_scene_depth(cam, [0.4, -0.1], [0.5, 0.05], 0.04)
        depth += rng.normal(0, 0.002, depth.shape).astype(np.float32)
        depth[rng.random(depth.shape) < 0.05] = np.nan
        cams.append(cam)
        depths.append(depth)
        colors.append(rng.integers(0, 256, (*cam.image_size, 3), dtype=np.uint8))
    height, color = p3.projection.fuse(cams, colors, depths, ws)
    h_ref, c_ref = ref.fuse(cams, colors, depths, ws.bounds, ws.pixel_size, ws.shape)
    np.testing.assert_array_equal(height, h_ref)
    np.testing.assert_array_equal(color, c_ref)


def test_fused_default_cameras_see_a_box_on_the_table():
    ws = Workspace()
    cams = p3.cameras.ravens_default()
    box_min, box_max, box_h = np.array([0.45, -0.05]), np.array([0.55, 0.05]), 0.04
    depths = [box_scene_depth(c, box_min, box_max, box_h) for c in cams]
    colors = [np.full((*c.image_size, 3), 80 * (i + 1), np.uint8) for i, c in enumerate(cams)]
    height, color = p3.projection.fuse(cams, colors, depths, ws)
    xy = ws.pixel_to_world(np.argwhere(np.ones(ws.shape, bool)))
    inside = np.all((xy > box_min + 0.01) & (xy < box_max - 0.01), axis=1).reshape(ws.shape)
    outside = np.any((xy < box_min - 0.01) | (xy > box_max + 0.01), axis=1).reshape(ws.shape)
    np.testing.assert_allclose(height[inside], box_h, atol=1e-5)
    assert np.all(height[outside] < 1e-5)
    # Every camera sees the box top; each cell's colour is that of one camera.
    assert set(np.unique(color[inside][:, 0])) <= {80, 160, 240}
    assert np.all(color[inside] != 0)


def test_default_cameras_match_ravens_configuration():
    cams = p3.cameras.ravens_default()
    assert [c.image_size for c in cams] == [(480, 640)] * 3
    np.testing.assert_array_equal(cams[0].intrinsics, [[450, 0, 320], [0, 450, 240], [0, 0, 1]])
    np.testing.assert_allclose([c.pose[:3, 3] for c in cams], [[1, 0, 0.75], [0, 0.5, 0.75], [0, -0.5, 0.75]])
    for c in cams:
        r = c.pose[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert r[2, 2] < -0.5  # optical axis points down
    # Front camera: Euler (pi/4, pi, -pi/2), R = Rz Ry Rx; its optical axis is (-1, 0, -1)/sqrt(2).
    np.testing.assert_allclose(cams[0].pose[:3, 2], [-math.sqrt(0.5), 0, -math.sqrt(0.5)], atol=1e-12)


def test_camera_attributes_round_trip():
    k = np.array([[400.0, 0, 100], [0, 410.0, 80], [0, 0, 1]])
    pose = np.eye(4)
    pose[:3, 3] = [0.1, 0.2, 0.3]
    cam = Camera(k, pose, (160, 200))
    np.testing.assert_array_equal(cam.intrinsics, k)
    np.testing.assert_array_equal(cam.pose, pose)
    assert cam.image_size == (160, 200)
