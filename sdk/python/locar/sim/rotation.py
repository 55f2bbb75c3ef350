"""The simulator's attitude helpers, (qx, qy, qz, qw) order, +y up: device attitudes from yaw, pitch
and roll, rotations about +y, headings. The quaternion algebra itself is ``locar.core.quaternions``
(pure numpy, shared with the TUM export and the evaluation), re-exported here.
"""

from __future__ import annotations

import numpy as np

from locar.core.quaternions import quat_about_axis, quat_conjugate, quat_multiply, quat_rotate

__all__ = ["quat_about_axis", "quat_conjugate", "quat_from_yaw_pitch_roll", "quat_multiply", "quat_rotate",
           "rotate_about_y", "yaw_of"]


def quat_from_yaw_pitch_roll(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Ry(yaw) Rx(pitch) Rz(roll). With the camera looking along -z, yaw turns it about +y
    (yaw 0 looks along world -z), pitch > 0 tilts it up, roll spins it about its optical axis."""
    return quat_multiply(quat_multiply(quat_about_axis(yaw, 1), quat_about_axis(pitch, 0)), quat_about_axis(roll, 2))


def rotate_about_y(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 3) about +y by ``angle`` (rad): x' = x cos + z sin, z' = z cos - x sin."""
    v = np.asarray(v, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.empty_like(v)
    out[..., 0] = v[..., 0] * c + v[..., 2] * s
    out[..., 1] = v[..., 1]
    out[..., 2] = v[..., 2] * c - v[..., 0] * s
    return out


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading (rad) of the camera's -z axis: atan2(-fx, -fz) where f = R @ (0, 0, -1)... i.e. the
    yaw that :func:`quat_from_yaw_pitch_roll` would take for this orientation."""
    f = quat_rotate(q, np.broadcast_to(np.array([0.0, 0.0, -1.0]), np.shape(q)[:-1] + (3,)))
    return np.arctan2(-f[..., 0], -f[..., 2])
