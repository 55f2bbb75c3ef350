"""Bounded load test of ``locar serve`` on loopback (a benchmark, not part of the test suite).

    python -m locar_server.loadtest [--teams 10] [--phones 5] [--duration 60] [--vio-hz 60] [--range-hz 10]
                                    [--instances 1] [--server-config extra.toml] [--json load.json]
                                    [--mqtt-link-s 10] [--skip-server]

Starts ``locar serve`` as child processes on 127.0.0.1 (port 0; ``--instances N`` puts team i on instance
i mod N, the team affinity of a load balancer), connects ``teams x phones`` simulated phones, each
streaming its VIO at ``vio_hz`` and its board's ranges at ``range_hz`` (round robin over its teammates,
like the firmware's scheduler) in real time for ``duration`` seconds, and reads every estimate batch.
Then it stops the servers with SIGTERM and reports:

- throughput: samples sent and accepted per second, estimate batches received per second, drops;
- end-to-end estimate latency: a batch for tick t_k can be computed once every phone of the team has sent
  its samples up to t_k; latency = arrival time of the batch - t_k, both on the phones' session clock
  (wall-clock monotonic seconds since start, the same machine), percentiles over all batches;
- server CPU: user+system CPU seconds of the server process (``os.wait4`` rusage) per wall second;
- the MQTT peer exchange: bytes per second on one neighbour link (one device's 10 Hz VIO + its ranges, as
  a neighbour's subscription receives them), measured on a private mosquitto with two PeerExchanges.

Everything is bounded: the run stops by itself after ``duration`` plus fixed setup/teardown timeouts.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SETUP_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 20.0


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions stored (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


@dataclass
class Walker:
    """A phone walking a circle; positions in its own VIO frame (random origin and yaw)."""

    centre: np.ndarray
    radius: float
    speed: float
    phase: float
    frame_yaw: float
    frame_origin: np.ndarray

    def world(self, t: float) -> np.ndarray:
        a = self.phase + self.speed * t / self.radius
        return np.array([self.centre[0] + self.radius * math.cos(a), 1.3, self.centre[1] + self.radius * math.sin(a)])

    def vio(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """(position m, orientation (qx, qy, qz, qw)) in the walker's VIO frame: heading along the
        circle plus a few degrees of hand-held pitch/roll jitter, so all four quaternion components
        are non-zero as on a real phone (message sizes depend on it)."""
        w = self.world(t) - self.frame_origin
        c, s = math.cos(self.frame_yaw), math.sin(self.frame_yaw)
        heading = self.phase + self.speed * t / self.radius - self.frame_yaw
        pitch, roll = 0.08 * math.sin(1.7 * t + self.phase), 0.05 * math.sin(2.3 * t)
        q = _qmul(_qmul((0.0, math.sin(heading / 2), 0.0, math.cos(heading / 2)),
                        (math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2))),
                  (0.0, 0.0, math.sin(roll / 2), math.cos(roll / 2)))
        qx, qy, qz, qw = q
        return (c * w[0] - s * w[2], w[1], s * w[0] + c * w[2]), (qx, qy, qz, qw)


def make_walkers(n: int, rng: np.random.Generator) -> list[Walker]:
    return [
        Walker(rng.uniform(-8, 8, 2), float(rng.uniform(1.0, 4.0)), float(rng.uniform(0.8, 1.4) * rng.choice([-1, 1])),
               float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(-math.pi, math.pi)), rng.uniform(-3, 3, 3))
        for _ in range(n)
    ]


@dataclass
class PhoneResult:
    latencies_s: list[float] = field(default_factory=list)
    batches: int = 0
    estimates: int = 0
    sent_vio: int = 0
    sent_ranges: int = 0
    skipped_vio: int = 0
    skipped_ranges: int = 0
    status: str = ""


async def _run_phones(ports: list[int], teams: int, phones: int, duration_s: float, vio_hz: float, range_hz: float,
                      seed: int) -> tuple[dict[str, PhoneResult], float, list[Any]]:
    import grpc

    from locar.v1 import localization_service_pb2 as svc_pb2
    from locar.v1 import localization_service_pb2_grpc as svc_grpc
    from locar.v1 import types_pb2

    rng = np.random.default_rng(seed)
    loop = asyncio.get_running_loop()
    results: dict[str, PhoneResult] = {}
    channels, calls, readers = [], {}, []
    # One HTTP/2 connection per phone, as real phones have.
    for team in range(teams):
        for p in range(phones):
            node = f"t{team}p{p}"
            channel = grpc.aio.insecure_channel(f"127.0.0.1:{ports[team % len(ports)]}")
            channels.append(channel)
            call = svc_grpc.LocalizationServiceStub(channel).Session(metadata=[("authorization", f"Bearer token-{team}")])
            await call.write(svc_pb2.SessionRequest(join=svc_pb2.SessionJoin(team_id=f"team-{team}", node_id=node)))
            joined = await call.read()
            if not joined.HasField("joined"):
                raise RuntimeError(f"{node} did not join: {joined}")
            calls[node] = call
            results[node] = PhoneResult()
    clock_start = loop.time()

    def session_time() -> float:
        return loop.time() - clock_start

    async def read(node: str) -> None:
        result = results[node]
        call = calls[node]
        try:
            while True:
                response = await call.read()
                if response is grpc.aio.EOF:
                    break
                if response.HasField("estimates"):
                    batch = response.estimates
                    result.batches += 1
                    result.estimates += len(batch.estimates)
                    result.latencies_s.append(session_time() - batch.time_s)
        except (grpc.aio.AioRpcError, asyncio.CancelledError) as err:
            result.status = type(err).__name__
        result.status = result.status or str(await call.code())

    for node in calls:
        readers.append(loop.create_task(read(node)))

    busy: set[str] = set()
    in_flight: set[asyncio.Task] = set()

    async def write_in_order(node: str, requests: list) -> None:
        # One write at a time per call (gRPC allows a single outstanding write per stream).
        try:
            for request in requests:
                await calls[node].write(request)
        finally:
            busy.discard(node)
            in_flight.discard(asyncio.current_task())

    async def team_sender(team: int) -> None:
        nodes = [f"t{team}p{p}" for p in range(phones)]
        walkers = make_walkers(phones, np.random.default_rng(rng.integers(2**32)))
        noise = np.random.default_rng(rng.integers(2**32))
        per_range = max(1, round(vio_hz / range_hz))
        k = 0
        while True:
            t = k / vio_hz
            if t >= duration_s:
                return
            wait = t - session_time()
            if wait > 0:
                await asyncio.sleep(wait)
            for i, node in enumerate(nodes):
                result = results[node]
                ranging = phones > 1 and (k + i * per_range // phones) % per_range == 0
                if node in busy:
                    # Like a real-time app: while the previous write still waits on flow control, this
                    # frame is skipped (a phone sends the latest pose, it does not queue old ones).
                    result.skipped_vio += 1
                    result.skipped_ranges += int(ranging)
                    continue
                position, orientation = walkers[i].vio(t)
                sample = types_pb2.VioSample(
                    node_id=node, time_s=t, position_m=types_pb2.Vec3(x=position[0], y=position[1], z=position[2]),
                    orientation=types_pb2.Quaternion(x=orientation[0], y=orientation[1], z=orientation[2], w=orientation[3]),
                    tracking_state=types_pb2.TRACKING_STATE_NORMAL,
                )
                requests = [svc_pb2.SessionRequest(vio=sample)]
                result.sent_vio += 1
                # Stagger the phones' range slots inside each 1/range_hz period.
                if ranging:
                    j = (i + 1 + (k // per_range) % (phones - 1)) % phones
                    d = float(np.linalg.norm(walkers[i].world(t) - walkers[j].world(t)) + noise.normal(0, 0.1))
                    rs = types_pb2.RangeSample(initiator_id=node, responder_id=nodes[j], time_s=t, distance_m=max(d, 0.0))
                    requests.append(svc_pb2.SessionRequest(range=rs))
                    result.sent_ranges += 1
                busy.add(node)
                in_flight.add(loop.create_task(write_in_order(node, requests)))
            k += 1

    senders = [loop.create_task(team_sender(team)) for team in range(teams)]
    await asyncio.wait_for(asyncio.gather(*senders), duration_s + SETUP_TIMEOUT_S)
    if in_flight:
        await asyncio.wait(list(in_flight), timeout=DRAIN_TIMEOUT_S)
    send_wall = session_time()
    # Let the last ticks arrive, then read the server's own counters before closing.
    await asyncio.sleep(1.0)
    stats = []
    for team in range(teams):
        stub = svc_grpc.LocalizationServiceStub(channels[team * phones])  # a channel to the team's instance
        stats.append(await stub.GetSessionStats(svc_pb2.GetSessionStatsRequest(team_id=f"team-{team}"),
                                                metadata=[("authorization", f"Bearer token-{team}")], timeout=10))
    for call in calls.values():
        await call.done_writing()
    # The server drains what it still holds; a reader still open after the drain timeout is cancelled
    # and reported as such (the run stays bounded even when the server fell behind).
    done, pending = await asyncio.wait(readers, timeout=DRAIN_TIMEOUT_S)
    for task in pending:
        task.cancel()
    for node, result in results.items():
        if not result.status:
            result.status = "drain-timeout"
    for channel in channels:
        await channel.close()
    return results, send_wall, stats


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    arr = np.asarray(values)
    return {f"p{q}": round(float(np.percentile(arr, q)) * 1000.0, 1) for q in (50, 90, 99)} | {"max": round(float(arr.max()) * 1000.0, 1)}


def run_server_load(*, teams: int, phones: int, duration_s: float, vio_hz: float, range_hz: float, seed: int = 0,
                    workers: int = 2, instances: int = 1, extra_args: list[str] | None = None) -> dict[str, Any]:
    """Run ``instances`` ``locar serve`` child processes under the load described in the module docstring.

    With several instances, team i goes to instance i mod N: the team affinity a load balancer would give
    (docs/servers.md, "Scaling out"). Server CPU is the sum over the instances.
    """
    import resource

    with tempfile.TemporaryDirectory(prefix="locar-load-") as tmp:
        tokens = [arg for team in range(teams) for arg in ("--token", f"team-{team}=token-{team}")]
        servers, port_files = [], []
        for i in range(instances):
            port_file = Path(tmp) / f"port{i}"
            cmd = [sys.executable, "-m", "locar", "serve", "--address", "127.0.0.1:0", "--port-file", str(port_file),
                   "--workers", str(workers), "--seed", str(seed), *tokens, *(extra_args or [])]
            if os.environ.get("LOCAR_LOADTEST_PROFILE"):
                # Profile the (first) server process; cProfile output file given by the variable.
                cmd[1:3] = ["-m", "cProfile", "-o", f"{os.environ['LOCAR_LOADTEST_PROFILE']}.{i}", "-m", "locar"]
            servers.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
            port_files.append(port_file)
        usages = []
        try:
            deadline = time.monotonic() + SETUP_TIMEOUT_S
            ports = []
            for server, port_file in zip(servers, port_files):
                while not (port_file.exists() and port_file.read_text().strip()):
                    if server.poll() is not None:
                        raise RuntimeError(f"locar serve exited: {server.stderr.read().decode()[-2000:]}")
                    if time.monotonic() > deadline:
                        raise RuntimeError("locar serve did not start")
                    time.sleep(0.05)
                ports.append(int(port_file.read_text()))
            wall_start = time.monotonic()
            client_cpu_start = resource.getrusage(resource.RUSAGE_SELF)
            results, send_wall, stats = asyncio.run(
                _run_phones(ports, teams, phones, duration_s, vio_hz, range_hz, seed)
            )
            wall = time.monotonic() - wall_start
            client_usage = resource.getrusage(resource.RUSAGE_SELF)
            client_cpu = (client_usage.ru_utime - client_cpu_start.ru_utime) + (client_usage.ru_stime - client_cpu_start.ru_stime)
        finally:
            for server in servers:
                if server.poll() is None:
                    server.send_signal(signal.SIGTERM)
            for server in servers:
                try:
                    usages.append(os.wait4(server.pid, 0)[2])
                    server.returncode = 0
                except ChildProcessError:
                    pass
    latencies = [x for r in results.values() for x in r.latencies_s]
    sent_vio = sum(r.sent_vio for r in results.values())
    sent_ranges = sum(r.sent_ranges for r in results.values())
    accepted = sum(n.vio_received + n.ranges_received for s in stats for n in s.nodes)
    dropped = sum(n.dropped for s in stats for n in s.nodes)
    batches = sum(r.batches for r in results.values())
    filter_cpu = sum(s.filter_cpu_s for s in stats)
    server_cpu = sum(u.ru_utime + u.ru_stime for u in usages) if len(usages) == instances else float("nan")
    return {
        "teams": teams, "phones_per_team": phones, "phones": teams * phones, "duration_s": duration_s,
        "instances": instances,
        "server_args": extra_args or [],
        "vio_hz": vio_hz, "range_hz": range_hz, "cpu_count": os.cpu_count(),
        "send_wall_s": round(send_wall, 2),
        "samples_sent_per_s": round((sent_vio + sent_ranges) / duration_s, 1),
        "vio_sent": sent_vio, "ranges_sent": sent_ranges,
        "vio_skipped_by_phones": sum(r.skipped_vio for r in results.values()),
        "ranges_skipped_by_phones": sum(r.skipped_ranges for r in results.values()),
        "samples_accepted_per_s": round(accepted / duration_s, 1), "samples_dropped": dropped,
        "estimate_batches_per_s": round(batches / duration_s, 1),
        "estimates_per_s": round(sum(r.estimates for r in results.values()) / duration_s, 1),
        "latency_ms": _percentiles(latencies),
        "server_cpu_s": round(server_cpu, 2),
        "server_cpu_percent_of_one_core": round(100.0 * server_cpu / wall, 1),
        "filter_cpu_s": round(filter_cpu, 2),
        # Per phone and second of streaming: the figure to set beside `locar bench`'s cpu_percent.
        "filter_cpu_percent_per_phone": round(100.0 * filter_cpu / (teams * phones * duration_s), 2),
        "server_estimate_batches_sent_per_s": round(sum(n.estimates_sent for s in stats for n in s.nodes) / duration_s, 1),
        "load_generator_cpu_percent_of_one_core": round(100.0 * client_cpu / wall, 1),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
        "wall_s": round(wall, 2),
        "sessions_ended": sorted({r.status for r in results.values()}),
    }


def measure_mqtt_link(duration_s: float = 10.0, *, vio_hz: float = 60.0, range_hz: float = 10.0, seed: int = 0) -> dict[str, Any]:
    """Bytes per second on one neighbour link of the MQTT peer exchange (alice -> bob) at 10 Hz VIO.

    Two PeerExchanges on a private mosquitto, streaming in real time; a third client subscribed to
    alice's topics counts what a neighbour receives from her: payload bytes and MQTT PUBLISH bytes
    (payload + topic + 2-byte topic length + fixed header; TCP/IP headers not included).
    """
    from locar.localizer import RelativeLocalizer
    from locar.transport.mosquitto import MosquittoBroker
    from locar.transport.mqtt import MqttTransport
    from locar.transport.peer import PeerExchange
    from locar.transport.topics import subscription

    received: list[tuple[str, int]] = []
    with MosquittoBroker() as broker:
        exchanges = [PeerExchange.connect(broker.url, "team-a", n, RelativeLocalizer(n, seed=i)) for i, n in enumerate(("alice", "bob"))]
        counter = MqttTransport(broker.url, on_message=lambda m: received.append((m.kind, m.payload_bytes))).connect()
        for kind in ("vio", "range"):
            counter.subscribe(subscription("team-a", kind, node="alice"))
        time.sleep(0.3)
        walkers = make_walkers(2, np.random.default_rng(seed))
        noise = np.random.default_rng(seed + 1)
        start = time.monotonic()
        per_range = max(1, round(vio_hz / range_hz))
        for k in range(int(duration_s * vio_hz)):
            t = k / vio_hz
            while time.monotonic() - start < t:
                time.sleep(0.0005)
            for i, exchange in enumerate(exchanges):
                position, orientation = walkers[i].vio(t)
                exchange.add_own_vio(t, position, orientation)
                if k % per_range == (i * per_range) // 2:
                    d = float(np.linalg.norm(walkers[0].world(t) - walkers[1].world(t)) + noise.normal(0, 0.1))
                    exchange.add_own_range(("bob", "alice")[i], t, max(d, 0.0))
        time.sleep(0.3)
        counter.close()
        estimates = exchanges[1].estimates()
        for exchange in exchanges:
            exchange.close()
    topic_len = {"vio": len("locar/v1/team-a/alice/vio"), "range": len("locar/v1/team-a/alice/range")}
    payload = sum(size for _, size in received)
    # PUBLISH, QoS 0: 1 byte type/flags + remaining-length varint (1 byte below 128) + 2 + topic + payload.
    wire = sum(size + topic_len[kind] + 2 + 1 + (1 if size + topic_len[kind] + 2 < 128 else 2) for kind, size in received)
    return {
        "duration_s": duration_s, "messages": len(received),
        "vio_messages": sum(1 for k, _ in received if k == "vio"),
        "range_messages": sum(1 for k, _ in received if k == "range"),
        "payload_bytes_per_s": round(payload / duration_s, 1),
        "mqtt_bytes_per_s": round(wire / duration_s, 1),
        "mqtt_kbit_per_s": round(wire * 8 / duration_s / 1000.0, 2),
        "bob_estimates_alice": "alice" in estimates,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m locar_server.loadtest", description=__doc__.split("\n\n")[0])
    parser.add_argument("--teams", type=int, default=10)
    parser.add_argument("--phones", type=int, default=5, help="phones per team")
    parser.add_argument("--duration", type=float, default=60.0, help="streaming time, s")
    parser.add_argument("--vio-hz", type=float, default=60.0)
    parser.add_argument("--range-hz", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2, help="server filter threads")
    parser.add_argument("--instances", type=int, default=1, help="locar serve processes (team i -> instance i mod N)")
    parser.add_argument("--filter-processes", type=int, default=0, help="filter worker processes per instance (locar serve --processes)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mqtt-link-s", type=float, default=10.0, help="duration of the MQTT link measurement (0 = skip)")
    parser.add_argument("--skip-server", action="store_true", help="only the MQTT link measurement")
    parser.add_argument("--server-config", help="extra locar serve config file (e.g. [filter] overrides)")
    parser.add_argument("--filter", action="append", default=[], metavar="KEY=VALUE",
                        help="FilterConfig override for the servers (repeatable), e.g. display_particles=4")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    report: dict[str, Any] = {"command": "python -m locar_server.loadtest " + " ".join(argv if argv is not None else sys.argv[1:])}
    if args.filter and args.server_config:
        parser.error("--filter and --server-config cannot be combined")
    if args.filter:
        lines = ["[filter]"]
        for pair in args.filter:
            key, sep, value = pair.partition("=")
            if not sep:
                parser.error(f"--filter expects KEY=VALUE, got {pair!r}")
            lines.append(f"{key.strip()} = {value.strip()}")
        handle = tempfile.NamedTemporaryFile("w", suffix=".toml", prefix="locar-load-filter-", delete=False)
        handle.write("\n".join(lines) + "\n")
        handle.close()
        args.server_config = handle.name
    extra = ["--config", args.server_config] if args.server_config else []
    if args.filter_processes:
        extra += ["--processes", str(args.filter_processes)]
    if not args.skip_server:
        report["server"] = run_server_load(teams=args.teams, phones=args.phones, duration_s=args.duration,
                                           vio_hz=args.vio_hz, range_hz=args.range_hz, seed=args.seed, workers=args.workers,
                                           instances=args.instances, extra_args=extra)
    if args.filter:
        os.unlink(args.server_config)
    if args.mqtt_link_s > 0:
        report["mqtt_link"] = measure_mqtt_link(args.mqtt_link_s, seed=args.seed)
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
