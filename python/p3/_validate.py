"""Argument checks shared by the Python wrappers: arrays come out C-contiguous with the dtype the core
expects, or a `p3.P3Error` subclass names the argument, what was expected and what came."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._core import DTypeError, InvalidParameterError, ShapeError

Shape = Sequence[int | None]


def _shape_text(shape: Sequence[int | None] | tuple[int, ...]) -> str:
    dims = ["N" if d is None else str(d) for d in shape]
    return f"({dims[0]},)" if len(dims) == 1 else "(" + ", ".join(dims) + ")"


def check_shape(a: np.ndarray, name: str, shape: Shape) -> None:
    if a.ndim != len(shape) or any(e is not None and e != s for s, e in zip(a.shape, shape)):
        raise ShapeError(f"{name}: expected shape {_shape_text(shape)}, got {_shape_text(a.shape)}")


def float_array(x: object, name: str, shape: Shape | None = None, dtype: type = np.float64) -> np.ndarray:
    """A C-contiguous float array of `x`; integers and other floats are converted, anything else raises."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as e:  # ragged nested lists
        raise ShapeError(f"{name}: could not read an array ({e})") from None
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise DTypeError(f"{name}: expected a real numeric array, got dtype {a.dtype}")
    if shape is not None:
        check_shape(a, name, shape)
    return np.asarray(a, dtype=dtype, order="C")  # unlike ascontiguousarray, keeps 0-d arrays 0-d


def uint8_array(x: object, name: str, shape: Shape | None = None) -> np.ndarray:
    """A C-contiguous uint8 array; other dtypes raise rather than being silently rescaled or wrapped."""
    a = np.asarray(x)
    if a.dtype != np.uint8:
        raise DTypeError(f"{name}: expected dtype uint8 (colours 0..255), got {a.dtype}")
    if shape is not None:
        check_shape(a, name, shape)
    return np.asarray(a, order="C")


def int_at_least(x: object, name: str, minimum: int) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < minimum:
        raise InvalidParameterError(f"invalid {name}: expected an integer >= {minimum}, got {x!r}")
    return int(x)


def positive_int(x: object, name: str) -> int:
    return int_at_least(x, name, 1)
