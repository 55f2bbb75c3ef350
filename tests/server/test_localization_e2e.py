"""End to end: phones stream to a real ``locar serve`` over gRPC; what they receive equals offline
RelativeLocalizers run on the same events (same seed, same order, same estimate grid), their estimates
fused across the team the way the server does (``fuse_team_ticks``), bit for bit."""

from __future__ import annotations

import asyncio
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from phones import PhoneClient, team_streams  # noqa: E402

from locar.core.config import FilterConfig  # noqa: E402
from locar.localizer import RelativeLocalizer  # noqa: E402
from locar_server.localization import create_server  # noqa: E402
from locar.core.team_fusion import TeamViews  # noqa: E402
from locar_server.localization_team import TickOutput, fuse_team_ticks, phone_seed  # noqa: E402

TEAM, TOKEN = "team-a", "token-a"
NODES = ["alice", "bob", "carol"]
RATE_HZ = 10.0
PEER_VIO_HZ = 10.0


def offline_ticks(display: str, stream, *, seed_base: int, rate_hz: float,
                  config: FilterConfig | None = None, outputs: list | None = None) -> dict[float, dict]:
    """The reference: one RelativeLocalizer fed the team's events sorted by (time, source, send order),
    flushed on the grid k / rate_hz; returns tick time -> {target: PeerEstimate} (its own estimates).
    ``outputs``: also gets each tick as a TickOutput with the display's frame, for team fusion."""
    sequence: dict[str, int] = {}
    keyed = []
    for node, request in stream:
        sequence[node] = sequence.get(node, 0) + 1
        sample = request.vio if request.HasField("vio") else request.range
        keyed.append((sample.time_s, node, sequence[node], request))
    keyed.sort(key=lambda item: item[:3])
    loc = RelativeLocalizer(display, config=config or FilterConfig(), seed=phone_seed(seed_base, TEAM, display))
    ticks: dict[float, dict] = {}
    k = None
    last_peer_vio: dict[str, float] = {}
    for t, node, _seq, request in keyed:
        # Teammates' ranges reach the filter too when it uses them (FilterConfig.peer_ranges, on by default).
        if (request.HasField("range") and not loc.config.peer_ranges
                and display not in (request.range.initiator_id, request.range.responder_id)):
            continue
        if request.HasField("vio") and node != display:
            # Teammates' VIO reaches the filter at peer_vio_rate_hz (10 Hz by default).
            if t - last_peer_vio.get(node, -math.inf) < 1.0 / PEER_VIO_HZ - 1e-9:
                continue
            last_peer_vio[node] = t
        if k is None:
            k = math.ceil(t * rate_hz)
        while k / rate_hz < t:
            loc.flush(until_t=k / rate_hz)
            ticks[k / rate_hz] = loc.own_estimates()
            if outputs is not None:
                outputs.append(TickOutput(display, k / rate_hz, ticks[k / rate_hz], own=ticks[k / rate_hz],
                                          frame=loc.display_frame()))
            k += 1
        if request.HasField("vio"):
            v = request.vio
            loc.add_vio(v.node_id, v.time_s, (v.position_m.x, v.position_m.y, v.position_m.z),
                        (v.orientation.x, v.orientation.y, v.orientation.z, v.orientation.w))
        else:
            r = request.range
            try:
                loc.add_range_between(r.initiator_id, r.responder_id, r.time_s, r.distance_m, reported_by=node)
            except Exception:  # noqa: BLE001 - the server drops the same refused ranges (peer not seen yet)
                pass
    return ticks


async def stream_team(port: int, stream, *, until_tick: float, nodes=NODES, join_extra=None,
                      joined=None) -> dict[str, list]:
    clients = {n: PhoneClient(f"127.0.0.1:{port}", TEAM, n, TOKEN, rate_hz=RATE_HZ) for n in nodes}
    for client in clients.values():
        await client.join(**(join_extra or {}))
        if joined is not None:
            joined[client.node] = client.joined
    # Interleave the phones' sends in real concurrency: each phone is its own task.
    async def send_all(node):
        for i, (who, request) in enumerate(r for r in stream if r[0] == node):
            await clients[node].send(request)
            if i % 50 == 0:
                await asyncio.sleep(0)
    await asyncio.gather(*(send_all(n) for n in nodes))
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 60
    while min(c.latest_time() for c in clients.values()) < until_tick and loop.time() < deadline:
        await asyncio.sleep(0.02)
    behind = {n: c.latest_time() for n, c in clients.items() if c.latest_time() < until_tick}
    if behind:
        # The comparison below still runs on what arrives once the phones close their streams, but a
        # server that kept the last ticks back for a minute must not pass unnoticed. (The minute-long
        # stalls this test once showed were server.stop() waiting for the team to idle out, fixed in
        # commit 7d9abe9; this wait had not been measured then.)
        warnings.warn(f"the server sent no tick at {until_tick} s within 60 s; newest per phone: {behind}")
    for client in clients.values():
        await client.close()
    return {n: c.batches for n, c in clients.items()}


def run_and_compare(stream, nodes, *, last_tick: float, seed: int = 7, broker_url: str | None = None,
                    join_extra=None, reference_config: FilterConfig | None = None, joined=None,
                    **server_options) -> int:
    """Stream to a real server, compare every received batch with the offline reference; returns the
    number of estimates compared. With ``broker_url`` the server also bridges to MQTT (its own echoes
    must not disturb anything). ``join_extra``: more SessionJoin fields; ``reference_config``: the
    offline filters' configuration (default FilterConfig()); ``joined``: filled with each phone's
    SessionJoined."""

    async def main():
        # The phones stream far faster than real time here, so the filters lag on purpose: no shedding.
        server, port = create_server("127.0.0.1:0", tokens={TEAM: (TOKEN,)}, outbox_batches=10_000, seed=seed,
                                     max_lag_s=0.0, broker_url=broker_url, **server_options)
        await server.start()
        try:
            return await stream_team(port, stream, until_tick=last_tick, nodes=nodes, join_extra=join_extra,
                                     joined=joined)
        finally:
            await server.stop(0.5)

    received = asyncio.run(main())
    compared = 0
    config = reference_config or FilterConfig()
    outputs: list[TickOutput] = []
    for display in nodes:
        offline_ticks(display, stream, seed_base=seed, rate_hz=RATE_HZ, config=config, outputs=outputs)
    fused = fuse_team_ticks(outputs, TeamViews(), set(), {display: config for display in nodes})
    assert any(e.sources > 1 for tick in fused for e in tick.estimates.values())  # the team's estimates went in
    for display in nodes:
        reference = {tick.t: tick.estimates for tick in fused if tick.display == display}
        batches = received[display]
        assert batches, display
        times = [b.time_s for b in batches]
        assert times == sorted(times) and len(set(times)) == len(times)
        # Every tick from the first to the end arrives, none skipped (outbox large enough here).
        assert np.allclose(np.diff(times), 1.0 / RATE_HZ)
        assert times[-1] >= last_tick
        for batch in batches:
            expected = reference[batch.time_s]
            assert sorted(e.target_id for e in batch.estimates) == sorted(expected)
            for est in batch.estimates:
                ref = expected[est.target_id]
                assert (est.position_m.x, est.position_m.y, est.position_m.z) == tuple(float(v) for v in ref.position)
                assert est.yaw_spread_rad == float(ref.yaw_spread)
                assert est.converged == ref.converged
                assert list(est.position_covariance_m2) == [float(v) for v in ref.covariance.reshape(-1)]
                assert est.yaw_offset_rad == pytest.approx(float(ref.yaw_offset), abs=1e-15) and est.sources == ref.sources
                if ref.position_camera is not None:
                    cam = est.position_in_camera_m
                    assert (cam.x, cam.y, cam.z) == tuple(float(v) for v in ref.position_camera)
                compared += 1
    return compared


@pytest.mark.slow
def test_server_estimates_equal_an_offline_localizer_bit_for_bit(mosquitto_broker):
    duration = 6.0
    stream = team_streams(NODES, duration, seed=3)
    last_tick = math.floor((100.0 + duration - 0.1) * RATE_HZ) / RATE_HZ - 0.2
    assert run_and_compare(stream, NODES, last_tick=last_tick, broker_url=mosquitto_broker.url) > 3 * 2 * 40


def simulated_stream(users: int, duration_s: float, seed: int):
    """Phones of a simulated building walk (locar.sim): each phone sends its VIO and the ranges its
    board initiated to other phones (beacon ranges belong to the oracle baseline, not to phones)."""
    import dataclasses

    from locar.sim import load_scenario, simulate
    from locar.v1 import localization_service_pb2 as svc_pb2
    from locar.v1 import types_pb2

    scenario = load_scenario(Path(__file__).parents[2] / "scenarios" / "nlos-mixed.toml")
    scenario = dataclasses.replace(scenario, users=dataclasses.replace(scenario.users, count=users),
                                   beacons=dataclasses.replace(scenario.beacons, count=0))
    recording = simulate(scenario, seed=seed, duration_s=duration_s)
    phones = recording.ids_of_kind("mobile")
    items = []
    vio = recording.vio
    for i in range(len(vio)):
        p, q = vio.position[i], vio.orientation[i]
        sample = types_pb2.VioSample(node_id=str(vio.node[i]), time_s=float(vio.t[i]),
                                     position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
                                     orientation=types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                                     tracking_state=types_pb2.TRACKING_STATE_NORMAL)
        items.append((sample.time_s, 0, sample.node_id, svc_pb2.SessionRequest(vio=sample)))
    r = recording.ranges
    for i in range(len(r)):
        initiator, responder = str(r.initiator[i]), str(r.responder[i])
        if initiator in phones and responder in phones:
            sample = types_pb2.RangeSample(initiator_id=initiator, responder_id=responder, time_s=float(r.t[i]),
                                           distance_m=float(r.range_m[i]))
            items.append((sample.time_s, 1, initiator, svc_pb2.SessionRequest(range=sample)))
    items.sort(key=lambda item: item[:3])
    return phones, [(node, request) for _, _, node, request in items], recording


@pytest.mark.slow
def test_simulated_phones_match_offline_localizers():
    phones, stream, recording = simulated_stream(3, 12.0, seed=4)
    assert len(phones) == 3 and any(req.HasField("range") for _, req in stream)
    end = max(req.vio.time_s for _, req in stream if req.HasField("vio"))
    last_tick = math.floor((end - 0.1) * RATE_HZ) / RATE_HZ - 0.2
    assert run_and_compare(stream, phones, last_tick=last_tick) > 3 * 2 * 50


@pytest.mark.slow
def test_filters_in_worker_processes_give_the_same_estimates():
    duration = 4.0
    stream = team_streams(NODES, duration, seed=9)
    last_tick = math.floor((100.0 + duration - 0.1) * RATE_HZ) / RATE_HZ - 0.2
    assert run_and_compare(stream, NODES, last_tick=last_tick, filter_processes=1) > 3 * 2 * 20


@pytest.mark.slow
@pytest.mark.parametrize("filter_processes", [0, 1])
def test_a_servers_filter_table_can_ask_for_ensembles(filter_processes):
    # [filter] ensemble_members = 2: every phone gets two filters, mixed, in this process or a filter
    # process alike; the offline reference with the same FilterConfig matches bit for bit.
    duration = 4.0
    stream = team_streams(NODES, duration, seed=9)
    last_tick = math.floor((100.0 + duration - 0.1) * RATE_HZ) / RATE_HZ - 0.2
    settings = {"ensemble_members": 2, "display_particles": 8}
    assert run_and_compare(stream, NODES, last_tick=last_tick, filter=settings,
                           reference_config=FilterConfig(**settings), filter_processes=filter_processes) > 3 * 2 * 20


@pytest.mark.slow
@pytest.mark.parametrize("filter_processes", [0, 1])
def test_a_join_that_says_its_site_has_one_floor_gets_a_one_floor_filter(filter_processes):
    # The simulated office has one floor; phones that say so get filters told the same (in this process
    # and in a filter process alike). The 3-floor default gives other estimates, so a server that ignored
    # the site would fail the bit-for-bit comparison.
    from locar.v1 import localization_service_pb2 as svc_pb2

    phones, stream, _recording = simulated_stream(3, 12.0, seed=4)
    end = max(req.vio.time_s for _, req in stream if req.HasField("vio"))
    last_tick = math.floor((end - 0.1) * RATE_HZ) / RATE_HZ - 0.2
    one_floor = FilterConfig(floor_levels=0)
    joined = {}
    compared = run_and_compare(stream, phones, last_tick=last_tick, join_extra={"site": svc_pb2.Site(floors=1)},
                               reference_config=one_floor, joined=joined, filter_processes=filter_processes)
    assert compared > 3 * 2 * 50
    assert all(j.site.floors == 1 and j.site.floor_height_m == 4.0 for j in joined.values()), joined
    display = phones[0]
    three_floors = offline_ticks(display, stream, seed_base=7, rate_hz=RATE_HZ)
    one = offline_ticks(display, stream, seed_base=7, rate_hz=RATE_HZ, config=one_floor)
    differs = [t for t in one if any(not np.array_equal(one[t][k].position, three_floors[t][k].position)
                                     for k in one[t] if k in three_floors.get(t, {}))]
    assert differs, "the site must change the filter"


def test_a_join_without_a_site_is_told_the_servers_default():
    from locar.v1 import localization_service_pb2 as svc_pb2

    async def main():
        server, port = create_server("127.0.0.1:0", tokens={TEAM: (TOKEN,)}, seed=1)
        await server.start()
        try:
            plain = PhoneClient(f"127.0.0.1:{port}", TEAM, "alice", TOKEN)
            await plain.join()
            tall = PhoneClient(f"127.0.0.1:{port}", TEAM, "bob", TOKEN)
            await tall.join(site=svc_pb2.Site(floors=12, floor_height_m=3.2))
            sites = plain.joined.site, tall.joined.site
            await plain.close()
            await tall.close()
            return sites
        finally:
            await server.stop(0.5)

    plain, tall = asyncio.run(main())
    default = FilterConfig()
    assert (plain.floors, plain.floor_height_m) == (default.floor_levels + 1, default.floor_height_m)
    assert (tall.floors, tall.floor_height_m) == (12, 3.2)
