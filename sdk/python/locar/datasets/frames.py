"""Frame conversions at the dataset boundary: ROS (z up) -> SDK (ARKit, y up).

The world rotation is ``C``: ``(x, y, z)_zup -> (x, z, -y)_yup`` (x kept, ROS up becomes +y, ROS +y becomes
-z), a proper rotation, so handedness is kept. Orientations become ``C R C^T`` (for a quaternion: the vector
part rotated by C, the scalar unchanged), the same convention as :mod:`locar.io.recording`, so a recording
written with ``up_axis = "z"`` holds exactly the bag's poses and reads back to the same y-up poses.

A robot body (REP-103: x forward, y left, z up) therefore becomes a device frame with x forward, +y up and
+z to the robot's right; its "camera" (-z) looks to the robot's left. The metrics are unaffected: 3D
errors are norms, and DPE points the camera at the true target.
"""

from __future__ import annotations

import numpy as np

_S = np.sqrt(0.5)
# (qx, qy, qz, qw) of C = Rx(-90 deg): world z-up -> y-up.
Q_ZUP_TO_YUP = np.array([-_S, 0.0, 0.0, _S])


def normalize_quats(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (N,4) with qw >= 0 (sign fixed so equal rotations compare equal)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def positions_zup_to_yup(p: np.ndarray) -> np.ndarray:
    """Positions (N,3) z-up -> y-up: ``(x, y, z) -> (x, z, -y)``."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def quats_zup_to_yup(q: np.ndarray) -> np.ndarray:
    """Orientations (N,4) (qx, qy, qz, qw) in a z-up frame -> ``C R C^T`` in y-up: (qx, qz, -qy, qw)."""
    q = np.asarray(q, dtype=float)
    return np.stack([q[..., 0], q[..., 2], -q[..., 1], q[..., 3]], axis=-1)


def robot_poses_to_sdk(position_zup: np.ndarray, orientation_zup: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses in a z-up ROS frame -> the y-up SDK frame (module docstring).

    ``position_zup`` (N,3) m, ``orientation_zup`` (N,4) body->world -> ((N,3), (N,4) unit, qw >= 0).
    """
    return positions_zup_to_yup(position_zup), normalize_quats(quats_zup_to_yup(orientation_zup))
