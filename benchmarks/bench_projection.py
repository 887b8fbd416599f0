"""Fusion of the three default cameras (480x640 each) into the 320x160 heightmap, and SE(2) compose /
transform on 10^6 poses: p3 against the plain numpy reference, side by side in one run.

    python benchmarks/bench_projection.py
"""

from __future__ import annotations

import os

import numpy as np
from _common import best_time, numpy_reference, report

import p3


def scene_images(cams, rng):
    """Depth of a table with a few boxes, ray-cast in numpy, with sensor noise and dropouts."""
    depths, colors = [], []
    boxes = [((0.35, -0.2), (0.42, -0.12), 0.04), ((0.5, 0.1), (0.6, 0.16), 0.06)]
    for cam in cams:
        h, w = cam.image_size
        k, pose = cam.intrinsics, cam.pose
        v, u = np.mgrid[0:h, 0:w].astype(float)
        dirs = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones((h, w))], -1) @ pose[:3, :3].T
        o = pose[:3, 3]
        depth = -o[2] / dirs[..., 2]
        for lo, hi, top in boxes:
            t = (top - o[2]) / dirs[..., 2]
            hit = o[:2] + t[..., None] * dirs[..., :2]
            on = np.all((hit >= lo) & (hit <= hi), -1)
            depth = np.where(on & (t < depth), t, depth)
        depth = (depth + rng.normal(0, 0.001, depth.shape)).astype(np.float32)
        depth[rng.random(depth.shape) < 0.02] = 0.0
        depths.append(depth)
        colors.append(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    return colors, depths


def main() -> None:
    rng = np.random.default_rng(0)
    ws = p3.Workspace()
    cams = p3.cameras.ravens_default()
    colors, depths = scene_images(cams, rng)

    ours = p3.projection.fuse(cams, colors, depths, ws)
    theirs = numpy_reference.fuse(cams, colors, depths, ws.bounds, ws.pixel_size, ws.shape)
    assert all(np.array_equal(a, b) for a, b in zip(ours, theirs)), "p3 and the reference disagree"

    print(f"threads: {os.cpu_count()} cores, numpy {np.__version__}")
    print("| operation | p3 | numpy | speed-up |")
    print("|---|---|---|---|")
    report(
        "fuse 3 cameras 480x640 -> 320x160",
        best_time(lambda: p3.projection.fuse(cams, colors, depths, ws)),
        best_time(lambda: numpy_reference.fuse(cams, colors, depths, ws.bounds, ws.pixel_size, ws.shape), repeats=3),
    )

    n = 1_000_000
    a = rng.uniform(-1, 1, (n, 3))
    b = rng.uniform(-1, 1, (n, 3))
    np.testing.assert_allclose(p3.se2.compose(a, b), numpy_reference.se2_compose(a, b), atol=1e-12)
    report(
        "SE(2) compose, 10^6 pose pairs",
        best_time(lambda: p3.se2.compose(a, b)),
        best_time(lambda: numpy_reference.se2_compose(a, b)),
    )
    pose = p3.SE2(0.1, 0.2, 0.3)
    pts = rng.uniform(-1, 1, (n, 2))
    report(
        "SE(2) transform, 10^6 points",
        best_time(lambda: pose.transform_points(pts)),
        best_time(lambda: numpy_reference.se2_transform_points(pose.as_array(), pts)),
    )


if __name__ == "__main__":
    main()
