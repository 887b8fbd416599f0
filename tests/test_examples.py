"""The examples run and print what they say they compute."""

import re
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).parents[1] / "examples"


def run(name: str, capsys, monkeypatch) -> str:
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / name)])  # as `python examples/NAME` runs it, no arguments
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    return capsys.readouterr().out


def test_every_example_has_a_check():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(CHECKS)


def check_fuse_cameras(out: str) -> None:
    # The example's box spans x 0.45 to 0.55 m, y -0.05 to 0.05 m and is 40 mm tall; the fused
    # heightmap must find it within a pixel (3.125 mm) of its sides.
    assert "heightmap (320, 160), max height 40.0 mm" in out
    found = re.search(r"x = ([-\d.]+) to ([-\d.]+) m, y = ([-\d.]+) to ([-\d.]+) m", out)
    assert found, out
    x0, x1, y0, y1 = map(float, found.groups())
    for got, want in ((x0, 0.45), (x1, 0.55), (y0, -0.05), (y1, 0.05)):
        assert abs(got - want) <= 0.0032, out


def check_robot_adapter(out: str) -> None:
    # Two recorded cube episodes, one pick-and-place each, taught through the adapter and acted on.
    assert "taught 2 set-ups from" in out and ": 2 samples, checkpoint step-000004.pt" in out, out
    confidence = float(re.search(r"confidence ([\d.]+)", out).group(1))
    assert 0 < confidence <= 1


CHECKS = {"fuse_cameras.py": check_fuse_cameras, "robot_adapter.py": check_robot_adapter}


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_example_prints_what_it_computes(name, capsys, monkeypatch):
    CHECKS[name](run(name, capsys, monkeypatch))
