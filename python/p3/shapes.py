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


def _extent_mm(shape: ShapeInfo) -> tuple[float, float]:
    outline = shape.outline
    size = outline.max(axis=0) - outline.min(axis=0)
    return float(size[0] * 1000), float(size[1] * 1000)


def table_markdown() -> str:
    """The object table of the README, made from the library itself (`p3 shapes` prints it)."""
    rows = [
        "| object | used in | extent x x y (mm) | height (mm) | area (cm2) | circumradius (mm) | symmetry |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names():
        s = get(name)
        used = [label for label, group in (("insertion", INSERTION), ("kits", KIT_TRAIN), ("kits unseen", KIT_TEST)) if name in group]
        w, h = _extent_mm(s)
        sym = "continuous" if s.symmetry_order is None else str(s.symmetry_order)
        rows.append(
            f"| {name} | {', '.join(used)} | {w:.1f} x {h:.1f} | {s.height * 1000:.0f} | {s.area * 1e4:.1f} | "
            f"{s.circumradius * 1000:.1f} | {sym} |"
        )
    return "\n".join(rows)
