"""MqttTransport's ``on_malformed``: a dropped payload whose topic parses is reported with the topic's
team/node/kind and the codec's reason, against a real mosquitto. Good messages never reach it, topics
that do not parse are only counted (``malformed``), and a callback that raises (it runs on paho's network
thread) is logged and counted without breaking the transport."""

from __future__ import annotations

import queue
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from inbox import take  # noqa: E402

from locar.transport import codec  # noqa: E402
from locar.transport.mqtt import MalformedMessage, MqttTransport  # noqa: E402
from locar.transport.topics import subscription, topic  # noqa: E402
from locar.v1 import envelope_pb2, types_pb2  # noqa: E402


def vio_envelope(node: str, t: float) -> envelope_pb2.Envelope:
    return envelope_pb2.Envelope(
        sender_id=node,
        vio=types_pb2.VioSample(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=t, y=1.3, z=-t),
                                orientation=types_pb2.Quaternion(w=1.0), tracking_state=types_pb2.TRACKING_STATE_NORMAL),
    )


def wait_stat(transport: MqttTransport, key: str, value: int, timeout: float = 5.0) -> dict[str, int]:
    deadline = time.monotonic() + timeout
    while transport.stats()[key] < value and time.monotonic() < deadline:
        time.sleep(0.02)
    return transport.stats()


def test_on_malformed_names_team_node_kind_and_reason_of_each_malformed_kind(mosquitto_broker):
    good: queue.Queue = queue.Queue()
    bad: queue.Queue = queue.Queue()
    garbage = b"\x0a\xff garbage"
    oversized = envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="r" * codec.MAX_PAYLOAD_BYTES, responder_id="x"))
    oversized_bytes = oversized.SerializeToString()
    wrong_kind = codec.encode("range", envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="p4", responder_id="p1")))
    # a 2 MiB check-in is within the check-in limit (17 MiB): a good message, not a malformed one
    big_check_in = envelope_pb2.Envelope(check_in=types_pb2.CheckIn(node_id="p7", image=b"\x00" * (2 << 20)))
    with MqttTransport(mosquitto_broker.url, on_message=good.put, on_malformed=bad.put) as rx, MqttTransport(mosquitto_broker.url) as tx:
        # retained before rx listens: delivered retained on subscribe (once a watcher has seen it, the
        # broker holds it)
        tx.publish_raw(topic("team-a", "p6", "status"), b"\xff\xff", qos=1, retain=True)
        seen: queue.Queue = queue.Queue()
        with MqttTransport(mosquitto_broker.url, on_malformed=seen.put) as watcher:
            watcher.subscribe(topic("team-a", "p6", "status"), qos=1)
            take(seen)
        rx.subscribe("locar/v1/#", qos=1)
        (retained,) = take(bad)
        tx.publish_raw(topic("team-a", "p2", "vio"), garbage)
        tx.publish_raw(topic("team-a", "p3", "range"), oversized_bytes)
        tx.publish_raw(topic("team-b", "p4", "vio"), wrong_kind)  # a range on a vio topic
        # topics that do not parse name no team: counted, never reported
        tx.publish_raw("locar/v1/team-a/p5/video", garbage)
        tx.publish_raw("locar/v1/team-a/p5", garbage)
        tx.publish_raw("locar/v1/team-a/p5/x/vio", garbage)
        # good messages of several kinds: on_message only
        tx.publish("team-a", "p1", "vio", vio_envelope("p1", 2.5))
        tx.publish("team-a", "p1", "range", envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="p1", responder_id="p2")))
        tx.publish("team-a", "p7", "checkin", big_check_in)
        undecodable, too_large, wrong = take(bad, 3)
        received = take(good, 3)
        stats = wait_stat(rx, "malformed", 7)

    assert all(isinstance(m, MalformedMessage) for m in (retained, undecodable, too_large, wrong))
    assert (retained.team, retained.node, retained.kind, retained.payload_bytes, retained.retained) == ("team-a", "p6", "status", 2, True)
    assert "not a locar.v1.Envelope" in retained.reason
    assert (undecodable.team, undecodable.node, undecodable.kind, undecodable.payload_bytes) == ("team-a", "p2", "vio", len(garbage))
    assert "not a locar.v1.Envelope" in undecodable.reason and not undecodable.retained
    assert (too_large.team, too_large.node, too_large.kind, too_large.payload_bytes) == ("team-a", "p3", "range", len(oversized_bytes))
    assert f"at most {codec.MAX_PAYLOAD_BYTES} are read" in too_large.reason
    assert (wrong.team, wrong.node, wrong.kind, wrong.payload_bytes) == ("team-b", "p4", "vio", len(wrong_kind))
    assert "carries 'range'" in wrong.reason and "'vio' topic" in wrong.reason
    assert sorted((m.node, m.kind) for m in received) == [("p1", "range"), ("p1", "vio"), ("p7", "checkin")]
    # nothing else was reported: not the good ones, not the three on topics that do not parse
    time.sleep(0.2)
    assert bad.empty() and good.empty()
    # the connection-wide count keeps every malformed message, reported or not
    assert stats["malformed"] == 7 and stats["received"] == 10 and stats["callback_errors"] == 0


def test_a_raising_on_malformed_is_counted_and_the_transport_goes_on(mosquitto_broker):
    good: queue.Queue = queue.Queue()
    calls: queue.Queue = queue.Queue()

    def explode(message: MalformedMessage) -> None:
        calls.put(message)
        raise RuntimeError("consumer bug")

    with MqttTransport(mosquitto_broker.url, on_message=good.put, on_malformed=explode) as rx, MqttTransport(mosquitto_broker.url) as tx:
        rx.subscribe(subscription("team-a", "vio"))
        time.sleep(0.2)  # SUBACK
        for i in range(3):
            tx.publish_raw(topic("team-a", "p2", "vio"), b"\xff\xfe")
            tx.publish("team-a", "p1", "vio", vio_envelope("p1", float(i)))
        assert [m.node for m in take(calls, 3)] == ["p2"] * 3
        assert [m.envelope.vio.time_s for m in take(good, 3)] == [0.0, 1.0, 2.0]
        stats = wait_stat(rx, "callback_errors", 3)
        assert stats["malformed"] == 3 and stats["callback_errors"] == 3 and rx.connected
        # without a handler the drop is still counted, and nobody is called
        rx.set_malformed_handler(None)
        tx.publish_raw(topic("team-a", "p2", "vio"), b"\xff\xfe")
        tx.publish("team-a", "p1", "vio", vio_envelope("p1", 3.0))
        assert take(good)[0].envelope.vio.time_s == 3.0
        stats = wait_stat(rx, "malformed", 4)
        assert stats["malformed"] == 4 and stats["callback_errors"] == 3
        assert calls.empty()
