"""Compute cost of one display's filter at the reference rates (design.md 7 and 9).

A session of ``users`` nodes walking on one floor: every node's VIO at 60 Hz, ranges on the firmware's
schedule (every node polls one neighbour per 100 ms, round robin), of which the display hears those it
initiates and those others initiate to it. The stream is generated first (not timed); then one
``RelativeLocalizer`` consumes it through its public API (validation, reorder buffer, filter) while the
display reads every estimate at 10 Hz, and ``time.process_time`` of exactly that loop is the filter's CPU.
Numba kernels are compiled (and cached) by a short warm-up run before timing.

Rows (stable keys): users, cpu_percent (filter CPU s / session s x 100), memory_mb (bytes of the filter's
arrays, MiB), realtime_factor (session s / filter CPU s), particle_updates_per_s (particle weight updates
per filter CPU second), plus ranges_per_s, vio_per_s, tracemalloc_peak_mb (Python heap peak of a 10 s run).
"""

from __future__ import annotations

import logging
import math
import time
import tracemalloc
from dataclasses import asdict, dataclass

import numpy as np

from locar.core.config import FilterConfig
from locar.core.estimate import PeerEstimate

log = logging.getLogger(__name__)

VIO_HZ = 60.0
POLL_PERIOD_S = 0.1
ESTIMATE_HZ = 10.0


@dataclass(frozen=True)
class BenchRow:
    users: int
    cpu_percent: float
    memory_mb: float
    realtime_factor: float
    particle_updates_per_s: float
    ranges_per_s: float
    vio_per_s: float
    tracemalloc_peak_mb: float
    session_s: float
    cpu_s: float
    method: str

    def to_dict(self) -> dict:
        return asdict(self)


def _quat_yaw(yaw: np.ndarray) -> np.ndarray:
    q = np.zeros((yaw.size, 4))
    q[:, 1] = np.sin(yaw / 2.0)
    q[:, 3] = np.cos(yaw / 2.0)
    return q


def synthetic_stream(users: int, duration_s: float, seed: int = 0) -> list[tuple]:
    """Events for display ``u0``, sorted by arrival: ("vio", t, node, position, quaternion), ("range", t,
    peer, d) for the ranges it takes part in and ("between", arrival, initiator, d, responder, t) for its
    teammates' ranges (shared 100 ms later).

    Walkers: smooth random headings at 1.2 m/s inside a 30 x 30 m floor (reflecting at the walls); each
    VIO frame has its own random yaw and origin. Ranges: N(0, 0.1) noise plus a positive NLOS excess on
    a third of them. Team fusion: ("estimates", arrival, teammate, [PeerEstimate]) once a second per
    teammate, 100 ms late: its filter's estimates of every other node (the truth plus 0.5 m of noise per
    axis), which the display fuses into every estimate it reads.
    """
    rng = np.random.default_rng(seed)
    n = int(duration_s * VIO_HZ)
    t = np.arange(n) / VIO_HZ
    nodes = [f"u{i}" for i in range(users)]
    world = np.empty((users, n, 3))
    frames: list[tuple[float, np.ndarray]] = []  # per node: (frame yaw, world origin) of its VIO frame
    events: list[tuple] = []
    for k, node in enumerate(nodes):
        heading = rng.uniform(-math.pi, math.pi) + np.cumsum(rng.normal(0.0, 0.05, n))
        pos = np.empty((n, 3))
        p = np.array([rng.uniform(2, 28), 1.3, rng.uniform(2, 28)])
        for i in range(n):
            step = 1.2 / VIO_HZ * np.array([math.sin(heading[i]), 0.0, -math.cos(heading[i])])
            p = p + step
            for axis in (0, 2):
                if not 1.0 <= p[axis] <= 29.0:
                    p[axis] = min(max(p[axis], 1.0), 29.0)
                    heading[i:] += math.pi / 2
            pos[i] = p
        world[k] = pos
        frame_yaw = rng.uniform(-math.pi, math.pi)
        frames.append((frame_yaw, pos[0].copy()))
        c, s = math.cos(-frame_yaw), math.sin(-frame_yaw)
        rel = pos - pos[0]
        vio = np.stack([rel[:, 0] * c + rel[:, 2] * s, rel[:, 1], rel[:, 2] * c - rel[:, 0] * s], axis=1)
        quats = _quat_yaw(-heading - frame_yaw)
        for i in range(n):
            events.append(("vio", float(t[i]), node, vio[i], quats[i]))
    # Firmware-like schedule: node k starts at a random phase, polls its neighbours round robin.
    for k in range(users):
        phase = rng.uniform(0.0, POLL_PERIOD_S)
        neighbours = [j for j in range(users) if j != k]
        polls = np.arange(phase, duration_s - 0.2, POLL_PERIOD_S)
        for m, tp in enumerate(polls):
            j = neighbours[m % len(neighbours)]
            i = min(int(tp * VIO_HZ), n - 1)
            d = float(np.linalg.norm(world[k, i] - world[j, i]))
            d += rng.normal(0.0, 0.1) + (rng.exponential(0.8) if rng.random() < 0.33 else 0.0)
            if k != 0 and j != 0:
                # a teammate's range, shared with the display (arrives 100 ms later)
                events.append(("between", float(tp) + 0.1, nodes[k], max(d, 0.0), nodes[j], float(tp)))
                continue
            peer = nodes[j] if k == 0 else nodes[k]
            events.append(("range", float(tp), peer, max(d, 0.0)))
    events += _teammate_estimates(rng, nodes, world, frames, duration_s)
    events.sort(key=lambda e: (e[1], 0 if e[0] == "vio" else 1, e[2]))
    return events


def _teammate_estimates(rng: np.random.Generator, nodes: list[str], world: np.ndarray,
                        frames: list[tuple[float, np.ndarray]], duration_s: float) -> list[tuple]:
    """Every teammate's published estimates (see :func:`synthetic_stream`), once a second."""
    def into(frame: tuple[float, np.ndarray], x_world: np.ndarray) -> np.ndarray:
        yaw, origin = frame
        c, s = math.cos(-yaw), math.sin(-yaw)
        d = x_world - origin
        return np.array([c * d[0] + s * d[2], d[1], c * d[2] - s * d[0]])

    events = []
    covariance = np.eye(3) * 0.25
    for k in range(1, len(nodes)):
        for tp in np.arange(1.0, duration_s - 0.2, 1.0):
            i = min(int(tp * VIO_HZ), world.shape[1] - 1)
            published = []
            for j in range(len(nodes)):
                if j == k:
                    continue
                position = into(frames[k], world[j, i]) + rng.normal(0.0, 0.5, 3)
                yaw = math.remainder(frames[j][0] - frames[k][0], 2.0 * math.pi)
                published.append(PeerEstimate(nodes[j], float(tp), position, yaw, covariance, 0.1, True, None,
                                              target_vio_position=into(frames[j], world[j, i])))
            events.append(("estimates", float(tp) + 0.1, nodes[k], published))
    return events


def scenario_stream(scenario_path, users: int, duration_s: float, seed: int = 0) -> tuple[str, list[tuple], list[str]]:
    """Events of display ``u1`` in a simulated scenario with ``users`` mobile users (the file's count
    replaced; its static tags and beacons kept): every user's VIO at 60 Hz, the ranges u1 takes part in and
    its teammates' ranges, on the simulator's MAC (BLE discovery, round robin, backoff, collisions, NLOS drops). Returns
    (display, events in the ``synthetic_stream`` format, static peers). Beacons' ranges are dropped by the
    localizer like a device drops them (it never heard of them)."""
    from dataclasses import replace

    from locar.sim import load_scenario, simulate

    scenario = load_scenario(scenario_path)
    scenario = replace(scenario, users=replace(scenario.users, count=users))
    rec = simulate(scenario, seed=seed or None, duration_s=duration_s)
    display = "u1"
    t0 = rec.start_time
    events: list[tuple] = []
    vio = rec.vio
    for i in range(len(vio)):
        events.append(("vio", float(vio.t[i] - t0), str(vio.node[i]), vio.position[i], vio.orientation[i]))
    r = rec.ranges
    for i in range(len(r)):
        a, b = str(r.initiator[i]), str(r.responder[i])
        if r.range_m[i] < 0.0:
            continue
        if display in (a, b):
            events.append(("range", float(r.t[i] - t0), b if a == display else a, float(r.range_m[i])))
        else:  # a teammate's range, shared with the display (arrives 100 ms later)
            t = float(r.t[i] - t0)
            events.append(("between", t + 0.1, a, float(r.range_m[i]), b, t))
    events.sort(key=lambda e: (e[1], 0 if e[0] == "vio" else 1, e[2]))
    return display, events, rec.ids_of_kind("static")


def _replay(events: list[tuple], config: FilterConfig, method: str, seed: int, until_s: float | None = None,
            *, display: str = "u0", static: tuple[str, ...] = ()):
    from locar.localizer import RelativeLocalizer

    loc = RelativeLocalizer(display, config=config, seed=seed, method=method)
    for peer in static:
        loc.add_static_peer(peer)
    next_estimate = 0.0
    period = 1.0 / ESTIMATE_HZ
    # Peers the display has heard VIO from: a range to anyone else (a beacon, a peer whose VIO has not
    # arrived yet) is dropped, as a device would drop it.
    heard: set[str] = set(static)
    started = time.process_time()
    for kind, t, node, a, *rest in events:
        if until_s is not None and t > until_s:
            break
        if kind == "vio":
            loc.add_vio(node, t, a, rest[0])
            heard.add(node)
        elif kind == "between":
            loc.add_range_between(node, rest[0], rest[1], a)
        elif kind == "estimates":
            loc.add_teammate_estimates(node, a)
        elif node in heard:
            loc.add_range(node, t, a)
        if t >= next_estimate:
            loc.estimates()
            next_estimate += period
    loc.flush()
    cpu = time.process_time() - started
    return loc, cpu


def bench_users(
    users: int,
    duration_s: float = 60.0,
    *,
    config: FilterConfig | None = None,
    method: str = "locar",
    seed: int = 0,
    measure_heap: bool = True,
    scenario=None,
) -> BenchRow:
    """Measure one row: a ``users``-node session of ``duration_s`` seconds seen by one display, from the
    synthetic worst-case stream or, with ``scenario`` (a scenario TOML path), from the simulator."""
    config = config or FilterConfig()
    if scenario is None:
        display, events, static = "u0", synthetic_stream(users, duration_s, seed), []
    else:
        display, events, static = scenario_stream(scenario, users, duration_s, seed)
    replay_kw = {"display": display, "static": tuple(static)}
    loc, cpu = _replay(events, config, method, seed, **replay_kw)
    stats = loc.stats()
    peak_mb = float("nan")
    if measure_heap:
        tracemalloc.start()
        _replay(events, config, method, seed, until_s=min(duration_s, 10.0), **replay_kw)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        peak_mb = peak / 2**20
    ranges = stats["ranges_received"] + stats["peer_ranges_received"]
    vio = stats["vio_received"]
    cpu = max(cpu, 1e-9)
    return BenchRow(
        users=users,
        cpu_percent=100.0 * cpu / duration_s,
        memory_mb=stats["memory_bytes"] / 2**20,
        realtime_factor=duration_s / cpu,
        particle_updates_per_s=stats["particle_updates"] / cpu,
        ranges_per_s=ranges / duration_s,
        vio_per_s=vio / duration_s,
        tracemalloc_peak_mb=peak_mb,
        session_s=duration_s,
        cpu_s=cpu,
        method=method,
    )


def warm_up(config: FilterConfig | None = None, method: str = "locar") -> None:
    """Compile (or load from cache) every numba kernel on a short stream, so timing excludes it."""
    config = config or FilterConfig()
    events = synthetic_stream(3, 25.0, seed=123)
    _replay(events, config, method, 0)


def run_bench(
    users: list[int],
    duration_s: float = 60.0,
    *,
    config: FilterConfig | None = None,
    method: str = "locar",
    seed: int = 0,
    measure_heap: bool = True,
    scenario=None,
) -> list[BenchRow]:
    warm_up(config, method)
    rows = []
    for n in users:
        row = bench_users(n, duration_s, config=config, method=method, seed=seed, measure_heap=measure_heap,
                          scenario=scenario)
        log.info("users=%d cpu=%.2f%% mem=%.2f MB", n, row.cpu_percent, row.memory_mb)
        rows.append(row)
    return rows
