"""Every `p3 ...` command in README.md's fenced code blocks parses with the CLI's own parser: a flag
renamed or removed in p3.cli, or mistyped in the README, fails here. Flags are matched whole (argparse
would take `--snapshot` for `--snapshots` until another flag starts the same)."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from p3.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```")
SEPARATORS = {"&&", "||", ";", "|"}
SHELLS = {"bash", "sh", "shell", "console"}


def readme_commands(text: str) -> list[tuple[int, list[str]]]:
    """(line number, argv after `p3`) of each p3 command in the fenced code blocks: lines continued with
    a backslash are joined, comments dropped, and a line of several commands (`a && p3 b`) split."""
    commands = []
    in_block, pending, start = False, "", 0
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line):
            # Shell blocks only: the layouts and Python blocks hold no commands.
            in_block, pending = (not in_block and line.strip().lstrip("`") in SHELLS), ""
            continue
        if not in_block:
            continue
        if not pending:
            start = number
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        words, pending = shlex.split(pending + line, comments=True), ""
        segment: list[str] = []
        for word in [*words, ";"]:
            if word not in SEPARATORS:
                segment.append(word)
                continue
            if segment and segment[0] == "p3":
                commands.append((start, segment[1:]))
            segment = []
    return commands


COMMANDS = readme_commands(README.read_text())


def strict_parser() -> argparse.ArgumentParser:
    """The CLI's own parser, which refuses abbreviated flags itself."""
    return build_parser()


def test_the_readme_has_commands_of_every_kind_it_documents():
    # The extraction itself: the README's walkthroughs run these (a broken extraction finds none).
    assert len(COMMANDS) >= 15
    assert {"demos", "train", "eval", "sweep", "analyze", "tables", "teach", "show", "quickstart"} <= {argv[0] for _, argv in COMMANDS}


def test_the_extraction_joins_continued_lines_and_drops_comments_and_other_commands():
    text = "```bash\npip install -e . && p3 info\np3 train --data d \\\n    --steps 5  # resumable\n```\np3 not --in-a-block\n"
    assert readme_commands(text) == [(2, ["info"]), (3, ["train", "--data", "d", "--steps", "5"])]


@pytest.mark.parametrize(
    "good,bad,flag",
    [
        ("train --data d --out m --snapshots 1000", "train --data d --out m --snapshot 1000", "--snapshot"),  # abbreviated
        ("eval --model m.pt --data d --turned-view", "eval --model m.pt --data d --turned-veiw", "--turned-veiw"),  # unknown
    ],
)
def test_abbreviated_and_unknown_flags_are_refused(good, bad, flag, capsys):
    assert strict_parser().parse_args(good.split()).command == good.split()[0]
    with pytest.raises(SystemExit):
        strict_parser().parse_args(bad.split())
    assert f"unrecognized arguments: {flag}" in capsys.readouterr().err


@pytest.mark.parametrize("line,argv", COMMANDS, ids=[f"line{n}-{argv[0]}" for n, argv in COMMANDS])
def test_a_readme_command_parses(line, argv, capsys):
    try:
        args = strict_parser().parse_args(argv)
    except SystemExit as e:
        pytest.fail(f"README.md line {line}: `p3 {shlex.join(argv)}` does not parse (exit {e.code}): {capsys.readouterr().err.strip()}")
    assert args.command == argv[0]
