import dataclasses

import numpy as np
import pytest

from locar.sim.rotation import quat_rotate
from locar.sim.walkers import simulate_walkers


def _walk(building, reference, pattern, seconds=300.0, seed=3, count=4):
    users = dataclasses.replace(reference.users, pattern=pattern, count=count)
    t = np.arange(0.0, seconds, 1.0 / 60.0)
    return simulate_walkers(building, users, building.floors, t, np.random.default_rng(seed)), users


@pytest.mark.parametrize("pattern", ["random", "pairs", "fast"])
def test_devices_never_pass_through_walls(building, reference, pattern):
    traj, _ = _walk(building, reference, pattern)
    for u in range(traj.position.shape[0]):
        p = traj.position[u]
        c = building.crossings(p[:-1], p[1:])
        assert c.walls.sum() == 0, f"user {u} crossed {c.walls.sum()} walls"
        # and they stay inside the building
        assert p[:, 0].min() > 0 and p[:, 0].max() < building.width
        assert p[:, 2].min() > 0 and p[:, 2].max() < building.depth


def test_random_walkers_speed_pauses_height_and_floor_changes(building, reference):
    traj, users = _walk(building, reference, "random", seconds=600.0, count=5)
    dt = traj.t[1] - traj.t[0]
    for u in range(5):
        p = traj.position[u]
        v = np.hypot(*np.diff(p[:, [0, 2]], axis=0).T) / dt
        # walking speed: use 1 s averages while clearly walking, so gait sway does not count
        k = int(1.0 / dt)
        v1 = np.linalg.norm(p[k:, [0, 2]] - p[:-k, [0, 2]], axis=1)
        walking = v1[v1 > 0.9]
        assert walking.size > 0 and np.median(walking) <= users.speed_max_mps + 0.1
        assert (v < 0.05).mean() > 0.1, "walkers pause now and then"
        height = p[:, 1] - traj.floor_base[u]
        assert abs(np.median(height) - 1.3) < 0.1 and height.min() > 1.0
    floors_seen = {int(f) for u in range(5) for f in np.unique(building.floor_of(traj.floor_base[u] + 0.1))}
    assert len(floors_seen) == 3


def test_pairs_walk_a_metre_or_two_apart(building, reference):
    traj, _ = _walk(building, reference, "pairs", seconds=400.0)
    d = np.linalg.norm(traj.position[0] - traj.position[1], axis=1)[600:]
    assert 0.8 < np.median(d) < 2.2
    assert np.quantile(d, 0.95) < 3.0
    far = np.linalg.norm(traj.position[0] - traj.position[2], axis=1)[600:]
    assert np.median(far) > 4.0  # different pairs walk independently


def test_fast_walkers_are_faster_and_crouch(building, reference):
    slow, _ = _walk(building, reference, "random", seconds=400.0)
    fast, _ = _walk(building, reference, "fast", seconds=400.0)
    dt = slow.t[1] - slow.t[0]

    def path_speed(tr):
        return np.mean([np.linalg.norm(np.diff(tr.position[u][:, [0, 2]], axis=0), axis=1).sum() / (tr.t[-1]) for u in range(4)])

    assert path_speed(fast) > 1.2 * path_speed(slow)
    h_fast = fast.position[:, :, 1] - fast.floor_base
    assert (h_fast < 1.0).mean() > 0.02  # crouching now and then
    assert ((slow.position[:, :, 1] - slow.floor_base) < 1.0).mean() == 0.0
    assert dt > 0


def test_device_faces_the_walking_direction(building, reference):
    traj, _ = _walk(building, reference, "random", seconds=300.0)
    forward = quat_rotate(traj.orientation[0], np.array([0.0, 0.0, -1.0]))
    k = 60
    v = traj.position[0][k:] - traj.position[0][:-k]
    speed = np.linalg.norm(v[:, [0, 2]], axis=1)
    sel = speed > 1.0
    cosang = np.sum(forward[:-k][sel][:, [0, 2]] * v[sel][:, [0, 2]], axis=1) / (
        np.linalg.norm(forward[:-k][sel][:, [0, 2]], axis=1) * speed[sel])
    ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    assert np.median(ang) < 15.0
    # camera roughly level: pitch a few degrees down on average, |pitch| rarely beyond 25 deg
    pitch = np.degrees(np.arcsin(forward[:, 1]))
    assert -15.0 < np.median(pitch) < 0.0 and np.mean(np.abs(pitch) > 25.0) < 0.02
    assert np.allclose(np.linalg.norm(traj.orientation, axis=2), 1.0)


def test_walkers_are_deterministic_per_seed(building, reference):
    a, _ = _walk(building, reference, "random", seconds=60.0, seed=9)
    b, _ = _walk(building, reference, "random", seconds=60.0, seed=9)
    c, _ = _walk(building, reference, "random", seconds=60.0, seed=10)
    assert np.array_equal(a.position, b.position) and np.array_equal(a.orientation, b.orientation)
    assert not np.allclose(a.position, c.position)
