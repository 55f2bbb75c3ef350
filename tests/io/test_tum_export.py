"""TUM trajectory files and per-pair relative trajectories (target in the display's camera frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locar.core.quaternions import quat_about_axis, quat_multiply, quat_rotate
from locar.errors import BadValueError, LocarInputError, NonUnitQuaternionError, TimeOrderError
from locar.io.model import PoseTable
from locar.io.tum import (
    Trajectory,
    read_tum,
    relative_trajectory,
    target_poses_from_estimates,
    write_tum,
)


def _table(t, position, orientation, node="n") -> PoseTable:
    t = np.asarray(t, float)
    return PoseTable(t, np.full(len(t), node, dtype=object), np.asarray(position, float).reshape(-1, 3),
                     np.asarray(orientation, float).reshape(-1, 4))


def _random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_tum_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    traj = Trajectory(np.cumsum(rng.uniform(0.01, 0.1, 50)), rng.normal(size=(50, 3)), _random_quats(rng, 50))
    path = write_tum(tmp_path / "x.tum", traj)
    first = path.read_text().splitlines()[1].split(" ")
    assert len(first) == 8
    back = read_tum(path)
    assert np.array_equal(back.t, traj.t) and np.array_equal(back.position, traj.position)
    assert np.array_equal(back.orientation, traj.orientation)


@pytest.mark.parametrize(
    "row, error, fragment",
    [
        ("1.0 0 0 0 0 0 1", BadValueError, "8 entries"),
        ("1.0 0 0 x 0 0 0 1", BadValueError, "non-numeric"),
        ("1.0 0 0 nan 0 0 0 1", BadValueError, "NaN"),
        ("1.0 0 0 0 0 0 0 2", NonUnitQuaternionError, "norm"),
        ("0.5 0 0 0 0 0 0 1", TimeOrderError, "does not increase"),
    ],
)
def test_tum_defects_name_the_line(tmp_path, row, error, fragment):
    path = tmp_path / "bad.tum"
    path.write_text("# t tx ty tz qx qy qz qw\n0.5 0 0 0 0 0 0 1\n" + row + "\n")
    with pytest.raises(error) as info:
        read_tum(path)
    assert info.value.line == 3 and fragment in str(info.value)


def test_target_ahead_of_a_turned_display_is_at_minus_z():
    # Display yawed +90 degrees about +y: its camera (-z) looks along world -x.
    q_display = quat_about_axis(np.array([math.pi / 2]), 1)
    display = _table([0.0], [[1.0, 0.0, 0.0]], q_display)
    target = _table([0.0], [[-1.0, 0.5, 0.0]], [[0, 0, 0, 1.0]])
    rel = relative_trajectory(display, target)
    assert np.allclose(rel.position, [[0.0, 0.5, -2.0]])
    assert np.allclose(np.abs(rel.orientation), np.abs(quat_about_axis(np.array([-math.pi / 2]), 1)))


def test_relative_pose_composes_back_to_the_target():
    rng = np.random.default_rng(2)
    n = 40
    t = np.arange(n) * 0.1
    display = _table(t, rng.normal(size=(n, 3)), _random_quats(rng, n))
    target = _table(t, rng.normal(size=(n, 3)), _random_quats(rng, n))
    rel = relative_trajectory(display, target)
    assert len(rel) == n
    assert np.allclose(display.position + quat_rotate(display.orientation, rel.position), target.position)
    q = quat_multiply(display.orientation, rel.orientation)
    assert np.allclose(np.abs(np.sum(q * target.orientation, axis=1)), 1.0)


def test_interpolation_and_gaps():
    display = _table([0.0, 1.0, 2.0, 10.0], np.zeros((4, 3)), np.tile([0, 0, 0, 1.0], (4, 1)))
    target = _table([0.0, 2.0, 10.0], [[0, 0, 0], [2, 0, 0], [3, 0, 0]], np.tile([0, 0, 0, 1.0], (3, 1)))
    rel = relative_trajectory(display, target, max_gap_s=3.0)
    # t = 1.0 is interpolated, t = 10.0 exact; nothing in (2, 10) because that gap exceeds 3 s.
    assert rel.t.tolist() == [0.0, 1.0, 2.0, 10.0]
    assert rel.position[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]
    rel = relative_trajectory(display, target, times=np.array([-1.0, 5.0, 1.5]), max_gap_s=3.0)
    assert rel.t.tolist() == [1.5]


def test_perfect_estimates_give_the_true_relative_trajectory():
    rng = np.random.default_rng(3)
    n = 30
    t = np.arange(n) * 0.2
    # Display VIO frame = world. The target's VIO frame is yawed by theta and shifted by c.
    theta, c = 0.7, np.array([3.0, 0.2, -1.0])
    display = _table(t, rng.normal(size=(n, 3)), _random_quats(rng, n), "d")
    p_vio, q_vio = rng.normal(size=(n, 3)), _random_quats(rng, n)
    target_vio = _table(t, p_vio, q_vio, "x")
    q_yaw = quat_about_axis(np.full(n, theta), 1)
    truth = _table(t, quat_rotate(q_yaw, p_vio) + c, quat_multiply(q_yaw, q_vio), "x")
    estimated = target_poses_from_estimates(t, truth.position, np.full(n, theta), target_vio, target="x")
    est_rel = relative_trajectory(display, estimated)
    true_rel = relative_trajectory(display, truth)
    assert np.allclose(est_rel.position, true_rel.position)
    assert np.allclose(np.abs(np.sum(est_rel.orientation * true_rel.orientation, axis=1)), 1.0)


def test_multi_node_table_is_rejected():
    table = PoseTable(np.array([0.0, 0.1]), np.array(["a", "b"], dtype=object), np.zeros((2, 3)),
                      np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(LocarInputError):
        relative_trajectory(table, table)
