"""Compose building, walkers, VIO, MAC and UWB models into a :class:`~locar.io.model.Recording`."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from locar.core.quaternions import quat_about_axis
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.sim.building import Building, Crossings
from locar.sim.mac import Exchanges, ble_neighbour_lists, ble_rssi_dbm, simulate_mac
from locar.sim.network import NetworkModel
from locar.sim.scenario import BuildingSpec, Scenario
from locar.sim.uwb import FIRMWARE_MAX_RANGE_M, FIRMWARE_MIN_RANGE_M, RangeDraw, draw_ranges, link_attenuation_db, link_failure_probability
from locar.sim.vio import VioTrack, simulate_vio
from locar.sim.walkers import Trajectories, simulate_walkers

log = logging.getLogger(__name__)

GROUNDTRUTH_RATE_HZ = 10.0
MAX_DURATION_S = 86_400.0  # as a scenario file's duration_s: a --duration override gets the same bound
_MAC_GRID_S = 0.5  # channel state (distance, walls) for the MAC's failure draws, refreshed every 0.5 s


@lru_cache(maxsize=8)
def building_for(spec: BuildingSpec) -> Building:
    """The (deterministic) building of a spec, cached: building the navigation graph takes a moment."""
    return Building(spec)


@dataclass(frozen=True)
class SimulationDetail:
    """Everything the simulator knows, for calibration and tests (not part of a recording)."""

    recording: Recording
    building: Building
    node_ids: tuple[str, ...]
    node_kinds: tuple[str, ...]
    t: np.ndarray  # (T,) VIO grid, s
    world_position: np.ndarray  # (N, T, 3) device positions of every node on the grid
    world_orientation: np.ndarray  # (N, T, 4)
    vio: tuple[VioTrack, ...]  # one per mobile user
    exchanges: Exchanges
    ranges: RangeDraw  # of the emitted range rows (same order)
    crossings: Crossings  # of the emitted range rows
    antenna_bias_m: np.ndarray  # (N,)


def simulate(scenario: Scenario, *, seed: int | None = None, duration_s: float | None = None) -> Recording:
    """Simulate a scenario into a recording (design.md 6.2), deterministic per seed.

    ``seed`` defaults to ``scenario.seed``, ``duration_s`` to ``scenario.duration_s``. Nodes: mobile users
    ``u1..``, static tags ``t1..`` (unknown positions), beacons ``b1..`` (positions in ``NodeInfo``).
    ``vio``: mobile users only, each in its own VIO frame at ``vio.rate_hz``; ``groundtruth``: every node,
    world frame, 10 Hz, camera orientation (looks along -z, +y up); ``ranges``: every successful
    exchange between any two nodes, with extra columns ``rssi_dbm``, ``walls``, ``concrete_walls``,
    ``slabs`` (diagnostics: what the straight path crossed).
    """
    return simulate_detailed(scenario, seed=seed, duration_s=duration_s).recording


def _interp_rows(t_grid: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of every node's (N, T, 3) grid values at times t (M,): (N, M, 3)."""
    dt = t_grid[1] - t_grid[0] if t_grid.size > 1 else 1.0
    x = np.clip((t - t_grid[0]) / dt, 0.0, t_grid.size - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), t_grid.size - 1)
    i1 = np.minimum(i0 + 1, t_grid.size - 1)
    f = (x - i0)[None, :, None]
    return values[:, i0] * (1.0 - f) + values[:, i1] * f


def _interp_nodes(t_grid: np.ndarray, values: np.ndarray, node: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Positions (M, 3) of node ``node[k]`` at time ``t[k]``, linear between grid samples of (N, T, 3)."""
    dt = t_grid[1] - t_grid[0] if t_grid.size > 1 else 1.0
    x = np.clip((t - t_grid[0]) / dt, 0.0, t_grid.size - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), t_grid.size - 1)
    i1 = np.minimum(i0 + 1, t_grid.size - 1)
    f = (x - i0)[:, None]
    return values[node, i0] * (1.0 - f) + values[node, i1] * f


def simulate_detailed(scenario: Scenario, *, seed: int | None = None, duration_s: float | None = None) -> SimulationDetail:
    """:func:`simulate` plus the simulator's internals (true crossings, range components, VIO tracks)."""
    started = time.perf_counter()
    seed = scenario.seed if seed is None else int(seed)
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    from locar.errors import ScenarioError

    if not 0 < duration <= MAX_DURATION_S:  # NaN fails it too
        raise ScenarioError("duration_s", f"must be > 0 and at most {MAX_DURATION_S:g} s (a day), got {duration!r}")
    if seed < 0:
        raise ScenarioError("seed", f"must be >= 0, got {seed}")
    streams = np.random.SeedSequence(seed).spawn(8)
    rng_walk, rng_tags, rng_vio, rng_ble, rng_mac, rng_uwb, rng_antenna, rng_rssi = (np.random.default_rng(s) for s in streams)
    building = building_for(scenario.building)
    floors = scenario.used_floors
    rate = scenario.vio.rate_hz
    t = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    t = t[t <= duration + 1e-9]

    # --- nodes and their world tracks
    users = scenario.users
    traj: Trajectories = simulate_walkers(building, users, floors, t, rng_walk)
    n_users, n_tags, n_beacons = users.count, scenario.static_tags.count, scenario.beacons.count
    ids = [f"u{k + 1}" for k in range(n_users)] + [f"t{k + 1}" for k in range(n_tags)] + [f"b{k + 1}" for k in range(n_beacons)]
    kinds = ["mobile"] * n_users + ["static"] * n_tags + ["beacon"] * n_beacons
    n = len(ids)
    tag_floors = scenario.static_tags.floors_used or floors
    tag_regions = building.walkable_regions(tag_floors)
    if scenario.static_tags.placement != "any":
        kind = "corridor" if scenario.static_tags.placement == "corridor" else "room"
        tag_regions = tag_regions[np.array([building.regions[k].kind == kind for k in tag_regions], dtype=bool)]
    static_pos = []
    static_quat = []
    for _ in range(n_tags):
        areas = np.array([building.regions[k].area for k in tag_regions])
        region = int(rng_tags.choice(tag_regions, p=areas / areas.sum()))
        p = building.random_point(region, rng_tags)
        p[1] += rng_tags.uniform(scenario.static_tags.height_min_m, scenario.static_tags.height_max_m)
        static_pos.append(p)
        static_quat.append(quat_about_axis(rng_tags.uniform(-np.pi, np.pi), 1))
    beacon_pos = building.beacon_positions(n_beacons, scenario.beacons.height_m, floors)
    if len(beacon_pos) < n_beacons:
        raise ScenarioError("beacons.count", f"this building has spots for {len(beacon_pos)} beacons on the floors "
                            f"used, {n_beacons} asked; lower beacons.count or enlarge the building")
    for p in beacon_pos:
        static_pos.append(p)
        static_quat.append(quat_about_axis(0.0, 1))
    world_pos = np.zeros((n, t.size, 3))
    world_quat = np.zeros((n, t.size, 4))
    world_pos[:n_users] = traj.position
    world_quat[:n_users] = traj.orientation
    for k, (p, q) in enumerate(zip(static_pos, static_quat)):
        world_pos[n_users + k] = p
        world_quat[n_users + k] = q

    # --- VIO of mobile users
    vio_tracks = tuple(
        simulate_vio(t, traj.position[u], traj.orientation[u], traj.moving[u], scenario.vio, np.random.default_rng(rng_vio.integers(2**63)))
        for u in range(n_users)
    )

    # --- channel state on a coarse grid for BLE discovery and the MAC's failure draws
    iu, ju = np.triu_indices(n, k=1)
    grid = np.arange(0.0, duration + 1e-9, _MAC_GRID_S)
    gpos = _interp_rows(t, world_pos, grid)  # (N, G, 3)
    pa = gpos[iu].reshape(-1, 3)
    pb = gpos[ju].reshape(-1, 3)
    cross = building.crossings(pa, pb)
    dist = np.linalg.norm(pa - pb, axis=1)
    uwb = scenario.uwb
    wall_loss = (uwb.drywall_loss_db * cross.drywall + uwb.concrete_loss_db * cross.concrete + uwb.slab_loss_db * cross.slabs)
    p_fail_pairs = link_failure_probability(dist, cross, uwb).reshape(iu.size, grid.size)
    rssi_pairs = ble_rssi_dbm(dist, wall_loss, scenario.mac).reshape(iu.size, grid.size)
    p_fail = np.ones((grid.size, n, n))
    p_fail[:, iu, ju] = p_fail_pairs.T
    p_fail[:, ju, iu] = p_fail_pairs.T
    check_s = scenario.mac.ble_check_s
    checks = np.arange(0.0, duration + 1e-9, check_s)
    gi = np.minimum(np.round(checks / _MAC_GRID_S).astype(np.int64), grid.size - 1)
    rssi = np.full((checks.size, n, n), -200.0)
    rssi[:, iu, ju] = rssi_pairs.T[gi]
    rssi[:, ju, iu] = rssi_pairs.T[gi]
    neighbours = ble_neighbour_lists(rssi, scenario.mac, rng_ble)
    exchanges = simulate_mac(duration, neighbours, p_fail, _MAC_GRID_S, scenario.mac, rng_mac)

    # --- ranges of successful exchanges, with exact geometry at report time
    ok = exchanges.ok
    t_rep = exchanges.t[ok] + scenario.mac.exchange_ms / 1000.0
    ini = exchanges.initiator[ok]
    res = exchanges.responder[ok]
    keep_t = t_rep <= duration
    t_rep, ini, res = t_rep[keep_t], ini[keep_t], res[keep_t]
    p_i = _interp_nodes(t, world_pos, ini, t_rep)
    p_j = _interp_nodes(t, world_pos, res, t_rep)
    rc = building.crossings(p_i, p_j)
    true_d = np.linalg.norm(p_i - p_j, axis=1)
    antenna = np.zeros(n)
    if uwb.antenna_delay_std_m > 0 or uwb.antenna_delay_mean_m != 0:
        antenna = rng_antenna.normal(uwb.antenna_delay_mean_m, uwb.antenna_delay_std_m, n)
    draw = draw_ranges(t_rep, ini, res, true_d, rc, uwb, rng_uwb, antenna)
    rssi_uwb = -60.0 - link_attenuation_db(true_d, rc, uwb) + rng_rssi.normal(0.0, 2.0, t_rep.size)
    valid = (draw.range_m >= FIRMWARE_MIN_RANGE_M) & (draw.range_m <= FIRMWARE_MAX_RANGE_M)
    draw = RangeDraw(*(getattr(draw, f)[valid] for f in ("range_m", "true_m", "noise_m", "bias_m", "antenna_m", "outlier")))
    rc = Crossings(rc.drywall[valid], rc.concrete[valid], rc.slabs[valid])
    t_rep, ini, res, rssi_uwb = t_rep[valid], ini[valid], res[valid], rssi_uwb[valid]
    id_arr = np.asarray(ids, dtype=object)
    ranges = RangeTable(
        t_rep, id_arr[ini], id_arr[res], draw.range_m,
        extras={"rssi_dbm": np.round(rssi_uwb, 1), "walls": rc.walls.astype(float), "concrete_walls": rc.concrete.astype(float),
                "slabs": rc.slabs.astype(float)},
    )

    # --- VIO and ground-truth tables
    vt, vn, vp, vq = [], [], [], []
    for u, track in enumerate(vio_tracks):
        sel = track.tracking
        vt.append(t[sel])
        vn.append(np.full(int(sel.sum()), ids[u], dtype=object))
        vp.append(track.position[sel])
        vq.append(track.orientation[sel])
    vio = _pose_table(vt, vn, vp, vq)
    # Ground truth at GROUNDTRUTH_RATE_HZ on the VIO grid: with VIO slower than that, one row per VIO sample
    # (several ground-truth instants would land on the same sample: duplicate rows).
    t_gt = np.arange(0.0, duration + 1e-9, 1.0 / min(GROUNDTRUTH_RATE_HZ, rate))
    gi = np.unique(np.clip(np.round(t_gt * rate).astype(np.int64), 0, t.size - 1))
    gt_t = [t[gi]] * n
    gt = _pose_table(gt_t, [np.full(gi.size, ids[k], dtype=object) for k in range(n)],
                     [world_pos[k, gi] for k in range(n)], [world_quat[k, gi] for k in range(n)])
    nodes = tuple(
        NodeInfo(ids[k], kinds[k], tuple(float(v) for v in world_pos[k, 0]) if kinds[k] == "beacon" else None) for k in range(n)
    )
    net = NetworkModel.from_spec(scenario.network)
    meta = {
        "generator": "locar.sim",
        "scenario": scenario.name,
        "seed": seed,
        "duration_s": duration,
        "vio_rate_hz": rate,
        "network": {"latency_s": net.latency_s, "jitter_s": net.jitter_s, "drop_rate": net.drop_rate, "vio_rate_hz": net.vio_rate_hz},
        "building": dict(building.summary),
        "antenna_bias_m": {ids[k]: float(antenna[k]) for k in range(n)},
        "tracking_loss": {ids[u]: vio_tracks[u].loss_intervals.tolist() for u in range(n_users)},
    }
    rec = Recording(scenario.name, nodes, vio, ranges, gt, meta=meta)
    log.info("simulated %s: %.0f s, %d nodes, %d VIO rows, %d ranges in %.1f s", scenario.name, duration, n, len(vio),
             len(ranges), time.perf_counter() - started)
    return SimulationDetail(rec, building, tuple(ids), tuple(kinds), t, world_pos, world_quat, vio_tracks, exchanges, draw, rc, antenna)


def _pose_table(ts, ns, ps, qs) -> PoseTable:
    if not ts:
        return PoseTable.empty()
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], np.concatenate(ns)[order], np.concatenate(ps)[order], np.concatenate(qs)[order])
