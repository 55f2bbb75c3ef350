"""Small vectorized quaternion helpers, (qx, qy, qz, qw) order, +y up.

Kept local to the simulator so it does not depend on the estimator's internals.
"""

from __future__ import annotations

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of (..., 4) arrays (rotation b first, then a)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_about_axis(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotation by ``angle`` (rad, any shape) about x (0), y (1) or z (2): (..., 4)."""
    angle = np.asarray(angle, dtype=float)
    out = np.zeros(angle.shape + (4,))
    out[..., axis] = np.sin(0.5 * angle)
    out[..., 3] = np.cos(0.5 * angle)
    return out


def quat_from_yaw_pitch_roll(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Ry(yaw) Rx(pitch) Rz(roll). With the camera looking along -z, yaw turns it about +y
    (yaw 0 looks along world -z), pitch > 0 tilts it up, roll spins it about its optical axis."""
    return quat_multiply(quat_multiply(quat_about_axis(yaw, 1), quat_about_axis(pitch, 0)), quat_about_axis(roll, 2))


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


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
