"""Reading ROS 2 bags (sqlite3 storage, CDR) into flat numpy arrays, with clear errors.

A thin layer over the ``rosbags`` package: it opens a bag, lists its topics, and decodes the three
message types the importers need (``geometry_msgs/msg/PoseStamped``, ``sensor_msgs/msg/Range``,
``nav_msgs/msg/Odometry``) into column arrays. Every failure a user can cause (a path that is not a bag,
a truncated or corrupt database, an unknown message type, a message that does not decode) becomes a
:class:`locar.errors.DatasetError` that names the bag, the topic and what to do.

Times: every message carries two clocks, the recorder's receive time (``bag_t``) and the source's header
stamp (``stamp``). Both are returned in seconds (float64, Unix epoch as recorded).
"""

from __future__ import annotations

import functools
import logging
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locar.errors import DatasetError

log = logging.getLogger(__name__)

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
RANGE = "sensor_msgs/msg/Range"
ODOMETRY = "nav_msgs/msg/Odometry"
SUPPORTED_TYPES = (POSE_STAMPED, RANGE, ODOMETRY)


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: name, message type, message count (from the bag's index)."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class TopicArrays:
    """Decoded messages of one topic, in bag order.

    ``bag_t`` (N,) and ``stamp`` (N,) in seconds (``stamp`` is 0 where the source left the header empty);
    ``values`` holds per-type columns: PoseStamped/Odometry -> ``position`` (N,3) m and ``orientation``
    (N,4) (qx, qy, qz, qw) in the message's own frame (z up for ROS); Range -> ``range`` (N,) m.
    """

    topic: str
    msgtype: str
    bag_t: np.ndarray
    stamp: np.ndarray
    values: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.bag_t.shape[0])


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    # The TIERS bags carry no embedded definitions; their types are all standard ROS 2 messages.
    return get_typestore(Stores.ROS2_HUMBLE)


def known_types() -> frozenset[str]:
    """Message types the reader can decode without definitions embedded in the bag."""
    return frozenset(_typestore().types)


def _bag_dir(path: Path) -> Path:
    path = Path(path)
    if path.is_file() and path.suffix == ".db3":
        path = path.parent
    if not path.exists():
        raise DatasetError(f"{path}: no such bag; pass the bag directory (the one holding metadata.yaml)")
    if not path.is_dir() or not (path / "metadata.yaml").is_file():
        raise DatasetError(
            f"{path}: not a ROS 2 bag directory (expected metadata.yaml and a .db3 file beside it)"
        )
    return path


def bag_directory(path: str | Path) -> Path:
    """The bag directory of ``path`` (the directory itself, or the parent of its .db3 file)."""
    return _bag_dir(Path(path))


def _open_reader(path: Path):
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    bag = _bag_dir(path)
    try:
        reader = Reader(bag)
        reader.open()
    except ReaderError as err:
        raise DatasetError(f"{bag}: cannot open the bag: {err}") from err
    except (sqlite3.DatabaseError, OSError) as err:
        raise DatasetError(f"{bag}: the bag database is truncated or corrupt ({err})") from err
    except UnicodeDecodeError as err:
        raise DatasetError(
            f"{bag / 'metadata.yaml'}: not a UTF-8 text file ({err}); the bag's metadata.yaml is corrupt "
            "(restore it from the original recording, or regenerate it with `ros2 bag reindex`)"
        ) from err
    return reader


def list_topics(path: str | Path) -> list[BagTopic]:
    """Topics of the bag at ``path`` (directory or its .db3), sorted by name."""
    reader = _open_reader(Path(path))
    try:
        return sorted(
            (BagTopic(c.topic, c.msgtype, int(c.msgcount)) for c in reader.connections),
            key=lambda t: t.name,
        )
    finally:
        reader.close()


def _decode(msg, msgtype: str) -> tuple[float, tuple]:
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    if msgtype == RANGE:
        return stamp, (float(msg.range),)
    pose = msg.pose if msgtype == POSE_STAMPED else msg.pose.pose
    p, q = pose.position, pose.orientation
    return stamp, ((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def read_topics(path: str | Path, topics: list[str]) -> dict[str, TopicArrays]:
    """Decode every message of ``topics`` from the bag at ``path``.

    Raises DatasetError when a topic is missing, has a type other than the three supported ones, or when
    a message cannot be read or decoded (truncated/corrupt bag); the message names the topic and index.
    """
    from rosbags.rosbag2.errors import ReaderError

    bag = _bag_dir(Path(path))
    reader = _open_reader(bag)
    store = _typestore()
    try:
        by_topic = {c.topic: c for c in reader.connections}
        missing = [t for t in topics if t not in by_topic]
        if missing:
            raise DatasetError(
                f"{bag}: missing topic(s) {', '.join(missing)}; the bag has "
                f"{len(by_topic)} topics (list them with `locar import inspect {bag}`)"
            )
        for t in topics:
            msgtype = by_topic[t].msgtype
            if msgtype not in SUPPORTED_TYPES:
                raise DatasetError(
                    f"{bag}: topic {t} has message type {msgtype!r}; the importer reads "
                    f"{', '.join(SUPPORTED_TYPES)}"
                )
            if msgtype not in store.types:
                raise DatasetError(f"{bag}: unknown message type {msgtype!r} on {t}")
        conns = [by_topic[t] for t in topics]
        rows: dict[str, list] = {t: [] for t in topics}
        index = {t: 0 for t in topics}
        try:
            for conn, bag_ns, raw in reader.messages(connections=conns):
                try:
                    msg = store.deserialize_cdr(raw, conn.msgtype)
                    stamp, vals = _decode(msg, conn.msgtype)
                except Exception as err:  # rosbags raises assorted struct/index errors on bad bytes
                    raise DatasetError(
                        f"{bag}: message {index[conn.topic]} of {conn.topic} does not decode as "
                        f"{conn.msgtype} ({type(err).__name__}: {err}); the bag is corrupt"
                    ) from err
                rows[conn.topic].append((bag_ns * 1e-9, stamp, vals))
                index[conn.topic] += 1
        except (sqlite3.DatabaseError, ReaderError) as err:
            raise DatasetError(f"{bag}: the bag database is truncated or corrupt ({err})") from err
    finally:
        reader.close()
    out: dict[str, TopicArrays] = {}
    for t in topics:
        msgtype = by_topic[t].msgtype
        r = rows[t]
        bag_t = np.array([x[0] for x in r], dtype=float)
        stamp = np.array([x[1] for x in r], dtype=float)
        if msgtype == RANGE:
            values = {"range": np.array([x[2][0] for x in r], dtype=float)}
        else:
            values = {
                "position": np.array([x[2][0] for x in r], dtype=float).reshape(-1, 3),
                "orientation": np.array([x[2][1] for x in r], dtype=float).reshape(-1, 4),
            }
        out[t] = TopicArrays(t, msgtype, bag_t, stamp, values)
        declared = by_topic[t].msgcount
        if declared and declared != len(bag_t):
            log.warning("%s: %s declares %d messages, %d read", bag, t, declared, len(bag_t))
    return out


def source_times(arrays: dict[str, TopicArrays]) -> tuple[dict[str, np.ndarray], dict]:
    """One clock for all topics: the header stamps, with the recorder's time as fallback.

    Header stamps are the source's clock (mocap server, UWB host), which is what the data means; but some
    publishers leave them empty (``stamp == 0``, e.g. a static robot's odometry). Those topics get the
    receive time shifted by the median (receive - stamp) offset of all stamped messages, so they share the
    stamped clock. Returns ``{topic: t (N,) s}`` and a report ``{"clock_offset_s", "fallback_topics"}``.
    """
    offsets = [a.bag_t - a.stamp for a in arrays.values() if len(a) and np.all(a.stamp > 0)]
    offset = float(np.median(np.concatenate(offsets))) if offsets else 0.0
    times: dict[str, np.ndarray] = {}
    fallback: list[str] = []
    for topic, a in arrays.items():
        if len(a) and np.all(a.stamp > 0):
            times[topic] = a.stamp
        else:
            times[topic] = a.bag_t - offset
            if len(a):
                fallback.append(topic)
    return times, {"clock_offset_s": offset, "fallback_topics": sorted(fallback)}
