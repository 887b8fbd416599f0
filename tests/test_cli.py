import subprocess
import sys

import p3
from p3.cli import main


def test_help_runs_as_a_console_script():
    out = subprocess.run(["p3", "--help"], capture_output=True, text=True, check=True).stdout
    assert "usage: p3" in out


def test_module_entry_point_and_version():
    out = subprocess.run([sys.executable, "-m", "p3.cli", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == p3.__version__


def test_info_prints_the_workspace(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "(320, 160)" in out and "camera front" in out
