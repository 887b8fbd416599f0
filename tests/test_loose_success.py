"""ravens' loose success test beside p3's physical one: within 1 cm and 15 degrees of a target of the
object's shape, modulo its symmetry; kits score the fraction of objects."""

import math

import pytest

import p3
from p3.metrics import loose_success


def scene(offsets, shape="cube"):
    """One object per offset (dx m, dy m, dtheta rad) from its own target of the same shape."""
    objects, targets = [], []
    for k, (dx, dy, dt) in enumerate(offsets):
        target = p3.SE2(0.35 + 0.1 * k, 0.0, 0.3)
        targets.append((shape, target))
        objects.append((shape, p3.SE2(target.x + dx, target.y + dy, target.theta + dt)))
    return p3.Scene(objects=objects, targets=targets)


@pytest.mark.parametrize(
    "offset, inside",
    [((0.006, 0.0, 0.0), True), ((0.006, 0.007, 0.0), True), ((0.011, 0.0, 0.0), False), ((0.0, 0.0, math.radians(14)), True),
     ((0.0, 0.0, math.radians(16)), False), ((0.0, 0.0, math.radians(90 + 10)), True)],  # a cube turned by a quarter is in place
)
def test_one_object_is_in_place_within_1_cm_and_15_degrees_modulo_its_symmetry(offset, inside):
    assert loose_success(scene([offset])) == (1.0 if inside else 0.0)


def test_an_object_without_symmetry_has_no_quarter_turns():
    assert loose_success(scene([(0.0, 0.0, math.radians(90))], shape="l")) == 0.0


def test_a_kit_scores_the_fraction_of_its_objects():
    offsets = [(0, 0, 0), (0.02, 0, 0), (0, 0, 0.5), (0.001, 0.002, 0.01), (0, 0, 0)]
    assert loose_success(scene(offsets)) == pytest.approx(3 / 5)


def test_evaluate_reports_both_tests_per_episode_and_in_the_summary(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_closed_loop_oracle import OraclePolicy

    from p3.data import generate
    from p3.evaluation import evaluate_policy, format_table

    demos = generate("block-insertion-cube", 3, "test", tmp_path / "t", render="ortho", progress=False)
    result = evaluate_policy(OraclePolicy(), demos, progress=False)
    assert all(e["loose"] == 1.0 and e["success"] for e in result["episodes"])
    assert result["summary"]["loose_success_rate"] == 1.0
    assert "| 100% | 100% |" in format_table({"oracle": result})
