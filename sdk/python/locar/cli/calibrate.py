"""``locar calibrate``: per-node antenna-delay corrections from a short recording of ranges.

    locar calibrate SOURCE [--with-groundtruth] [--out FILE.toml] [--json FILE] [--apply-to OUT_DIR]
                    [--write-to NODE=PORT ...]

SOURCE: a recording directory or a TIERS-layout bag. Without --with-groundtruth only the ranges (and the
VIO of moving nodes) are used, as in the field.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from locar.cli._types import seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="recording directory or ROS 2 bag")
    parser.add_argument("--with-groundtruth", action="store_true", help="use the ground truth (lab calibration)")
    parser.add_argument("--synthesize-vio", default="arkit-typical", metavar="PRESET",
                        help="for a bag without odometry: VIO preset (default arkit-typical)")
    parser.add_argument("--seed", type=seed, default=0, help="seed (>= 0) of the VIO synthesis for bags (default 0)")
    parser.add_argument("--static-only", action="store_true", help="geometry mode: ignore moving nodes")
    parser.add_argument("--out", type=Path, default=None, help="write the corrections as TOML")
    parser.add_argument("--json", type=Path, default=None, help="write the corrections and fit as JSON")
    parser.add_argument("--apply-to", type=Path, default=None, metavar="OUT_DIR",
                        help="write a copy of the recording with corrected ranges")
    parser.add_argument("--write-to", nargs="+", default=None, metavar="NODE=PORT",
                        help="send AT+CALIBRATE to the boards (LocAR firmware) on these serial ports")


def run(args: argparse.Namespace) -> int:
    from locar.datasets.calibration import (
        calibrate_from_geometry,
        calibrate_recording,
        calibrate_with_groundtruth,
        groundtruth_pair_error_rms,
        write_to_boards,
    )
    from locar.cli._files import check_output_dir, check_output_file, writing
    from locar.datasets.range_tables import pairs_from_recording
    from locar.datasets.sources import load_recording

    for option, path in (("--out", args.out), ("--json", args.json)):
        if path:
            check_output_file(path, option)
    if args.apply_to:
        check_output_dir(args.apply_to, "--apply-to")
    rec = load_recording(args.source, synthesize_vio=args.synthesize_vio, seed=args.seed)
    if args.with_groundtruth:
        cal = calibrate_with_groundtruth(pairs_from_recording(rec))
    else:
        cal = calibrate_from_geometry(rec, use_moving=not args.static_only)
    print(f"{rec.name}: per-node range bias ({cal.method}); subtract b_i + b_j from a range of pair i-j")
    print(f"  {'node':16s} {'bias m':>8s} {'+-':>6s} {'DW1000 units':>13s}")
    for node, units in cal.dw_units().items():
        print(f"  {node:16s} {cal.node_bias_m[node]:+8.3f} {cal.node_bias_std_m[node]:6.3f} {units:+13d}")
    for node, why in cal.excluded.items():
        print(f"  {node:16s} not estimated: {why}")
    print(f"pair constants RMS {cal.rms_before_m:.3f} m -> {cal.rms_after_m:.3f} m after correction (fit)")
    judged_before = groundtruth_pair_error_rms(rec)
    if judged_before is not None:
        print(f"against ground truth: per-pair median error RMS {judged_before:.3f} m -> "
              f"{groundtruth_pair_error_rms(rec, cal):.3f} m")
    for note in cal.notes:
        print(f"note: {note}")
    if args.out:
        with writing(args.out, "--out"):
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(cal.to_toml())
    if args.json:
        with writing(args.json, "--json"):
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(cal.to_dict(), indent=2) + "\n")
    if args.apply_to:
        from locar.io.recording import write_recording

        calibrated = calibrate_recording(rec, cal)
        with writing(args.apply_to, "--apply-to"):
            write_recording(calibrated, args.apply_to, up_axis=rec.source_up_axis)
        print(f"wrote the calibrated recording to {args.apply_to}")
    if args.write_to:
        targets = {}
        for item in args.write_to:
            node, sep, port = item.partition("=")
            if not sep:
                from locar.errors import LocarInputError

                raise LocarInputError("--write-to", f"{item!r} is not NODE=PORT")
            targets[node] = port
        for node, value in write_to_boards(cal, targets).items():
            print(f"{node}: AT+CALIBRATE {value} OK")
    return 0
