"""Accuracy of the check-in pipeline on rendered images: render -> detect -> IPPE, vs the true pose.

    python3 -m locar.groundtruth.bench [--views 200] [--seed 0] [--json FILE]

Each view puts an iPhone-like 960x540 camera (f = 725 px, ~67 deg horizontal field of view) at a
random distance (0.5 .. 3 m) and angle (0 .. 60 deg off the tag's normal) from a 0.1651 m tag36h11,
looking at it with a few degrees of jitter and roll, renders the image with 2 grey levels of noise,
detects and solves it with only VIO gravity as a prior (a first check-in; the prior is off by
``--vio-tilt-error-deg``, 0.5 deg by default), and scores accepted solutions against the truth. Seeded: the same arguments give the same numbers.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter

import numpy as np

from locar.groundtruth.detect import detect_tags
from locar.groundtruth.geometry import look_at_arkit, quat_to_matrix, rotation_angle
from locar.groundtruth.render import render_tag_view
from locar.groundtruth.solve import Intrinsics, PosePrior, Thresholds, solve_check_in
from locar.groundtruth.tagmap import parse_tag_map

CAMERA = Intrinsics(fx=725.0, fy=725.0, cx=480.0, cy=270.0, width=960, height=540)


def rendered_accuracy(views: int = 200, seed: int = 0, distance_range_m=(0.5, 3.0), max_angle_deg: float = 60.0,
                      thresholds: Thresholds = Thresholds(), min_angle_deg: float = 0.0, vio_tilt_error_deg: float = 0.5) -> dict:
    """Run ``views`` rendered check-ins; returns counts by outcome and error percentiles (m, deg)."""
    rng = np.random.default_rng(seed)
    tag = parse_tag_map({"tags": [{"id": 0, "size_m": 0.1651, "position": [0, 1.5, 0], "orientation": [0, 0, 0, 1]}]}).tags[0]
    outcomes: Counter = Counter()
    resolved: Counter = Counter()
    by_resolution: dict[str, list[float]] = {}
    rows = []
    for _ in range(views):
        distance = rng.uniform(*distance_range_m)
        angle = math.radians(rng.uniform(min_angle_deg, max_angle_deg))
        azimuth = rng.uniform(0.0, 2 * math.pi)
        direction = np.array([math.sin(angle) * math.cos(azimuth), math.sin(angle) * math.sin(azimuth), math.cos(angle)])
        position = tag.position + distance * direction
        rotation = look_at_arkit(position, tag.position + rng.normal(0.0, 0.03 * distance, 3))
        roll = rng.normal(0.0, math.radians(5.0))
        rotation = rotation @ quat_to_matrix([0.0, 0.0, math.sin(roll / 2), math.cos(roll / 2)])
        try:
            view = render_tag_view(tag, position, rotation, CAMERA, rng=rng)
        except ValueError:
            outcomes["out_of_view"] += 1
            continue
        detections = [d for d in detect_tags(view.image) if d.tag_id == tag.id]
        if not detections:
            outcomes["no_tag_detected"] += 1
            continue
        # VIO's gravity is good but not perfect: tilt the prior by vio_tilt_error_deg about a random axis.
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        half = math.radians(vio_tilt_error_deg) / 2
        vio_rotation = quat_to_matrix([*(axis * math.sin(half)), math.cos(half)]) @ rotation
        solution = solve_check_in(detections[0].corners_px, CAMERA, tag, prior=PosePrior(vio_rotation=vio_rotation),
                                  thresholds=thresholds)
        outcomes[solution.reason] += 1
        if solution.accepted:
            resolved[solution.resolved_by] += 1
            by_resolution.setdefault(solution.resolved_by, []).append(float(np.linalg.norm(solution.position - position)))
            rows.append((solution.tag_side_px, float(np.linalg.norm(solution.position - position)),
                         math.degrees(rotation_angle(solution.rotation, rotation))))
    result: dict = {"views": views, "seed": seed, "distance_m": list(distance_range_m), "vio_tilt_error_deg": vio_tilt_error_deg,
                    "angle_deg": [min_angle_deg, max_angle_deg], "outcomes": dict(sorted(outcomes.items()))}
    if rows:
        arr = np.array(rows)
        result["accepted"] = len(rows)
        result["resolved_by"] = {
            name: {"n": len(errs), "median_m": float(np.median(errs)), "max_m": float(np.max(errs))}
            for name, errs in sorted(by_resolution.items())
        }
        result["position_error_m"] = {k: float(np.percentile(arr[:, 1], q)) for k, q in (("median", 50), ("p90", 90), ("max", 100))}
        result["rotation_error_deg"] = {k: float(np.percentile(arr[:, 2], q)) for k, q in (("median", 50), ("p90", 90), ("max", 100))}
        bins = {}
        for lo, hi in ((0, 40), (40, 60), (60, 100), (100, 10_000)):
            sel = arr[(arr[:, 0] >= lo) & (arr[:, 0] < hi)]
            if len(sel):
                bins[f"{lo}-{hi} px"] = {"n": len(sel), "median_m": float(np.median(sel[:, 1])), "p90_m": float(np.percentile(sel[:, 1], 90)),
                                         "max_m": float(sel[:, 1].max())}
        # Shortest side of the tag in the image: what the accuracy depends on, whatever the resolution.
        result["position_error_by_tag_side"] = bins
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--views", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--min-tag-side-px", type=float, default=Thresholds().min_tag_side_px,
                        help="accept smaller tags, to see how accuracy degrades (default %(default)s)")
    parser.add_argument("--distance-m", nargs=2, type=float, default=(0.5, 3.0), metavar=("MIN", "MAX"))
    parser.add_argument("--angle-deg", nargs=2, type=float, default=(0.0, 60.0), metavar=("MIN", "MAX"),
                        help="camera direction off the tag's normal (default 0 60)")
    parser.add_argument("--vio-tilt-error-deg", type=float, default=0.5, help="error of the VIO gravity prior (default 0.5)")
    parser.add_argument("--json", help="also write the result to this file")
    args = parser.parse_args(argv)
    result = rendered_accuracy(args.views, args.seed, distance_range_m=tuple(args.distance_m), min_angle_deg=args.angle_deg[0],
                               max_angle_deg=args.angle_deg[1], thresholds=Thresholds(min_tag_side_px=args.min_tag_side_px),
                               vio_tilt_error_deg=args.vio_tilt_error_deg)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
