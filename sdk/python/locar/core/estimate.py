"""The estimator's output per target."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class PeerEstimate:
    """Relative pose of one target as seen by the display, at time ``t`` (s).

    position: (3,) m, the target in the display's VIO frame, consistent with the display's *current* VIO
        pose (display VIO position + estimated display-to-target vector), i.e. where an overlay draws it.
    yaw_offset: rad in (-pi, pi], rotation about +y taking the target's VIO frame into the display's
        (0 for a static peer, which has no frame).
    covariance: (3, 3) m^2, covariance of the display-to-target vector (display VIO frame axes).
    yaw_spread: rad, circular standard deviation of the yaw offset (0 for static peers).
    converged: True when position (and yaw for mobile targets) are certain and the display has moved
        enough to observe bearing (design.md 3.3).
    position_camera: (3,) m, the target in the display's camera frame (x right, y up, camera looks
        along -z), or None when the display has no VIO orientation yet.
    range_bias: m, estimated constant range bias of this pair (only with estimate_range_bias), else None.
    target_vio_position: (3,) m, the target's own VIO position the estimate was made at (None for a static
        peer): with ``position`` and ``yaw_offset`` it gives the alignment of the two VIO frames, which is
        what a teammate needs to use this estimate (``locar.core.team_fusion``).
    sources: how many displays' estimates went into this one (1: the display's filter alone; more when
        teammates' published estimates were fused in, ``locar.core.team_fusion``).
    """

    target: str
    t: float
    position: np.ndarray
    yaw_offset: float
    covariance: np.ndarray
    yaw_spread: float
    converged: bool
    position_camera: np.ndarray | None
    range_bias: float | None = None
    target_vio_position: np.ndarray | None = None
    sources: int = 1


@njit(cache=True, nogil=True)
def display_frame_kernel(mean, covariance, anchor_yaw, display_vio, qx, qy, qz, qw, position, covariance_out, camera):
    """Moments of the display-to-target vector, from the filter's internal frame to the display's.

    The internal frame is the display's VIO frame turned back by its anchor heading (``locar.core.motion``),
    so the vector in VIO axes is ``relative = R_y(anchor_yaw) mean``. Writes ``position = display_vio +
    relative`` (3,), ``covariance_out = R_y C R_y^T`` (3, 3) and ``camera = R(q)^T relative`` (3,), the
    target in the camera frame of the display's orientation q = (qx, qy, qz, qw). One kernel because an
    estimate is read at every display frame and a dozen 3-vector numpy operations cost several times this.
    """
    c = math.cos(anchor_yaw)
    s = math.sin(anchor_yaw)
    r = np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))
    relative = np.zeros(3)
    for i in range(3):
        for k in range(3):
            relative[i] += r[i, k] * mean[k]
        position[i] = display_vio[i] + relative[i]
    rc = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                rc[i, j] += r[i, k] * covariance[k, j]
    for i in range(3):
        for j in range(3):
            total = 0.0
            for k in range(3):
                total += rc[i, k] * r[j, k]
            covariance_out[i, j] = total
    # Device-to-VIO rotation of q (frames.quaternion_to_matrix); camera = its transpose times relative.
    q = np.array((
        (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qz * qw), 2.0 * (qx * qz + qy * qw)),
        (2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qx * qw)),
        (2.0 * (qx * qz - qy * qw), 2.0 * (qy * qz + qx * qw), 1.0 - 2.0 * (qx * qx + qy * qy)),
    ))
    for i in range(3):
        total = 0.0
        for k in range(3):
            total += q[k, i] * relative[k]
        camera[i] = total
