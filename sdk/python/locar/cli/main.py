"""Entry point of the ``locar`` console script.

Subcommands live in their own modules under ``locar.cli`` and are imported only when run, so
``locar --help`` never pays for numba, gRPC or OpenCV. Each module defines::

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...
    def run(args: argparse.Namespace) -> int: ...

and is registered below with a one-line help text.
"""

from __future__ import annotations

import argparse
import logging
import sys
from importlib import import_module

from locar import __version__
from locar.errors import LocarError

# name -> (module, one-line help). Keep alphabetical.
COMMANDS: dict[str, tuple[str, str]] = {
    "bench": ("locar.cli.bench", "compute cost (CPU, memory) of one display's filter at the reference rates"),
    "calibrate": ("locar.cli.calibrate", "estimate per-node antenna-delay (range bias) corrections"),
    "convert": ("locar.cli.convert", "convert a recording directory to a .pblog log or back"),
    "dashboard": ("locar.cli.dashboard", "serve the live field dashboard of one team (fed from MQTT)"),
    "demo": ("locar.cli.demo", "the main job: simulate the reference building, run every method, write a report"),
    "device": ("locar.cli.device", "find MDEK1001 boards, configure them (AT), show or record their ranges"),
    "eval": ("locar.cli.eval", "evaluate methods on a scenario (simulated) or a recording; JSON, report, TUM"),
    "fit-range-model": ("locar.cli.fit_range_model", "fit the range likelihood to ranges with true distances"),
    "groundtruth": ("locar.cli.groundtruth", "ground-truth server (AprilTag check-ins, rounds, logging) and its export to a recording"),
    "import": ("locar.cli.import_", "import a ROS 2 bag (TIERS UWB layout) or CSV range tables"),
    "serve": ("locar.cli.serve", "gRPC localization server for phones (per-phone filters, MQTT bridge)"),
    "simulate": ("locar.cli.simulate", "simulate a scenario (TOML) into a recording directory"),
}


def _configure_logging(verbosity: int) -> None:
    level = logging.WARNING - 10 * verbosity
    logging.basicConfig(level=max(level, logging.DEBUG), format="%(levelname)s %(name)s: %(message)s")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="locar",
        description="LocAR: infrastructure-free collaborative AR localization (VIO + peer-to-peer UWB).",
    )
    parser.add_argument("--version", action="version", version=f"locar {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (repeatable; default: warnings and errors only)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        # add_help=False: the real parser (with the command's own options) is built on dispatch.
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _describe_os_error(err: OSError) -> str:
    """``/proc/x: No such file or directory`` rather than ``[Errno 2] No such file or directory: '/proc/x'``."""
    reason = err.strerror or str(err) or type(err).__name__
    if err.filename is not None and err.filename2 is not None:
        return f"{err.filename} -> {err.filename2}: {reason}"
    if err.filename is not None:
        return f"{err.filename}: {reason}"
    return reason


def _one_line(text: str) -> str:
    return " ".join(text.split()) or "unknown error"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 0 if not rest else 2
    module_name, help_text = COMMANDS[args.command]
    module = import_module(module_name)
    cmd_parser = argparse.ArgumentParser(prog=f"locar {args.command}", description=help_text)
    module.add_arguments(cmd_parser)
    # Everything after the command name belongs to the command.
    index = argv.index(args.command)
    cmd_args = cmd_parser.parse_args(argv[index + 1 :])
    _configure_logging(args.verbose)
    try:
        return int(module.run(cmd_args) or 0)
    except LocarError as err:
        print(f"locar {args.command}: error: {_one_line(str(err))}", file=sys.stderr)
        return 1
    except OSError as err:
        # Last safety net: a file, socket or device the command could not use. The commands convert
        # the errors they expect into LocarError subclasses naming the option; this keeps the rest
        # to one line too (other exceptions are bugs and keep their traceback).
        print(f"locar {args.command}: error: {_one_line(_describe_os_error(err))}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
