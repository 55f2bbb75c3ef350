"""Small synthetic ROS 2 bags in the TIERS layout, written with rosbags' own writer (real sqlite3 + CDR).

``write_tiers_bag`` makes robots drive known circles under mocap, UWB nodes ride them with a chosen
(possibly non-obvious) node map, ranges = true distance + per-node bias + noise, and optional odometry.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_700_000_000.0


def _stamp(t: float):
    Time = STORE.types["builtin_interfaces/msg/Time"]
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def _header(t: float, frame: str = "world"):
    return STORE.types["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame)


def _pose(p, yaw: float):
    T = STORE.types
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]), orientation=q)


def heading(k: int, t: float) -> float:
    """Yaw (ROS, about z) of robot k driving its circle counter-clockwise: tangent direction."""
    w = 0.3 + 0.05 * k
    return w * t + k + np.pi / 2


def robot_position(k: int, t: float) -> np.ndarray:
    """Robot k drives a circle of radius 0.5 + 0.2 k around its own centre (z up, metres)."""
    centre = np.array([2.0 * k, 1.0 * (k % 2), 0.1])
    r = 0.5 + 0.2 * k
    w = 0.3 + 0.05 * k
    return centre + np.array([r * np.cos(w * t + k), r * np.sin(w * t + k), 0.0])


def write_tiers_bag(
    path: Path,
    *,
    robots: tuple[int, ...] = (1, 2, 3),
    node_of_robot: dict[int, str] | None = None,
    extra_nodes: tuple[str, ...] = ("n_9",),
    bias: dict[str, float] | None = None,
    duration_s: float = 8.0,
    odometry: tuple[int, ...] = (),
    mirrored: bool = False,
    sigma: float = 0.03,
    seed: int = 0,
    range_type: str = "sensor_msgs/msg/Range",
    frozen_odometry: bool = False,
    parked: tuple[int, ...] = (),
) -> Path:
    """Write a TIERS-layout bag to ``path`` (a new directory) and return it."""
    rng = np.random.default_rng(seed)
    node_of_robot = node_of_robot or {k: f"n_{k}" for k in robots}
    bias = bias or {}
    static_pos = {n: np.array([1.0 + 1.5 * i, -2.0, 0.3]) for i, n in enumerate(extra_nodes)}
    T = STORE.types
    with Writer(path, version=9) as w:
        mocap = {k: w.add_connection(f"/vrpn_client_node/turtlebot{k}/pose", "geometry_msgs/msg/PoseStamped", typestore=STORE) for k in robots}
        chair = w.add_connection("/vrpn_client_node/chair/pose", "geometry_msgs/msg/PoseStamped", typestore=STORE)
        odom = {k: w.add_connection(f"/cali/turtle{k:02d}/odom", "nav_msgs/msg/Odometry", typestore=STORE) for k in odometry}
        nodes = [node_of_robot[k] for k in robots] + list(extra_nodes)
        where = {node_of_robot[k]: (lambda t, k=k: robot_position(k, t)) for k in robots}
        robot_of = {node_of_robot[k]: k for k in robots}
        where.update({n: (lambda t, p=p: p) for n, p in static_pos.items()})
        pairs = [(a, b) for i, a in enumerate(nodes) for b in nodes[i + 1:]]
        uwb = {}
        for a, b in pairs:
            uwb[(a, b)] = w.add_connection(f"/uwb/tof/{a}/{b}/distance", range_type, typestore=STORE)
            if mirrored:
                uwb[(b, a)] = w.add_connection(f"/uwb/tof/{b}/{a}/distance", range_type, typestore=STORE)
        events = []
        for t in np.arange(0.0, duration_s, 1 / 30):
            for k in robots:
                events.append((t, "mocap", k))
            events.append((t, "chair", 0))
        for t in np.arange(0.0, duration_s, 0.05):
            for k in odometry:
                events.append((t + 0.001, "odom", k))
        for t in np.arange(0.01, duration_s, 0.15):
            for p in pairs:
                events.append((t, "uwb", p))
        events.sort(key=lambda e: e[0])
        for t, kind, key in events:
            ts = T0 + t
            ns = int(round((ts + 0.02) * 1e9))  # recorder receives 20 ms after the source stamp
            if kind == "mocap":
                p = robot_position(key, 0.0 if key in parked else t)
                msg = T["geometry_msgs/msg/PoseStamped"](header=_header(ts), pose=_pose(p, heading(key, 0.0 if key in parked else t)))
                w.write(mocap[key], ns, STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
            elif kind == "chair":
                msg = T["geometry_msgs/msg/PoseStamped"](header=_header(ts), pose=_pose([9.0, 9.0, 0.4], 0.0))
                w.write(chair, ns, STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
            elif kind == "odom":
                p = robot_position(key, 0.0 if key in parked else t)
                cov = np.zeros(36)
                msg = T["nav_msgs/msg/Odometry"](
                    header=_header(ts, "odom"), child_frame_id="base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(p, heading(key, 0.0 if frozen_odometry else t)), covariance=cov),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                           angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                        covariance=cov),
                )
                w.write(odom[key], ns, STORE.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
            else:
                a, b = key
                d = float(np.linalg.norm(where[a](0.0 if robot_of.get(a) in parked else t)
                                         - where[b](0.0 if robot_of.get(b) in parked else t)))
                z = d + bias.get(a, 0.0) + bias.get(b, 0.0) + sigma * rng.standard_normal()
                if range_type == "sensor_msgs/msg/Range":
                    msg = T["sensor_msgs/msg/Range"](header=_header(ts, ""), radiation_type=1, field_of_view=0.0,
                                                     min_range=0.0, max_range=0.0, range=z)
                else:
                    msg = T[range_type](data=z)
                raw = STORE.serialize_cdr(msg, range_type)
                w.write(uwb[key], ns, raw)
                if mirrored:
                    w.write(uwb[(b, a)], ns + 1_000_000, raw)
    return path


def _db3(bag: Path) -> Path:
    (db,) = sorted(Path(bag).glob("*.db3"))
    return db


def edit_messages(bag: Path, topic: str, edit) -> int:
    """Rewrite the messages of ``topic`` in a written bag: ``edit(k, msg)`` mutates the k-th decoded message
    (in bag order) in place, or returns False to leave it unchanged. Returns the number rewritten."""
    import sqlite3

    con = sqlite3.connect(_db3(bag))
    (tid, msgtype), = con.execute("select id, type from topics where name = ?", (topic,)).fetchall()
    rows = con.execute("select id, data from messages where topic_id = ? order by timestamp, id", (tid,)).fetchall()
    n = 0
    for k, (mid, data) in enumerate(rows):
        msg = STORE.deserialize_cdr(data, msgtype)
        if edit(k, msg) is False:
            continue
        con.execute("update messages set data = ? where id = ?", (STORE.serialize_cdr(msg, msgtype), mid))
        n += 1
    con.commit()
    con.close()
    return n


def delete_messages(bag: Path, topic_like: str) -> None:
    """Delete every message of the topics matching the SQL LIKE pattern (metadata.yaml still counts them)."""
    import sqlite3

    con = sqlite3.connect(_db3(bag))
    con.execute("delete from messages where topic_id in (select id from topics where name like ?)", (topic_like,))
    con.commit()
    con.close()
