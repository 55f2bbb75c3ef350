"""MQTT side of the ground-truth server (uses :class:`locar.transport.mqtt.MqttTransport`).

Subscribed (per configured team, or every team ``+`` when the server runs without tokens):

- ``locar/v1/{team}/{node}/checkin`` (QoS 1): solved and stored like a gRPC ``CheckIn``; the outcome
  goes back on ``locar/v1/{team}/{node}/groundtruth`` (QoS 1) as an Envelope carrying
  ``ground_truth`` (accepted) or a ``notice`` whose message starts with ``rejected: <reason>``.
- ``.../vio``, ``.../range``, ``.../estimate``: logged into the session recording.
- ``.../status``: a node's retained online/offline status makes it active / inactive for rounds.

Published: every change of a round as an Envelope carrying ``check_in_round``, retained, QoS 1, on
``locar/v1/{team}/{server_id}/round``, so a phone that connects late still gets the open round.

A message whose topic names one node but whose payload names another is dropped (a device may only
speak for itself; the broker ACL already confines it to its team).

Check-ins have a client of their own: a persistent session (``clean_session=False``, fixed client id)
with manual acknowledgements. The PUBACK goes to the broker only after the check-in is committed (or
definitively refused), so a check-in published while the server is down or crashing is kept by the
broker and delivered again when the server reconnects; the store's idempotence makes a redelivery of
an already committed check-in harmless. (The broker's own durability across *its* restarts depends on
its persistence setting.)
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from typing import Any

import ssl

import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion

from locar.errors import LocarError, LocarInputError, TransportError
from locar.transport import codec
from locar.transport.codec import is_online
from locar.transport.mqtt import MqttMessage, MqttTransport, parse_broker_url
from locar.transport.topics import QOS, TOPIC_ROOT, check_topic_level, parse_topic, subscription, topic
from locar.v1 import envelope_pb2, types_pb2
from locar_server.groundtruth_rounds import Round
from locar_server.gt_store import StoreError

log = logging.getLogger(__name__)

ROUND_KIND = "round"
RESULT_KIND = "groundtruth"
_SUBSCRIBED = ("vio", "range", "estimate", "status")  # check-ins: see _CheckInClient
MAX_PENDING = 10_000


def round_topic(team: str, server_id: str) -> str:
    return topic(team, server_id, ROUND_KIND)


def result_topic(team: str, node: str) -> str:
    return topic(team, node, RESULT_KIND)


class GroundTruthMqttBridge:
    """Connects a :class:`~locar_server.groundtruth.GroundTruthCore` to a broker.

    ``start()``/``stop()`` block (call them from a worker thread); messages are handed to the core's
    event loop ``loop``.
    """

    def __init__(self, core: Any, loop: asyncio.AbstractEventLoop) -> None:
        self.core = core
        self.loop = loop
        cfg = core.config
        self.server_id = check_topic_level(cfg.server_id, "server_id")
        self.teams = sorted(cfg.tokens)
        self.stats = {"received": 0, "dropped_team": 0, "dropped_node_mismatch": 0, "dropped_backlog": 0,
                      "check_ins": 0, "check_in_errors": 0, "check_in_store_errors": 0, "dropped_malformed": 0,
                      "rounds_published": 0}
        self._pending = 0
        self._pending_lock = threading.Lock()  # paho's thread increments, the event loop decrements
        self._tasks: set[asyncio.Task] = set()
        self.transport = MqttTransport(
            cfg.broker_url,
            client_id=f"locar-groundtruth-{self.server_id}",
            username=cfg.broker_username or None,
            password=cfg.broker_password or None,
            ca_file=cfg.broker_ca_file or None,
            on_message=self._on_message,
            on_connect=self._republish_rounds,
            max_queued_messages=10_000,
        )
        for kind in _SUBSCRIBED:
            for topic_filter in self._filters(kind):
                self.transport.subscribe(topic_filter, QOS[kind])
        self._checkin_client = self._make_checkin_client()
        self._checkin_connected = threading.Event()
        core.add_round_listener(self._publish_round)

    def _filters(self, kind: str) -> list[str]:
        return [subscription(team, kind) for team in self.teams] or [f"{TOPIC_ROOT}/+/+/{kind}"]

    def _make_checkin_client(self) -> paho.Client:
        cfg = self.core.config
        address = parse_broker_url(cfg.broker_url)
        client = paho.Client(CallbackAPIVersion.VERSION2, client_id=f"locar-groundtruth-{self.server_id}-checkin",
                             clean_session=False, protocol=paho.MQTTv311, manual_ack=True)
        username = cfg.broker_username or address.username
        if username:
            client.username_pw_set(username, cfg.broker_password or address.password)
        if address.tls or cfg.broker_ca_file:
            client.tls_set(ca_certs=cfg.broker_ca_file or None, cert_reqs=ssl.CERT_REQUIRED)
        client.reconnect_delay_set(min_delay=0.1, max_delay=5.0)  # type: ignore[arg-type]
        client.on_connect = self._checkin_connect
        client.on_disconnect = lambda *_args: self._checkin_connected.clear()
        client.on_message = self._checkin_message
        self._address = address
        return client

    def start(self, timeout_s: float = 10.0) -> None:
        self.transport.connect(timeout_s)
        try:
            self._checkin_client.connect(self._address.host, self._address.port, keepalive=15)
        except OSError as err:
            self.transport.close()
            raise TransportError(f"cannot reach MQTT broker {self._address.host}:{self._address.port}: {err}") from err
        self._checkin_client.loop_start()
        if not self._checkin_connected.wait(timeout_s):
            self.stop()
            raise TransportError("the MQTT broker did not accept the check-in session (check the server's credentials)")
        log.info("ground-truth MQTT bridge connected to %s", self.core.config.broker_url)

    def stop(self) -> None:
        self.transport.close()
        self._checkin_client.disconnect()
        self._checkin_client.loop_stop()

    # -- check-in session (its own paho thread) ------------------------------------------------------

    def _checkin_connect(self, client, _userdata, _flags, reason_code, _props) -> None:
        if reason_code.is_failure:
            log.warning("MQTT check-in session refused: %s", reason_code)
            return
        for topic_filter in self._filters("checkin"):
            client.subscribe(topic_filter, qos=QOS["checkin"])
        self._checkin_connected.set()

    def _checkin_message(self, client, _userdata, message) -> None:
        try:
            parts = parse_topic(message.topic)
            envelope = codec.decode(parts.kind, message.payload)
            if parts.kind != "checkin":
                raise LocarInputError("topic", f"{message.topic!r} is not a check-in topic")
        except LocarInputError as err:
            log.debug("dropping malformed check-in message on %s: %s", message.topic, err)
            self.stats["dropped_malformed"] += 1
            client.ack(message.mid, message.qos)  # garbage stays garbage: do not have it redelivered
            return
        wrapped = MqttMessage(parts.team, parts.node, parts.kind, envelope, len(message.payload), bool(message.retain))
        mid, qos = message.mid, message.qos
        with self._pending_lock:
            self._pending += 1
        self.loop.call_soon_threadsafe(self._dispatch, wrapped, lambda: client.ack(mid, qos))

    # -- inbound (paho network thread) -------------------------------------------------------------

    def _on_message(self, message: MqttMessage) -> None:
        with self._pending_lock:
            self.stats["received"] += 1
            if self._pending >= MAX_PENDING:
                self.stats["dropped_backlog"] += 1
                return
            self._pending += 1
        self.loop.call_soon_threadsafe(self._dispatch, message)

    # -- on the event loop --------------------------------------------------------------------------

    def _dispatch(self, message: MqttMessage, ack=None) -> None:
        """Route one message (on the loop). ``ack`` (check-ins) is called once the message is dealt with."""
        with self._pending_lock:
            self._pending -= 1
        if self.teams and message.team not in self.teams:
            self.stats["dropped_team"] += 1
            if ack is not None:
                ack()
            return
        env = message.envelope
        case = env.WhichOneof("payload")
        speaker = {
            "vio": lambda: env.vio.node_id,
            "range": lambda: env.range.initiator_id,
            "estimate": lambda: env.estimate.display_id,
            "estimate_batch": lambda: env.estimate_batch.display_id,
            "check_in": lambda: env.check_in.node_id,
            "notice": lambda: env.notice.node_id,
        }.get(case)
        if speaker is None or speaker() != message.node:
            self.stats["dropped_node_mismatch"] += 1
            if ack is not None:
                ack()
            return
        if case == "check_in":
            task = asyncio.ensure_future(self._check_in(message.team, env.check_in, ack))
            self._tasks.add(task)  # keep a reference until done (the loop holds tasks only weakly)
            task.add_done_callback(self._tasks.discard)
        elif case == "notice":
            track = self.core.tracks[(message.team, message.node)]
            track.last_seen_s = self.core.clock() if is_online(env) else -math.inf
        else:
            self.core.observe(message.team, env)

    async def _check_in(self, team: str, check_in: types_pb2.CheckIn, ack=None) -> None:
        self.stats["check_ins"] += 1
        reply = envelope_pb2.Envelope(team_id=team, sender_id=self.server_id, sent_time_s=time.time())
        try:
            response = await self.core.check_in(team, check_in)
        except StoreError:
            # Not committed: no PUBACK, so the broker delivers it again after a reconnect.
            self.stats["check_in_store_errors"] += 1
            log.exception("check-in of %s/%s not stored; left unacknowledged", team, check_in.node_id)
            return
        except LocarError as err:
            self.stats["check_in_errors"] += 1
            reply.notice.CopyFrom(types_pb2.SessionNotice(
                kind=types_pb2.NOTICE_KIND_INFO, message=f"rejected: invalid: {err}", node_id=check_in.node_id, time_s=time.time()))
        else:
            if response.status == types_pb2.CHECK_IN_STATUS_ACCEPTED:
                reply.ground_truth.CopyFrom(response.ground_truth)
            else:
                reply.notice.CopyFrom(types_pb2.SessionNotice(
                    kind=types_pb2.NOTICE_KIND_INFO, message=f"rejected: {response.reason}: {response.detail}",
                    node_id=check_in.node_id, time_s=time.time()))
        if ack is not None:
            ack()  # committed (or refused for good): the broker may forget it
        try:
            self.transport.publish_raw(result_topic(team, check_in.node_id), reply.SerializeToString(), qos=1)
        except LocarInputError:
            pass  # the node id cannot be a topic level; validation already answered it

    def _publish_round(self, r: Round) -> None:
        env = envelope_pb2.Envelope(team_id=r.team, sender_id=self.server_id, sent_time_s=time.time(), check_in_round=r.to_proto())
        self.transport.publish_raw(round_topic(r.team, self.server_id), env.SerializeToString(), qos=1, retain=True)
        self.stats["rounds_published"] += 1

    def _republish_rounds(self) -> None:
        """On (re)connect: the latest round of every team again (a restarted broker lost its retained copy)."""
        latest: dict[str, Round] = {}
        for r in list(self.core.rounds.values()):
            if r.team not in latest or r.opened_s > latest[r.team].opened_s:
                latest[r.team] = r
        for r in latest.values():
            self._publish_round(r)
