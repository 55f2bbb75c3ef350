"""MQTT client of the LocAR transport (paho-mqtt 2.x, ``CallbackAPIVersion.VERSION2``).

``MqttTransport`` wraps one paho client running its network loop in a background thread:

- connects with username/password (team id + team token on a team broker) and optional TLS;
- reconnects by itself with exponential backoff (``reconnect_min_s`` .. ``reconnect_max_s``) and, on
  every (re)connect, re-subscribes every filter it was asked for and republishes its retained status;
- publishes ``locar.v1.Envelope`` payloads on ``locar/v1/{team}/{node}/{kind}`` with the QoS of the kind
  (0 for vio/range/estimate, 1 for checkin/status); a retained ``status`` says ``online`` and the broker
  publishes the last will (retained ``offline``) when the connection dies without a clean goodbye;
- decodes incoming payloads; malformed ones (bad topic, undecodable bytes, over the size limit, payload
  case not matching the topic kind) are dropped and counted in ``stats()`` (``malformed``, over the whole
  connection), never raised into the network thread. When the topic itself parses, ``on_malformed`` is
  told which team/node/kind it was and why (a ``MalformedMessage``), so a consumer can count per team.

Callbacks (``on_message``, ``on_malformed``, ``on_connect``) run in paho's network thread: keep them
short and thread-safe (hand the message to a queue or an asyncio loop with ``call_soon_threadsafe``).
One that raises is logged and counted (``callback_errors``); the transport goes on.
"""

from __future__ import annotations

import logging
import ssl
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote, urlsplit

import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode

from locar.errors import AuthError, LocarInputError, TransportError
from locar.transport import codec
from locar.transport.topics import QOS, parse_topic, topic

log = logging.getLogger(__name__)

DEFAULT_PORTS = {"mqtt": 1883, "tcp": 1883, "mqtts": 8883, "ssl": 8883}


@dataclass(frozen=True)
class BrokerAddress:
    """A parsed broker URL: ``mqtt://[user:password@]host[:port]`` or ``mqtts://...`` (TLS)."""

    host: str
    port: int
    tls: bool
    username: str | None = None
    password: str | None = None


def parse_broker_url(url: str) -> BrokerAddress:
    """Parse ``mqtt://host:port`` / ``mqtts://host:port`` (``tcp://``, ``ssl://`` also accepted)."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS or not parts.hostname:
        raise LocarInputError("broker_url", f"{url!r} is not mqtt://host[:port] or mqtts://host[:port]")
    try:
        port = parts.port or DEFAULT_PORTS[scheme]
    except ValueError as err:
        raise LocarInputError("broker_url", f"{url!r} has an invalid port") from err
    return BrokerAddress(
        host=parts.hostname,
        port=port,
        tls=scheme in ("mqtts", "ssl"),
        username=unquote(parts.username) if parts.username else None,
        password=unquote(parts.password) if parts.password else None,
    )


@dataclass(frozen=True)
class MqttMessage:
    """One decoded message: the topic's ``team``/``node``/``kind`` and the ``envelope`` it carried."""

    team: str
    node: str
    kind: str
    envelope: Any  # locar.v1.Envelope
    payload_bytes: int
    retained: bool = False


@dataclass(frozen=True)
class MalformedMessage:
    """One dropped payload whose topic parsed: the topic's ``team``/``node``/``kind`` and the codec's
    ``reason`` (human-readable: undecodable bytes, over the size limit, or the wrong payload case for the
    kind). Messages on topics that do not parse name no team and are only counted (``malformed``)."""

    team: str
    node: str
    kind: str
    reason: str
    payload_bytes: int
    retained: bool = False


class MqttTransport:
    """One MQTT connection with reconnect, resubscription, retained status and a last will.

    ``status_identity=(team, node)`` makes this client the owner of that node's ``status`` topic: it
    publishes a retained ``online`` status on every connect and the broker publishes the retained
    ``offline`` last will when the connection is lost. Thread-safe: publish from any thread.
    """

    def __init__(
        self,
        url: str,
        *,
        client_id: str = "",
        username: str | None = None,
        password: str | None = None,
        ca_file: str | None = None,
        status_identity: tuple[str, str] | None = None,
        keepalive_s: int = 15,
        reconnect_min_s: float = 0.1,
        reconnect_max_s: float = 5.0,
        max_queued_messages: int = 1000,
        on_message: Callable[[MqttMessage], None] | None = None,
        on_connect: Callable[[], None] | None = None,
        on_malformed: Callable[[MalformedMessage], None] | None = None,
    ) -> None:
        self.address = parse_broker_url(url)
        self.url = url
        self._username = username if username is not None else self.address.username
        self._password = password if password is not None else self.address.password
        self._on_message_cb = on_message
        self._on_connect_cb = on_connect
        self._on_malformed_cb = on_malformed
        self._status_identity = status_identity
        self._subscriptions: dict[str, int] = {}
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._first_result = threading.Event()
        self._refused: str | None = None
        self._closed = False
        self._stats = {
            "published": 0,
            "published_bytes": 0,
            "publish_dropped": 0,
            "received": 0,
            "received_bytes": 0,
            "malformed": 0,
            "callback_errors": 0,
            "connects": 0,
            "disconnects": 0,
        }

        client = paho.Client(CallbackAPIVersion.VERSION2, client_id=client_id, protocol=paho.MQTTv311, clean_session=True)
        if self._username is not None:
            client.username_pw_set(self._username, self._password)
        if self.address.tls or ca_file is not None:
            client.tls_set(ca_certs=ca_file, cert_reqs=ssl.CERT_REQUIRED)
        # paho's network thread reconnects by itself, doubling the delay from min to max (floats work,
        # although paho annotates ints): a restarted broker on a LAN is found again in ~0.1 s.
        client.reconnect_delay_set(min_delay=reconnect_min_s, max_delay=reconnect_max_s)  # type: ignore[arg-type]
        client.max_queued_messages_set(max_queued_messages)
        if status_identity is not None:
            team, node = status_identity
            client.will_set(topic(team, node, "status"), codec.encode_status(node, online=False, team=team), qos=QOS["status"], retain=True)
        client.on_connect = self._handle_connect
        client.on_disconnect = self._handle_disconnect
        client.on_message = self._handle_message
        self._client = client
        self.keepalive_s = keepalive_s

    # -- lifecycle ---------------------------------------------------------------------------------

    def connect(self, timeout_s: float = 10.0) -> "MqttTransport":
        """Connect and wait for the broker's answer; raise AuthError if refused, TransportError on timeout."""
        try:
            self._client.connect(self.address.host, self.address.port, keepalive=self.keepalive_s)
        except OSError as err:
            raise TransportError(f"cannot reach MQTT broker {self.address.host}:{self.address.port}: {err}") from err
        self._client.loop_start()
        if not self._first_result.wait(timeout_s):
            self.close()
            raise TransportError(f"MQTT broker {self.address.host}:{self.address.port} did not answer within {timeout_s} s")
        if self._refused is not None:
            self.close()
            raise AuthError(f"MQTT broker refused the connection: {self._refused} (check the team id and token)")
        return self

    def close(self) -> None:
        """Publish ``offline`` (retained) if this client owns a status, then disconnect cleanly."""
        if self._closed:
            return
        self._closed = True
        if self._status_identity is not None and self._connected.is_set():
            team, node = self._status_identity
            info = self._client.publish(topic(team, node, "status"), codec.encode_status(node, online=False, team=team), qos=QOS["status"], retain=True)
            try:
                info.wait_for_publish(timeout=2.0)
            except (RuntimeError, ValueError):
                pass
        self._client.disconnect()
        self._client.loop_stop()

    def __enter__(self) -> "MqttTransport":
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    def stats(self) -> dict[str, int]:
        with self._lock:
            return dict(self._stats)

    def set_message_handler(self, on_message: Callable[[MqttMessage], None] | None) -> None:
        """Replace the callback that receives decoded messages (runs on paho's network thread)."""
        self._on_message_cb = on_message

    def set_malformed_handler(self, on_malformed: Callable[[MalformedMessage], None] | None) -> None:
        """Replace the callback told of dropped payloads whose topic parsed (runs on paho's network thread)."""
        self._on_malformed_cb = on_malformed

    # -- subscribe / publish -----------------------------------------------------------------------

    def subscribe(self, topic_filter: str, qos: int = 0) -> None:
        """Subscribe now (if connected) and again after every reconnect."""
        with self._lock:
            self._subscriptions[topic_filter] = qos
        if self._connected.is_set():
            self._client.subscribe(topic_filter, qos)

    def unsubscribe(self, topic_filter: str) -> None:
        with self._lock:
            self._subscriptions.pop(topic_filter, None)
        if self._connected.is_set():
            self._client.unsubscribe(topic_filter)

    def publish(self, team: str, node: str, kind: str, envelope: Any, *, retain: bool = False) -> bool:
        """Publish one Envelope on ``locar/v1/{team}/{node}/{kind}``; False if it was dropped.

        QoS 0 messages are dropped (and counted) while disconnected; QoS 1 messages are queued by paho
        up to ``max_queued_messages`` and sent after the reconnect.
        """
        payload = codec.encode(kind, envelope)
        return self.publish_raw(topic(team, node, kind), payload, qos=QOS[kind], retain=retain)

    def publish_raw(self, topic_name: str, payload: bytes, *, qos: int = 0, retain: bool = False) -> bool:
        if qos == 0 and not self._connected.is_set():
            self._count("publish_dropped")
            return False
        info = self._client.publish(topic_name, payload, qos=qos, retain=retain)
        ok = info.rc in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN) and not (
            qos == 0 and info.rc == MQTTErrorCode.MQTT_ERR_NO_CONN
        )
        with self._lock:
            if ok:
                self._stats["published"] += 1
                self._stats["published_bytes"] += len(payload)
            else:
                self._stats["publish_dropped"] += 1
        return ok

    def set_online(self) -> None:
        """Publish the retained ``online`` status of ``status_identity``."""
        if self._status_identity is None:
            return
        team, node = self._status_identity
        self.publish_raw(topic(team, node, "status"), codec.encode_status(node, online=True, team=team), qos=QOS["status"], retain=True)

    # -- paho callbacks (network thread) -----------------------------------------------------------

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._stats[key] += n

    def _handle_connect(self, client: paho.Client, _userdata: Any, _flags: Any, reason_code: Any, _props: Any) -> None:
        if reason_code.is_failure:
            log.warning("MQTT connection to %s refused: %s", self.url, reason_code)
            if not self._first_result.is_set():
                self._refused = str(reason_code)
                self._first_result.set()
            return
        with self._lock:
            self._stats["connects"] += 1
            subscriptions = list(self._subscriptions.items())
        for topic_filter, qos in subscriptions:
            client.subscribe(topic_filter, qos)
        self._connected.set()
        self._first_result.set()
        self.set_online()
        log.info("MQTT connected to %s (%d subscriptions)", self.url, len(subscriptions))
        if self._on_connect_cb is not None:
            try:
                self._on_connect_cb()
            except Exception:  # noqa: BLE001 - a user callback must not kill the network thread
                log.exception("MQTT on_connect callback failed")
                self._count("callback_errors")

    def _handle_disconnect(self, _client: paho.Client, _userdata: Any, _flags: Any, reason_code: Any, _props: Any) -> None:
        was_connected = self._connected.is_set()
        self._connected.clear()
        if was_connected:
            self._count("disconnects")
            if not self._closed:
                log.warning("MQTT connection to %s lost (%s); reconnecting", self.url, reason_code)

    def _handle_message(self, _client: paho.Client, _userdata: Any, message: paho.MQTTMessage) -> None:
        payload = message.payload
        with self._lock:
            self._stats["received"] += 1
            self._stats["received_bytes"] += len(payload)
        try:
            parts = parse_topic(message.topic)
        except LocarInputError as err:
            log.debug("dropping MQTT message on %s, not a LocAR topic: %s", message.topic, err)
            self._count("malformed")
            return
        try:
            envelope = codec.decode(parts.kind, payload)
        except LocarInputError as err:
            log.debug("dropping malformed MQTT message on %s: %s", message.topic, err)
            self._count("malformed")
            self._report_malformed(MalformedMessage(parts.team, parts.node, parts.kind, err.reason, len(payload), bool(message.retain)))
            return
        if self._on_message_cb is None:
            return
        try:
            self._on_message_cb(MqttMessage(parts.team, parts.node, parts.kind, envelope, len(payload), bool(message.retain)))
        except Exception:  # noqa: BLE001 - a consumer bug must not kill the network thread
            log.exception("MQTT message callback failed for %s", message.topic)
            self._count("callback_errors")

    def _report_malformed(self, malformed: MalformedMessage) -> None:
        callback = self._on_malformed_cb
        if callback is None:
            return
        try:
            callback(malformed)
        except Exception:  # noqa: BLE001 - a consumer bug must not kill the network thread
            log.exception("MQTT malformed-message callback failed for %s/%s/%s", malformed.team, malformed.node, malformed.kind)
            self._count("callback_errors")
