"""Validation of incoming contract messages, shared by the MQTT peer exchange and the servers.

Each check raises :class:`~locar.errors.LocarInputError` whose ``field`` is the dotted path of the
offending field as a client sees it (``vio.position_m.x``, ``range.distance_m``), so a gRPC server can
answer INVALID_ARGUMENT naming it and an MQTT consumer can count the drop by cause.
"""

from __future__ import annotations

import math

from locar.errors import LocarInputError
from locar.limits import MAX_ABS_POSITION_M, MAX_ABS_TIME_S
from locar.transport.topics import check_topic_level
from locar.v1 import types_pb2

#: Longest range accepted, m (UWB reaches ~300 m at most; anything longer is garbage).
MAX_RANGE_M = 1000.0
QUATERNION_NORM_TOLERANCE = 1e-3


def _finite(value: float, field: str, *, bound: float) -> float:
    if not math.isfinite(value):
        raise LocarInputError(field, f"must be finite, got {value!r}")
    if abs(value) > bound:
        raise LocarInputError(field, f"|{value!r}| exceeds {bound:g}")
    return value


def check_node_id(node_id: str, field: str) -> str:
    """A node id must be usable as one MQTT topic level (no / + # NUL, not empty, no leading $)."""
    check_topic_level(node_id, field)
    if len(node_id) > 128:
        raise LocarInputError(field, f"is {len(node_id)} characters long; at most 128")
    return node_id


def check_time(value: float, field: str) -> float:
    return _finite(value, field, bound=MAX_ABS_TIME_S)


def check_vec3(vec, field: str, *, bound: float = MAX_ABS_POSITION_M) -> None:
    for axis in ("x", "y", "z"):
        _finite(getattr(vec, axis), f"{field}.{axis}", bound=bound)


def check_quaternion(quat, field: str) -> None:
    for axis in ("x", "y", "z", "w"):
        _finite(getattr(quat, axis), f"{field}.{axis}", bound=1.0 + QUATERNION_NORM_TOLERANCE)
    norm = math.sqrt(quat.x**2 + quat.y**2 + quat.z**2 + quat.w**2)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise LocarInputError(field, f"must be a unit quaternion (x, y, z, w), norm is {norm:.6f}")


def check_vio(msg, prefix: str = "vio") -> None:
    """Validate a ``locar.v1.VioSample`` (node id, time, finite position, unit quaternion)."""
    check_node_id(msg.node_id, f"{prefix}.node_id")
    check_time(msg.time_s, f"{prefix}.time_s")
    if not msg.HasField("position_m"):
        raise LocarInputError(f"{prefix}.position_m", "is required")
    check_vec3(msg.position_m, f"{prefix}.position_m")
    if not msg.HasField("orientation"):
        raise LocarInputError(f"{prefix}.orientation", "is required")
    check_quaternion(msg.orientation, f"{prefix}.orientation")


def check_range(msg, prefix: str = "range") -> None:
    """Validate a ``locar.v1.RangeSample`` (two distinct node ids, time, 0 <= distance <= 1 km)."""
    check_node_id(msg.initiator_id, f"{prefix}.initiator_id")
    check_node_id(msg.responder_id, f"{prefix}.responder_id")
    if msg.initiator_id == msg.responder_id:
        raise LocarInputError(f"{prefix}.responder_id", "equals initiator_id; a range needs two nodes")
    check_time(msg.time_s, f"{prefix}.time_s")
    distance = _finite(msg.distance_m, f"{prefix}.distance_m", bound=MAX_RANGE_M)
    if distance < 0.0:
        raise LocarInputError(f"{prefix}.distance_m", f"must be >= 0, got {distance!r}")
    if msg.HasField("rssi_dbm"):
        _finite(msg.rssi_dbm, f"{prefix}.rssi_dbm", bound=1000.0)
    if msg.HasField("quality"):
        q = _finite(msg.quality, f"{prefix}.quality", bound=100.0)
        if q < 0.0:
            raise LocarInputError(f"{prefix}.quality", f"must be in 0..100, got {q!r}")


def check_published_vio(msg, node: str) -> None:
    """:func:`check_vio`, and the sample is ``node``'s own: a node publishes only its own VIO, on its topic."""
    check_vio(msg)
    if msg.node_id != node:
        raise LocarInputError("vio.node_id", f"{msg.node_id!r} published on {node!r}'s topic")


def check_published_status(notice, node: str) -> None:
    """A ``status`` topic's SessionNotice: online (PEER_JOINED) or offline (PEER_LEFT), of ``node`` itself
    (its ``node_id``, when set, names the topic's node): any other notice there is not a status."""
    if notice.kind not in (types_pb2.NOTICE_KIND_PEER_JOINED, types_pb2.NOTICE_KIND_PEER_LEFT):
        raise LocarInputError("notice.kind", f"a status is PEER_JOINED or PEER_LEFT, got {notice.kind}")
    if notice.node_id and notice.node_id != node:
        raise LocarInputError("notice.node_id", f"{notice.node_id!r} published on {node!r}'s status topic")


def check_published_range(msg, node: str) -> None:
    """:func:`check_range`, and ``node`` is one end of it: a node publishes only its own board's ranges."""
    check_range(msg)
    if node not in (msg.initiator_id, msg.responder_id):
        raise LocarInputError("range", f"range {msg.initiator_id}-{msg.responder_id} published on {node!r}'s topic")


def check_estimate(msg, prefix: str = "estimate") -> None:
    """Validate a ``locar.v1.PeerEstimate`` as far as a receiver uses it: ids, time, finite position and
    covariance (9 values), finite yaw offset and spread (>= 0), finite target VIO position when present."""
    check_node_id(msg.display_id, f"{prefix}.display_id")
    check_node_id(msg.target_id, f"{prefix}.target_id")
    if msg.display_id == msg.target_id:
        raise LocarInputError(f"{prefix}.target_id", "equals display_id; a display does not estimate itself")
    check_time(msg.time_s, f"{prefix}.time_s")
    if not msg.HasField("position_m"):
        raise LocarInputError(f"{prefix}.position_m", "is required")
    check_vec3(msg.position_m, f"{prefix}.position_m")
    if len(msg.position_covariance_m2) != 9:
        raise LocarInputError(f"{prefix}.position_covariance_m2", f"needs 9 values, got {len(msg.position_covariance_m2)}")
    for value in msg.position_covariance_m2:
        _finite(value, f"{prefix}.position_covariance_m2", bound=MAX_ABS_POSITION_M**2)
    _finite(msg.yaw_offset_rad, f"{prefix}.yaw_offset_rad", bound=4.0 * math.pi)
    if _finite(msg.yaw_spread_rad, f"{prefix}.yaw_spread_rad", bound=4.0 * math.pi) < 0.0:
        raise LocarInputError(f"{prefix}.yaw_spread_rad", f"must be >= 0, got {msg.yaw_spread_rad!r}")
    if msg.HasField("target_vio_position_m"):
        check_vec3(msg.target_vio_position_m, f"{prefix}.target_vio_position_m")


def check_published_estimate(msg, node: str) -> None:
    """:func:`check_estimate`, and the estimate is ``node``'s own: a node publishes only what its filter
    estimates, on its topic."""
    check_estimate(msg)
    if msg.display_id != node:
        raise LocarInputError("estimate.display_id", f"{msg.display_id!r} published on {node!r}'s topic")
