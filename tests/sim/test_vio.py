import dataclasses

import numpy as np

from locar.sim.calibration import vio_only_errors
from locar.sim.rotation import quat_about_axis, quat_conjugate, quat_multiply, quat_rotate, rotate_about_y, yaw_of
from locar.sim.scenario import VioSpec
from locar.sim.vio import simulate_vio

PERFECT = VioSpec(scale_error_std=0.0, yaw_drift_deg_per_min=0.0, jump_interval_s=0.0, yaw_random_walk_deg_per_sqrt_min=0.0,
                  position_random_walk_m_per_sqrt_s=0.0, velocity_bias_walk_m_per_s_per_sqrt_s=0.0,
                  distance_noise_fraction=0.0, tracking_loss_interval_s=0.0)


def _square_walk(seconds=240.0, rate=60.0):
    """A device walking a 10 m square at 1 m/s, always facing its walking direction."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    s = np.mod(t, 40.0)
    side = (s // 10).astype(int)
    f = s - 10 * side
    corners = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]], dtype=float)
    xz = corners[side] + (corners[side + 1] - corners[side]) * (f / 10.0)[:, None]
    pos = np.stack([xz[:, 0] + 5, np.full(t.size, 1.3), xz[:, 1] + 5], axis=1)
    d = corners[side + 1] - corners[side]
    yaw = np.arctan2(-d[:, 0], -d[:, 1])
    return t, pos, quat_about_axis(yaw, 1), np.ones(t.size, dtype=bool)


def _to_world(track, pos0, q0):
    """World poses from a VIO track aligned at its first sample (what vio-only does)."""
    align = quat_multiply(q0, quat_conjugate(track.orientation[0]))
    p = pos0 + quat_rotate(np.broadcast_to(align, track.orientation.shape), track.position - track.position[0])
    return p, quat_multiply(np.broadcast_to(align, track.orientation.shape), track.orientation)


def test_perfect_vio_is_the_truth_in_a_random_frame():
    t, pos, quat, moving = _square_walk()
    track = simulate_vio(t, pos, quat, moving, PERFECT, np.random.default_rng(1))
    assert np.allclose(track.position[0], track.frame_origin)
    assert abs(track.frame_yaw) > 1e-3  # a random frame, not the world
    # distances between samples are preserved, and after aligning the first pose the path is exact
    assert np.allclose(np.linalg.norm(np.diff(track.position, axis=0), axis=1), np.linalg.norm(np.diff(pos, axis=0), axis=1))
    p, q = _to_world(track, pos[0], quat[0])
    assert np.allclose(p, pos, atol=1e-9)
    assert np.allclose(np.abs(np.sum(q * quat, axis=1)), 1.0, atol=1e-9)
    # gravity alignment: the VIO frame differs from the world by a yaw only
    up_world = quat_rotate(quat, np.array([0.0, 1.0, 0.0]))
    up_vio = quat_rotate(track.orientation, np.array([0.0, 1.0, 0.0]))
    assert np.allclose(up_world, up_vio)


def test_yaw_drift_rotates_subsequent_motion():
    t, pos, quat, moving = _square_walk()
    spec = dataclasses.replace(PERFECT, yaw_drift_deg_per_min=1.0)
    track = simulate_vio(t, pos, quat, moving, spec, np.random.default_rng(2))
    rate = track.yaw_drift_rad_per_s
    assert np.deg2rad(0.5) / 60 <= abs(rate) <= np.deg2rad(1.5) / 60 + 1e-12
    p, q = _to_world(track, pos[0], quat[0])
    # heading error grows linearly at the drift rate ...
    err_yaw = np.unwrap(yaw_of(q) - yaw_of(quat))
    assert np.allclose(err_yaw, rate * (t - t[0]), atol=1e-6)
    # ... and the position error is the integral of the rotated displacements (not a rotation of the end point)
    dp = np.diff(pos, axis=0)
    expected = pos[0] + np.vstack([[0, 0, 0], np.cumsum(rotate_about_y(dp, rate * (t[1:] - t[0])), axis=0)])
    assert np.allclose(p, expected, atol=1e-6)
    assert np.linalg.norm(p[-1] - pos[-1]) > 0.2


def test_scale_error_scales_displacements():
    t, pos, quat, moving = _square_walk(seconds=20.0)
    spec = dataclasses.replace(PERFECT, scale_error_std=0.05)
    track = simulate_vio(t, pos, quat, moving, spec, np.random.default_rng(3))
    ratio = np.linalg.norm(track.position[-1] - track.position[0]) / np.linalg.norm(pos[-1] - pos[0])
    assert np.isclose(ratio, 1.0 + track.scale_error)
    assert abs(track.scale_error) > 1e-4


def test_jumps_and_tracking_losses():
    t, pos, quat, moving = _square_walk(seconds=600.0)
    spec = dataclasses.replace(PERFECT, jump_interval_s=60.0, tracking_loss_interval_s=60.0)
    track = simulate_vio(t, pos, quat, moving, spec, np.random.default_rng(4))
    assert track.jump_times.size >= 4
    assert track.loss_intervals.shape[0] >= 3
    assert (~track.tracking).sum() > 0
    for a, b in track.loss_intervals:
        inside = (t >= a) & (t < b)
        assert not track.tracking[inside].any()
        assert 0.5 - 1e-9 <= b - a <= 3.0 + 1.0 / 60 + 1e-9
    # each jump moves the VIO position by 0.2..1 m in one step beyond the true step
    step_err = np.linalg.norm(np.diff(track.position, axis=0), axis=1) - np.linalg.norm(np.diff(pos, axis=0), axis=1)
    for tj in track.jump_times:
        k = np.searchsorted(t, tj)
        if k < 1 or not track.tracking[k]:
            continue
        assert 0.2 - 0.05 <= np.linalg.norm(track.position[k] - track.position[k - 1]) <= 1.0 + 0.1
    assert np.sum(step_err > 0.15) >= 3


def test_vio_only_on_the_reference_run_lands_near_the_papers_2_5_m(reference):
    """Calibration regression (docs/simulator.md): dead reckoning from the true start pose, 15 min."""
    from locar.sim import simulate

    errors = vio_only_errors(simulate(reference))
    assert errors.size > 3000
    assert 2.0 <= float(np.median(errors)) <= 3.3


def test_fast_motion_degrades_vio():
    from locar.sim.vio import _poisson_times, motion_stress

    t, pos, quat, moving = _square_walk(seconds=120.0)
    spec = VioSpec()
    assert np.allclose(motion_stress(t, pos, spec)[120:-120], 1.0)  # 1 m/s: below the threshold
    fast_pos = pos.copy()
    fast_pos[:, [0, 2]] = 5.0 + (pos[:, [0, 2]] - 5.0) * 2.5  # same timing, 2.5 m/s
    stress = motion_stress(t, fast_pos, spec)
    assert np.allclose(np.median(stress), 1.0 + spec.fast_motion_gain_per_mps * (2.5 - spec.fast_motion_threshold_mps), atol=0.02)
    rng = np.random.default_rng(0)
    slow_events = sum(_poisson_times(rng, 10.0, t, np.ones(t.size)).size for _ in range(50))
    fast_events = sum(_poisson_times(rng, 10.0, t, np.full(t.size, 2.0)).size for _ in range(50))
    assert 1.7 < fast_events / slow_events < 2.3
