"""``GetSessionStats.remote``: what a team's remote (MQTT) data became on this server, over a real
mosquitto broker and a real gRPC server on port 0. One phone of team-a streams to ``locar serve``; a
field device ("carol", a plain MQTT client) publishes on the team's topics. Each kind of drop moves its
own counter of ``RemoteStats``, by exactly what was sent, and nothing else in the response. Payloads that do
not even decode are counted for the team their topic names (team-b, with its own phone, gets its own)."""

from __future__ import annotations

import asyncio
import math
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from phones import PhoneClient  # noqa: E402

from locar.transport.mqtt import MqttTransport  # noqa: E402
from locar.transport.topics import topic  # noqa: E402
from locar.v1 import envelope_pb2, localization_service_pb2 as svc_pb2, localization_service_pb2_grpc as svc_grpc  # noqa: E402
from locar.v1 import types_pb2  # noqa: E402
from locar_server.localization import MAX_REMOTE_ESTIMATES, REMOTE_OVERFLOW_FACTOR, create_server  # noqa: E402

TEAM, TOKEN = "team-a", "token-a"
TEAM_B, TOKEN_B = "team-b", "token-b"
QUEUE = 2  # team_queue_items: a small queue makes the overflow bound small
BURST = 100
REMOTE_FIELDS = [f.name for f in svc_pb2.RemoteStats.DESCRIPTOR.fields]


def vio(node, t, x=0.0):
    return types_pb2.VioSample(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=x, y=1.3, z=0.0),
                               orientation=types_pb2.Quaternion(w=1.0), tracking_state=types_pb2.TRACKING_STATE_NORMAL)


def estimate(display, target, t, sources=1):
    return types_pb2.PeerEstimate(display_id=display, target_id=target, time_s=t, position_m=types_pb2.Vec3(x=1.0, y=0.0, z=2.0),
                                  position_covariance_m2=[0.1, 0, 0, 0, 0.1, 0, 0, 0, 0.1], yaw_offset_rad=0.2,
                                  yaw_spread_rad=0.05, converged=True, sources=sources)


def remote_of(stats):
    return {name: getattr(stats.remote, name) for name in REMOTE_FIELDS}


def nodes_of(stats):
    return [n.SerializeToString(deterministic=True) for n in stats.nodes]


def moved(before, after):
    """The RemoteStats fields that changed, with how much."""
    a, b = remote_of(before), remote_of(after)
    return {name: b[name] - a[name] for name in REMOTE_FIELDS if b[name] != a[name]}


class LoopCalls:
    """Stands in for the bridge's event loop: counts what the paho thread hands over to it."""

    def __init__(self, loop):
        self.loop, self.calls = loop, 0

    def call_soon_threadsafe(self, *args):
        self.calls += 1
        return self.loop.call_soon_threadsafe(*args)


@pytest.mark.slow
def test_each_kind_of_dropped_remote_data_moves_its_own_counter_in_get_session_stats(mosquitto_broker):
    async def main():
        server, port = create_server(
            "127.0.0.1:0", tokens={TEAM: (TOKEN,), TEAM_B: (TOKEN_B,)}, broker_url=mosquitto_broker.url, instance_id="serve-a",
            team_queue_items=QUEUE, max_remote_sources=1, max_lag_s=0.2,
            stall_timeout_s=60.0,  # the phone holds the team clock through every step
        )
        await server.start()
        carol = MqttTransport(mosquitto_broker.url, client_id="field-carol").connect()
        # 1 Hz: a few batches per step, so the phone's own outbox never drops one (its `dropped` stays 0)
        phone = PhoneClient(f"127.0.0.1:{port}", TEAM, "alice", TOKEN, rate_hz=1.0)
        phone_b = PhoneClient(f"127.0.0.1:{port}", TEAM_B, "bob", TOKEN_B, rate_hz=1.0)
        stub = svc_grpc.LocalizationServiceStub(phone.channel)
        loop = asyncio.get_running_loop()
        steps = {}

        async def stats(team=TEAM, token=TOKEN):
            return await stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id=team),
                                              metadata=[("authorization", f"Bearer {token}")], timeout=5)

        async def until(condition, what, timeout=20.0, team=TEAM, token=TOKEN):
            deadline = loop.time() + timeout
            while True:
                current = await stats(team, token)
                if condition(current):
                    return current
                if loop.time() > deadline:
                    raise AssertionError(f"timed out waiting for {what}: {current}")
                await asyncio.sleep(0.05)

        async def settled():
            """Stats once the team's counters stay put for 0.3 s (what was sent has been dealt with)."""
            last, same = None, 0
            for _ in range(200):
                current = await stats()
                key = (remote_of(current), nodes_of(current))
                same = same + 1 if key == last else 0
                if same >= 3:
                    return current
                last = key
                await asyncio.sleep(0.1)
            raise AssertionError(f"stats never settled: {current}")

        def publish(kind, envelope, node="carol"):
            carol.publish(TEAM, node, kind, envelope)

        try:
            await phone.join()
            await phone.send(svc_pb2.SessionRequest(vio=vio("alice", 100.0)))
            await phone_b.join()
            await phone_b.send(svc_pb2.SessionRequest(vio=vio("bob", 100.0)))
            # carol publishes until the server's subscriptions are in place and her VIO is taken in (in
            # team-b too, as "erin": the server subscribed to both teams' topics)
            k = 0
            deadline = loop.time() + 20
            while (await stats()).remote.events_received == 0 or (await stats(TEAM_B, TOKEN_B)).remote.events_received == 0:
                assert loop.time() < deadline, "the server never received carol's VIO"
                publish("vio", envelope_pb2.Envelope(vio=vio("carol", 99.0 + 0.01 * k)))
                carol.publish(TEAM_B, "erin", "vio", envelope_pb2.Envelope(vio=vio("erin", 99.0 + 0.01 * k)))
                k += 1
                await asyncio.sleep(0.1)
            steps["start"] = before = await settled()
            malformed_before = server.mqtt.transport.stats()["malformed"]

            # invalid: decodes, fails validation (NaN, another node's sample, bad or oversized batch)
            nan = vio("carol", 100.1)
            nan.position_m.x = math.nan
            publish("vio", envelope_pb2.Envelope(vio=nan))
            publish("vio", envelope_pb2.Envelope(vio=vio("dave", 100.1)))  # dave's VIO on carol's topic
            oversized = types_pb2.EstimateBatch(display_id="carol", time_s=100.1,
                                                estimates=[estimate("carol", "alice", 100.1)] * (MAX_REMOTE_ESTIMATES + 1))
            publish("estimate", envelope_pb2.Envelope(estimate_batch=oversized))
            forged = types_pb2.EstimateBatch(display_id="carol", time_s=100.1, estimates=[estimate("dave", "alice", 100.1)])
            publish("estimate", envelope_pb2.Envelope(estimate_batch=forged))
            # ...and what does not even decode (bytes that are not an Envelope, a range on a vio topic) is
            # dropped by the server's MQTT client, and counted for the team of its topic
            carol.publish_raw(topic(TEAM, "carol", "vio"), b"\xff\xfe not an envelope")
            carol.publish_raw(topic(TEAM, "carol", "vio"), envelope_pb2.Envelope(range=types_pb2.RangeSample()).SerializeToString())
            await until(lambda s: s.remote.invalid_dropped >= before.remote.invalid_dropped + 4
                        and s.remote.undecodable_dropped >= before.remote.undecodable_dropped + 2,
                        "invalid_dropped and undecodable_dropped")
            steps["invalid"] = after = await settled()

            # undecodable: a well-formed VIO Envelope over the 1 MiB cap (not parsed), an estimate topic
            # carrying VIO, and one on team-b's topic (team-b's counter, not team-a's)
            before = after
            before_b = await stats(TEAM_B, TOKEN_B)
            huge = vio("carol", 100.1)
            huge.node_id = "c" * (1 << 20)
            carol.publish_raw(topic(TEAM, "carol", "vio"), envelope_pb2.Envelope(vio=huge).SerializeToString())
            carol.publish_raw(topic(TEAM, "carol", "estimate"), envelope_pb2.Envelope(vio=vio("carol", 100.1)).SerializeToString())
            carol.publish_raw(topic(TEAM_B, "erin", "range"), b"\x0a\xff garbage")
            await until(lambda s: s.remote.undecodable_dropped >= before.remote.undecodable_dropped + 2, "undecodable_dropped")
            steps["undecodable"] = after = await settled()
            after_b = await until(lambda s: s.remote.undecodable_dropped > before_b.remote.undecodable_dropped,
                                  "team-b's undecodable_dropped", team=TEAM_B, token=TOKEN_B)
            steps["undecodable_b"] = moved(before_b, after_b)
            malformed = server.mqtt.transport.stats()["malformed"] - malformed_before

            # off the team clock: far ahead of, and far behind, the phone's 100 s
            before = after
            publish("vio", envelope_pb2.Envelope(vio=vio("carol", 1e9)))
            publish("vio", envelope_pb2.Envelope(vio=vio("carol", 60.0)))
            await until(lambda s: s.remote.off_clock_dropped >= before.remote.off_clock_dropped + 2, "off_clock_dropped")
            steps["off_clock"] = after = await settled()

            # a second remote node, beyond max_remote_sources = 1 (carol is the one)
            before = after
            publish("vio", envelope_pb2.Envelope(vio=vio("dave", 100.1)), node="dave")
            await until(lambda s: s.remote.source_limit_dropped >= before.remote.source_limit_dropped + 1, "source_limit_dropped")
            steps["source_limit"] = after = await settled()

            # published estimates that are already fused: skipped (one batch keeps its own estimate)
            before = after
            mixed = types_pb2.EstimateBatch(display_id="carol", time_s=100.2,
                                            estimates=[estimate("carol", "alice", 100.2), estimate("carol", "bob", 100.2, sources=3)])
            publish("estimate", envelope_pb2.Envelope(estimate_batch=mixed))
            publish("estimate", envelope_pb2.Envelope(estimate=estimate("carol", "bob", 100.2, sources=2)))
            await until(lambda s: s.remote.fused_estimates_ignored >= before.remote.fused_estimates_ignored + 2, "fused_estimates_ignored")
            steps["fused"] = after = await settled()

            # a burst while the team's loop is busy (blocked here): beyond the queue and its backlog, dropped
            before = after
            bridge_loop = server.mqtt.loop = LoopCalls(server.mqtt.loop)
            for i in range(BURST):
                publish("vio", envelope_pb2.Envelope(vio=vio("carol", 100.2 + 0.001 * i)))
            block_until = time.monotonic() + 20
            while bridge_loop.calls < BURST and time.monotonic() < block_until:
                time.sleep(0.01)  # blocks the event loop: every message of the burst waits for one pass
            handed_over = bridge_loop.calls
            await until(lambda s: s.remote.overflow_dropped > before.remote.overflow_dropped, "overflow_dropped")
            steps["overflow"] = after = await settled()

            # a remote range that waits longer than max_lag_s for the phone's clock to pass it: shed
            before = after
            publish("range", envelope_pb2.Envelope(range=types_pb2.RangeSample(
                initiator_id="carol", responder_id="alice", time_s=100.5, distance_m=3.0)))
            await until(lambda s: s.remote.events_received > before.remote.events_received, "the range taken in")
            await asyncio.sleep(0.6)  # > max_lag_s: nothing releases it before the phone's next sample
            await phone.send(svc_pb2.SessionRequest(vio=vio("alice", 101.0)))
            await until(lambda s: s.remote.ranges_shed > before.remote.ranges_shed, "ranges_shed")
            steps["shed"] = await settled()
        finally:
            await phone.close()
            await phone_b.close()
            carol.close()
            await server.stop(0.2)
        return steps, malformed, handed_over

    steps, malformed, handed_over = asyncio.run(asyncio.wait_for(main(), 120))
    start = steps["start"]
    assert start.team_id == TEAM and start.HasField("remote")
    assert start.remote.events_received >= 1
    assert all(getattr(start.remote, name) == 0 for name in REMOTE_FIELDS if name != "events_received")
    assert [n.node_id for n in start.nodes] == ["alice"]

    # Only its own counter moves, by what was sent; the phone's counters stay as they were.
    assert moved(start, steps["invalid"]) == {"invalid_dropped": 4, "undecodable_dropped": 2}
    assert nodes_of(steps["invalid"]) == nodes_of(start)
    assert moved(steps["invalid"], steps["undecodable"]) == {"undecodable_dropped": 2}
    assert nodes_of(steps["undecodable"]) == nodes_of(start)
    assert steps["undecodable_b"] == {"undecodable_dropped": 1}
    assert malformed == 5  # the MQTT client's connection-wide count has every one of them, of both teams
    assert moved(steps["undecodable"], steps["off_clock"]) == {"off_clock_dropped": 2}
    assert nodes_of(steps["off_clock"]) == nodes_of(start)
    # dave's sample was taken in, then refused by the team: it is among the events received
    assert moved(steps["off_clock"], steps["source_limit"]) == {"events_received": 1, "source_limit_dropped": 1}
    assert nodes_of(steps["source_limit"]) == nodes_of(start)
    # one batch still carried an own estimate (taken in), the other only a fused one (nothing to take)
    assert moved(steps["source_limit"], steps["fused"]) == {"events_received": 1, "fused_estimates_ignored": 2}
    assert nodes_of(steps["fused"]) == nodes_of(start)
    # the whole burst waited for one pass of the team's loop: the queue and its backlog took their fill
    assert handed_over == BURST
    accepted = QUEUE + REMOTE_OVERFLOW_FACTOR * QUEUE
    assert moved(steps["fused"], steps["overflow"]) == {"events_received": accepted, "overflow_dropped": BURST - accepted}
    assert nodes_of(steps["overflow"]) == nodes_of(start)
    # the shed range is carol's, not the phone's: alice's dropped count does not move
    assert moved(steps["overflow"], steps["shed"]) == {"events_received": 1, "ranges_shed": 1}
    (alice_before,), (alice_after,) = steps["overflow"].nodes, steps["shed"].nodes
    assert alice_after.dropped == alice_before.dropped == 0
    assert alice_after.vio_received == alice_before.vio_received + 1


def test_a_server_without_a_broker_reports_zero_remote_counters():
    async def main():
        server, port = create_server("127.0.0.1:0", tokens={TEAM: (TOKEN,)})
        await server.start()
        phone = PhoneClient(f"127.0.0.1:{port}", TEAM, "alice", TOKEN)
        try:
            await phone.join()
            await phone.send(svc_pb2.SessionRequest(vio=vio("alice", 100.0)))
            stub = svc_grpc.LocalizationServiceStub(phone.channel)
            return await stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id=TEAM),
                                              metadata=[("authorization", f"Bearer {TOKEN}")], timeout=5)
        finally:
            await phone.close()
            await server.stop(0.2)

    stats = asyncio.run(asyncio.wait_for(main(), 60))
    assert stats.HasField("remote")
    assert remote_of(stats) == dict.fromkeys(REMOTE_FIELDS, 0)
