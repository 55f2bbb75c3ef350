"""MqttTransport against a real mosquitto: QoS, retained status + last will, auth, malformed payloads,
broker restart (reconnect and resubscribe)."""

from __future__ import annotations

import queue
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from inbox import take  # noqa: E402

from locar.errors import AuthError, LocarInputError  # noqa: E402
from locar.transport import codec  # noqa: E402
from locar.transport.mqtt import MqttTransport, parse_broker_url  # noqa: E402
from locar.transport.topics import parse_topic, subscription, topic  # noqa: E402
from locar.v1 import envelope_pb2, types_pb2  # noqa: E402


def vio_envelope(node: str, t: float) -> envelope_pb2.Envelope:
    return envelope_pb2.Envelope(
        sender_id=node,
        vio=types_pb2.VioSample(
            node_id=node,
            time_s=t,
            position_m=types_pb2.Vec3(x=t, y=1.3, z=-t),
            orientation=types_pb2.Quaternion(w=1.0),
            tracking_state=types_pb2.TRACKING_STATE_NORMAL,
        ),
    )


def collector():
    inbox: queue.Queue = queue.Queue()
    return inbox, inbox.put


def test_topics_round_trip_and_reject_bad_levels():
    name = topic("team-a", "phone1", "vio")
    assert name == "locar/v1/team-a/phone1/vio"
    parts = parse_topic(name)
    assert (parts.team, parts.node, parts.kind) == ("team-a", "phone1", "vio")
    assert subscription("team-a", "range", share_group="servers") == "$share/servers/locar/v1/team-a/+/range"
    for bad in ("", "a/b", "a+", "#", "$SYS"):
        with pytest.raises(LocarInputError):
            topic(bad, "n", "vio")
    with pytest.raises(LocarInputError):
        topic("t", "n", "video")
    with pytest.raises(LocarInputError):
        parse_topic("locar/v1/t/n/unknown")


def test_broker_url_parsing():
    addr = parse_broker_url("mqtts://team-a:s%40cret@broker.example:8884")
    assert (addr.host, addr.port, addr.tls, addr.username, addr.password) == ("broker.example", 8884, True, "team-a", "s@cret")
    assert parse_broker_url("mqtt://127.0.0.1").port == 1883
    with pytest.raises(LocarInputError):
        parse_broker_url("http://x")


def test_codec_rejects_payload_of_the_wrong_kind():
    env = vio_envelope("p", 1.0)
    assert codec.decode("vio", codec.encode("vio", env)) == env
    with pytest.raises(LocarInputError):
        codec.encode("range", env)
    with pytest.raises(LocarInputError):
        codec.decode("range", env.SerializeToString())
    with pytest.raises(LocarInputError):
        codec.decode("vio", b"\xff\xff\xff\xff")
    # A well-formed VIO envelope past the size limit (a 1 MB node id) is not even parsed.
    huge = envelope_pb2.Envelope(vio=env.vio)
    huge.vio.node_id = "p" * codec.MAX_PAYLOAD_BYTES
    with pytest.raises(LocarInputError) as err:
        codec.decode("vio", huge.SerializeToString())
    assert "at most" in str(err.value)


def test_publish_subscribe_and_malformed_payloads_are_counted(mosquitto_broker):
    inbox, put = collector()
    with MqttTransport(mosquitto_broker.url, on_message=put) as rx, MqttTransport(mosquitto_broker.url) as tx:
        rx.subscribe(subscription("team-a", "vio"))
        time.sleep(0.2)  # SUBACK
        tx.publish_raw(topic("team-a", "p2", "vio"), b"\x0a\xff garbage")
        tx.publish_raw(topic("team-a", "p2", "vio"), codec.encode("range", envelope_pb2.Envelope(range=types_pb2.RangeSample())))
        tx.publish("team-a", "p2", "vio", vio_envelope("p2", 2.5))
        (msg,) = take(inbox)
        assert (msg.team, msg.node, msg.kind) == ("team-a", "p2", "vio")
        assert msg.envelope.vio.time_s == 2.5
        deadline = time.monotonic() + 2
        while rx.stats()["malformed"] < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert rx.stats()["malformed"] == 2
        assert inbox.empty()


def test_retained_status_and_last_will_offline(mosquitto_broker):
    # A device process that dies without DISCONNECT: the broker must publish its retained "offline" will.
    script = textwrap.dedent(
        f"""
        import sys, time
        from locar.transport.mqtt import MqttTransport
        t = MqttTransport({mosquitto_broker.url!r}, status_identity=("team-a", "phone9"), keepalive_s=5)
        t.connect()
        time.sleep(0.3)
        print("ready", flush=True)
        time.sleep(60)
        """
    )
    device = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert device.stdout.readline().strip() == "ready"
        inbox, put = collector()
        with MqttTransport(mosquitto_broker.url, on_message=put) as watcher:
            watcher.subscribe(subscription("team-a", "status"), qos=1)
            (online,) = take(inbox)
            assert online.retained and codec.is_online(online.envelope) and online.node == "phone9"
            device.kill()
            (offline,) = take(inbox)
            assert not codec.is_online(offline.envelope) and offline.envelope.notice.node_id == "phone9"
        # A late subscriber still sees the retained offline status.
        inbox2, put2 = collector()
        with MqttTransport(mosquitto_broker.url, on_message=put2) as late:
            late.subscribe(subscription("team-a", "status", node="phone9"), qos=1)
            (retained,) = take(inbox2)
            assert retained.retained and not codec.is_online(retained.envelope)
    finally:
        device.kill()
        device.wait()


def test_clean_close_publishes_offline(mosquitto_broker):
    inbox, put = collector()
    with MqttTransport(mosquitto_broker.url, on_message=put) as watcher:
        watcher.subscribe(subscription("team-a", "status"), qos=1)
        time.sleep(0.2)
        device = MqttTransport(mosquitto_broker.url, status_identity=("team-a", "phone3")).connect()
        assert codec.is_online(take(inbox)[0].envelope)
        device.close()
        assert not codec.is_online(take(inbox)[0].envelope)


def test_team_token_auth_and_acl(make_mosquitto_broker):
    broker = make_mosquitto_broker(users={"team-a": "token-a", "team-b": "token-b"})
    with pytest.raises(AuthError):
        MqttTransport(broker.url, username="team-a", password="wrong").connect(timeout_s=5)
    inbox, put = collector()
    with MqttTransport(broker.url, username="team-a", password="token-a", on_message=put) as a, MqttTransport(
        broker.url, username="team-b", password="token-b"
    ) as b:
        a.subscribe(subscription("team-b", "vio"))  # the ACL must deny this silently
        a.subscribe(subscription("team-a", "vio"))
        time.sleep(0.2)
        b.publish("team-b", "pb", "vio", vio_envelope("pb", 1.0))
        b.publish("team-a", "pb", "vio", vio_envelope("pb", 2.0))  # team-b may not inject into team-a
        a.publish("team-a", "pa", "vio", vio_envelope("pa", 3.0))
        got = take(inbox)
        assert got[0].node == "pa" and got[0].envelope.vio.time_s == 3.0
        time.sleep(0.3)
        assert inbox.empty()


def test_reconnects_and_resubscribes_after_broker_restart(mosquitto_broker):
    inbox, put = collector()
    with MqttTransport(mosquitto_broker.url, on_message=put, reconnect_min_s=0.05, reconnect_max_s=0.5) as rx:
        rx.subscribe(subscription("team-a", "vio"))
        mosquitto_broker.restart()
        deadline = time.monotonic() + 10
        while rx.stats()["connects"] < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert rx.stats()["connects"] == 2 and rx.stats()["disconnects"] == 1
        time.sleep(0.2)  # SUBACK of the resubscription
        with MqttTransport(mosquitto_broker.url) as tx:
            tx.publish("team-a", "p1", "vio", vio_envelope("p1", 7.0))
            assert take(inbox)[0].envelope.vio.time_s == 7.0
