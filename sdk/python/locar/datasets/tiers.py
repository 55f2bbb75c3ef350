"""Importer for ROS 2 bags in the TIERS UWB layout (University of Turku, MIT-licensed data sets).

Topics are discovered by pattern, so any sequence of the published layout imports, not just one bag:

- ranges: ``/uwb/tof/<I>/<J>/distance`` (``sensor_msgs/msg/Range``, metres); initiator I, responder J.
  Case 4 publishes every measurement on both ``I/J`` and ``J/I``; such mirrored copies (same value within
  ``MIRROR_WINDOW_S``) are merged so a filter does not count one measurement twice.
- ground truth: ``/vrpn_client_node/<body>/pose`` (``geometry_msgs/msg/PoseStamped``, OptiTrack, z up).
- odometry: ``[/cali]/<robot>/odom`` (``nav_msgs/msg/Odometry``); the calibrated ``/cali`` stream wins.

Robots are matched by the number in their names (``turtlebot1_cap`` <-> ``turtle01``). Which UWB node rides
which body is decided from the data (:mod:`locar.datasets.mapping`), unless given explicitly. Nodes
without a mocap body are kept as static peers with ``scored = False``.

Output: an in-memory :class:`locar.io.model.Recording` in the SDK frame (y up), ``source_up_axis = "z"``;
time zero is the first message (its Unix time is ``meta["import"]["time_origin_unix_s"]``).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locar.datasets import rosbag
from locar.datasets.frames import robot_poses_to_sdk
from locar.datasets.mapping import MappingEvidence, Trajectory, verify_mapping
from locar.datasets.vio_synth import sort_poses, spec_to_dict, synthesize_vio, vio_preset
from locar.errors import DatasetError
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording

log = logging.getLogger(__name__)

RANGE_TOPIC = re.compile(r"^/uwb/tof/(?P<i>[^/]+)/(?P<j>[^/]+)/distance$")
MOCAP_TOPIC = re.compile(r"^/vrpn_client_node/(?P<body>[^/]+)/pose$")
ODOM_TOPIC = re.compile(r"^(?P<cali>/cali)?/(?P<robot>[^/]+)/odom$")
ROBOT_NUMBER = re.compile(r"^turtle(?:bot)?0*(?P<k>\d+)(?:_cap)?$")
NODE_NUMBER = re.compile(r"^n_?0*(?P<k>\d+)$")
MIRROR_WINDOW_S = 0.02
STATIC_PATH_M = 0.3
# Sample sanitation (see _clean_topic): poses farther than this from the origin are not a lab's data.
MAX_POSITION_M = 1e4
# Quaternions whose norm is farther than this from 1 are corrupt (the rest are normalised).
QUAT_NORM_TOLERANCE = 0.01
# Samples stamped more than this outside the recorder's own time span are dropped; the span itself is
# taken from the recorder's receive times within MAX_BAG_SPAN_S of their median (one bad row cannot widen it).
STAMP_SLACK_S = 60.0
MAX_BAG_SPAN_S = 7 * 86400.0


@dataclass(frozen=True)
class BagLayout:
    """Topics of one bag, grouped: ranges (topic -> (initiator, responder)), mocap (topic -> body),
    odometry (robot number -> topic), plus topics matched by no pattern."""

    ranges: dict[str, tuple[str, str]]
    mocap: dict[str, str]
    odometry: dict[int, str]
    other: list[str] = field(default_factory=list)


def robot_number(name: str) -> int | None:
    m = ROBOT_NUMBER.match(name)
    return int(m.group("k")) if m else None


def discover_layout(path: str | Path) -> BagLayout:
    """Group a bag's topics by the TIERS patterns; ignores empty topics; raises if it has no range topic."""
    topics = rosbag.list_topics(path)
    ranges, mocap, odometry, other = {}, {}, {}, []
    odom_cali: dict[int, bool] = {}
    expected = ((RANGE_TOPIC, rosbag.RANGE), (MOCAP_TOPIC, rosbag.POSE_STAMPED), (ODOM_TOPIC, rosbag.ODOMETRY))
    for t in topics:
        for pattern, msgtype in expected:
            if pattern.match(t.name) and t.msgtype != msgtype and t.count:
                known = "unknown message type" if t.msgtype not in rosbag.known_types() else "message type"
                raise DatasetError(
                    f"{path}: topic {t.name} has {known} {t.msgtype!r}; the importer expects {msgtype} "
                    "on it (convert the topic, or rename it so it is not taken for one)"
                )
    for t in topics:
        if (m := RANGE_TOPIC.match(t.name)) and t.msgtype == rosbag.RANGE:
            if t.count:
                ranges[t.name] = (m.group("i"), m.group("j"))
        elif (m := MOCAP_TOPIC.match(t.name)) and t.msgtype == rosbag.POSE_STAMPED:
            if t.count:
                mocap[t.name] = m.group("body")
        elif (m := ODOM_TOPIC.match(t.name)) and t.msgtype == rosbag.ODOMETRY:
            k = robot_number(m.group("robot"))
            cali = bool(m.group("cali"))
            if t.count and k is not None and (k not in odometry or (cali and not odom_cali[k])):
                odometry[k] = t.name
                odom_cali[k] = cali
        else:
            other.append(t.name)
    if not ranges:
        found = ", ".join(t.name for t in topics[:8]) + (" ..." if len(topics) > 8 else "")
        raise DatasetError(
            f"{path}: missing topic: no sensor_msgs/msg/Range topic /uwb/tof/<I>/<J>/distance "
            f"(the bag has: {found or 'no topics'})"
        )
    return BagLayout(ranges, mocap, odometry, other)


def _yaw_about_y(q: np.ndarray) -> np.ndarray:
    """Heading (N,) rad about +y of body frames whose x axis is the robot's forward (y-up world)."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    fx = 1 - 2 * (y * y + z * z)  # body x axis in the world: first column of R
    fz = 2 * (x * z - y * w)
    return np.arctan2(-fz, fx)


def frozen_orientation(p: np.ndarray, q: np.ndarray, *, min_path_m: float = 0.5, turn_deg: float = 20.0) -> bool:
    """True when a track visibly turns (its travel direction sweeps > ``turn_deg``) over > ``min_path_m``
    while its reported orientation stays within 1 degree: the orientation was not recorded."""
    step = np.diff(p[:, [0, 2]], axis=0)
    length = np.linalg.norm(step, axis=1)
    moving = length > 1e-3
    if length.sum() < min_path_m or moving.sum() < 5:
        return False
    travel = np.unwrap(np.arctan2(-step[moving, 1], step[moving, 0]))
    yaw = np.unwrap(_yaw_about_y(q))
    return bool(np.ptp(travel) > np.deg2rad(turn_deg) and np.ptp(yaw) < np.deg2rad(1.0))


def heading_from_track(t: np.ndarray, p: np.ndarray, q: np.ndarray, *, min_speed_mps: float = 0.05,
                       smooth_s: float = 0.5) -> np.ndarray:
    """Orientations (N,4) about +y from the direction of travel of positions ``p`` (N,3), y-up, body x
    forward. The velocity is smoothed over ``smooth_s``; while slower than ``min_speed_mps`` the heading
    is held (before the first motion: the first motion's heading, so the offset to the true body stays one
    constant, absorbed by the VIO frame's yaw)."""
    n = len(t)
    heading = np.full(n, np.nan)
    k = max(1, int(round(smooth_s / max(np.median(np.diff(t)) if n > 1 else 1.0, 1e-3) / 2)))
    for i in range(n):
        a, b = max(0, i - k), min(n - 1, i + k)
        dt = t[b] - t[a]
        if dt > 0:
            v = (p[b, [0, 2]] - p[a, [0, 2]]) / dt
            if np.hypot(*v) >= min_speed_mps:
                heading[i] = float(np.arctan2(-v[1], v[0]))
    known = np.flatnonzero(np.isfinite(heading))
    if known.size == 0:
        return q
    heading[: known[0]] = heading[known[0]]
    for i in range(known[0] + 1, n):  # hold through stops
        if not np.isfinite(heading[i]):
            heading[i] = heading[i - 1]
    half = 0.5 * heading
    z = np.zeros(n)
    return np.stack([z, np.sin(half), z, np.cos(half)], axis=1)


def _recorder_span(arrays: dict[str, rosbag.TopicArrays]) -> tuple[float, float] | None:
    """Span (s) of the recorder's receive times, ignoring rows more than ``MAX_BAG_SPAN_S`` from their
    median (one absurd row cannot widen it). None when the bag has no message."""
    bag_t = np.concatenate([a.bag_t for a in arrays.values()]) if arrays else np.zeros(0)
    bag_t = bag_t[np.isfinite(bag_t)]
    if not bag_t.size:
        return None
    mid = float(np.median(bag_t))
    near = bag_t[np.abs(bag_t - mid) <= MAX_BAG_SPAN_S]
    return float(near.min()), float(near.max())


def _time_span(a: rosbag.TopicArrays, t: np.ndarray, recorder: tuple[float, float]) -> tuple[float, float]:
    """Accepted interval of one topic's sample times ``t`` (its own clock): the recorder's span shifted by
    the topic's median (receive - sample time) offset, widened by ``STAMP_SLACK_S`` on both sides."""
    d = a.bag_t - t
    d = d[np.isfinite(d)]
    offset = float(np.median(d)) if d.size else 0.0
    return recorder[0] - offset - STAMP_SLACK_S, recorder[1] - offset + STAMP_SLACK_S


def _clean_topic(a: rosbag.TopicArrays, t: np.ndarray, span: tuple[float, float]) -> tuple[np.ndarray, dict[str, int]]:
    """Indices (in bag order) of the samples of one topic worth keeping, and counts of the dropped ones:

    - ``bad_values``: a range that is not finite or not > 0; a pose whose position is not finite or beyond
      ``MAX_POSITION_M``, or whose quaternion is not finite or not unit within ``QUAT_NORM_TOLERANCE``;
    - ``out_of_span``: time outside the bag's own time span (``_time_span``), e.g. a corrupt header stamp;
    - ``repeated_stamps``: time not after the previous kept sample of the same topic (a duplicate or a
      stamp that goes backwards), so every stream of the recording strictly increases in time.
    """
    if a.msgtype == rosbag.RANGE:
        z = a.values["range"]
        good = np.isfinite(z) & (z > 0.0)
    else:
        p, q = a.values["position"], a.values["orientation"]
        with np.errstate(invalid="ignore", over="ignore"):
            norm = np.linalg.norm(q, axis=1)
            good = (
                np.isfinite(p).all(axis=1) & (np.abs(p) <= MAX_POSITION_M).all(axis=1)
                & np.isfinite(q).all(axis=1) & (np.abs(norm - 1.0) <= QUAT_NORM_TOLERANCE)
            )
    inside = np.isfinite(t) & (t >= span[0]) & (t <= span[1])
    cand = np.flatnonzero(good & inside)
    keep = np.zeros(len(cand), dtype=bool)
    last = -np.inf
    for k, i in enumerate(cand):
        if t[i] > last:
            keep[k] = True
            last = t[i]
    counts = {
        "bad_values": int((~good).sum()),
        "out_of_span": int((good & ~inside).sum()),
        "repeated_stamps": int((~keep).sum()),
    }
    return cand[keep], counts


def _subset(a: rosbag.TopicArrays, idx: np.ndarray) -> rosbag.TopicArrays:
    return rosbag.TopicArrays(a.topic, a.msgtype, a.bag_t[idx], a.stamp[idx], {k: v[idx] for k, v in a.values.items()})


def _merge_mirrored(
    t: np.ndarray, i: np.ndarray, j: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, int]:
    """Mask (N,) keeping one copy of measurements published on both I/J and J/I topics."""
    keep = np.ones(len(t), dtype=bool)
    dropped = 0
    lo = np.where(i <= j, i, j)
    hi = np.where(i <= j, j, i)
    for a, b in set(zip(lo.tolist(), hi.tolist())):
        fwd = np.nonzero((i == a) & (j == b))[0]
        rev = np.nonzero((i == b) & (j == a))[0]
        if a == b or not len(fwd) or not len(rev):
            continue
        # Drop a reverse sample when a forward one has the same value within the window.
        order = np.argsort(t[fwd])
        tf, zf = t[fwd][order], z[fwd][order]
        for k in rev:
            lo_k = np.searchsorted(tf, t[k] - MIRROR_WINDOW_S)
            hi_k = np.searchsorted(tf, t[k] + MIRROR_WINDOW_S)
            if np.any(np.abs(zf[lo_k:hi_k] - z[k]) < 1e-6):
                keep[k] = False
                dropped += 1
    return keep, dropped


def _dropped_summary(dropped: dict[str, dict[str, int]]) -> str:
    parts = [f"{sum(v.values())} {k.replace('_', ' ')}" for k, v in dropped.items() if v]
    return ", ".join(parts)


def _parse_node_map(node_map: dict[str, str] | None, bodies: list[str], nodes: list[str]) -> dict[str, str]:
    """Validate an explicit body -> node map."""
    out = {}
    for body, node in (node_map or {}).items():
        if body not in bodies:
            raise DatasetError(f"--node-map: no mocap body {body!r} (bodies: {', '.join(bodies)})")
        if node not in nodes:
            raise DatasetError(f"--node-map: no UWB node {node!r} (nodes: {', '.join(nodes)})")
        out[body] = node
    if len(set(out.values())) != len(out):
        raise DatasetError("--node-map: two bodies mapped to the same UWB node")
    return out


def import_tiers_bag_report(
    path: str | Path,
    *,
    synthesize_vio_preset: str | object | None = None,
    replace_odometry: bool = False,
    seed: int = 0,
    node_map: dict[str, str] | None = None,
    body_pattern: str = r"^turtlebot\d+",
    name: str | None = None,
    static_nodes: str = "auto",
    keep_nodes: list[str] | None = None,
) -> "TiersImport":
    """Import one TIERS-layout ROS 2 bag as a y-up :class:`Recording`, with its import report.

    ``synthesize_vio_preset``: a preset name (:func:`locar.datasets.vio_synth.vio_presets`) or a VioSpec
    used for mocap-tracked nodes without odometry (all of them with ``replace_odometry``); without it such
    nodes raise DatasetError. ``seed`` seeds that synthesis. ``node_map``: explicit body -> UWB node map
    (skips the search, still scored and reported). ``body_pattern``: which mocap bodies carry UWB nodes
    (others, e.g. chairs, are reported and left out). ``static_nodes``: "auto" makes robots whose ground
    truth stays within ``STATIC_PATH_M`` static tags (unless that leaves no mobile node), "none" keeps every
    robot mobile. ``keep_nodes``: keep only these node ids (and the ranges among them), e.g. to study the
    effect of the number of peers.
    """
    path = Path(path)
    layout = discover_layout(path)
    range_topics = set(layout.ranges)
    topics = sorted(layout.ranges) + sorted(layout.mocap) + sorted(layout.odometry.values())
    arrays = rosbag.read_topics(path, topics)
    times, clock = rosbag.source_times(arrays)

    # Sanitation: drop samples a recording cannot hold (module _clean_topic), per topic, and counted.
    recorder = _recorder_span(arrays)
    dropped = {"bad_values": {}, "out_of_span": {}, "repeated_stamps": {}}
    empty_topics: list[str] = []
    for topic in topics:
        if recorder is None or not len(arrays[topic]):
            idx, counts = np.zeros(0, dtype=int), {}
        else:
            span = _time_span(arrays[topic], times[topic], recorder)
            idx, counts = _clean_topic(arrays[topic], times[topic], span)
        for what, n in counts.items():
            if n:
                dropped[what][topic] = n
        arrays[topic] = _subset(arrays[topic], idx)
        times[topic] = times[topic][idx]
        if not len(idx):
            empty_topics.append(topic)
    for topic in empty_topics:
        log.warning("%s: topic %s has no usable sample; it is left out", path, topic)
    layout = BagLayout(
        {t: v for t, v in layout.ranges.items() if t not in empty_topics},
        {t: v for t, v in layout.mocap.items() if t not in empty_topics},
        {k: t for k, t in layout.odometry.items() if t not in empty_topics},
        layout.other,
    )
    if not layout.ranges:
        raise DatasetError(
            f"{path}: no usable range sample: every /uwb/tof/<I>/<J>/distance topic is empty or holds only "
            f"dropped samples ({_dropped_summary(dropped) or 'no messages'}); check the bag with "
            f"`locar import inspect {path}`"
        )
    topics = [t for t in topics if t not in empty_topics]
    t0 = min(float(times[t].min()) for t in topics)

    # Ranges, one table, mirrored duplicates merged, non-physical values dropped.
    rt, ri, rj, rz = [], [], [], []
    for topic, (i, j) in sorted(layout.ranges.items()):
        rt.append(times[topic] - t0)
        ri.append(np.full(len(times[topic]), i, dtype=object))
        rj.append(np.full(len(times[topic]), j, dtype=object))
        rz.append(arrays[topic].values["range"])
    t_r, i_r, j_r, z_r = map(np.concatenate, (rt, ri, rj, rz))
    keep, mirrored = _merge_mirrored(t_r, i_r, j_r, z_r)
    order = np.argsort(t_r[keep], kind="stable")
    ranges = RangeTable(
        t_r[keep][order], i_r[keep][order].astype(object), j_r[keep][order].astype(object), z_r[keep][order]
    )
    uwb_nodes = sorted(set(ranges.initiator.tolist()) | set(ranges.responder.tolist()))

    # Mocap bodies that can carry a UWB node.
    pattern = re.compile(body_pattern)
    body_topics = {b: t for t, b in layout.mocap.items() if pattern.search(b)}
    unused_bodies = sorted(b for b in layout.mocap.values() if b not in body_topics)
    if len(body_topics) < 2:
        raise DatasetError(
            f"{path}: missing topic: need at least two /vrpn_client_node/<body>/pose topics matching "
            f"{body_pattern!r} for ground truth (found: {', '.join(sorted(layout.mocap.values())) or 'none'}"
            + (f"; left out as empty or without usable samples: {', '.join(t for t in empty_topics if MOCAP_TOPIC.match(t))}"
               if any(MOCAP_TOPIC.match(t) for t in empty_topics) else "")
            + ")"
        )
    trajectories = {}
    for body, topic in body_topics.items():
        tb = times[topic] - t0
        order_b = np.argsort(tb, kind="stable")
        trajectories[body] = Trajectory(tb[order_b], arrays[topic].values["position"][order_b])

    pair_series: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    lo = np.where(ranges.initiator <= ranges.responder, ranges.initiator, ranges.responder)
    hi = np.where(ranges.initiator <= ranges.responder, ranges.responder, ranges.initiator)
    for a, b in sorted(set(zip(lo.tolist(), hi.tolist()))):
        m = (lo == a) & (hi == b)
        pair_series[(a, b)] = (ranges.t[m], ranges.range_m[m])

    named = {}
    by_number = {int(m.group("k")): n for n in uwb_nodes if (m := NODE_NUMBER.match(n))}
    for body in trajectories:
        k = robot_number(body)
        if k is not None and k in by_number:
            named[body] = by_number[k]
    explicit = _parse_node_map(node_map, sorted(trajectories), uwb_nodes)
    evidence = verify_mapping(trajectories, pair_series, named=named or None)
    if explicit:
        mapping = explicit
        log.info("using the explicit node map %s (data prefer %s)", explicit, evidence.mapping)
    else:
        mapping = evidence.mapping
        if evidence.margin < 1.2:
            log.warning(
                "%s: the node mapping is weakly determined (next best scores only %.2fx worse); "
                "check it or pass --node-map", path, evidence.margin,
            )
    node_of_body = mapping
    body_of_node = {n: b for b, n in node_of_body.items()}

    def node_id(uwb: str) -> str:
        body = body_of_node.get(uwb)
        return re.sub(r"_cap$", "", body) if body else uwb

    ranges = RangeTable(
        ranges.t,
        np.array([node_id(n) for n in ranges.initiator], dtype=object),
        np.array([node_id(n) for n in ranges.responder], dtype=object),
        ranges.range_m,
    )

    # Ground truth, y up, device (camera-like) orientation.
    gt_t, gt_n, gt_p, gt_q = [], [], [], []
    for body, topic in sorted(body_topics.items()):
        if body not in node_of_body:
            continue
        p, q = robot_poses_to_sdk(arrays[topic].values["position"], arrays[topic].values["orientation"])
        gt_t.append(times[topic] - t0)
        gt_n.append(np.full(len(p), node_id(node_of_body[body]), dtype=object))
        gt_p.append(p)
        gt_q.append(q)
    groundtruth = sort_poses(*map(np.concatenate, (gt_t, gt_n, gt_p, gt_q)))

    # VIO: real odometry where recorded, synthesized otherwise (when asked).
    vio_t, vio_n, vio_p, vio_q = [], [], [], []
    vio_source: dict[str, str] = {}
    need_synth: list[str] = []
    frozen: list[str] = []
    for body in sorted(node_of_body):
        nid = node_id(node_of_body[body])
        k = robot_number(body)
        topic = layout.odometry.get(k) if k is not None else None
        if topic is not None and not replace_odometry:
            p, q = robot_poses_to_sdk(arrays[topic].values["position"], arrays[topic].values["orientation"])
            tv = times[topic] - t0
            if frozen_orientation(p, q):
                # The published /cali odometry moves the position but keeps the first orientation forever;
                # a wheeled robot drives where it points, so its heading is taken from its own track.
                q = heading_from_track(tv, p, q)
                frozen.append(nid)
            vio_t.append(tv)
            vio_n.append(np.full(len(p), nid, dtype=object))
            vio_p.append(p)
            vio_q.append(q)
            vio_source[nid] = topic
        else:
            need_synth.append(nid)
    model = None
    if need_synth:
        if synthesize_vio_preset is None:
            raise DatasetError(
                f"{path}: no odometry recorded for {', '.join(need_synth)}; pass "
                "--synthesize-vio PRESET (arkit-typical, poor or none) to derive VIO from the mocap poses"
            )
        model = (
            vio_preset(synthesize_vio_preset)
            if isinstance(synthesize_vio_preset, str)
            else synthesize_vio_preset
        )
        synth = synthesize_vio(groundtruth, need_synth, model, np.random.default_rng(seed))
        vio_t.append(synth.t)
        vio_n.append(synth.node)
        vio_p.append(synth.position)
        vio_q.append(synth.orientation)
        for nid in need_synth:
            vio_source[nid] = f"synthesized:{synthesize_vio_preset if isinstance(synthesize_vio_preset, str) else 'custom'}"
    vio = sort_poses(*map(np.concatenate, (vio_t, vio_n, vio_p, vio_q)))

    # Robots that never move in this sequence are static tags (scored as targets, not as displays: a
    # display that never moves cannot observe directions, design.md 3.3), unless none would stay mobile.
    parked = []
    if static_nodes == "auto":
        for uwb in uwb_nodes:
            if uwb in body_of_node:
                g = groundtruth.for_node(node_id(uwb))
                if float(np.max(np.linalg.norm(g.position[:, [0, 2]] - g.position[0, [0, 2]], axis=1))) < STATIC_PATH_M:
                    parked.append(node_id(uwb))
        if len(parked) == len(body_of_node):
            parked = []
    elif static_nodes != "none":
        raise DatasetError(f"static_nodes must be 'auto' or 'none', got {static_nodes!r}")
    nodes = []
    for uwb in uwb_nodes:
        if uwb in body_of_node:
            nid = node_id(uwb)
            nodes.append(NodeInfo(nid, "static" if nid in parked else "mobile", None, True))
        else:
            nodes.append(NodeInfo(uwb, "static", None, False))
    if keep_nodes is not None:
        unknown = sorted(set(keep_nodes) - {n.id for n in nodes})
        if unknown:
            raise DatasetError(f"--nodes: no node {', '.join(unknown)} (nodes: {', '.join(n.id for n in nodes)})")
        keep = set(keep_nodes)
        nodes = [n for n in nodes if n.id in keep]
        rmask = np.array([a in keep and b in keep for a, b in zip(ranges.initiator, ranges.responder)], dtype=bool)
        ranges = RangeTable(ranges.t[rmask], ranges.initiator[rmask], ranges.responder[rmask], ranges.range_m[rmask])
        gmask = np.isin(groundtruth.node, list(keep))
        groundtruth = PoseTable(groundtruth.t[gmask], groundtruth.node[gmask], groundtruth.position[gmask],
                                groundtruth.orientation[gmask])
        vmask = np.isin(vio.node, list(keep))
        vio = PoseTable(vio.t[vmask], vio.node[vmask], vio.position[vmask], vio.orientation[vmask])
    report = {
        "source": str(path),
        "format": "tiers-ros2-bag",
        "time_origin_unix_s": t0,
        "clock": clock,
        "uwb_node_of": {node_id(n): n for n in uwb_nodes},
        "mocap_body_of": {node_id(n): b for b, n in node_of_body.items()},
        "node_map_source": "explicit" if explicit else "data",
        "mapping_evidence": evidence.to_dict(),
        "unused_mocap_bodies": unused_bodies,
        "vio_source": vio_source,
        "odometry_heading_from_track": frozen,
        "parked_robots_as_static": parked,
        "vio_model": None if model is None else spec_to_dict(model),
        "seed": seed,
        "mirrored_ranges_merged": int(mirrored),
        "nonphysical_ranges_dropped": sum(n for t, n in dropped["bad_values"].items() if t in range_topics),
        "bad_poses_dropped": sum(n for t, n in dropped["bad_values"].items() if t not in range_topics),
        "out_of_span_samples_dropped": sum(dropped["out_of_span"].values()),
        "repeated_stamps_dropped": sum(dropped["repeated_stamps"].values()),
        "dropped_by_topic": {k: v for k, v in dropped.items() if v},
        "empty_topics_left_out": empty_topics,
        "unused_topics": layout.other,
    }
    # meta.toml keeps a compact, TOML-safe summary; the full evidence goes to import_report.json.
    summary = {
        "source": str(path),
        "format": "tiers-ros2-bag",
        "time_origin_unix_s": t0,
        "uwb_node_of": report["uwb_node_of"],
        "mocap_body_of": report["mocap_body_of"],
        "node_map_source": report["node_map_source"],
        "mapping_score_m": round(evidence.score, 4),
        "mapping_margin": round(evidence.margin, 3),
        "vio_source": vio_source,
        "vio_seed": seed,
        "mirrored_ranges_merged": int(mirrored),
    }
    rec = Recording(
        name=name or rosbag.bag_directory(path).name,
        nodes=tuple(nodes),
        vio=vio,
        ranges=ranges,
        groundtruth=groundtruth,
        source_up_axis="z",
        meta={"import": summary},
    )
    return TiersImport(rec, report)


@dataclass(frozen=True)
class TiersImport:
    """Result of :func:`import_tiers_bag_report`: the recording and the full import report (JSON-safe:
    clock, node-map evidence, VIO sources and model, dropped/merged counts, unused topics and bodies)."""

    recording: Recording
    report: dict


def import_tiers_bag(path: str | Path, **options) -> Recording:
    """Import one TIERS-layout bag (see :func:`import_tiers_bag_report` for the options)."""
    return import_tiers_bag_report(path, **options).recording
