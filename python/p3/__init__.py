"""p3: precise planar pick-and-place with Transporter Networks.

The geometry (SE(2), the workspace grid, RGB-D projection) is computed in a Rust core, `p3._core`;
this package wraps it with checked, documented Python functions.
"""

from . import cameras, projection, se2
from ._core import (
    SE2,
    Camera,
    DTypeError,
    InvalidParameterError,
    NonFiniteError,
    P3Error,
    ShapeError,
    Workspace,
    __version__,
)

__all__ = [
    "SE2",
    "Camera",
    "DTypeError",
    "InvalidParameterError",
    "NonFiniteError",
    "P3Error",
    "ShapeError",
    "Workspace",
    "__version__",
    "cameras",
    "projection",
    "se2",
]
