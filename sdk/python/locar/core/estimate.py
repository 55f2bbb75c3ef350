"""The estimator's output per target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
