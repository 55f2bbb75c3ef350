"""locar.core.quaternions: the one copy of the quaternion algebra the simulator, the TUM export and the
evaluation share."""

import numpy as np

from locar.core.frames import quaternion_to_matrix
from locar.core.quaternions import quat_about_axis, quat_conjugate, quat_multiply, quat_rotate, quat_slerp


def _random_unit(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rotation_matches_the_matrix_and_products_compose():
    rng = np.random.default_rng(3)
    a, b = _random_unit(rng, 50), _random_unit(rng, 50)
    v = rng.normal(size=(50, 3))
    for qi, vi in zip(a, v):
        assert np.allclose(quat_rotate(qi, vi), quaternion_to_matrix(qi) @ vi)
    assert np.allclose(quat_rotate(quat_multiply(a, b), v), quat_rotate(a, quat_rotate(b, v)))  # b first, then a
    identity = quat_multiply(a, quat_conjugate(a))
    assert np.allclose(np.abs(identity), [0.0, 0.0, 0.0, 1.0])


def test_a_rotation_about_y_turns_x_towards_minus_z():
    q = quat_about_axis(np.array([np.pi / 2]), 1)
    assert np.allclose(quat_rotate(q, np.array([[1.0, 0.0, 0.0]])), [[0.0, 0.0, -1.0]])


def test_slerp_hits_the_ends_takes_the_short_arc_and_keeps_unit_norm():
    q0 = quat_about_axis(np.zeros(3), 1)
    q1 = quat_about_axis(np.full(3, np.pi / 2), 1)
    out = quat_slerp(q0, -q1, np.array([0.0, 0.5, 1.0]))  # -q1: the same rotation, the far sign
    assert np.allclose(out[0], q0[0]) and np.allclose(np.abs(out[2]), np.abs(q1[2]))
    assert np.allclose(np.abs(out[1]), np.abs(quat_about_axis(np.array(np.pi / 4), 1)))
    same = quat_slerp(q1[:1], q1[:1], np.array([0.3]))  # sin(omega) = 0: the linear limit, no NaN
    assert np.allclose(same, q1[:1]) and np.allclose(np.linalg.norm(out, axis=1), 1.0)
