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
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
