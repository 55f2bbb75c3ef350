"""``locar convert SRC DST``: recording directory <-> protobuf log (.pblog), chosen by suffix."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("src", help="recording directory, or a .pblog file")
    parser.add_argument("dst", help="output: a .pblog file, or a recording directory")
    parser.add_argument(
        "--up-axis", choices=("y", "z"), default="y",
        help="up axis of a written recording directory (default y; data is y-up in memory)",
    )


def run(args: argparse.Namespace) -> int:
    from locar.io.convert import convert

    summary = convert(args.src, args.dst, up_axis=args.up_axis)
    print(summary)
    return 0
