"""PeerExchange between two devices over a real mosquitto with team credentials: each device's
localizer gets its neighbour's VIO (10 Hz) and ranges; hostile messages are dropped and counted; one
neighbour link stays under the paper's 16 kbit/s."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from locar.core.config import FilterConfig
from locar.localizer import RelativeLocalizer
from locar.transport.mqtt import MqttTransport
from locar.transport.peer import PeerExchange
from locar.v1 import envelope_pb2, types_pb2


ONE_TEAMMATE = FilterConfig(team_fusion_min_teammates=1)


def walk(i: int, t: float) -> np.ndarray:
    """Device i's position in its own VIO frame (its frame origin and yaw are arbitrary)."""
    a = 0.5 * t + i
    return np.array([2.0 * math.cos(a) + 3.0 * i, 1.3, 2.0 * math.sin(a)])


@pytest.mark.slow
def test_two_devices_exchange_vio_and_ranges(make_mosquitto_broker):
    broker = make_mosquitto_broker(users={"team-a": "token-a", "team-b": "token-b"})
    nodes = ("alice", "bob")
    exchanges = {
        # Two devices: each has one teammate, so team fusion is asked to use one teammate's view.
        n: PeerExchange.connect(broker.url, "team-a", n, RelativeLocalizer(n, config=ONE_TEAMMATE, seed=i),
                                token="token-a")
        for i, n in enumerate(nodes)
    }
    rogue = MqttTransport(broker.url, username="team-a", password="token-a").connect()
    outsider = MqttTransport(broker.url, username="team-b", password="token-b").connect()
    rng = np.random.default_rng(0)
    duration, hz = 4.0, 60.0
    try:
        deadline = time.monotonic() + 15
        # Each sees the other's retained "online" status: the subscriptions are in place.
        while exchanges["alice"].peers().get("bob") is not True or exchanges["bob"].peers().get("alice") is not True:
            assert time.monotonic() < deadline, "the devices never saw each other online"
            time.sleep(0.02)
        start = time.monotonic()
        # Same world frame for simplicity of the truth; the filters do not know that.
        for k in range(int(duration * hz)):
            t = 100.0 + k / hz
            while time.monotonic() - start < k / hz:
                time.sleep(0.001)
            for i, n in enumerate(nodes):
                exchanges[n].add_own_vio(t, walk(i, t), (0.0, 0.0, 0.0, 1.0))
            if k % 6 == 3:  # 10 Hz ranges, alternating initiators
                initiator = k // 6 % 2
                d = float(np.linalg.norm(walk(0, t) - walk(1, t)) + rng.normal(0, 0.05))
                exchanges[nodes[initiator]].add_own_range(nodes[1 - initiator], t, d)
            if k == 30:
                bad = types_pb2.VioSample(node_id="bob", time_s=t, position_m=types_pb2.Vec3(x=math.nan),
                                          orientation=types_pb2.Quaternion(w=1.0))
                rogue.publish("team-a", "bob", "vio", envelope_pb2.Envelope(vio=bad))
                rogue.publish_raw("locar/v1/team-a/bob/vio", b"\x52\x03abc")
                spoof = types_pb2.VioSample(node_id="alice", time_s=t, position_m=types_pb2.Vec3(x=50.0),
                                            orientation=types_pb2.Quaternion(w=1.0))
                rogue.publish("team-a", "mallory", "vio", envelope_pb2.Envelope(vio=spoof))
                # Another team cannot inject: the broker's ACL refuses the publish.
                outsider.publish("team-a", "bob", "vio", envelope_pb2.Envelope(vio=spoof))
                # Estimates on bob's topic that claim to be alice's: refused (alice; bob ignores his own topic)
                forged = types_pb2.EstimateBatch(display_id="alice", estimates=[types_pb2.PeerEstimate(
                    display_id="alice", target_id="bob", time_s=t, position_m=types_pb2.Vec3(x=1.0),
                    position_covariance_m2=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])])
                rogue.publish("team-a", "bob", "estimate", envelope_pb2.Envelope(estimate_batch=forged))
                # A notice on bob's status topic that is no status (a DROPPED notice): refused, and bob
                # stays online for alice
                rogue.publish("team-a", "bob", "status", envelope_pb2.Envelope(notice=types_pb2.SessionNotice(
                    kind=types_pb2.NOTICE_KIND_DROPPED, node_id="bob")))
        # Let the last QoS 0 messages land: wait until both counters stop moving (loopback: milliseconds).
        deadline = time.monotonic() + 10
        previous = None
        while time.monotonic() < deadline:
            time.sleep(0.3)
            current = [(exchanges[n].stats()["peer_vio"], exchanges[n].stats()["peer_ranges"]) for n in nodes]
            if current == previous:
                break
            previous = current
        elapsed = duration
        stats = {n: exchanges[n].stats() for n in nodes}
        estimates = {n: exchanges[n].estimates() for n in nodes}
        alice_sees_bob = exchanges["alice"].peers().get("bob")
    finally:
        rogue.close()
        outsider.close()
        for exchange in exchanges.values():
            exchange.close()

    for n, other in (("alice", "bob"), ("bob", "alice")):
        s = stats[n]
        assert s["own_vio"] == int(duration * hz)
        assert s["vio_published"] == pytest.approx(duration * 10, abs=2)
        # Everything the neighbour published at 10 Hz arrived (loopback, QoS 0).
        assert s["peer_vio"] >= stats[other]["vio_published"] - 1
        assert s["peer_ranges"] >= stats[other]["ranges_published"] - 1 > 0
        assert other in estimates[n]
        # Team fusion: each published its filter's own estimate once a second, and the other fused it
        assert s["estimates_published"] == pytest.approx(duration, abs=1)
        assert s["teammate_estimates"] >= 2 and estimates[n][other].sources == 2
    # the NaN, the forged estimates and the false status on bob's topics, mallory's spoof of alice
    assert stats["alice"]["invalid"] == 4 and alice_sees_bob is True
    assert stats["bob"]["invalid"] == 1  # the spoof (bob ignores samples on his own topic)
    assert stats["alice"]["malformed"] == 1 and stats["bob"]["malformed"] == 1  # undecodable, on both
    # One neighbour link (alice -> bob: VIO at 10 Hz + alice's ranges), payload bytes per second.
    link_bytes_per_s = stats["alice"]["published_bytes"] / elapsed
    assert link_bytes_per_s * 8 < 16_000


def test_exchange_survives_a_broker_restart(mosquitto_broker):
    """After a broker restart both devices reconnect, resubscribe and republish their status."""
    exchanges = {}
    for i, n in enumerate(("alice", "bob")):
        transport = MqttTransport(mosquitto_broker.url, status_identity=("team-a", n), reconnect_min_s=0.05, reconnect_max_s=0.5)
        exchanges[n] = PeerExchange(transport, "team-a", n, RelativeLocalizer(n, seed=i)).start()

    def wait(condition, what):
        deadline = time.monotonic() + 15
        while not condition():
            assert time.monotonic() < deadline, what
            time.sleep(0.02)

    try:
        wait(lambda: exchanges["bob"].peers().get("alice") is True, "bob never saw alice online")
        mosquitto_broker.restart()  # no persistence: retained statuses and subscriptions are gone
        wait(lambda: all(e.transport.stats()["connects"] == 2 for e in exchanges.values()), "no reconnect")
        # The new broker knows alice's retained "online" again: she republished it on reconnect.
        seen = []
        watcher = MqttTransport(mosquitto_broker.url, on_message=seen.append).connect()
        watcher.subscribe("locar/v1/team-a/alice/status", qos=1)
        wait(lambda: any(m.retained and m.kind == "status" for m in seen), "alice's status was not republished")
        watcher.close()
        before = exchanges["bob"].stats()["peer_vio"]
        for k in range(20):
            exchanges["alice"].add_own_vio(200.0 + k * 0.1, (0.1 * k, 1.3, 0.0), (0.0, 0.0, 0.0, 1.0))
        wait(lambda: exchanges["bob"].stats()["peer_vio"] >= before + 19, "alice's VIO did not reach bob after the restart")
    finally:
        for exchange in exchanges.values():
            exchange.close()


@pytest.mark.slow
def _team_online(make_mosquitto_broker, nodes) -> dict[str, PeerExchange]:
    """One PeerExchange per node on a fresh broker (team-a), returned once each sees every other online."""
    broker = make_mosquitto_broker(users={"team-a": "token-a"})
    exchanges = {
        n: PeerExchange.connect(broker.url, "team-a", n, RelativeLocalizer(n, seed=i), token="token-a")
        for i, n in enumerate(nodes)
    }
    deadline = time.monotonic() + 15
    while not all(exchanges[a].peers().get(b) is True for a in nodes for b in nodes if a != b):
        if time.monotonic() > deadline:
            for exchange in exchanges.values():
                exchange.close()
            raise AssertionError("the devices never saw each other online")
        time.sleep(0.02)
    return exchanges


def test_a_teammates_ranges_reach_a_third_device(make_mosquitto_broker):
    """carol never ranges bob, but alice's ranges to bob reach carol's filter over MQTT."""
    nodes = ("alice", "bob", "carol")
    exchanges = _team_online(make_mosquitto_broker, nodes)
    try:
        hz = 60.0
        for k in range(int(3.0 * hz)):
            t = 100.0 + k / hz
            for i, n in enumerate(nodes):
                exchanges[n].add_own_vio(t, walk(i, t), (0.0, 0.0, 0.0, 1.0))
            if k % 6 == 3:
                exchanges["alice"].add_own_range("bob", t, float(np.linalg.norm(walk(0, t) - walk(1, t))))
                exchanges["carol"].add_own_range("alice", t, float(np.linalg.norm(walk(2, t) - walk(0, t))))
            time.sleep(0.002)
        deadline = time.monotonic() + 10
        while exchanges["carol"].stats()["teammate_ranges"] < 20:
            assert time.monotonic() < deadline, exchanges["carol"].stats()
            time.sleep(0.05)
        carol = exchanges["carol"].localizer.stats()
        assert carol["peer_ranges_received"] == exchanges["carol"].stats()["teammate_ranges"]
        assert exchanges["bob"].stats()["teammate_ranges"] > 0  # carol's ranges to alice reach bob
    finally:
        for exchange in exchanges.values():
            exchange.close()


def test_an_exchange_both_boards_report_is_used_once(make_mosquitto_broker):
    """Each board reports every exchange it takes part in (docs/driver.md): alice's filter keeps her
    board's report and drops bob's shared copy, so every exchange is applied once."""
    nodes = ("alice", "bob")
    exchanges = _team_online(make_mosquitto_broker, nodes)
    try:
        hz, sent = 60.0, 0
        for k in range(int(3.0 * hz)):
            t = 100.0 + k / hz
            for i, n in enumerate(nodes):
                exchanges[n].add_own_vio(t, walk(i, t), (0.0, 0.0, 0.0, 1.0))
            if k == 0:  # a range to a peer whose VIO has not arrived is refused: range once both have
                deadline = time.monotonic() + 10
                while any(exchanges[n].stats()["peer_vio"] == 0 for n in nodes):
                    assert time.monotonic() < deadline, "no VIO arrived"
                    time.sleep(0.01)
            if k % 6 == 3:
                d = float(np.linalg.norm(walk(0, t) - walk(1, t)))
                exchanges["alice"].add_own_range("bob", t, d)
                exchanges["bob"].add_own_range("alice", t + 0.004, d + 0.02)  # the responder's report
                sent += 1
            time.sleep(0.002)
        deadline = time.monotonic() + 10
        while any(exchanges[n].localizer.stats()["duplicate_ranges"] < sent - 1 for n in nodes):
            assert time.monotonic() < deadline, {n: exchanges[n].localizer.stats() for n in nodes}
            time.sleep(0.05)
        for n in nodes:
            stats = exchanges[n].localizer.stats()
            assert stats["ranges_received"] == exchanges[n].stats()["own_ranges"] == sent
            assert stats["duplicate_ranges"] <= sent
    finally:
        for exchange in exchanges.values():
            exchange.close()
