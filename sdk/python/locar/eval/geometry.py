"""Small, vectorized rigid-body helpers for the evaluation: quaternions (qx, qy, qz, qw), yaw about +y,
and time-interpolated trajectories.

Frames follow the SDK convention (design.md 2): right-handed, +y up, a camera looks along its -z axis.
Everything here is pure numpy; shapes are stated per function.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.core.quaternions import quat_slerp


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions. ``q`` (..., 4) as (qx, qy, qz, qw) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) (qx, qy, qz, qw, qw >= 0) of rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, r in enumerate(flat):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            out[i] = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            out[i] = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            out[i] = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            out[i] = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    out[out[:, 3] < 0] *= -1.0
    return out.reshape(m.shape[:-2] + (4,))


def yaw_matrix(theta: np.ndarray | float) -> np.ndarray:
    """Rotations about +y by ``theta`` (rad), shape (...) -> (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    m = np.zeros(theta.shape + (3, 3))
    m[..., 0, 0] = c
    m[..., 0, 2] = s
    m[..., 1, 1] = 1.0
    m[..., 2, 0] = -s
    m[..., 2, 2] = c
    return m


def yaw_of_matrix(m: np.ndarray) -> np.ndarray:
    """Heading about +y (rad) of rotations (..., 3, 3): the angle of the rotated x axis in the x-z plane,
    matching :func:`yaw_matrix` (``yaw_of_matrix(yaw_matrix(a)) == a``)."""
    m = np.asarray(m, dtype=float)
    return np.arctan2(-m[..., 2, 0], m[..., 0, 0])


@dataclass(frozen=True)
class Trajectory:
    """One node's time-sorted poses: ``t`` (N,) s, ``position`` (N, 3) m, ``orientation`` (N, 4) quaternions.

    :meth:`at` interpolates (linear in position, slerp in orientation) inside ``[t[0], t[-1]]``; outside it
    returns NaN, so callers never score an extrapolated pose by accident.
    """

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    @staticmethod
    def from_arrays(t: np.ndarray, position: np.ndarray, orientation: np.ndarray) -> "Trajectory":
        order = np.argsort(t, kind="stable")
        t = np.asarray(t, dtype=float)[order]
        position = np.asarray(position, dtype=float)[order]
        orientation = np.asarray(orientation, dtype=float)[order]
        # Duplicate time stamps would make the interpolation divide by zero; keep the last of each.
        if t.size > 1:
            keep = np.append(np.diff(t) > 0, True)
            t, position, orientation = t[keep], position[keep], orientation[keep]
        return Trajectory(t, position, orientation)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def covers(self, times: np.ndarray) -> np.ndarray:
        """Boolean mask (M,) of ``times`` inside the trajectory's time span."""
        times = np.asarray(times, dtype=float)
        if len(self) == 0:
            return np.zeros(times.shape, dtype=bool)
        return (times >= self.t[0]) & (times <= self.t[-1])

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated poses at ``times`` (M,): positions (M, 3) and quaternions (M, 4), NaN outside."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        pos = np.full((times.size, 3), np.nan)
        quat = np.full((times.size, 4), np.nan)
        inside = self.covers(times)
        if not inside.any():
            return pos, quat
        if len(self) == 1:
            pos[inside] = self.position[0]
            quat[inside] = self.orientation[0]
            return pos, quat
        ti = times[inside]
        hi = np.clip(np.searchsorted(self.t, ti, side="right"), 1, len(self) - 1)
        lo = hi - 1
        alpha = (ti - self.t[lo]) / (self.t[hi] - self.t[lo])
        alpha = np.clip(alpha, 0.0, 1.0)
        pos[inside] = self.position[lo] + alpha[:, None] * (self.position[hi] - self.position[lo])
        quat[inside] = quat_slerp(self.orientation[lo], self.orientation[hi], alpha)
        return pos, quat


def trajectories(table) -> dict[str, Trajectory]:
    """Split a :class:`locar.io.model.PoseTable` into one :class:`Trajectory` per node id."""
    out: dict[str, Trajectory] = {}
    nodes = np.asarray(table.node)
    for node in sorted(set(nodes.tolist())):
        mask = nodes == node
        out[str(node)] = Trajectory.from_arrays(table.t[mask], table.position[mask], table.orientation[mask])
    return out


def to_camera_frame(
    display_position: np.ndarray, display_orientation: np.ndarray, target_position: np.ndarray
) -> np.ndarray:
    """Target positions expressed in the display's camera frame: ``R_D^T (p_T - p_D)``.

    All inputs in one common frame (world, or the display's VIO frame): display positions (N, 3), display
    orientations (N, 4) (camera-to-frame rotation), target positions (N, 3). Returns (N, 3) metres, x right,
    y up, -z along the view direction.
    """
    r = quat_to_matrix(display_orientation)
    delta = np.asarray(target_position, dtype=float) - np.asarray(display_position, dtype=float)
    return np.einsum("nji,nj->ni", r, delta)
