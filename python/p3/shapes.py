"""The object library: footprints, heights, colours and rotational symmetries of every object of the
block-insertion and assembling-kits tasks. Sizes are listed in the README's object table."""

from __future__ import annotations

from ._core import ShapeInfo, shape_info, shape_names, task_shapes

__all__ = ["INSERTION", "KIT_TEST", "KIT_TRAIN", "ShapeInfo", "get", "names"]

INSERTION, KIT_TRAIN, KIT_TEST = (tuple(names) for names in task_shapes())


def names() -> list[str]:
    """Every shape name, in library order."""
    return shape_names()


def get(name: str) -> ShapeInfo:
    """The shape called `name`; an unknown name raises `p3.UnknownNameError` listing the known ones."""
    return shape_info(name)
