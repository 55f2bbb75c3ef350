"""``locar serve`` on a real mosquitto: two instances serve the same team (phones on either instance get
estimates of the phones on the other: VIO, ranges and published estimates cross over MQTT), and a field
device (``PeerExchange``) and a server's phones fuse each other's published estimates."""

from __future__ import annotations

import asyncio
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from phones import PhoneClient, team_streams  # noqa: E402

from locar.transport.mqtt import MqttTransport  # noqa: E402
from locar.transport.topics import subscription  # noqa: E402
from locar_server.config import ServerConfig  # noqa: E402
from locar_server.localization import create_server  # noqa: E402

TOKENS = {"team-a": ("token-a",)}
SPEEDUP = 4.0  # the stream plays this much faster than real time


@pytest.mark.slow
def test_second_instance_on_the_same_broker_serves_the_same_team(make_mosquitto_broker):
    broker = make_mosquitto_broker(users={"locar-server": "server-pw", "team-a": "token-a"}, admin_users=("locar-server",))
    nodes = ["alice", "bob", "carol"]
    stream = team_streams(nodes, 12.0, seed=11)
    home = {"alice": "A", "bob": "A", "carol": "B"}
    seen_estimates: list = []

    async def main():
        # The synthetic team ranges in clean line of sight (0.1 m noise): configure the filters for it, as a
        # deployment would with a fitted range model (the defaults are tuned for NLOS-heavy buildings).
        los = {"range_sigma_m": 0.1, "nlos_prob": 0.1, "nlos_bias_mean_m": 0.8}
        # The remote hold (in data seconds) is scaled by the playback speed to give the broker hop the
        # wall-clock margin a real-time deployment has; unscaled, a slow machine's remote samples arrived
        # after their time had been released and were dropped as late.
        common = dict(tokens=TOKENS, broker_url=broker.url, broker_username="locar-server", broker_password="server-pw", filter=los,
                      remote_hold_s=SPEEDUP * ServerConfig().remote_hold_s)
        server_a, port_a = create_server("127.0.0.1:0", instance_id="serve-a", **common)
        server_b, port_b = create_server("127.0.0.1:0", instance_id="serve-b", **common)
        await server_a.start()
        await server_b.start()
        # A field dashboard with the team's own MQTT credentials sees the servers' estimates.
        watcher = MqttTransport(broker.url, username="team-a", password="token-a", on_message=seen_estimates.append).connect()
        watcher.subscribe(subscription("team-a", "estimate"))
        ports = {"A": port_a, "B": port_b}
        clients = {n: PhoneClient(f"127.0.0.1:{ports[home[n]]}", "team-a", n, "token-a") for n in nodes}
        try:
            for c in clients.values():
                await c.join()
            loop = asyncio.get_running_loop()
            start, t0 = loop.time(), stream[0][1].vio.time_s
            last_range: dict[tuple[str, str], float] = {}
            for node, request in stream:
                sample = request.vio if request.HasField("vio") else request.range
                wait = start + (sample.time_s - t0) / SPEEDUP - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                await clients[node].send(request)
                if request.HasField("range"):
                    pair = tuple(sorted((request.range.initiator_id, request.range.responder_id)))
                    last_range[pair] = request.range.distance_m
            # The checks below are about the data, not the machine's speed: on a slow machine the filters
            # trail the sped-up stream, so wait (bounded) until every phone's batches reach its end.
            last = stream[-1][1]
            t_end = last.vio.time_s if last.HasField("vio") else last.range.time_s
            deadline = loop.time() + 30.0
            while loop.time() < deadline and min(c.latest_time() for c in clients.values()) < t_end - 0.5:
                await asyncio.sleep(0.1)
            await asyncio.sleep(0.5)
            batches = {n: list(c.batches) for n, c in clients.items()}
            remote_b = server_b.teams["team-a"].remote_events
            remote_a = server_a.teams["team-a"].remote_events
            remote_dropped = server_a.teams["team-a"].remote_dropped + server_b.teams["team-a"].remote_dropped
        finally:
            for c in clients.values():
                await c.close()
            watcher.close()
            await server_a.stop(0.2)
            await server_b.stop(0.2)
        return batches, last_range, remote_a, remote_b, remote_dropped

    batches, last_range, remote_a, remote_b, remote_dropped = asyncio.run(asyncio.wait_for(main(), 90))
    assert remote_a > 0 and remote_b > 0
    assert remote_dropped == 0  # a busy team loop holds MQTT samples back instead of dropping them
    # carol (instance B) estimates alice and bob (instance A), and they estimate her.
    final = {n: {e.target_id: e for e in batches[n][-1].estimates} for n in nodes}
    assert set(final["carol"]) == {"alice", "bob"}
    assert "carol" in final["alice"] and "carol" in final["bob"]
    # Converged cross-instance estimates agree with the measured range (the filter really used the
    # other instance's VIO and ranges); at least one pair converges within 12 s of data.
    converged = 0
    for display, target in [("carol", "alice"), ("carol", "bob"), ("alice", "carol"), ("bob", "carol")]:
        estimate = final[display][target]
        cam = estimate.position_in_camera_m
        assert all(math.isfinite(v) for v in (cam.x, cam.y, cam.z))
        if estimate.converged:
            converged += 1
            distance = math.sqrt(cam.x**2 + cam.y**2 + cam.z**2)
            measured = last_range[tuple(sorted((display, target)))]
            assert abs(distance - measured) < 0.75, (display, target, distance, measured)
    assert converged >= 1
    # Estimates were also published on MQTT, readable with the team's own broker credentials.
    displays = {m.node for m in seen_estimates}
    assert displays == set(nodes)
    assert all(m.envelope.HasField("estimate_batch") for m in seen_estimates)
    # once a second of data time per phone, as field devices publish theirs (mqtt_estimate_rate_hz)
    for node in nodes:
        times = sorted(m.envelope.estimate_batch.time_s for m in seen_estimates if m.node == node)
        assert len(times) >= 5 and min(b - a for a, b in zip(times, times[1:])) >= 1.0 - 1e-6, (node, times)
    # What is published is each filter's own (sources 1), for its teammates elsewhere to fuse...
    assert all(e.sources == 1 for m in seen_estimates for e in m.envelope.estimate_batch.estimates)
    # ...and carol, alone on instance B, is fused with what alice's and bob's filters on A published.
    assert max(e.sources for batch in batches["carol"] for e in batch.estimates) >= 3
    assert all(e.sources == 1 for batch in batches["carol"][:3] for e in batch.estimates)


@pytest.mark.slow
def test_a_field_device_and_a_servers_phones_fuse_each_others_estimates(make_mosquitto_broker):
    """alice and bob stream to ``locar serve``; carol is a field device (``PeerExchange`` over MQTT). Each
    side's published own estimates reach the other side's team fusion."""
    from locar.core.config import FilterConfig
    from locar.localizer import RelativeLocalizer
    from locar.transport.peer import PeerExchange

    broker = make_mosquitto_broker(users={"locar-server": "server-pw", "team-a": "token-a"}, admin_users=("locar-server",))
    nodes = ["alice", "bob", "carol"]
    stream = team_streams(nodes, 12.0, seed=11)
    los = {"range_sigma_m": 0.1, "nlos_prob": 0.1, "nlos_bias_mean_m": 0.8}  # as in the test above

    async def main():
        server, port = create_server("127.0.0.1:0", instance_id="serve-a", tokens=TOKENS, broker_url=broker.url,
                                     broker_username="locar-server", broker_password="server-pw", filter=los,
                                     remote_hold_s=SPEEDUP * ServerConfig().remote_hold_s)
        await server.start()
        carol = PeerExchange.connect(broker.url, "team-a", "carol",
                                     RelativeLocalizer("carol", config=FilterConfig.from_dict(los), seed=3), token="token-a")
        clients = {n: PhoneClient(f"127.0.0.1:{port}", "team-a", n, "token-a") for n in ("alice", "bob")}
        carol_sources: list[int] = []
        try:
            for c in clients.values():
                await c.join()
            loop = asyncio.get_running_loop()
            start, t0 = loop.time(), stream[0][1].vio.time_s
            for node, request in stream:
                sample = request.vio if request.HasField("vio") else request.range
                wait = start + (sample.time_s - t0) / SPEEDUP - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                if node != "carol":
                    await clients[node].send(request)
                elif request.HasField("vio"):
                    p, q = request.vio.position_m, request.vio.orientation
                    carol.add_own_vio(request.vio.time_s, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
                else:
                    carol.add_own_range(request.range.responder_id, request.range.time_s, request.range.distance_m)
                    carol_sources.extend(e.sources for e in carol.estimates().values())
            last = stream[-1][1]
            t_end = last.vio.time_s if last.HasField("vio") else last.range.time_s
            deadline = loop.time() + 30.0
            while loop.time() < deadline and min(c.latest_time() for c in clients.values()) < t_end - 0.5:
                await asyncio.sleep(0.1)
            return {n: list(c.batches) for n, c in clients.items()}, carol_sources, carol.stats()
        finally:
            for c in clients.values():
                await c.close()
            carol.close()
            await server.stop(0.2)

    batches, carol_sources, carol_stats = asyncio.run(asyncio.wait_for(main(), 90))
    # carol fuses what the server published for alice and bob: their filters' own estimates, never fused
    assert carol_stats["teammate_estimates"] > 0 and carol_stats["fused_estimates_ignored"] == 0
    assert max(carol_sources) >= 3
    # and alice's and bob's estimates on the server are fused with carol's published view
    for node in ("alice", "bob"):
        assert max(e.sources for batch in batches[node] for e in batch.estimates) >= 3, node
