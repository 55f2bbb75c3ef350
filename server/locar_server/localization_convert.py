"""Protobuf <-> domain conversions of the localization server (the servicer stays thin).

Incoming samples are validated first (``locar.transport.validate``), so conversion cannot fail here.
"""

from __future__ import annotations

import math
from typing import Any

from locar.convert import estimate_to_proto
from locar.errors import LocarInputError
from locar.v1 import localization_service_pb2 as svc_pb2
from locar.v1 import types_pb2
from locar_server.localization_team import EstimatePacer, RangeEvent, TickOutput, VioEvent

#: Tracking states whose pose the filter may use.
_TRACKING_OK = {
    types_pb2.TRACKING_STATE_UNSPECIFIED,
    types_pb2.TRACKING_STATE_NORMAL,
    types_pb2.TRACKING_STATE_LIMITED,
    types_pb2.TRACKING_STATE_RELOCALIZED,
}


_NLOS_HINTS = {types_pb2.NLOS_HINT_LOS: "los", types_pb2.NLOS_HINT_NLOS: "nlos"}


def vio_event(msg: types_pb2.VioSample) -> VioEvent:
    p, q = msg.position_m, msg.orientation
    return VioEvent(
        t=float(msg.time_s),
        node=msg.node_id,
        position=(p.x, p.y, p.z),
        orientation=(q.x, q.y, q.z, q.w),
        tracking=msg.tracking_state in _TRACKING_OK,
        relocalized=msg.tracking_state == types_pb2.TRACKING_STATE_RELOCALIZED,
    )


def range_event(msg: types_pb2.RangeSample) -> RangeEvent:
    quality: list[tuple[str, float]] = []
    if msg.HasField("rssi_dbm"):
        quality.append(("rssi_dbm", float(msg.rssi_dbm)))
    if msg.HasField("quality"):
        quality.append(("quality", float(msg.quality)))
    if msg.nlos_hint in _NLOS_HINTS:
        quality.append(("nlos_hint", _NLOS_HINTS[msg.nlos_hint]))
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
        tracking_state=(types_pb2.TRACKING_STATE_NOT_AVAILABLE if not event.tracking
                        else types_pb2.TRACKING_STATE_RELOCALIZED if event.relocalized else types_pb2.TRACKING_STATE_NORMAL),
    )


def range_sample(event: RangeEvent) -> types_pb2.RangeSample:
    msg = types_pb2.RangeSample(initiator_id=event.initiator, responder_id=event.responder, time_s=event.t, distance_m=event.distance_m)
    for key, value in event.quality:
        if key == "nlos_hint":
            msg.nlos_hint = types_pb2.NLOS_HINT_LOS if value == "los" else types_pb2.NLOS_HINT_NLOS
        else:
            setattr(msg, key, value)
    return msg


def estimate_batch(tick: TickOutput) -> types_pb2.EstimateBatch:
    return types_pb2.EstimateBatch(
        display_id=tick.display,
        time_s=tick.t,
        estimates=[estimate_to_proto(tick.estimates[target], tick.display) for target in sorted(tick.estimates)],
    )


def own_estimate_batch(tick: TickOutput) -> types_pb2.EstimateBatch | None:
    """The tick's filter's own estimates (``tick.own``; None for a localizer without them): what the
    server publishes on MQTT for its teammates' team fusion. The fused estimates a phone is sent are
    never published: a fused estimate fused again counts its teammates twice."""
    if tick.own is None:
        return None
    return types_pb2.EstimateBatch(
        display_id=tick.display,
        time_s=tick.t,
        estimates=[estimate_to_proto(tick.own[target], tick.display) for target in sorted(tick.own)],
    )


def tick_batches(tick: TickOutput, pacer: EstimatePacer | None
                 ) -> tuple[types_pb2.EstimateBatch, types_pb2.EstimateBatch | None]:
    """The batch the phone is sent (fused), and the batch to publish on MQTT when ``pacer`` (None: nothing
    is published) says this tick is due: the filter's own estimates, or the phone's batch for a localizer
    without them (nothing fused there). Only published ticks are converted twice."""
    drawn = estimate_batch(tick)
    if pacer is None or not pacer.due(tick.display, tick.t):
        return drawn, None
    own = own_estimate_batch(tick)
    return drawn, drawn if own is None else own


def estimates_response(batch: types_pb2.EstimateBatch) -> svc_pb2.SessionResponse:
    return svc_pb2.SessionResponse(estimates=batch)


#: Bounds of what a join may say about its site (a tall tower has ~160 floors; storeys are 2-10 m).
MAX_SITE_FLOORS = 200
SITE_FLOOR_HEIGHT_M = (2.0, 10.0)


def site_overrides(site: svc_pb2.Site) -> dict[str, Any]:
    """FilterConfig overrides for what a join says about its site ({} when it says nothing).

    Raises LocarInputError naming the field for a floor count or a floor height out of bounds."""
    overrides: dict[str, Any] = {}
    if site.floors:
        if site.floors > MAX_SITE_FLOORS:
            raise LocarInputError("join.site.floors", f"must be 0 (unknown) or 1..{MAX_SITE_FLOORS}, got {site.floors}")
        overrides["floor_levels"] = int(site.floors) - 1
    if site.floor_height_m:
        lo, hi = SITE_FLOOR_HEIGHT_M
        if not (math.isfinite(site.floor_height_m) and lo <= site.floor_height_m <= hi):
            raise LocarInputError("join.site.floor_height_m",
                                  f"must be 0 (the default) or {lo:g}..{hi:g} m, got {site.floor_height_m!r}")
        overrides["floor_height_m"] = float(site.floor_height_m)
    return overrides


def site_message(config: Any) -> svc_pb2.Site:
    """The site a filter configuration assumes (``SessionJoined.site``)."""
    return svc_pb2.Site(floors=config.floor_levels + 1, floor_height_m=config.floor_height_m)
