"""``locar simulate SCENARIO.toml --out DIR``: simulate a scenario into a recording directory."""

from __future__ import annotations

import argparse

from locar.cli._types import check_duration, seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML, see scenarios/ and docs/simulator.md)")
    parser.add_argument("--out", required=True, help="recording directory to write (created; files inside are replaced)")
    parser.add_argument("--seed", type=seed, default=None, help="random seed >= 0 (default: the scenario's seed)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds, at most 86400 (default: the scenario's)")
    parser.add_argument("--up-axis", choices=("y", "z"), default="y", help="up axis of the written files (default y)")


def run(args: argparse.Namespace) -> int:
    import time

    from locar.cli._files import check_output_dir, writing
    from locar.io.recording import write_recording
    from locar.sim import load_scenario, simulate

    scenario = load_scenario(args.scenario)
    check_duration(args.duration)
    check_output_dir(args.out, "--out")
    started = time.perf_counter()
    rec = simulate(scenario, seed=args.seed, duration_s=args.duration)
    with writing(args.out, "--out"):
        out = write_recording(rec, args.out, up_axis=args.up_axis)
    kinds = {k: len(rec.ids_of_kind(k)) for k in ("mobile", "static", "beacon")}
    print(
        f"{scenario.name}: {rec.duration_s:.0f} s, {kinds['mobile']} mobile, {kinds['static']} static, "
        f"{kinds['beacon']} beacons; {len(rec.vio)} VIO rows, {len(rec.ranges)} ranges, "
        f"{len(rec.groundtruth)} ground-truth rows -> {out} ({time.perf_counter() - started:.1f} s)"
    )
    return 0
