"""``locar demo``: simulate a shortened reference scenario (embedded, no files needed), run every method,
print the comparison table and write the report folder."""

from __future__ import annotations

import argparse
import time

from locar.cli._types import check_duration, positive_int, seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="locar-report", metavar="DIR", help="report folder (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds (default: 600; the full reference run is 900; at most 86400)")
    parser.add_argument("--seed", type=seed, default=None, help="simulation and filter seed, >= 0 (default: the scenario's)")
    parser.add_argument("--methods", default="locar,independent,vio-only,oracle",
                        help="comma-separated methods (default: %(default)s)")
    parser.add_argument("--workers", type=positive_int, default=2,
                        help="processes (>= 1) for per-display replays (default: 2)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from locar.cli._files import check_output_dir
    from locar.eval.demo import DEMO_DURATION_S, run_demo
    from locar.eval.methods import parse_methods
    from locar.eval.progress import ProgressBar
    from locar.eval.report import format_table

    duration = DEMO_DURATION_S if args.duration is None else check_duration(args.duration)
    methods = parse_methods(args.methods)
    check_output_dir(args.out, "--out")  # before the run, not after it
    print(f"simulating {duration:g} s of the reference scenario (3 floors, 5 users, 9 beacons) "
          f"and evaluating {', '.join(methods)} ...", flush=True)
    started = time.monotonic()
    bar = ProgressBar()
    try:
        result, paths = run_demo(args.out, duration_s=duration, seed=args.seed, methods=methods,
                                 workers=args.workers, progress=bar)
    finally:
        bar.close()
    print()
    print(format_table(result))
    print()
    print(f"paper (15 min run): locar median 0.9 m, vio-only 2.5 m, oracle 0.8 m; locar DPE median 0.1, p99 0.5")
    print(f"done in {time.monotonic() - started:.0f} s; report (plots, results.json, summary.md) in "
          f"{Path(args.out).resolve()}")
    return 0
