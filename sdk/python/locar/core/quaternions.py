"""Vectorized unit-quaternion algebra, (qx, qy, qz, qw) order, in the SDK's y-up frames (design.md 2).

One copy for every package that handles orientation arrays: the simulator (device attitudes, VIO frames),
the TUM export (relative trajectories) and the evaluation (ground-truth interpolation). Pure numpy; every
function takes (..., 4) quaternions and broadcasts over the leading axes.
"""

from __future__ import annotations

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) arrays: the rotation b first, then a."""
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
    """The inverse rotation of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v for vectors v (..., 3) and unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_about_axis(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotations by ``angle`` (rad, any shape) about x (0), y (1: yaw, as +y is up) or z (2): (..., 4)."""
    angle = np.asarray(angle, dtype=float)
    out = np.zeros(angle.shape + (4,))
    out[..., axis] = np.sin(0.5 * angle)
    out[..., 3] = np.cos(0.5 * angle)
    return out


def quat_slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions q0, q1 (N, 4) at fractions ``u`` (N,) in [0, 1],
    along the shorter arc; -> (N, 4), normalized."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.array(q1, dtype=float)
    u = np.asarray(u, dtype=float)[:, None]
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # q and -q are the same rotation: take the nearer one
    dot = np.abs(dot)
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_omega = np.sin(omega)
    near = sin_omega < 1e-6  # (nearly) the same rotation: the weights' 0/0 limit is linear
    safe = np.where(near, 1.0, sin_omega)
    w0 = np.where(near, 1.0 - u, np.sin((1.0 - u) * omega) / safe)
    w1 = np.where(near, u, np.sin(u * omega) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)
