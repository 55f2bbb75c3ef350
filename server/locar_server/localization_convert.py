"""Protobuf <-> domain conversions of the localization server (the servicer stays thin).

Incoming samples are validated first (``locar.transport.validate``), so conversion cannot fail here.
"""

from __future__ import annotations

import math
from typing import Any

from locar.v1 import localization_service_pb2 as svc_pb2
from locar.v1 import types_pb2
from locar_server.localization_team import RangeEvent, TickOutput, VioEvent

#: Tracking states whose pose the filter may use.
_TRACKING_OK = {
    types_pb2.TRACKING_STATE_UNSPECIFIED,
    types_pb2.TRACKING_STATE_NORMAL,
    types_pb2.TRACKING_STATE_LIMITED,
    types_pb2.TRACKING_STATE_RELOCALIZED,
}


def vio_event(msg: types_pb2.VioSample) -> VioEvent:
    p, q = msg.position_m, msg.orientation
    return VioEvent(
        t=float(msg.time_s),
        node=msg.node_id,
        position=(p.x, p.y, p.z),
        orientation=(q.x, q.y, q.z, q.w),
        tracking=msg.tracking_state in _TRACKING_OK,
    )


def range_event(msg: types_pb2.RangeSample) -> RangeEvent:
    quality: list[tuple[str, float]] = []
    if msg.HasField("rssi_dbm"):
        quality.append(("rssi_dbm", float(msg.rssi_dbm)))
    if msg.HasField("quality"):
        quality.append(("quality", float(msg.quality)))
    return RangeEvent(
        t=float(msg.time_s), initiator=msg.initiator_id, responder=msg.responder_id,
        distance_m=float(msg.distance_m), quality=tuple(quality),
    )


def vio_sample(event: VioEvent) -> types_pb2.VioSample:
    x, y, z = event.position
    qx, qy, qz, qw = event.orientation
    return types_pb2.VioSample(
        node_id=event.node,
        time_s=event.t,
        position_m=types_pb2.Vec3(x=x, y=y, z=z),
        orientation=types_pb2.Quaternion(x=qx, y=qy, z=qz, w=qw),
        tracking_state=types_pb2.TRACKING_STATE_NORMAL if event.tracking else types_pb2.TRACKING_STATE_NOT_AVAILABLE,
    )


def range_sample(event: RangeEvent) -> types_pb2.RangeSample:
    msg = types_pb2.RangeSample(initiator_id=event.initiator, responder_id=event.responder, time_s=event.t, distance_m=event.distance_m)
    for key, value in event.quality:
        setattr(msg, key, value)
    return msg


def _vec3(values: Any) -> types_pb2.Vec3:
    x, y, z = (float(v) for v in values)
    return types_pb2.Vec3(x=x, y=y, z=z)


def peer_estimate(display: str, estimate: Any) -> types_pb2.PeerEstimate:
    """``locar.core.estimate.PeerEstimate`` -> ``locar.v1.PeerEstimate`` (display VIO frame, metres)."""
    yaw = math.remainder(float(estimate.yaw_offset), 2.0 * math.pi)
    if yaw <= -math.pi:
        yaw += 2.0 * math.pi
    msg = types_pb2.PeerEstimate(
        display_id=display,
        target_id=estimate.target,
        time_s=float(estimate.t),
        position_m=_vec3(estimate.position),
        yaw_offset_rad=yaw,
        position_covariance_m2=[float(v) for v in estimate.covariance.reshape(-1)],
        yaw_spread_rad=float(estimate.yaw_spread),
        converged=bool(estimate.converged),
    )
    if estimate.position_camera is not None:
        msg.position_in_camera_m.CopyFrom(_vec3(estimate.position_camera))
    return msg


def estimate_batch(tick: TickOutput) -> types_pb2.EstimateBatch:
    return types_pb2.EstimateBatch(
        display_id=tick.display,
        time_s=tick.t,
        estimates=[peer_estimate(tick.display, tick.estimates[target]) for target in sorted(tick.estimates)],
    )


def estimates_response(batch: types_pb2.EstimateBatch) -> svc_pb2.SessionResponse:
    return svc_pb2.SessionResponse(estimates=batch)
