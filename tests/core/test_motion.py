import math

import numpy as np
import pytest

from locar.core.frames import quaternion_to_matrix, rot_y, wrap_angle, yaw_of_quaternion
from locar.core.motion import NodeTrack, motion_noise, move_target_particles
from locar.core.noise import kernel_seed, normal_table


def _quat_yaw(yaw):
    return np.array([0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)])


def _track():
    return NodeTrack(max_speed=5.0, min_jump=0.15, loss_speed=0.5, extrapolation_max_s=0.3)


def test_displacement_is_rotated_by_each_particles_theta():
    parts = np.zeros((1, 3, 5), dtype=np.float32)
    parts[0, :, 3] = [0.0, math.pi / 2, math.pi]
    table = normal_table(np.random.default_rng(0))
    move_target_particles(parts, np.array([1.0, 0.5, 0.0]), 0.0, 0.0, 0.0, 0.0, table, np.uint64(7))
    # x += dx cos + dz sin; z += dz cos - dx sin  (rotation about +y, y up)
    np.testing.assert_allclose(parts[0, :, :3], [[1, 0.5, 0], [0, 0.5, -1], [-1, 0.5, 0]], atol=1e-6)
    np.testing.assert_allclose(rot_y(math.pi / 2) @ [1.0, 0.5, 0.0], parts[0, 1, :3], atol=1e-6)


def test_noise_is_applied_and_theta_stays_wrapped_and_bias_non_negative():
    rng = np.random.default_rng(0)
    parts = np.zeros((2, 5000, 5), dtype=np.float32)
    parts[..., 3] = math.pi - 0.01
    move_target_particles(parts, np.zeros(3), 0.1, 0.02, 0.05, 0.02, normal_table(rng), kernel_seed(rng))
    assert parts[..., 0].std() == pytest.approx(0.1, rel=0.05)
    assert parts[..., 1].std() == pytest.approx(0.02, rel=0.05)
    assert np.all(parts[..., 3] <= math.pi) and np.all(parts[..., 3] > -math.pi)
    assert np.all(parts[..., 4] >= 0.0)


def test_motion_noise_scales_with_path_and_time():
    kw = dict(sigma_per_sqrt_m=0.1, sigma_per_sqrt_s=0.0, yaw_sigma_per_sqrt_s=0.01, yaw_sigma_per_sqrt_m=0.0)
    s1, y1 = motion_noise(1.0, 1.0, **kw)
    s4, y4 = motion_noise(4.0, 4.0, **kw)
    assert s4 == pytest.approx(2 * s1) and y4 == pytest.approx(2 * y1)
    assert motion_noise(0.0, 0.0, **kw) == (0.0, 0.0)


def test_yaw_extraction_adds_world_rotation_exactly():
    q = np.array([0.1, 0.3, -0.2, 0.9])
    q /= np.linalg.norm(q)
    r = quaternion_to_matrix(q)
    assert np.allclose(r @ r.T, np.eye(3))
    yaw = yaw_of_quaternion(q)
    a = 1.234
    qa = _quat_yaw(a)
    # q' = qa * q
    ax, ay, az, aw = qa
    bx, by, bz, bw = q
    q2 = np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                   aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])
    assert wrap_angle(yaw_of_quaternion(q2) - yaw - a) == pytest.approx(0.0, abs=1e-12)


def test_lazy_accumulation_is_anchored_to_the_first_heading():
    track = _track()
    track.add(0.0, np.array([5.0, 1.0, 5.0]), _quat_yaw(math.pi / 2), True)
    for i in range(1, 61):  # walk 1 m along the frame's -x (the device's forward at yaw 90 deg)
        track.add(i / 60, np.array([5.0 - i / 60, 1.0, 5.0]), _quat_yaw(math.pi / 2), True)
    disp = track.take(1.0)
    # In the anchored frame (first heading = 0), forward is -z.
    np.testing.assert_allclose(disp.d, [0.0, 0.0, -1.0], atol=1e-9)
    assert disp.path_m == pytest.approx(1.0)
    assert disp.dt_s == pytest.approx(1.0)
    assert not disp.reset
    assert np.allclose(track.take(1.0).d, 0.0)


def test_extrapolation_to_the_range_time_is_not_double_counted():
    track = _track()
    for i in range(11):
        track.add(i * 0.1, np.array([i * 0.1, 0.0, 0.0]), _quat_yaw(0.0), True)  # 1 m/s along x
    d1 = track.take(1.05)
    assert d1.d[0] == pytest.approx(1.05)
    track.add(1.1, np.array([1.1, 0.0, 0.0]), _quat_yaw(0.0), True)
    d2 = track.take(1.2)
    assert d1.d[0] + d2.d[0] == pytest.approx(1.2)
    assert d2.path_m == pytest.approx(0.15, abs=1e-9)


def test_vio_reset_jump_is_not_motion_and_later_motion_is_kept():
    track = _track()
    for i in range(11):
        track.add(i * 0.1, np.array([i * 0.1, 0.0, 0.0]), _quat_yaw(0.0), True)
    track.take(1.0)
    # Relocalization: the frame jumps 3 m and turns 90 degrees while the node keeps walking at 1 m/s.
    jump_yaw = math.pi / 2
    r = rot_y(jump_yaw)
    new_frame = lambda p: r @ p + np.array([3.0, 0.0, -2.0])  # noqa: E731
    for i in range(11, 21):
        track.add(i * 0.1, new_frame(np.array([i * 0.1, 0.0, 0.0])), quaternion_from_matrix(r), True)
    disp = track.take(2.0)
    assert track.resets == 1 and disp.reset
    np.testing.assert_allclose(disp.d, [1.0, 0.0, 0.0], atol=0.11)  # about 1 m forward, no 3 m jump
    assert disp.extra_pos_var > 0 and disp.extra_yaw_var > 0


def quaternion_from_matrix(r):
    yaw = math.atan2(r[0, 2], r[2, 2])
    return _quat_yaw(yaw)


def test_tracking_loss_is_skipped_and_adds_uncertainty():
    track = _track()
    track.add(0.0, np.zeros(3), _quat_yaw(0.0), True)
    track.add(0.5, np.array([50.0, 0.0, 0.0]), _quat_yaw(0.0), False)  # garbage while lost: ignored
    track.add(2.0, np.array([1.0, 0.0, 0.0]), _quat_yaw(0.0), True)
    disp = track.take(2.0)
    assert track.tracking_losses == 1
    np.testing.assert_allclose(disp.d, [1.0, 0.0, 0.0])
    assert disp.extra_pos_var == pytest.approx((0.5 * 2.0) ** 2)
    assert disp.reset  # a gap over 1 s also invites recovery


def test_relocalized_hint_forces_a_reset_even_for_a_small_jump():
    track = _track()
    track.add(0.0, np.zeros(3), _quat_yaw(0.0), True)
    track.add(0.1, np.array([0.1, 0.0, 0.0]), _quat_yaw(0.0), True)
    track.add(0.2, np.array([0.3, 0.0, 0.0]), _quat_yaw(0.0), True, relocalized=True)  # 0.2 m: plausible
    assert track.resets == 1
    assert track.take(0.2).reset
