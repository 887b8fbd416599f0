"""p3: precise planar pick-and-place with Transporter Networks.

The geometry (SE(2), the workspace grid, RGB-D projection, the object library, grasp segments, the
oracle and the error metrics) is computed in a Rust core, `p3._core`;
this package wraps it with checked, documented Python functions. `p3.Policy` is a trained model to
deploy (`p3.policy`; loaded on first use, so that `import p3` does not load torch).
"""

from . import cameras, metrics, projection, se2, shapes, sim
from ._core import (
    SE2,
    Camera,
    DTypeError,
    GraspSegment,
    Gripper,
    InvalidParameterError,
    NonFiniteError,
    Oracle,
    P3Error,
    Scene,
    ShapeError,
    ShapeInfo,
    UnknownNameError,
    Workspace,
    __version__,
)
from .sim import make_env

__all__ = [
    "Action",
    "Policy",
    "SE2",
    "Camera",
    "DTypeError",
    "GraspSegment",
    "Gripper",
    "InvalidParameterError",
    "NonFiniteError",
    "Oracle",
    "P3Error",
    "Scene",
    "ShapeError",
    "ShapeInfo",
    "UnknownNameError",
    "Workspace",
    "__version__",
    "cameras",
    "make_env",
    "metrics",
    "projection",
    "se2",
    "shapes",
    "sim",
]


def __getattr__(name: str):
    if name in ("Action", "Policy"):
        from . import policy

        return getattr(policy, name)
    raise AttributeError(f"module 'p3' has no attribute {name!r}")
