"""Camera set-ups. `ravens_default()` gives the three RealSense D415-like cameras ravens uses, so that
data rendered by p3's simulator and data recorded with that set-up look alike."""

from __future__ import annotations

from ._core import Camera, ravens_default_cameras

__all__ = ["Camera", "ravens_default"]


def ravens_default() -> list[Camera]:
    """Front (1, 0, 0.75), left (0, 0.5, 0.75) and right (0, -0.5, 0.75) cameras, 480x640 pixels,
    fx = fy = 450, cx = 320, cy = 240, all looking down at the default workspace."""
    return ravens_default_cameras()
