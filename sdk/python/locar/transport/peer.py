"""Device-side peer exchange over MQTT: what an SDK instance on a phone or a field device runs.

``PeerExchange`` sits between a device's own sensors, its ``RelativeLocalizer`` and the team's MQTT topics:

- the device's own VIO goes into its localizer at full rate (60 Hz) and is published on
  ``locar/v1/{team}/{node}/vio`` at ``vio_rate_hz`` (10 Hz: the filter's lazy motion model only needs the
  displacement between ranges, and 10 Hz keeps a neighbour link far under 16 kbit/s);
- the ranges its board measures go into the localizer and are published on ``.../{node}/range``;
- neighbours' VIO and ranges (those between two neighbours too: the filter uses teammates' ranges, see
  ``FilterConfig.peer_ranges``) come back from the same topics and are fed into the localizer; a retained
  ``status`` tells who is online;
- team fusion: once per ``1 / estimate_rate_hz`` of its own VIO time the device publishes its filter's own
  estimates (``own_estimates()``, one ``EstimateBatch`` on ``.../{node}/estimate``), and neighbours'
  batches go into ``add_teammate_estimates``, so ``estimates()`` are fused with the team's
  (``locar.core.team_fusion``). Fused estimates (``sources`` > 1) are never published, and ignored when
  received: fusing them back would count a teammate twice.

Malformed or invalid messages (bad payloads, NaN, a node publishing samples of another node) are dropped
and counted in ``stats()``. Callbacks arrive on paho's thread; a lock serialises every localizer call, so
the application may call ``add_own_*`` and ``estimates()`` from its own thread.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
from typing import Any

from locar.convert import estimate_from_proto, estimate_to_proto, tracking_usable
from locar.errors import LocarInputError
from locar.transport.mqtt import MqttMessage, MqttTransport
from locar.transport.topics import check_topic_level, subscription
from locar.transport.validate import (
    check_published_estimate,
    check_published_range,
    check_published_status,
    check_published_vio,
)
from locar.v1 import envelope_pb2, types_pb2

log = logging.getLogger(__name__)


class PeerExchange:
    """Share one device's VIO and ranges with its team and feed the team's into ``localizer``.

    ``localizer`` is a ``locar.localizer.RelativeLocalizer`` whose ``self_id`` is ``node`` (anything with
    ``add_vio``, ``add_range_between``, ``estimates``). Use :meth:`connect` to build the MQTT transport
    from a broker URL and the team token, or pass an unconnected ``MqttTransport`` whose
    ``status_identity`` is ``(team, node)``.
    """

    def __init__(self, transport: MqttTransport, team: str, node: str, localizer: Any, *, vio_rate_hz: float = 10.0,
                 estimate_rate_hz: float = 1.0) -> None:
        check_topic_level(team, "team")
        check_topic_level(node, "node")
        if not (math.isfinite(vio_rate_hz) and vio_rate_hz > 0):
            raise LocarInputError("vio_rate_hz", f"must be a positive rate, got {vio_rate_hz!r}")
        if not (math.isfinite(estimate_rate_hz) and estimate_rate_hz >= 0):
            raise LocarInputError("estimate_rate_hz", f"must be a rate >= 0 (0: publish none), got {estimate_rate_hz!r}")
        self.estimate_period_s = 1.0 / estimate_rate_hz if estimate_rate_hz > 0 else math.inf
        self._last_published_estimates_t = -math.inf
        self.transport = transport
        self.team = team
        self.node = node
        self.localizer = localizer
        self.vio_period_s = 1.0 / vio_rate_hz
        self._lock = threading.Lock()
        self._last_published_vio_t = -math.inf
        self._sequence = itertools.count(1)
        self._peers: dict[str, bool] = {}
        self._counts = {
            "own_vio": 0, "own_ranges": 0, "vio_published": 0, "ranges_published": 0,
            "peer_vio": 0, "peer_ranges": 0, "teammate_ranges": 0, "invalid": 0, "refused": 0,
            "estimates_published": 0, "teammate_estimates": 0, "fused_estimates_ignored": 0,
        }
        transport.set_message_handler(self._on_message)

    @classmethod
    def connect(cls, url: str, team: str, node: str, localizer: Any, *, token: str | None = None,
                ca_file: str | None = None, vio_rate_hz: float = 10.0, estimate_rate_hz: float = 1.0,
                timeout_s: float = 10.0) -> "PeerExchange":
        """Connect to the team broker (username = team id, password = team token) and start exchanging."""
        transport = MqttTransport(url, client_id=f"locar-{team}-{node}", username=team if token else None,
                                  password=token, ca_file=ca_file, status_identity=(team, node))
        exchange = cls(transport, team, node, localizer, vio_rate_hz=vio_rate_hz, estimate_rate_hz=estimate_rate_hz)
        exchange.start(timeout_s=timeout_s)
        return exchange

    def start(self, timeout_s: float = 10.0) -> "PeerExchange":
        for kind, qos in (("vio", 0), ("range", 0), ("estimate", 0), ("status", 1)):
            self.transport.subscribe(subscription(self.team, kind), qos)
        if not self.transport.connected:
            self.transport.connect(timeout_s=timeout_s)
        return self

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> "PeerExchange":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- this device ---------------------------------------------------------------------------------

    def _envelope(self, **payload: Any) -> envelope_pb2.Envelope:
        # team_id and sender_id stay empty: the topic locar/v1/{team}/{node}/... already says both. No
        # sent_time_s either: the sample's own time_s is on the team's session clock, so its age is known.
        # Every byte counts on a 10 Hz neighbour link (paper: < 16 kbit/s); sequence lets receivers count losses.
        return envelope_pb2.Envelope(sequence=next(self._sequence), **payload)

    def add_own_vio(self, t: float, position: Any, orientation: Any, tracking: bool = True, relocalized: bool = False) -> None:
        """This device's VIO pose (t s, position (3,) m, orientation (qx, qy, qz, qw)) in its own frame.

        relocalized=True: the tracker's frame jumped just before this sample (published as RELOCALIZED,
        which neighbours' filters treat as a reset, so it is never thinned away).
        """
        with self._lock:
            if relocalized:
                self.localizer.add_vio(self.node, t, position, orientation, tracking=tracking, relocalized=True)
            else:
                self.localizer.add_vio(self.node, t, position, orientation, tracking=tracking)
            self._counts["own_vio"] += 1
            publish = relocalized or t - self._last_published_vio_t >= self.vio_period_s - 1e-9
            if publish:
                self._last_published_vio_t = t
            batch = None
            if t - self._last_published_estimates_t >= self.estimate_period_s - 1e-9:
                self._last_published_estimates_t = t
                batch = self._own_estimate_batch(t)
        if batch is not None and batch.estimates:
            if self.transport.publish(self.team, self.node, "estimate", self._envelope(estimate_batch=batch)):
                self._count("estimates_published")
        if publish:
            p, q = [float(v) for v in position], [float(v) for v in orientation]
            sample = types_pb2.VioSample(
                node_id=self.node, time_s=float(t), position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
                orientation=types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                tracking_state=(types_pb2.TRACKING_STATE_NOT_AVAILABLE if not tracking
                                else types_pb2.TRACKING_STATE_RELOCALIZED if relocalized else types_pb2.TRACKING_STATE_NORMAL),
            )
            if self.transport.publish(self.team, self.node, "vio", self._envelope(vio=sample)):
                self._count("vio_published")

    def add_own_range(self, peer: str, t: float, distance_m: float, **quality: float) -> None:
        """A range this device's board measured to ``peer`` (m, at t s); rssi_dbm / quality optional."""
        with self._lock:
            try:
                self.localizer.add_range_between(self.node, peer, t, distance_m, **quality)
            except LocarInputError as err:
                if err.field != "peer":
                    raise
                # The neighbour's first VIO has not arrived yet; the neighbour can still use the range.
                self._counts["refused"] += 1
            self._counts["own_ranges"] += 1
        sample = types_pb2.RangeSample(initiator_id=self.node, responder_id=peer, time_s=float(t), distance_m=float(distance_m))
        for key in ("rssi_dbm", "quality"):
            if quality.get(key) is not None:
                setattr(sample, key, float(quality[key]))
        if self.transport.publish(self.team, self.node, "range", self._envelope(range=sample)):
            self._count("ranges_published")

    def _own_estimate_batch(self, t: float) -> types_pb2.EstimateBatch | None:
        """The localizer's own estimates as one batch (without the camera-frame positions, which only the
        display itself can use: every byte counts on the neighbour link). Call under the lock."""
        own = getattr(self.localizer, "own_estimates", None)
        if own is None:
            return None
        batch = types_pb2.EstimateBatch(display_id=self.node, time_s=float(t))
        for estimate in own().values():
            msg = estimate_to_proto(estimate, display_id=self.node)
            msg.ClearField("position_in_camera_m")
            batch.estimates.append(msg)
        return batch

    # -- neighbours ----------------------------------------------------------------------------------

    def _count(self, key: str) -> None:
        with self._lock:
            self._counts[key] += 1

    def _on_message(self, message: MqttMessage) -> None:
        if message.team != self.team or message.node == self.node:
            return
        envelope = message.envelope
        try:
            if message.kind == "vio":
                check_published_vio(envelope.vio, message.node)
                v = envelope.vio
                extra = {"relocalized": True} if v.tracking_state == types_pb2.TRACKING_STATE_RELOCALIZED else {}
                with self._lock:
                    self.localizer.add_vio(
                        v.node_id, v.time_s, (v.position_m.x, v.position_m.y, v.position_m.z),
                        (v.orientation.x, v.orientation.y, v.orientation.z, v.orientation.w),
                        tracking=tracking_usable(v.tracking_state), **extra,
                    )
                    self._counts["peer_vio"] += 1
            elif message.kind == "range":
                r = envelope.range
                check_published_range(r, message.node)
                quality = {k: getattr(r, k) for k in ("rssi_dbm", "quality") if r.HasField(k)}
                with self._lock:
                    # Ranges between two teammates are used too (FilterConfig.peer_ranges); the localizer
                    # counts the ones it cannot use, and the teammate's reports of exchanges this device's
                    # board reported too (both boards of an exchange report it).
                    if self.localizer.add_range_between(r.initiator_id, r.responder_id, r.time_s, r.distance_m,
                                                        reported_by=message.node, **quality):
                        key = "peer_ranges" if self.node in (r.initiator_id, r.responder_id) else "teammate_ranges"
                        self._counts[key] += 1
            elif message.kind == "estimate":
                case = envelope.WhichOneof("payload")
                received = [envelope.estimate] if case == "estimate" else list(envelope.estimate_batch.estimates)
                for msg in received:
                    check_published_estimate(msg, message.node)
                own = [msg for msg in received if msg.sources <= 1]
                if len(own) < len(received):
                    self._count("fused_estimates_ignored")
                if own and hasattr(self.localizer, "add_teammate_estimates"):
                    with self._lock:
                        self.localizer.add_teammate_estimates(message.node, [estimate_from_proto(m) for m in own])
                        self._counts["teammate_estimates"] += len(own)
            elif message.kind == "status":
                from locar.transport.codec import is_online

                check_published_status(envelope.notice, message.node)
                with self._lock:
                    self._peers[message.node] = is_online(envelope)
        except LocarInputError as err:
            # Either our validation or the localizer refused it (e.g. a range before the peer's first VIO).
            key = "refused" if err.field in ("peer", "distance_m") else "invalid"
            log.debug("dropping %s from %s: %s", message.kind, message.node, err)
            self._count(key)

    # -- outputs -------------------------------------------------------------------------------------

    def estimates(self) -> dict[str, Any]:
        """The localizer's current estimates (target -> PeerEstimate, fused with the teammates' published
        ones), taken under the lock."""
        with self._lock:
            return dict(self.localizer.estimates())

    def peers(self) -> dict[str, bool]:
        """Neighbours seen on the status topic: node -> online."""
        with self._lock:
            return dict(self._peers)

    def stats(self) -> dict[str, int]:
        with self._lock:
            counts = dict(self._counts)
        transport = self.transport.stats()
        counts["malformed"] = transport["malformed"]
        counts["received_bytes"] = transport["received_bytes"]
        counts["published_bytes"] = transport["published_bytes"]
        return counts
