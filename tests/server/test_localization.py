"""``locar serve`` over real gRPC: auth, hostile input, back-pressure, unary queries, health/reflection,
TLS, graceful shutdown. Every hostile case runs next to a healthy pair of teammates that must keep
receiving estimates."""

from __future__ import annotations

import asyncio
import contextlib
import math
import subprocess
import sys
from pathlib import Path

import grpc
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from phones import PhoneClient, team_streams  # noqa: E402

from locar.v1 import localization_service_pb2 as svc_pb2  # noqa: E402
from locar.v1 import localization_service_pb2_grpc as svc_grpc  # noqa: E402
from locar.v1 import types_pb2  # noqa: E402
from locar_server.localization import create_server  # noqa: E402

TOKENS = {"team-a": ("token-a",), "team-b": ("token-b",)}


def run(coro, timeout: float = 180.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


@contextlib.asynccontextmanager
async def serving(**overrides):
    overrides.setdefault("tokens", TOKENS)
    server, port = create_server("127.0.0.1:0", **overrides)
    await server.start()
    try:
        yield server, port
    finally:
        await server.stop(0.2)


class HealthyPair:
    """alice and bob of team-a streaming a synthetic walk at 4x real time, reading everything."""

    def __init__(self, port: int, speedup: float = 4.0, duration_s: float = 30.0) -> None:
        self.clients = [PhoneClient(f"127.0.0.1:{port}", "team-a", n, "token-a") for n in ("alice", "bob")]
        self.stream = team_streams(["alice", "bob"], duration_s, seed=5)
        self.speedup = speedup
        self.task = None

    async def start(self) -> "HealthyPair":
        for c in self.clients:
            await c.join()
        self.task = asyncio.get_running_loop().create_task(self._pump())
        await self.progress()
        return self

    async def _pump(self) -> None:
        loop = asyncio.get_running_loop()
        start, t0 = loop.time(), self.stream[0][1].vio.time_s
        by_node = {c.node: c for c in self.clients}
        for node, request in self.stream:
            sample = request.vio if request.HasField("vio") else request.range
            wait = start + (sample.time_s - t0) / self.speedup - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            await by_node[node].send(request)

    async def progress(self, batches: int = 3, timeout: float = 15.0) -> None:
        """Both phones receive ``batches`` more estimate batches with teammates in them."""
        loop = asyncio.get_running_loop()
        before = [len(c.batches) for c in self.clients]
        deadline = loop.time() + timeout
        while any(len(c.batches) < b + batches for c, b in zip(self.clients, before)):
            assert loop.time() < deadline, "healthy teammates stopped receiving estimates"
            for c in self.clients:
                assert not c.call.done(), f"{c.node}'s session ended: {await c.call.code()}"
            await asyncio.sleep(0.02)
        assert all(c.batches[-1].estimates for c in self.clients)

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, grpc.aio.AioRpcError):
                await self.task
        for c in self.clients:
            await c.close()


async def session_error(port: int, token: str | None, requests: list, *, team: str = "team-a", node: str = "mallory"):
    """Open a Session, send ``requests`` (join first when given), return (code, details) of its end."""
    channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
    metadata = [("authorization", f"Bearer {token}")] if token is not None else []
    call = svc_grpc.LocalizationServiceStub(channel).Session(metadata=metadata)
    try:
        for request in requests:
            await call.write(request)
        while (await call.read()) is not grpc.aio.EOF:
            pass
    except grpc.aio.AioRpcError:
        pass
    code, details = await call.code(), await call.details()
    await channel.close()
    return code, details


async def eventually(condition, timeout: float = 15.0) -> None:
    """Wait until ``condition()`` holds (generous timeout: CI machines are shared and slow)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not condition():
        assert loop.time() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


def join(team="team-a", node="mallory", **kw):
    return svc_pb2.SessionRequest(join=svc_pb2.SessionJoin(team_id=team, node_id=node, **kw))


def announce(node, kind=types_pb2.NODE_KIND_STATIC):
    return svc_pb2.SessionRequest(announcement=types_pb2.NodeAnnouncement(node_id=node, kind=kind))


def vio(node, t, x=0.0, w=1.0):
    return svc_pb2.SessionRequest(vio=types_pb2.VioSample(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=x, y=1.3, z=0.0),
                                                          orientation=types_pb2.Quaternion(w=w)))


def test_auth_and_protocol_errors_end_only_the_offending_session():
    async def main():
        async with serving() as (_server, port):
            pair = await HealthyPair(port).start()
            cases = [
                (None, [join()], grpc.StatusCode.UNAUTHENTICATED, "authorization"),
                ("wrong", [join()], grpc.StatusCode.UNAUTHENTICATED, "token"),
                ("token-b", [join(team="team-a")], grpc.StatusCode.PERMISSION_DENIED, "join.team_id"),
                ("token-a", [vio("mallory", 100.0)], grpc.StatusCode.FAILED_PRECONDITION, "join"),
                ("token-a", [join(), join()], grpc.StatusCode.FAILED_PRECONDITION, "join"),
                ("token-a", [join(node="alice")], grpc.StatusCode.ALREADY_EXISTS, "join.node_id"),
                ("token-a", [join(node="a/b")], grpc.StatusCode.INVALID_ARGUMENT, "join.node_id"),
                ("token-a", [join(estimate_rate_hz=math.nan)], grpc.StatusCode.INVALID_ARGUMENT, "join.estimate_rate_hz"),
                ("token-a", [join(site=svc_pb2.Site(floors=1000))], grpc.StatusCode.INVALID_ARGUMENT, "join.site.floors"),
                ("token-a", [join(site=svc_pb2.Site(floors=2, floor_height_m=math.nan))], grpc.StatusCode.INVALID_ARGUMENT,
                 "join.site.floor_height_m"),
                ("token-a", [join(site=svc_pb2.Site(floor_height_m=40.0))], grpc.StatusCode.INVALID_ARGUMENT,
                 "join.site.floor_height_m"),
                # Injecting a teammate's VIO, or a range the session's board did not take part in.
                ("token-a", [join(), vio("alice", 100.0)], grpc.StatusCode.PERMISSION_DENIED, "vio.node_id"),
                ("token-a", [join(), svc_pb2.SessionRequest(range=types_pb2.RangeSample(
                    initiator_id="alice", responder_id="bob", time_s=100.0, distance_m=2.0))],
                 grpc.StatusCode.PERMISSION_DENIED, "range.initiator_id"),
                # Declaring a teammate a static tag (which would let the session report its ranges), and
                # VIO sent for a tag the session did announce: tags never move.
                ("token-a", [join(), announce("alice")], grpc.StatusCode.PERMISSION_DENIED, "announcement.node_id"),
                ("token-a", [join(), announce("tag9"), vio("tag9", 100.0)], grpc.StatusCode.PERMISSION_DENIED,
                 "vio.node_id"),
            ]
            for token, requests, code, needle in cases:
                got_code, details = await session_error(port, token, requests)
                assert got_code == code, (token, requests[0], details)
                assert needle in details, details
                await pair.progress(batches=1)
            await pair.progress()
            await pair.stop()

    run(main())


def test_nan_is_dropped_and_named_by_default_and_rejected_in_strict_mode():
    async def main():
        async with serving() as (_server, port):
            pair = await HealthyPair(port).start()
            mallory = PhoneClient(f"127.0.0.1:{port}", "team-a", "mallory", "token-a")
            await mallory.join()
            await mallory.send(vio("mallory", 101.0, x=math.nan))
            await eventually(lambda: any(n.kind == types_pb2.NOTICE_KIND_DROPPED for n in mallory.notices))
            (notice,) = [n for n in mallory.notices if n.kind == types_pb2.NOTICE_KIND_DROPPED]
            assert "vio.position_m.x" in notice.message and notice.dropped_count == 1
            assert not mallory.call.done()
            await pair.progress()
            await mallory.close()
            await pair.stop()
        async with serving(invalid_sample_policy="reject") as (_server, port):
            pair = await HealthyPair(port).start()
            code, details = await session_error(port, "token-a", [join(), vio("mallory", 101.0, x=math.nan)])
            assert code == grpc.StatusCode.INVALID_ARGUMENT and "vio.position_m.x" in details
            code, details = await session_error(port, "token-a", [join(), vio("mallory", 101.0, w=0.7)])
            assert code == grpc.StatusCode.INVALID_ARGUMENT and "vio.orientation" in details
            await pair.progress()
            await pair.stop()

    run(main())


def test_huge_message_is_resource_exhausted():
    async def main():
        async with serving(max_message_bytes=16 * 1024) as (_server, port):
            pair = await HealthyPair(port).start()
            huge = svc_pb2.SessionRequest(announcement=types_pb2.NodeAnnouncement(node_id="tag", display_name="x" * 100_000))
            code, details = await session_error(port, "token-a", [join(), huge])
            assert code == grpc.StatusCode.RESOURCE_EXHAUSTED, details
            # Just under the limit (and above the 8 KiB receive window) is fine.
            big = PhoneClient(f"127.0.0.1:{port}", "team-a", "big", "token-a")
            await big.join()
            await big.send(svc_pb2.SessionRequest(announcement=types_pb2.NodeAnnouncement(node_id="tag", display_name="y" * 15_000)))
            await big.send(vio("big", pair.clients[0].latest_time() + 0.1))
            await asyncio.sleep(0.3)
            assert not big.call.done()
            await big.close()
            await pair.progress()
            await pair.stop()

    run(main())


def test_out_of_order_and_off_clock_samples_are_dropped_and_counted():
    async def main():
        async with serving() as (_server, port):
            pair = await HealthyPair(port).start()
            dave = PhoneClient(f"127.0.0.1:{port}", "team-a", "dave", "token-a")
            await dave.join()
            now = pair.clients[0].latest_time()
            await dave.send(vio("dave", now + 0.5))
            await dave.send(vio("dave", now - 2.0))  # 2.5 s back: beyond the 0.25 s reorder window
            await dave.send(vio("dave", now + 1e6))  # another clock altogether
            stub = svc_grpc.LocalizationServiceStub(dave.channel)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 15
            while True:
                stats = await stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id="team-a"),
                                                   metadata=[("authorization", "Bearer token-a")])
                node = {n.node_id: n for n in stats.nodes}["dave"]
                if node.dropped >= 2 or loop.time() > deadline:
                    break
                await asyncio.sleep(0.02)
            assert node.dropped == 2 and node.vio_received == 3 and node.connected
            await eventually(lambda: any("vio.time_s" in n.message for n in dave.notices))
            assert not dave.call.done()
            await pair.progress()
            await dave.close()
            await pair.stop()

    run(main())


def test_one_far_future_stamp_does_not_move_a_lone_phones_clock_and_a_confirmed_jump_does():
    """A phone alone in its team has no team clock to compare with: one glitched stamp 1e9 s ahead must be
    dropped (else it becomes the stream's newest sample and every correct one after it is "old"), while
    a real pause of the app, which the samples after it confirm, is taken."""
    async def main():
        async with serving() as (server, port):
            alice = PhoneClient(f"127.0.0.1:{port}", "team-a", "alice", "token-a")
            await alice.join()
            for k in range(60):
                await alice.send(vio("alice", 100.0 + k / 60))
            await alice.send(vio("alice", 1e9))
            for k in range(60, 120):
                await alice.send(vio("alice", 100.0 + k / 60))
            counters = server.teams["team-a"].counters["alice"]
            await eventually(lambda: counters.vio_received == 121)
            assert counters.dropped_invalid == 1 and counters.dropped_late == 0
            assert counters.last_time_s == pytest.approx(100.0 + 119 / 60)
            await eventually(lambda: any("ahead of this stream's newest sample" in n.message for n in alice.notices))
            # A pause of 100 s: its first two samples wait for confirmation, the third confirms it.
            for k in range(5):
                await alice.send(vio("alice", 202.0 + k / 60))
            await eventually(lambda: counters.vio_received == 126)
            assert counters.dropped_invalid == 3 and counters.last_time_s == pytest.approx(202.0 + 4 / 60)
            assert not alice.call.done()
            await alice.close()

    run(main())


def test_undecodable_bytes_end_the_session_with_invalid_argument_and_spare_the_team():
    async def raw_session(port, frames):
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
        call = channel.stream_stream("/locar.v1.LocalizationService/Session", request_serializer=lambda b: b,
                                     response_deserializer=svc_pb2.SessionResponse.FromString)(
            metadata=[("authorization", "Bearer token-a")])
        with contextlib.suppress(grpc.aio.AioRpcError):
            for frame in frames:
                await call.write(frame)
            while (await call.read()) is not grpc.aio.EOF:
                pass
        code, details = await call.code(), await call.details()
        await channel.close()
        return code, details

    async def main():
        async with serving() as (server, port):
            pair = await HealthyPair(port).start()
            garbage = b"\x0a\xff\xff\xff\xff\x0f"  # a field whose length runs past the message
            t = pair.clients[0].latest_time()
            for frames in ([garbage], [join().SerializeToString(), vio("mallory", t).SerializeToString(), garbage]):
                code, details = await raw_session(port, frames)
                assert code == grpc.StatusCode.INVALID_ARGUMENT and "not a valid SessionRequest" in details, details
                await pair.progress(batches=1)
            assert sorted(server.teams["team-a"].sessions) == ["alice", "bob"]
            await pair.stop()

    run(main())


def test_a_phone_that_gives_up_while_its_join_waits_on_a_busy_team_can_join_again():
    """The session is registered before its join is queued; a client cancelling while the team's queue is
    full must not leave it registered (its id would be taken for good)."""
    async def main():
        async with serving(team_queue_items=2) as (server, port):
            pair = await HealthyPair(port).start()
            runtime = server.teams["team-a"]
            blocker = asyncio.Event()
            real_put = runtime.queue.put

            async def stalled_put(item):  # the team's queue is full and stays full while carol waits
                if item[0] == "join" and item[1].node == "carol":
                    await blocker.wait()
                await real_put(item)

            runtime.queue.put = stalled_put
            channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
            call = svc_grpc.LocalizationServiceStub(channel).Session(metadata=[("authorization", "Bearer token-a")])
            await call.write(join(node="carol"))
            await eventually(lambda: "carol" in runtime.sessions)
            call.cancel()
            await channel.close()
            await eventually(lambda: "carol" not in runtime.sessions)
            del runtime.queue.put
            carol = PhoneClient(f"127.0.0.1:{port}", "team-a", "carol", "token-a")
            await carol.join()
            await carol.send(vio("carol", pair.clients[0].latest_time() + 0.1))
            await pair.progress()
            assert not carol.call.done()
            await carol.close()
            await pair.stop()

    run(main())


def test_a_client_that_stops_reading_loses_its_oldest_batches_and_blocks_nobody():
    async def main():
        async with serving(outbox_batches=2, max_estimate_rate_hz=60.0) as (server, port):
            pair = await HealthyPair(port).start()
            # A tiny HTTP/2 window so the unread stream fills in a second, not in minutes.
            slow = PhoneClient(f"127.0.0.1:{port}", "team-a", "slowpoke", "token-a", rate_hz=60.0, read=False)
            await slow.channel.close()
            slow.channel = grpc.aio.insecure_channel(
                f"127.0.0.1:{port}", options=[("grpc.http2.lookahead_bytes", 1024), ("grpc.http2.bdp_probe", 0)]
            )
            slow.call = svc_grpc.LocalizationServiceStub(slow.channel).Session(metadata=[("authorization", "Bearer token-a")])
            await slow.join()
            loop = asyncio.get_running_loop()
            t = pair.clients[0].latest_time()
            dropped = 0
            deadline = loop.time() + 20
            while dropped == 0:
                assert loop.time() < deadline, "the unread session never dropped a batch"
                t = max(t + 1 / 60, pair.clients[0].latest_time())
                await slow.send(vio("slowpoke", t, x=0.01 * t))
                await asyncio.sleep(1 / 60)
                dropped = server.teams["team-a"].counters["slowpoke"].estimates_dropped
            await pair.progress(batches=5)
            assert len(server.teams["team-a"].sessions["slowpoke"].outbox) <= 2 + 8
            await slow.channel.close()
            await pair.stop()

    run(main())


def test_unary_queries_respect_teams():
    async def main():
        async with serving() as (_server, port):
            pair = await HealthyPair(port).start()
            channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
            stub = svc_grpc.LocalizationServiceStub(channel)
            auth_a = [("authorization", "Bearer token-a")]
            auth_b = [("authorization", "Bearer token-b")]
            response = await stub.GetEstimates(svc_pb2.GetEstimatesRequest(team_id="team-a", display_id="alice"), metadata=auth_a, timeout=5)
            assert [e.target_id for e in response.batch.estimates] == ["bob"]
            for call, code in [
                (stub.GetEstimates(svc_pb2.GetEstimatesRequest(team_id="team-a", display_id="alice"), metadata=auth_b, timeout=5), grpc.StatusCode.PERMISSION_DENIED),
                (stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id="team-a"), metadata=auth_b, timeout=5), grpc.StatusCode.PERMISSION_DENIED),
                (stub.GetEstimates(svc_pb2.GetEstimatesRequest(team_id="team-a", display_id="nobody"), metadata=auth_a, timeout=5), grpc.StatusCode.NOT_FOUND),
                (stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id="team-a"), timeout=5), grpc.StatusCode.UNAUTHENTICATED),
            ]:
                with pytest.raises(grpc.aio.AioRpcError) as info:
                    await call
                assert info.value.code() == code
            stats = await stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id="team-a"), metadata=auth_a, timeout=5)
            nodes = {n.node_id: n for n in stats.nodes}
            assert nodes["alice"].connected and nodes["alice"].vio_received > 0 and nodes["alice"].estimates_sent > 0
            assert stats.filter_cpu_s > 0
            await channel.close()
            await pair.stop()

    run(main())


def test_health_reflection_and_graceful_shutdown():
    from grpc_health.v1 import health_pb2, health_pb2_grpc
    from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

    async def main():
        server, port = create_server("127.0.0.1:0", tokens=TOKENS)
        await server.start()
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
        health = health_pb2_grpc.HealthStub(channel)
        reply = await health.Check(health_pb2.HealthCheckRequest(service="locar.v1.LocalizationService"), timeout=5)
        assert reply.status == health_pb2.HealthCheckResponse.SERVING
        refl = reflection_pb2_grpc.ServerReflectionStub(channel)
        async for answer in refl.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")])):
            names = {s.name for s in answer.list_services_response.service}
            break
        assert {"locar.v1.LocalizationService", "grpc.health.v1.Health"} <= names
        phone = PhoneClient(f"127.0.0.1:{port}", "team-a", "alice", "token-a")
        await phone.join()
        loop = asyncio.get_running_loop()
        start = loop.time()
        await server.stop(0.5)
        # The open stream ends (no hang) within the grace period.
        code = await asyncio.wait_for(phone.status(), 5)
        assert code == grpc.StatusCode.UNAVAILABLE and "shutting down" in await phone.call.details()
        assert loop.time() - start < 5
        await phone.close()
        await channel.close()

    run(main())


def test_tls_with_bearer_token(tmp_path):
    key, cert = tmp_path / "server.key", tmp_path / "server.crt"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
         "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"],
        check=True, capture_output=True,
    )

    async def main():
        async with serving(tls_cert=str(cert), tls_key=str(key)) as (_server, port):
            credentials = grpc.ssl_channel_credentials(root_certificates=cert.read_bytes())
            phone = PhoneClient(f"localhost:{port}", "team-a", "alice", "token-a", credentials=credentials)
            reply = await phone.join()
            assert reply.joined.node_id == "alice" and reply.joined.estimate_rate_hz == 10.0
            await phone.close()
            # Plaintext to a TLS port fails.
            code, _ = await session_error(port, "token-a", [join()])
            assert code == grpc.StatusCode.UNAVAILABLE

    run(main())


def test_static_tags_announced_by_a_phone_become_targets():
    async def main():
        async with serving(outbox_batches=1000) as (_server, port):
            alice = PhoneClient(f"127.0.0.1:{port}", "team-a", "alice", "token-a")
            await alice.join()
            await alice.send(svc_pb2.SessionRequest(announcement=types_pb2.NodeAnnouncement(node_id="tag1", kind=types_pb2.NODE_KIND_STATIC)))
            tag = (3.0, 1.0, -1.0)
            for k in range(6 * 60):
                t = 100.0 + k / 60
                p = (2.0 * math.cos(0.8 * (t - 100)), 1.3, 2.0 * math.sin(0.8 * (t - 100)))
                await alice.send(svc_pb2.SessionRequest(vio=types_pb2.VioSample(
                    node_id="alice", time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
                    orientation=types_pb2.Quaternion(w=1.0))))
                if k % 6 == 0:
                    d = math.dist(p, tag)
                    await alice.send(svc_pb2.SessionRequest(range=types_pb2.RangeSample(
                        initiator_id="alice", responder_id="tag1", time_s=t, distance_m=d)))
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 20
            while not (alice.batches and alice.batches[-1].time_s >= 105.0):
                assert loop.time() < deadline
                await asyncio.sleep(0.02)
            assert [e.target_id for e in alice.batches[-1].estimates] == ["tag1"]
            await alice.close()

    run(main())


def test_caps_on_phones_per_team_and_idle_teams_are_dropped():
    async def main():
        async with serving(max_phones_per_team=2, team_idle_s=0.3) as (server, port):
            a = PhoneClient(f"127.0.0.1:{port}", "team-a", "alice", "token-a")
            b = PhoneClient(f"127.0.0.1:{port}", "team-a", "bob", "token-a")
            await a.join()
            await b.join()
            assert [p.node_id for p in b.joined.peers] == ["alice"]
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 15
            while not any(n.kind == types_pb2.NOTICE_KIND_PEER_JOINED and n.node_id == "bob" for n in a.notices):
                assert loop.time() < deadline, "alice was not told that bob joined"
                await asyncio.sleep(0.02)
            code, details = await session_error(port, "token-a", [join(node="carol")])
            assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "max_phones_per_team" in details
            assert not a.call.done() and not b.call.done()
            await b.close()
            deadline = loop.time() + 15
            while not any(n.kind == types_pb2.NOTICE_KIND_PEER_LEFT and n.node_id == "bob" for n in a.notices):
                assert loop.time() < deadline, "alice was not told that bob left"
                await asyncio.sleep(0.02)
            await a.close()
            deadline = loop.time() + 10
            while "team-a" in server.teams:
                assert loop.time() < deadline, "an idle team was never dropped"
                await asyncio.sleep(0.05)
            # The team comes back on the next join.
            c = PhoneClient(f"127.0.0.1:{port}", "team-a", "carol", "token-a")
            assert (await c.join()).joined.node_id == "carol"
            await c.close()

    run(main())


def test_a_second_server_on_a_port_in_use_is_refused_not_sharing_it(tmp_path):
    """grpc's default SO_REUSEPORT let a second server bind the first one's port, and the kernel then
    split new connections between them (found by a new-user walkthrough: two `locar serve` on one
    port, both 'listening'). Both servers, either first."""
    from gt_helpers import write_tag_map

    from locar.errors import ConfigError
    from locar_server.groundtruth import GroundTruthConfig, create_server as create_gt_server

    gt_config = GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"), tokens=TOKENS)

    async def main():
        first, port = create_server("127.0.0.1:0", tokens=TOKENS)
        await first.start()
        try:
            with pytest.raises(ConfigError, match="in use"):
                create_server(f"127.0.0.1:{port}", tokens=TOKENS)
            with pytest.raises(ConfigError, match="in use"):
                await create_gt_server(f"127.0.0.1:{port}", gt_config)
        finally:
            await first.stop(0.1)
        gt, gt_port = await create_gt_server("127.0.0.1:0", gt_config)
        try:
            with pytest.raises(ConfigError, match="in use"):
                create_server(f"127.0.0.1:{gt_port}", tokens=TOKENS)
        finally:
            await gt.stop(0.1)

    run(main())
