"""User code named on the command line: `p3 teach --robot FILE.py:NAME` (or `MODULE:NAME`) loads the
robot adapter a user wrote, without making it part of an installed package."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from ._core import InvalidParameterError

__all__ = ["load_object", "make"]

_loaded: dict[Path, object] = {}  # one module per file, however many options name it


def load_object(spec: str, what: str) -> object:
    """The object `NAME` of `FILE.py:NAME` (a Python file, loaded as a module of its own) or of
    `MODULE:NAME` (an importable module). `what` names the option in errors."""
    source, sep, name = spec.rpartition(":")
    if not sep or not source or not name.isidentifier():
        raise InvalidParameterError(f"{what} {spec!r}: expected FILE.py:NAME or MODULE:NAME")
    if source.endswith(".py"):
        path = Path(source).resolve()
        if not path.is_file():
            raise InvalidParameterError(f"{what} {spec!r}: no file {path}")
        if path not in _loaded:
            module_name = f"p3_user_{path.stem}"
            loader = importlib.util.spec_from_file_location(module_name, path)
            module = importlib.util.module_from_spec(loader)
            sys.modules[module_name] = module  # dataclasses and pickling look modules up by name
            try:
                loader.loader.exec_module(module)
            except Exception as e:  # the user's code: any error, named with its file
                del sys.modules[module_name]
                raise InvalidParameterError(f"{what} {spec!r}: running {path} failed: {type(e).__name__}: {e}") from e
            _loaded[path] = module
        module = _loaded[path]
    else:
        try:
            module = importlib.import_module(source)
        except ImportError as e:
            raise InvalidParameterError(f"{what} {spec!r}: cannot import {source!r} ({e})") from e
    if not hasattr(module, name):
        raise InvalidParameterError(f"{what} {spec!r}: {source} has no {name!r}")
    return getattr(module, name)


def make(spec: str, what: str, *args: object) -> object:
    """`NAME(*args)` for the callable `spec` names (`load_object`); its failure is an error naming it."""
    factory = load_object(spec, what)
    if not callable(factory):
        raise InvalidParameterError(f"{what} {spec!r}: {type(factory).__name__} is not callable (a class or a function that returns the object)")
    try:
        return factory(*args)
    except Exception as e:  # the user's constructor
        raise InvalidParameterError(f"{what} {spec!r}: calling it with {len(args)} argument(s) failed: {type(e).__name__}: {e}") from e
