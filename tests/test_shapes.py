from pathlib import Path

import numpy as np
import pytest

import p3

README = Path(__file__).parents[1] / "README.md"


def test_task_families_name_library_shapes():
    assert p3.shapes.INSERTION == ("l", "t", "cuboid", "long-cuboid", "double-l", "cube", "cross")
    assert p3.shapes.KIT_TRAIN == ("cube", "long-cuboid", "t", "cross", "u", "double-l", "parallelogram")
    assert p3.shapes.KIT_TEST == ("cuboid", "l", "ring", "hexagon")
    assert set(p3.shapes.INSERTION + p3.shapes.KIT_TRAIN + p3.shapes.KIT_TEST) == set(p3.shapes.names())


@pytest.mark.parametrize(
    ("name", "order"),
    [("l", 1), ("t", 1), ("u", 1), ("cuboid", 2), ("long-cuboid", 2), ("double-l", 2), ("parallelogram", 2),
     ("cube", 4), ("cross", 4), ("hexagon", 6), ("ring", None)],
)
def test_symmetry_orders(name, order):
    assert p3.shapes.get(name).symmetry_order == order


def test_shape_info_geometry():
    cube = p3.shapes.get("cube")
    assert cube.outline.shape == (4, 2) and cube.holes == []
    np.testing.assert_allclose(np.abs(cube.outline), 0.02)
    assert cube.area == pytest.approx(0.0016) and cube.height == 0.04
    ring = p3.shapes.get("ring")
    assert len(ring.holes) == 1 and ring.area == pytest.approx(np.pi * (0.035**2 - 0.02**2), rel=0.01)
    assert "ring" in repr(ring)


def test_unknown_names_list_the_known_ones():
    with pytest.raises(p3.UnknownNameError, match="known: l, t, cuboid"):
        p3.shapes.get("sphere")
    with pytest.raises(p3.UnknownNameError, match="sphere"):
        p3.Scene(objects=[("sphere", p3.SE2())])


def test_readme_object_table_matches_the_library():
    assert p3.shapes.table_markdown() in README.read_text(), "regenerate the README table with `p3 shapes`"
