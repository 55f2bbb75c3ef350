"""``locar import``: bring public or your own UWB data into the recording format.

    locar import rosbag BAG_DIR --out REC_DIR [--synthesize-vio PRESET] [--seed N] [--node-map BODY=NODE,...]
    locar import range-table CSV [CSV...] --out PAIRS.csv
    locar import inspect BAG_DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from locar.cli._types import seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="kind", metavar="KIND", required=True)
    bag = sub.add_parser("rosbag", help="a ROS 2 bag in the TIERS UWB layout -> recording directory")
    bag.add_argument("bag", type=Path, help="bag directory (holding metadata.yaml) or its .db3 file")
    bag.add_argument("--out", type=Path, required=True, help="recording directory to write")
    bag.add_argument(
        "--synthesize-vio", metavar="PRESET", default=None,
        help="derive VIO from mocap for nodes without odometry: arkit-typical, poor, none (perfect) "
             "(default: none; a bag with such nodes is then refused)",
    )
    bag.add_argument("--replace-odometry", action="store_true", help="synthesize VIO even where odometry exists")
    bag.add_argument("--seed", type=seed, default=0, help="seed (>= 0) of the VIO synthesis (default 0)")
    bag.add_argument(
        "--node-map", default=None, metavar="BODY=NODE,...",
        help="explicit mocap body -> UWB node map (default: decided from the data)",
    )
    bag.add_argument("--body-pattern", default=r"^turtlebot\d+", help="regex of mocap bodies carrying UWB nodes (default %(default)s)")
    bag.add_argument("--name", default=None, help="recording name (default: the bag directory's name)")
    bag.add_argument("--static-nodes", choices=("auto", "none"), default="auto",
                     help="auto: robots that never move become static tags (default); none: all robots mobile")
    bag.add_argument("--nodes", default=None, metavar="ID,...", help="keep only these nodes (and their ranges)")
    bag.add_argument("--up-axis", choices=("z", "y"), default="z", help="frame of the written files (default z, as recorded)")
    table = sub.add_parser("range-table", help="CSV range tables with true distances -> generic pairs CSV")
    table.add_argument("tables", type=Path, nargs="+", help="CSV range tables with true distances (pooled)")
    table.add_argument("--out", type=Path, required=True, help="generic pairs CSV to write")
    inspect = sub.add_parser("inspect", help="list a bag's topics and how the importer would use them")
    inspect.add_argument("bag", type=Path, help="bag directory (holding metadata.yaml) or its .db3 file")


def _parse_map(text: str | None) -> dict[str, str] | None:
    from locar.errors import DatasetError

    if not text:
        return None
    out = {}
    for item in text.split(","):
        body, sep, node = item.partition("=")
        if not sep or not body.strip() or not node.strip():
            raise DatasetError(f"--node-map: {item!r} is not BODY=NODE")
        out[body.strip()] = node.strip()
    return out


def run(args: argparse.Namespace) -> int:
    if args.kind == "inspect":
        from locar.datasets import rosbag
        from locar.datasets.tiers import discover_layout

        for t in rosbag.list_topics(args.bag):
            print(f"{t.name:60s} {t.msgtype:40s} {t.count}")
        layout = discover_layout(args.bag)
        print(f"ranges: {len(layout.ranges)} topics; mocap bodies: {', '.join(sorted(layout.mocap.values()))}; "
              f"odometry: {', '.join(layout.odometry.values()) or 'none'}")
        return 0
    if args.kind == "range-table":
        from locar.datasets.range_tables import RangePairs, read_range_table, write_range_pairs

        pairs = RangePairs.concat([read_range_table(p) for p in args.tables])
        write_range_pairs(pairs, args.out)
        print(f"wrote {len(pairs)} ranges with true distances to {args.out}")
        return 0
    from locar.datasets.tiers import import_tiers_bag_report
    from locar.io.recording import write_recording

    result = import_tiers_bag_report(
        args.bag,
        synthesize_vio_preset=args.synthesize_vio,
        replace_odometry=args.replace_odometry,
        seed=args.seed,
        node_map=_parse_map(args.node_map),
        body_pattern=args.body_pattern,
        name=args.name,
        static_nodes=args.static_nodes,
        keep_nodes=args.nodes.split(",") if args.nodes else None,
    )
    rec, info = result.recording, result.report
    write_recording(rec, args.out, up_axis=args.up_axis)
    evidence = info["mapping_evidence"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "import_report.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    print(f"{rec.name}: {len(rec.nodes)} nodes, {len(rec.ranges)} ranges, {len(rec.vio)} VIO rows, "
          f"{len(rec.groundtruth)} ground-truth rows, {rec.duration_s:.1f} s -> {args.out}")
    print(f"node map (decided from the {info['node_map_source']}): "
          + ", ".join(f"{info['uwb_node_of'][n]} on {b}" for n, b in info["mocap_body_of"].items()))
    print(f"mapping score {evidence['score_m']:.3f} m (name-based: {evidence['named_score_m']}), "
          f"next best {evidence['margin']:.2f}x worse; per body: "
          + ", ".join(f"{b}->{m['next_node']} {m['ratio']:.2f}x" for b, m in evidence["body_margins"].items()))
    print("pair residuals (median, MAD over time, m): " + ", ".join(
        f"{k} {v['median_m']:+.2f}/{v['mad_m']:.2f}" for k, v in evidence["pair_residuals"].items()))
    print("VIO: " + ", ".join(f"{n} <- {s}" for n, s in info["vio_source"].items()))
    if info["odometry_heading_from_track"]:
        print("odometry orientation frozen in the bag; heading from the track for: "
              + ", ".join(info["odometry_heading_from_track"]))
    print("nodes: " + ", ".join(f"{n.id} ({n.kind}{'' if n.scored else ', unscored'})" for n in rec.nodes))
    drops = {"non-physical ranges": info["nonphysical_ranges_dropped"], "bad poses": info["bad_poses_dropped"],
             "samples outside the bag's time span": info["out_of_span_samples_dropped"],
             "repeated or backward stamps": info["repeated_stamps_dropped"]}
    if any(drops.values()):
        print("dropped: " + ", ".join(f"{n} {what}" for what, n in drops.items() if n)
              + " (per topic in import_report.json)")
    if info["empty_topics_left_out"]:
        print("left out (no usable sample): " + ", ".join(info["empty_topics_left_out"]))
    return 0
