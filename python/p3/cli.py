"""The `p3` command. Each subcommand parses its arguments and calls library functions; no logic here."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def _info(args: argparse.Namespace) -> int:
    import numpy as np

    import p3

    ws = p3.Workspace()
    print(f"p3 {p3.__version__}")
    print(f"workspace: bounds {ws.bounds} m, pixel size {ws.pixel_size * 1000:g} mm, grid {ws.shape} (rows, cols)")
    for name, cam in zip(("front", "left", "right"), p3.cameras.ravens_default()):
        pos = np.round(cam.pose[:3, 3], 3).tolist()
        print(f"camera {name}: {cam.image_size[1]}x{cam.image_size[0]} px at {pos} m")
    return 0


def _shapes(args: argparse.Namespace) -> int:
    from p3.shapes import table_markdown

    print(table_markdown())
    return 0


def _demos(args: argparse.Namespace) -> int:
    from p3.data import generate

    root = generate(args.task, args.n, args.split, args.out, render=args.render, progress=not args.quiet)
    print(f"{args.n} {args.split} demonstrations of {args.task} in {root}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from p3.show import save_png

    print(save_png(args.task, args.seed, args.out, render=args.render))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3",
        description="Precise planar pick-and-place with Transporter Networks.",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    info = sub.add_parser("info", help="show the version, the default workspace and cameras")
    info.set_defaults(func=_info)
    shapes = sub.add_parser("shapes", help="print the object library as a markdown table (sizes in mm)")
    shapes.set_defaults(func=_shapes)

    demos = sub.add_parser("demos", help="write oracle demonstrations of a task to a directory")
    demos.add_argument("--task", required=True, help="task name, e.g. block-insertion-cube")
    demos.add_argument("--n", type=int, required=True, help="number of episodes")
    demos.add_argument("--split", choices=("train", "test"), default="train", help="train: even seeds, test: odd seeds")
    demos.add_argument("--out", required=True, help="output directory (resumes if it holds some episodes)")
    demos.add_argument("--render", choices=("cameras", "ortho"), default="cameras", help="observation rendering")
    demos.add_argument("--quiet", action="store_true", help="no progress bar")
    demos.set_defaults(func=_demos)

    show = sub.add_parser("show", help="draw a task's observation with grasp segments, a pick and the targets")
    show.add_argument("--task", required=True)
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--render", choices=("cameras", "ortho"), default="cameras")
    show.set_defaults(func=_show)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        import p3

        print(p3.__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 0
    from p3 import P3Error

    try:
        return int(args.func(args))
    except P3Error as e:
        # Bad input gets one clear line, not a traceback.
        print(f"p3 {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
