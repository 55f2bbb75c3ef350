"""Rotations and camera-frame conventions for ground-truth check-ins (pure numpy, no I/O).

Frames (design.md 2):

- *world* (building frame of the surveyed tag map): right-handed, metres, +y up.
- *tag frame*: origin at the centre of the tag's black square, +x to the right and +y up as seen by a
  person facing the printed tag, +z out of the tag toward that person (right-handed).
- *OpenCV camera*: +x right, +y down, the camera looks along +z.
- *ARKit camera* (what the SDK stores): +x right, +y up, the camera looks along -z.
  ``X_opencv = CV_FROM_ARKIT @ X_arkit`` with ``CV_FROM_ARKIT = diag(1, -1, -1)``.

Quaternions are ``(qx, qy, qz, qw)`` and rotate frame-local vectors into the parent frame.
"""

from __future__ import annotations

import numpy as np

# diag(1, -1, -1) is its own inverse: it maps ARKit camera coordinates to OpenCV ones and back.
CV_FROM_ARKIT = np.diag([1.0, -1.0, -1.0])

# Corner order used everywhere in LocAR (OpenCV ArUco order): top-left, top-right, bottom-right,
# bottom-left of the tag as printed. The AprilTag C library (and pupil-apriltags) documents the
# reverse, counter-clockwise from bottom-left (lb, rb, rt, lt): ``corners[::-1]`` converts.
CORNER_NAMES = ("top-left", "top-right", "bottom-right", "bottom-left")


def tag_corners_in_tag_frame(size_m: float) -> np.ndarray:
    """(4, 3) corners of a tag's black square in the tag frame, LocAR corner order.

    This is exactly the object-point layout ``cv2.SOLVEPNP_IPPE_SQUARE`` requires.
    """
    h = 0.5 * float(size_m)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion ``(qx, qy, qz, qw)`` (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternion ``(qx, qy, qz, qw)`` of a (3, 3) rotation matrix, with ``qw >= 0``."""
    m = np.asarray(r, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle (rad) of the rotation taking ``r_a`` to ``r_b``."""
    c = (np.trace(np.asarray(r_a).T @ np.asarray(r_b)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def look_at_arkit(camera_position: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """(3, 3) world-from-camera rotation of an ARKit camera at ``camera_position`` looking at ``target``.

    The camera's -z axis points at the target and its +y axis is as close to ``up`` as possible.
    """
    forward = np.asarray(target, float) - np.asarray(camera_position, float)
    forward /= np.linalg.norm(forward)
    z_axis = -forward
    x_axis = np.cross(np.asarray(up, float), z_axis)
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError("look_at_arkit: viewing direction is parallel to 'up'")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return np.column_stack([x_axis, y_axis, z_axis])


def fit_rigid_transform(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rigid fit (Kabsch, no scale): ``target ~= R @ source + t``.

    ``source``, ``target``: (N, 3). Returns ``(R (3,3), t (3,), rms_residual_m)``.
    """
    src = np.asarray(source, float)
    dst = np.asarray(target, float)
    src_c, dst_c = src.mean(axis=0), dst.mean(axis=0)
    h = (src - src_c).T @ (dst - dst_c)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = dst_c - r @ src_c
    residual = dst - (src @ r.T + t)
    return r, t, float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
