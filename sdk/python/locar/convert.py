"""Conversions between the estimator's types and the contract's messages (``locar.v1``).

``PeerEstimate`` (``locar.core.estimate``), ``VioSample`` and ``RangeSample`` (``locar.core.samples``)
<-> ``locar.v1.PeerEstimate`` / ``VioSample`` / ``RangeSample``. Conversions do not validate values: the
``RelativeLocalizer`` does that when samples are fed (:func:`feed`), and raises ``LocarInputError`` naming
the field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from locar.core.estimate import PeerEstimate
from locar.core.samples import RangeSample, VioSample
from locar.errors import LocarInputError
from locar.v1 import envelope_pb2, types_pb2

_TRACKING_USABLE = {
    types_pb2.TRACKING_STATE_UNSPECIFIED,
    types_pb2.TRACKING_STATE_NORMAL,
    types_pb2.TRACKING_STATE_LIMITED,
    types_pb2.TRACKING_STATE_RELOCALIZED,
}


def tracking_usable(state: int) -> bool:
    """Whether a VIO sample of ``TrackingState`` ``state`` gives a usable pose: an unknown value (a newer
    contract's) does not, as NOT_AVAILABLE does not. Every reader of the contract decides the same."""
    return state in _TRACKING_USABLE


_NLOS_TO_PROTO = {None: types_pb2.NLOS_HINT_UNSPECIFIED, "los": types_pb2.NLOS_HINT_LOS, "nlos": types_pb2.NLOS_HINT_NLOS}
_NLOS_FROM_PROTO = {v: k for k, v in _NLOS_TO_PROTO.items()}


def _vec3(values: Any) -> types_pb2.Vec3:
    x, y, z = (float(v) for v in values)
    return types_pb2.Vec3(x=x, y=y, z=z)


def _array3(v: types_pb2.Vec3) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _wrap(angle: float) -> float:
    a = math.remainder(float(angle), 2.0 * math.pi)
    return a + 2.0 * math.pi if a <= -math.pi else a


def estimate_to_proto(estimate: PeerEstimate, display_id: str) -> types_pb2.PeerEstimate:
    """PeerEstimate -> locar.v1.PeerEstimate (positions in the display's VIO / camera frames, metres)."""
    msg = types_pb2.PeerEstimate(
        display_id=display_id,
        target_id=estimate.target,
        time_s=float(estimate.t),
        position_m=_vec3(estimate.position),
        yaw_offset_rad=_wrap(estimate.yaw_offset),
        position_covariance_m2=[float(v) for v in np.asarray(estimate.covariance, dtype=np.float64).reshape(-1)],
        yaw_spread_rad=float(estimate.yaw_spread),
        converged=bool(estimate.converged),
    )
    if estimate.position_camera is not None:
        msg.position_in_camera_m.CopyFrom(_vec3(estimate.position_camera))
    if estimate.target_vio_position is not None:
        msg.target_vio_position_m.CopyFrom(_vec3(estimate.target_vio_position))
    msg.sources = int(estimate.sources)
    return msg


def estimate_from_proto(msg: types_pb2.PeerEstimate) -> PeerEstimate:
    """locar.v1.PeerEstimate -> PeerEstimate (the display id stays on the message: ``msg.display_id``)."""
    cov = np.array(list(msg.position_covariance_m2), dtype=np.float64)
    covariance = cov.reshape(3, 3) if cov.size == 9 else np.full((3, 3), np.nan)
    return PeerEstimate(
        target=msg.target_id,
        t=float(msg.time_s),
        position=_array3(msg.position_m),
        yaw_offset=float(msg.yaw_offset_rad),
        covariance=covariance,
        yaw_spread=float(msg.yaw_spread_rad),
        converged=bool(msg.converged),
        position_camera=_array3(msg.position_in_camera_m) if msg.HasField("position_in_camera_m") else None,
        target_vio_position=_array3(msg.target_vio_position_m) if msg.HasField("target_vio_position_m") else None,
        sources=max(int(msg.sources), 1),
    )


def vio_to_proto(sample: VioSample) -> types_pb2.VioSample:
    if not sample.tracking:
        state = types_pb2.TRACKING_STATE_NOT_AVAILABLE
    elif sample.relocalized:
        state = types_pb2.TRACKING_STATE_RELOCALIZED
    else:
        state = types_pb2.TRACKING_STATE_NORMAL
    qx, qy, qz, qw = (float(v) for v in sample.orientation)
    return types_pb2.VioSample(
        node_id=sample.node,
        time_s=float(sample.t),
        position_m=_vec3(sample.position),
        orientation=types_pb2.Quaternion(x=qx, y=qy, z=qz, w=qw),
        tracking_state=state,
    )


def vio_from_proto(msg: types_pb2.VioSample) -> VioSample:
    q = msg.orientation
    return VioSample(
        node=msg.node_id,
        t=float(msg.time_s),
        position=_array3(msg.position_m),
        orientation=np.array([q.x, q.y, q.z, q.w], dtype=np.float64),
        tracking=tracking_usable(msg.tracking_state),
        relocalized=msg.tracking_state == types_pb2.TRACKING_STATE_RELOCALIZED,
    )


def range_to_proto(sample: RangeSample) -> types_pb2.RangeSample:
    msg = types_pb2.RangeSample(
        initiator_id=sample.initiator,
        responder_id=sample.responder,
        time_s=float(sample.t),
        distance_m=float(sample.distance_m),
        nlos_hint=_NLOS_TO_PROTO.get(sample.nlos_hint, types_pb2.NLOS_HINT_UNSPECIFIED),
    )
    if sample.rssi_dbm is not None:
        msg.rssi_dbm = float(sample.rssi_dbm)
    if sample.quality is not None:
        msg.quality = float(sample.quality)
    return msg


def range_from_proto(msg: types_pb2.RangeSample) -> RangeSample:
    return RangeSample(
        initiator=msg.initiator_id,
        responder=msg.responder_id,
        t=float(msg.time_s),
        distance_m=float(msg.distance_m),
        rssi_dbm=float(msg.rssi_dbm) if msg.HasField("rssi_dbm") else None,
        quality=float(msg.quality) if msg.HasField("quality") else None,
        nlos_hint=_NLOS_FROM_PROTO.get(msg.nlos_hint),
    )


def to_proto(obj: Any, *, display_id: str | None = None):
    """Domain object -> message (PeerEstimate needs ``display_id``)."""
    if isinstance(obj, PeerEstimate):
        if display_id is None:
            raise TypeError("estimate_to_proto needs display_id")
        return estimate_to_proto(obj, display_id)
    if isinstance(obj, VioSample):
        return vio_to_proto(obj)
    if isinstance(obj, RangeSample):
        return range_to_proto(obj)
    raise TypeError(f"no contract message for {type(obj).__name__}")


def from_proto(msg: Any):
    """Message -> domain object (PeerEstimate, VioSample or RangeSample)."""
    if isinstance(msg, types_pb2.PeerEstimate):
        return estimate_from_proto(msg)
    if isinstance(msg, types_pb2.VioSample):
        return vio_from_proto(msg)
    if isinstance(msg, types_pb2.RangeSample):
        return range_from_proto(msg)
    raise TypeError(f"no domain type for {type(msg).__name__}")


def feed(localizer: Any, item: Any) -> bool:
    """Feed a VioSample / RangeSample (domain object or message, or an Envelope carrying one) into a
    RelativeLocalizer. Returns False when the item is not for the estimator (another payload, a range the
    localizer does not use, or a teammate's copy of one of the display's own exchanges: an Envelope's
    ``sender_id`` names who reported its range, see ``RelativeLocalizer.add_range_between``). Invalid
    values raise LocarInputError from the localizer."""
    reported_by = None
    if isinstance(item, envelope_pb2.Envelope):
        reported_by = item.sender_id or None
        kind = item.WhichOneof("payload")
        if kind == "vio":
            item = item.vio
        elif kind == "range":
            item = item.range
        else:
            return False
    if isinstance(item, (types_pb2.VioSample, types_pb2.RangeSample)):
        item = from_proto(item)
    if isinstance(item, VioSample):
        localizer.add_vio(item.node, item.t, item.position, item.orientation, tracking=item.tracking,
                          relocalized=item.relocalized)
        return True
    if isinstance(item, RangeSample):
        quality = {k: v for k, v in (("rssi_dbm", item.rssi_dbm), ("quality", item.quality)) if v is not None}
        return localizer.add_range_between(item.initiator, item.responder, item.t, item.distance_m,
                                           reported_by=reported_by, **quality)
    raise LocarInputError("item", f"cannot feed {type(item).__name__} to a localizer; expected a VioSample, "
                          "a RangeSample (domain object or locar.v1 message) or an Envelope carrying one")
