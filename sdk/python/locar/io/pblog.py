"""Recording <-> protobuf log (``.pblog``): a length-delimited stream of ``locar.v1.Envelope``.

Layout written by :func:`write_pblog` (docs/protocol.md, "Log / file form"):

1. one ``recording_header`` (name, source up axis, further meta.toml keys as JSON, names of the
   extra range columns),
2. one ``announcement`` per node (id, kind, beacon position, scored), in meta.toml order,
3. every ``vio``, ``range`` and ``ground_truth`` sample merged in time order (stable: ties keep
   vio, range, ground-truth order and each table's own order).

Lossless both ways: floats travel as doubles, range extras as ``rssi_dbm`` / ``quality`` fields
or the ``extras`` map (NaN = "not reported" = absent). The log is always y-up.

Reading validates like the CSV reader (finite numbers, unit quaternions, declared nodes, time order
per stream, duplicates; announcements like meta.toml's [[nodes]], extra_meta_json must be a JSON
object); errors carry ``line`` = the 1-based index of the offending message.
A log without header or announcements (e.g. captured from a live session) is accepted: the name
comes from the file name and every node seen becomes a mobile node. Payloads that are not part of
a recording (estimates, check-ins, notices) are skipped and counted.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from locar.errors import BadValueError, RecordingError, UnknownNodeError
from locar.io.delimited import DEFAULT_MAX_MESSAGE_BYTES, iter_delimited, write_delimited_file
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.io.recording import _RESERVED_META_KEYS, _codes, check_node, check_stream_order, check_unit_quaternions

logger = logging.getLogger(__name__)

_KIND_TO_PROTO = {"mobile": 1, "static": 2, "beacon": 3}  # locar.v1.NodeKind numbers
_PROTO_TO_KIND = {v: k for k, v in _KIND_TO_PROTO.items()}
_OPTIONAL_RANGE_FIELDS = ("rssi_dbm", "quality")


def recording_to_envelopes(rec: Recording) -> Iterator:
    """The Envelopes of ``rec`` in log order (header, announcements, samples by time)."""
    from locar.v1 import envelope_pb2, types_pb2

    Envelope = envelope_pb2.Envelope
    Vec3, Quaternion = types_pb2.Vec3, types_pb2.Quaternion
    try:
        extra_json = json.dumps(rec.meta, ensure_ascii=False) if rec.meta else ""
    except TypeError as err:
        raise RecordingError(rec.name, f"meta cannot be stored in a log ({err}); use numbers, strings, lists, tables") from err
    yield Envelope(
        recording_header=types_pb2.RecordingHeader(
            name=rec.name,
            source_up_axis=rec.source_up_axis,
            extra_meta_json=extra_json,
            range_extra_columns=list(rec.ranges.extras),
        )
    )
    for node in rec.nodes:
        announcement = types_pb2.NodeAnnouncement(node_id=node.id, kind=_KIND_TO_PROTO[node.kind], scored=node.scored)
        if node.position is not None:
            x, y, z = node.position
            announcement.position_m.CopyFrom(Vec3(x=x, y=y, z=z))
        yield Envelope(announcement=announcement)

    def poses(table: PoseTable) -> tuple[list, list, list, list]:
        return table.t.tolist(), table.node.tolist(), table.position.tolist(), table.orientation.tolist()

    vt, vn, vp, vq = poses(rec.vio)
    gt, gn, gp, gq = poses(rec.groundtruth)
    r = rec.ranges
    rt, ri, rr, rd = r.t.tolist(), r.initiator.tolist(), r.responder.tolist(), r.range_m.tolist()
    extras = {name: values.tolist() for name, values in r.extras.items()}

    times = np.concatenate([rec.vio.t, r.t, rec.groundtruth.t]).astype(np.float64)
    kinds = np.concatenate([np.zeros(len(vt), int), np.ones(len(rt), int), np.full(len(gt), 2)])
    index = np.concatenate([np.arange(len(vt)), np.arange(len(rt)), np.arange(len(gt))])
    order = np.lexsort((index, kinds, times))
    tracking = types_pb2.TRACKING_STATE_NORMAL
    for kind, i in zip(kinds[order].tolist(), index[order].tolist()):
        if kind == 0:
            p, q = vp[i], vq[i]
            yield Envelope(vio=types_pb2.VioSample(
                node_id=vn[i], time_s=vt[i], position_m=Vec3(x=p[0], y=p[1], z=p[2]),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]), tracking_state=tracking,
            ))
        elif kind == 1:
            sample = types_pb2.RangeSample(initiator_id=ri[i], responder_id=rr[i], time_s=rt[i], distance_m=rd[i])
            for name, values in extras.items():
                value = values[i]
                if math.isnan(value):
                    continue
                if name in _OPTIONAL_RANGE_FIELDS:
                    setattr(sample, name, value)
                else:
                    sample.extras[name] = value
            yield Envelope(range=sample)
        else:
            p, q = gp[i], gq[i]
            yield Envelope(ground_truth=types_pb2.GroundTruthPose(
                node_id=gn[i], time_s=gt[i], position_m=Vec3(x=p[0], y=p[1], z=p[2]),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ))


def write_pblog(rec: Recording, path: str | Path) -> int:
    """Writes ``rec`` as a delimited Envelope log; returns the number of messages."""
    path = Path(path)
    if path.is_dir():
        raise RecordingError(path, "is a directory; give the path of the .pblog file to write")
    try:
        return write_delimited_file(path, recording_to_envelopes(rec))
    except OSError as err:
        raise RecordingError(path, f"cannot write: {err.strerror or err}") from err


class _PoseRows:
    def __init__(self) -> None:
        self.t: list[float] = []
        self.node: list[str] = []
        self.values: list[tuple[float, ...]] = []
        self.message: list[int] = []

    def add(self, sample, message_index: int) -> None:
        p, q = sample.position_m, sample.orientation
        self.t.append(sample.time_s)
        self.node.append(sample.node_id)
        self.values.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        self.message.append(message_index)


def envelopes_to_recording(envelopes: Iterable, *, source: str | Path = "<log>") -> Recording:
    """Builds and validates a Recording from Envelopes (see the module docstring)."""
    header = None
    header_message = None
    nodes: list[NodeInfo] = []
    announced: set[str] = set()
    vio, gt = _PoseRows(), _PoseRows()
    ranges: list = []
    range_messages: list[int] = []
    skipped = 0
    for k, env in enumerate(envelopes, start=1):
        which = env.WhichOneof("payload")
        if which == "vio":
            vio.add(env.vio, k)
        elif which == "range":
            ranges.append(env.range)
            range_messages.append(k)
        elif which == "ground_truth":
            gt.add(env.ground_truth, k)
        elif which == "announcement":
            nodes.append(_node_from_announcement(env.announcement, announced, source, k))
        elif which == "recording_header":
            if header is not None:
                raise BadValueError(source, "a second recording_header; a log holds one recording", line=k)
            header, header_message = env.recording_header, k
        else:
            skipped += 1
    if skipped:
        logger.info("%s: skipped %d messages that are not part of a recording", source, skipped)

    if header is not None:
        name = header.name
        if not name:
            raise BadValueError(source, "recording_header.name is empty; give the recording a name", line=header_message)
        source_up_axis = header.source_up_axis or "y"
        if source_up_axis not in ("y", "z"):
            raise BadValueError(source, f"recording_header.source_up_axis = {source_up_axis!r}; must be y or z")
        meta = _meta_from_json(header.extra_meta_json, source, header_message)
        extra_columns = list(header.range_extra_columns)
    else:
        name, source_up_axis, meta = Path(str(source)).stem, "y", {}
        extra_columns = sorted({n for r in ranges for n in r.extras} | {f for f in _OPTIONAL_RANGE_FIELDS if any(r.HasField(f) for r in ranges)})

    if not nodes:
        # Every node seen becomes a mobile node, validated like an announced one at its first message.
        first_seen: dict[str, int] = {}
        for node_id, message in [
            *zip(vio.node, vio.message), *zip(gt.node, gt.message),
            *((x, m) for r, m in zip(ranges, range_messages) for x in (r.initiator_id, r.responder_id)),
        ]:
            first_seen.setdefault(node_id, message)
        nodes = [check_node({"id": i}, set(), source, m, f"message {m}: node of a sample") for i, m in first_seen.items()]
    known = {n.id for n in nodes}

    vio_table = _pose_table(vio, known, source, "vio")
    gt_table = _pose_table(gt, known, source, "ground_truth")
    range_table = _range_table(ranges, range_messages, extra_columns, known, source)
    return Recording(
        name=name, nodes=tuple(nodes), vio=vio_table, ranges=range_table, groundtruth=gt_table,
        up_axis="y", source_up_axis=source_up_axis, meta=meta,
    )


def _node_from_announcement(a, announced: set[str], source, k: int) -> NodeInfo:
    """The announced node, validated like a meta.toml [[nodes]] table (``announced``: ids so far)."""
    kind = _PROTO_TO_KIND.get(a.kind)
    if kind is None:
        raise BadValueError(source, f"announcement of {a.node_id!r} has kind {a.kind}; use MOBILE, STATIC or BEACON", line=k)
    entry = {"id": a.node_id, "kind": kind}
    if a.HasField("position_m"):
        entry["position"] = [a.position_m.x, a.position_m.y, a.position_m.z]
    if a.HasField("scored"):
        entry["scored"] = a.scored
    return check_node(entry, announced, source, k, f"message {k}: announcement")


def _meta_from_json(text: str, source, k: int | None) -> dict:
    """``recording_header.extra_meta_json`` -> the further meta.toml keys (a JSON object; "" = none)."""
    if not text:
        return {}
    try:
        meta = json.loads(text)
    except ValueError as err:  # JSONDecodeError, or an integer of more digits than int() converts
        raise BadValueError(source, f"recording_header.extra_meta_json is not valid JSON: {err}", line=k) from err
    except RecursionError:
        raise BadValueError(source, "recording_header.extra_meta_json is not valid JSON: nested too deeply", line=k) from None
    if not isinstance(meta, dict):
        raise BadValueError(source, f"recording_header.extra_meta_json must be a JSON object ({{\"key\": value, ...}}), "
                            f"got {text[:40]!r}", line=k)
    reserved = sorted(_RESERVED_META_KEYS & set(meta))
    if reserved:
        raise BadValueError(source, f"recording_header.extra_meta_json: key(s) {', '.join(reserved)} are reserved "
                            "(name and up_axis have their own fields, nodes are announced); rename them", line=k)
    return meta


def _check_known(ids: np.ndarray, known: set[str], source, messages: list[int], what: str) -> None:
    unknown = set(ids.tolist()) - known
    if unknown:
        i = min(int(np.flatnonzero(ids == u)[0]) for u in unknown)
        raise UnknownNodeError(
            source, f"message {messages[i]}: {what} {ids[i]!r} is not announced; add a NodeAnnouncement", line=messages[i]
        )


def _check_finite(values: np.ndarray, source, messages: list[int], what: str) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))[0])
        raise BadValueError(source, f"message {messages[i]}: {what} is not finite", line=messages[i])


def _pose_table(rows: _PoseRows, known: set[str], source, what: str) -> PoseTable:
    if not rows.t:
        return PoseTable.empty()
    t = np.array(rows.t, dtype=np.float64)
    node = np.array(rows.node, dtype=object)
    values = np.array(rows.values, dtype=np.float64)
    locate = rows.message.__getitem__
    _check_finite(t, source, rows.message, f"{what}.time_s")
    _check_finite(values, source, rows.message, f"{what} position/orientation")
    _check_known(node, known, source, rows.message, f"{what}.node_id")
    check_unit_quaternions(values[:, 3:], source, locate)
    check_stream_order(t, _codes(node), source, locate, "node", lambda i: f"node {node[i]!r}")
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], node[order], values[order, :3], values[order, 3:])


def _range_table(ranges: list, messages: list[int], extra_columns: list[str], known, source) -> RangeTable:
    if not ranges:
        table = RangeTable.empty()
        return RangeTable(table.t, table.initiator, table.responder, table.range_m, {n: np.zeros(0) for n in extra_columns})
    t = np.array([r.time_s for r in ranges], dtype=np.float64)
    initiator = np.array([r.initiator_id for r in ranges], dtype=object)
    responder = np.array([r.responder_id for r in ranges], dtype=object)
    distance = np.array([r.distance_m for r in ranges], dtype=np.float64)
    nan = math.nan
    extras = {}
    for name in extra_columns:
        if name in _OPTIONAL_RANGE_FIELDS:
            extras[name] = np.array([getattr(r, name) if r.HasField(name) else nan for r in ranges], dtype=np.float64)
        else:
            extras[name] = np.array([r.extras.get(name, nan) for r in ranges], dtype=np.float64)
    locate = messages.__getitem__
    _check_finite(t, source, messages, "range.time_s")
    _check_finite(distance, source, messages, "range.distance_m")
    for name, values in extras.items():
        if np.isinf(values).any():
            i = int(np.flatnonzero(np.isinf(values))[0])
            raise BadValueError(source, f"message {messages[i]}: range extra {name!r} is infinite", line=messages[i])
    _check_known(initiator, known, source, messages, "range.initiator_id")
    _check_known(responder, known, source, messages, "range.responder_id")
    same = initiator == responder
    if same.any():
        i = int(np.flatnonzero(same)[0])
        raise BadValueError(source, f"message {messages[i]}: node {initiator[i]!r} ranges to itself", line=messages[i])
    check_stream_order(
        t, _codes(initiator, responder), source, locate, "(initiator, responder) pair",
        lambda i: f"pair {initiator[i]!r} -> {responder[i]!r}",
    )
    order = np.argsort(t, kind="stable")
    return RangeTable(t[order], initiator[order], responder[order], distance[order], {k: v[order] for k, v in extras.items()})


def read_pblog(
    path: str | Path, *, max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, lenient: bool = False
) -> Recording:
    """Reads a delimited Envelope log into a validated Recording.

    FramingError for a malformed stream (strict), RecordingError subclasses for invalid content.
    """
    from locar.v1 import envelope_pb2

    path = Path(path)
    if path.is_dir():
        raise RecordingError(path, "is a directory, not a .pblog file; a recording directory is read with read_recording")
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise RecordingError(path, "file not found") from None
    except OSError as err:
        raise RecordingError(path, f"cannot open: {err.strerror or err}") from err
    with stream:
        envelopes = iter_delimited(stream, envelope_pb2.Envelope, max_message_bytes=max_message_bytes, lenient=lenient)
        return envelopes_to_recording(envelopes, source=path)
