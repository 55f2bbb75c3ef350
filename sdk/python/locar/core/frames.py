"""Rotations in the SDK's y-up frame convention (ARKit: +y up, camera looks along -z).

Quaternions are (qx, qy, qz, qw). A rotation about +y by ``yaw`` maps (x, y, z) to
(x cos + z sin, y, z cos - x sin), the convention of the paper's motion model (design.md 3.1).
"""

from __future__ import annotations

import math

import numpy as np


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (qx, qy, qz, qw) -> (3, 3) rotation matrix (body -> frame)."""
    return matrix_of_quaternion(float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def matrix_of_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """:func:`quaternion_to_matrix` of a quaternion given as four floats (a tracker keeps its last one so)."""
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def yaw_of_matrix(rotation: np.ndarray) -> float:
    """Heading (rad) of a rotation about the vertical +y axis.

    Taken from the body z axis projected on the horizontal plane (atan2(R02, R22)); when the body z axis
    is near vertical (camera pointing at floor or ceiling) the body x axis is used instead. Rotating the
    world about +y by ``a`` adds exactly ``a`` to the result.
    """
    r = rotation
    if math.hypot(r[0, 2], r[2, 2]) >= math.hypot(r[0, 0], r[2, 0]):
        return math.atan2(r[0, 2], r[2, 2])
    return math.atan2(-r[2, 0], r[0, 0])


def yaw_of_quaternion(q: np.ndarray) -> float:
    return yaw_of_matrix(quaternion_to_matrix(q))


def rot_y(yaw: float) -> np.ndarray:
    """(3, 3) rotation about +y by ``yaw`` rad."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi
