"""Fuse the three default cameras' view of a flat table with one box into a heightmap and print where the
box is. The depth images are ray-cast analytically here; on a robot they come from the cameras.

    python examples/fuse_cameras.py
"""

import numpy as np

import p3


def table_with_box(cam: p3.Camera, lo=(0.45, -0.05), hi=(0.55, 0.05), top=0.04) -> np.ndarray:
    h, w = cam.image_size
    k, pose = cam.intrinsics, cam.pose
    v, u = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones((h, w))], -1) @ pose[:3, :3].T
    origin = pose[:3, 3]
    depth = -origin[2] / rays[..., 2]  # the table, z = 0
    t = (top - origin[2]) / rays[..., 2]
    hit = origin[:2] + t[..., None] * rays[..., :2]
    on_box = np.all((hit >= lo) & (hit <= hi), axis=-1)
    return np.where(on_box, t, depth).astype(np.float32)


def main() -> None:
    ws = p3.Workspace()
    cameras = p3.cameras.ravens_default()
    depths = [table_with_box(c) for c in cameras]
    colors = [np.full((*c.image_size, 3), 128, np.uint8) for c in cameras]
    height, _ = p3.projection.fuse(cameras, colors, depths, ws)
    rows, cols = np.nonzero(height > 0.02)
    corners = ws.pixel_to_world(np.array([[rows.min(), cols.min()], [rows.max(), cols.max()]]))
    print(f"heightmap {height.shape}, max height {height.max() * 1000:.1f} mm")
    print(f"box seen from x = {corners[0, 0]:.3f} to {corners[1, 0]:.3f} m, y = {corners[0, 1]:.3f} to {corners[1, 1]:.3f} m")


if __name__ == "__main__":
    main()
