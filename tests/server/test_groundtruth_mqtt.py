"""The ground-truth server on a real mosquitto (password + per-team ACL): timed rounds announced
on MQTT, check-ins over MQTT (QoS 1), telemetry logged from MQTT."""

from __future__ import annotations

import queue
import sqlite3
import time

import numpy as np
import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion

from gt_helpers import TOKENS, Client, camera_pose_facing, corners_check_in, vio_envelope, write_tag_map
from locar.transport.mqtt import MqttTransport
from locar.v1 import envelope_pb2, types_pb2
from locar_server.groundtruth import GroundTruthConfig, GroundTruthServerThread


def _listener(broker, username, password, topic_filter):
    """A plain paho subscriber (round/groundtruth topics are not transport kinds): returns (client, queue)."""
    inbox: queue.Queue = queue.Queue()
    client = paho.Client(CallbackAPIVersion.VERSION2, client_id=f"listener-{username}")
    client.username_pw_set(username, password)
    client.on_message = lambda _c, _u, m: inbox.put((m.topic, bytes(m.payload), m.retain))
    client.connect(broker.host, broker.port)
    client.subscribe(topic_filter, qos=1)
    client.loop_start()
    return client, inbox


def _next(inbox, predicate, timeout=10.0):
    """The first message (in arrival order, also among those already seen) matching ``predicate``;
    each message is returned at most once."""
    seen = inbox.__dict__.setdefault("seen", [])
    deadline = time.monotonic() + timeout
    while True:
        for i, (topic, env) in enumerate(seen):
            if predicate(topic, env):
                del seen[i]
                return topic, env
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError("expected MQTT message did not arrive")
        try:
            topic, payload, _retain = inbox.get(timeout=remaining)
        except queue.Empty:
            continue
        env = envelope_pb2.Envelope()
        env.ParseFromString(payload)
        seen.append((topic, env))


def test_timed_round_over_mqtt_check_ins_and_logging(tmp_path, make_mosquitto_broker):
    broker = make_mosquitto_broker(users={"alpha": "alpha-token", "bravo": "bravo-token", "gt-server": "gt-secret"},
                                   admin_users=("gt-server",))
    config = GroundTruthConfig(
        tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"), tokens=TOKENS,
        broker_url=broker.url, broker_username="gt-server", broker_password="gt-secret",
        round_interval_s=0.5, round_duration_s=20.0, active_window_s=30.0,
    )
    listener, inbox = _listener(broker, "alpha", "alpha-token", "locar/v1/alpha/#")
    devices = {node: MqttTransport(broker.url, client_id=node, username="alpha", password="alpha-token").connect()
               for node in ("phone-a", "phone-b")}
    intruder = MqttTransport(broker.url, client_id="intruder", username="bravo", password="bravo-token").connect()
    try:
        with GroundTruthServerThread(config) as srv:
            time.sleep(0.3)  # subscriptions settle
            for k in range(5):
                for node, dev in devices.items():
                    dev.publish("alpha", node, "vio", vio_envelope(node, 100.0 + 0.1 * k, [0.0, 1.4, float(k)], np.eye(3)))
            # A device speaking for another node is ignored.
            devices["phone-a"].publish("alpha", "phone-a", "vio", vio_envelope("phone-b", 200.0, [0, 0, 0], np.eye(3)))
            # The timer opens a round for the two active phones, announced retained on MQTT.
            topic, env = _next(inbox, lambda t, e: t.endswith("/round") and e.check_in_round.state == types_pb2.ROUND_STATE_OPEN)
            assert topic == "locar/v1/alpha/groundtruth/round"
            opened = env.check_in_round
            assert [s.node_id for s in opened.node_statuses] == ["phone-a", "phone-b"]
            # Each phone checks in over MQTT (QoS 1) and gets its ground-truth pose back.
            position, rotation = camera_pose_facing(1)
            for node, dev in devices.items():
                msg = corners_check_in(node, 101.0, 1, position, rotation, round_id=opened.round_id)
                dev.publish("alpha", node, "checkin", envelope_pb2.Envelope(check_in=msg))
                _, reply = _next(inbox, lambda t, e, n=node: t == f"locar/v1/alpha/{n}/groundtruth")
                assert reply.WhichOneof("payload") == "ground_truth"
                np.testing.assert_allclose([reply.ground_truth.position_m.x, reply.ground_truth.position_m.y,
                                            reply.ground_truth.position_m.z], position, atol=1e-6)
            _, env = _next(inbox, lambda t, e: t.endswith("/round") and e.check_in_round.state == types_pb2.ROUND_STATE_CLOSED)
            assert env.check_in_round.round_id == opened.round_id and env.check_in_round.close_reason == "complete"
            # A malformed check-in over MQTT is answered with a rejection notice, not a crash.
            bad = corners_check_in("phone-a", 102.0, 1, position, rotation)
            bad.corners_px[0].x = float("nan")
            devices["phone-a"].publish("alpha", "phone-a", "checkin", envelope_pb2.Envelope(check_in=bad))
            _, reply = _next(inbox, lambda t, e: t == "locar/v1/alpha/phone-a/groundtruth")
            assert reply.notice.message.startswith("rejected: invalid") and "corners_px" in reply.notice.message
            # Team bravo cannot inject into alpha (the broker's ACL drops it).
            intruder.publish_raw("locar/v1/alpha/phone-a/checkin", envelope_pb2.Envelope(
                check_in=corners_check_in("phone-a", 103.0, 1, position, rotation)).SerializeToString(), qos=1)
            # gRPC still answers for the same round state.
            c = Client(srv.port)
            assert c.get_round(opened.round_id).state == types_pb2.ROUND_STATE_CLOSED
            c.close()
            time.sleep(0.5)
            bridge_stats = dict(srv.server.bridge.stats)
    finally:
        for dev in devices.values():
            dev.close()
        intruder.close()
        listener.loop_stop()
        listener.disconnect()
    assert bridge_stats["dropped_node_mismatch"] == 1
    conn = sqlite3.connect(config.db)
    vio_rows = conn.execute("SELECT count(*) FROM vio WHERE team = 'alpha'").fetchone()[0]
    check_ins = conn.execute("SELECT node, time_s, accepted FROM check_ins ORDER BY id").fetchall()
    conn.close()
    assert vio_rows == 10
    assert check_ins == [("phone-a", 101.0, 1), ("phone-b", 101.0, 1)]


def test_a_check_in_published_while_the_server_is_down_is_stored_when_it_returns(tmp_path, mosquitto_broker):
    config = GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"),
                               tokens=TOKENS, broker_url=mosquitto_broker.url)
    with GroundTruthServerThread(config):
        pass  # the first run leaves a persistent check-in session (and its subscription) at the broker
    position, rotation = camera_pose_facing(1)
    with MqttTransport(mosquitto_broker.url, client_id="phone-a") as device:
        device.publish("alpha", "phone-a", "checkin", envelope_pb2.Envelope(check_in=corners_check_in("phone-a", 42.0, 1, position, rotation)))
        time.sleep(0.3)  # QoS 1: the broker has it (and holds it for the absent server)
    with GroundTruthServerThread(config) as srv:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and srv.server.bridge.stats["check_ins"] < 1:
            time.sleep(0.05)
        time.sleep(0.2)
    conn = sqlite3.connect(config.db)
    rows = conn.execute("SELECT node, time_s, accepted FROM check_ins").fetchall()
    conn.close()
    assert rows == [("phone-a", 42.0, 1)]


def test_wrong_broker_credentials_fail_the_start_cleanly(tmp_path, make_mosquitto_broker):
    import pytest

    from locar.errors import AuthError

    broker = make_mosquitto_broker(users={"alpha": "alpha-token"})
    config = GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"),
                               tokens=TOKENS, broker_url=broker.url, broker_username="alpha", broker_password="wrong")
    with pytest.raises(AuthError):
        GroundTruthServerThread(config).start()
