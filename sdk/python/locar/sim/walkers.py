"""People walking through the building, and the hand-held device's pose.

A walker repeatedly picks a destination (a random point in a random room or corridor; now and then on
another floor), walks the navigation graph's shortest route there at 1.0-1.5 m/s (stairs slower), and
pauses (5-30 s with ``pause_probability``, otherwise a short stop). Patterns:

- ``random``: every user independently, as above.
- ``pairs``: users 2k and 2k+1 walk together: the follower trails the leader by ``pair_gap_m`` along
  the leader's own path (so it goes through the same doors and stops behind the leader).
- ``fast``: 1.6x speed, jerky (the speed changes every couple of metres, brief stops), and crouching
  (the device drops to 0.6-0.9 m for a few seconds now and then); shorter pauses.

Positions are world frame, metres, +y up, sampled on one time grid. The device is held at about
``device_height_m`` above the floor, facing (mostly) the walking direction: its yaw follows the smoothed
heading plus a slow wander (wider when standing: people look around), pitch about -8 deg with a few
degrees of jitter, roll a few degrees, plus hand tremor. Camera convention: looks along -z, +y up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.sim.building import Building
from locar.sim.rotation import quat_from_yaw_pitch_roll
from locar.sim.scenario import UsersSpec


@dataclass(frozen=True)
class Walk:
    """One walker's plan: knots of a piecewise-linear path in time (floor-base heights, no device)."""

    t: np.ndarray  # (K,) s, non-decreasing
    position: np.ndarray  # (K, 3) m, world, y = floor base
    arc: np.ndarray  # (K,) m, cumulative path length at each knot


@dataclass(frozen=True)
class Trajectories:
    """Device poses of every walker on a common grid: ``t`` (T,), ``position`` (U, T, 3) world metres,
    ``orientation`` (U, T, 4) world quaternions (camera looks along -z), ``moving`` (U, T) bool."""

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    moving: np.ndarray
    floor_base: np.ndarray  # (U, T) floor-base height (m) under each sample


def plan_walk(building: Building, users: UsersSpec, floors: int, duration_s: float, rng: np.random.Generator,
              *, fast: bool = False, start: tuple[np.ndarray, int] | None = None) -> Walk:
    """Destinations, routes and pauses for one walker until ``duration_s`` (plus a margin)."""
    regions = building.walkable_regions(floors)
    areas = np.array([building.regions[k].area for k in regions])
    weights = areas / areas.sum()
    if start is None:
        region = int(rng.choice(regions, p=weights))
        pos = building.random_point(region, rng)
    else:
        pos, region = start
    speed_gain = 1.6 if fast else 1.0
    t = float(rng.uniform(0.0, 3.0))  # a first short stand-still
    times = [0.0, t]
    points = [pos.copy(), pos.copy()]
    horizon = duration_s + 5.0
    while t < horizon:
        current_floor = building.regions[region].floor
        if floors > 1 and rng.random() < users.floor_change_probability:
            other = regions[np.array([building.regions[k].floor != current_floor for k in regions])]
            w = areas[np.isin(regions, other)]
            goal_region = int(rng.choice(other, p=w / w.sum()))
        else:
            same = regions[np.array([building.regions[k].floor == current_floor for k in regions])]
            w = areas[np.isin(regions, same)]
            goal_region = int(rng.choice(same, p=w / w.sum()))
        goal = building.random_point(goal_region, rng)
        route = building.route(pos, region, goal, goal_region)
        speed = rng.uniform(users.speed_min_mps, users.speed_max_mps) * speed_gain
        for a, b in zip(route[:-1], route[1:]):
            seg = b - a
            length = float(np.linalg.norm(seg))
            if length < 1e-9:
                continue
            climbing = abs(seg[1]) > 1e-9
            if fast and not climbing and length > 2.5:
                # jerky: break the leg into ~2 m pieces, each at its own speed, some with a brief halt
                n = int(length // 2.0)
                cuts = np.linspace(0.0, 1.0, n + 1)
                for c0, c1 in zip(cuts[:-1], cuts[1:]):
                    piece_speed = speed * rng.uniform(0.55, 1.4)
                    t += (c1 - c0) * length / piece_speed
                    times.append(t)
                    points.append(a + c1 * seg)
                    if rng.random() < 0.08:
                        t += rng.uniform(0.3, 1.2)
                        times.append(t)
                        points.append(a + c1 * seg)
                continue
            v = speed * (0.45 if climbing else 1.0)
            t += length / v
            times.append(t)
            points.append(b.copy())
        pos, region = goal, goal_region
        if rng.random() < users.pause_probability * (0.6 if fast else 1.0):
            pause = rng.uniform(users.pause_min_s, users.pause_max_s) * (0.5 if fast else 1.0)
        else:
            pause = rng.uniform(0.0, 2.0)
        t += pause
        times.append(t)
        points.append(pos.copy())
    p = np.asarray(points, dtype=float)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    return Walk(np.asarray(times, dtype=float), p, arc)


def _ou(rng: np.random.Generator, n: int, dt: float, sigma: float, tau: float) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck samples on a regular grid: std ``sigma``, correlation time ``tau``."""
    from scipy.signal import lfilter

    a = float(np.exp(-dt / tau))
    w = rng.standard_normal(n) * sigma * np.sqrt(1.0 - a * a)
    w[0] = rng.standard_normal() * sigma
    return lfilter([1.0], [1.0, -a], w)


def _moving_average(x: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return x
    kernel = np.ones(window) / window
    pad = window // 2
    xp = np.pad(x, (pad, window - 1 - pad), mode="edge")
    return np.convolve(xp, kernel, mode="valid")


def device_track(walk: Walk, t: np.ndarray, users: UsersSpec, rng: np.random.Generator, *, fast: bool = False,
                 arc_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample a walk on grid ``t`` (T,) as a hand-held device: (position (T,3), quaternion (T,4),
    moving (T,) bool, floor base (T,)). ``arc_offset`` > 0 trails the walk by that path length (pairs)."""
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    s = np.interp(t, walk.t, walk.arc) - arc_offset
    s = np.maximum(s, 0.0)
    base = np.stack([np.interp(s, walk.arc, walk.position[:, k]) for k in range(3)], axis=1)
    vel = np.gradient(base, dt, axis=0) if t.size > 1 else np.zeros_like(base)
    hspeed = np.hypot(vel[:, 0], vel[:, 2])
    moving = hspeed > 0.2
    n = t.size
    # gait: vertical bob at the step frequency, lateral sway at half of it, only while walking
    step_hz = rng.uniform(1.7, 2.0)
    phase = 2.0 * np.pi * step_hz * np.cumsum(moving) * dt
    heading_dir = np.where(hspeed[:, None] > 1e-6, vel[:, [0, 2]] / np.maximum(hspeed[:, None], 1e-6), 0.0)
    lateral = np.stack([heading_dir[:, 1], -heading_dir[:, 0]], axis=1)
    sway = 0.02 * np.sin(0.5 * phase) * moving
    bob = 0.015 * np.sin(phase) * moving
    height = users.device_height_m + _ou(rng, n, dt, 0.04, 4.0)
    if fast:
        height = height + _crouches(t, rng)
    pos = base.copy()
    pos[:, 0] += sway * lateral[:, 0]
    pos[:, 2] += sway * lateral[:, 1]
    pos[:, 1] += height + bob
    # heading: direction of travel, held while standing, smoothed over ~0.6 s (people round corners)
    raw = np.arctan2(-vel[:, 0], -vel[:, 2])
    idx = np.where(moving, np.arange(n), 0)
    np.maximum.accumulate(idx, out=idx)
    first = np.argmax(moving) if moving.any() else 0
    held = raw[np.where(moving[idx], idx, first)] if moving.any() else np.zeros(n)
    heading = _moving_average(np.unwrap(held), max(1, int(round(0.6 / dt))))
    walking_share = _moving_average(moving.astype(float), max(1, int(round(1.5 / dt))))
    wander_walk = _ou(rng, n, dt, np.deg2rad(7.0 * (1.5 if fast else 1.0)), 1.5)
    wander_stand = _ou(rng, n, dt, np.deg2rad(35.0), 6.0)
    yaw = heading + walking_share * wander_walk + (1.0 - walking_share) * wander_stand
    pitch = np.deg2rad(-8.0) + _ou(rng, n, dt, np.deg2rad(5.0), 2.0)
    roll = _ou(rng, n, dt, np.deg2rad(3.0), 1.5)
    tremor = np.deg2rad(0.4) * rng.standard_normal((3, n))
    quat = quat_from_yaw_pitch_roll(yaw + tremor[0], pitch + tremor[1], roll + tremor[2])
    return pos, quat, moving, base[:, 1]


def _crouches(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Height offsets (T,) of crouching: every ~40 s on average, down to 0.6-0.9 m for 2-6 s, with
    0.5 s transitions."""
    out = np.zeros(t.size)
    if t.size == 0:
        return out
    when = float(rng.exponential(40.0))
    while when < t[-1]:
        depth = -rng.uniform(0.4, 0.7)
        hold = rng.uniform(2.0, 6.0)
        ramp = 0.5
        prof = np.interp(t, [when, when + ramp, when + ramp + hold, when + 2 * ramp + hold], [0.0, depth, depth, 0.0], left=0.0, right=0.0)
        out = np.minimum(out, prof)
        when += hold + 2 * ramp + float(rng.exponential(40.0))
    return out


def simulate_walkers(building: Building, users: UsersSpec, floors: int, t: np.ndarray, rng: np.random.Generator) -> Trajectories:
    """Trajectories of ``users.count`` walkers on grid ``t`` following ``users.pattern``."""
    n_users = users.count
    duration = float(t[-1]) if t.size else 0.0
    fast = users.pattern == "fast"
    pos = np.zeros((n_users, t.size, 3))
    quat = np.zeros((n_users, t.size, 4))
    moving = np.zeros((n_users, t.size), dtype=bool)
    floor_base = np.zeros((n_users, t.size))
    walks: list[Walk] = []
    for u in range(n_users):
        walker_rng = np.random.default_rng(rng.integers(2**63))
        if users.pattern == "pairs" and u % 2 == 1:
            walk = walks[u - 1]  # follow the leader's path, ``pair_gap_m`` behind
            offset = users.pair_gap_m * walker_rng.uniform(0.8, 1.2)
        else:
            walk = plan_walk(building, users, floors, duration, walker_rng, fast=fast)
            offset = 0.0
        walks.append(walk)
        pos[u], quat[u], moving[u], floor_base[u] = device_track(walk, t, users, walker_rng, fast=fast, arc_offset=offset)
    return Trajectories(t, pos, quat, moving, floor_base)
