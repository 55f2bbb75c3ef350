"""VIO error model: a node's 60 Hz pose in its own drifting VIO frame, from its true world track.

Per node (all draws from the node's own generator):

- frame: random yaw ``phi`` (uniform) and random origin ``o`` (uniform in +-``frame_offset_m``
  horizontally, +-2 m vertically): the first VIO pose is ``o``; the estimator never sees phi or o.
- scale error ``s ~ N(0, scale_error_std)``: every displacement is multiplied by (1 + s).
- yaw drift: ``eps(t) = rate * t + random walk + jumps``, ``|rate|`` = ``yaw_drift_deg_per_min`` times
  U(0.5, 1.5), random sign. It rotates every *subsequent* displacement about +y (that is how a heading
  error integrates) and it is part of the reported orientation.
- position error: white velocity noise (``position_random_walk_m_per_sqrt_s``), a random walk in
  proportion to the distance walked (``distance_noise_fraction`` per sqrt metre), and a slowly varying
  velocity bias (``velocity_bias_walk_m_per_s_per_sqrt_s``) while moving; vertical terms scaled by
  ``vertical_error_factor`` (gravity makes VIO's vertical axis good).
- relocalization jumps: Poisson, mean interval ``jump_interval_s``; a step of U(jump_min_m,
  jump_max_m) in a random horizontal direction, with a small yaw step (N(0, 1 deg)).
- tracking losses: Poisson, mean interval ``tracking_loss_interval_s``, lasting U(min, max) s; no VIO
  output during the loss (ARKit's "limited" state, the pose stalls); on recovery the pose resumes with
  an extra error of ``tracking_loss_error_m_per_s`` per second lost (IMU-only dead reckoning).

- fast motion: above ``fast_motion_threshold_mps`` of horizontal speed, the white and per-metre noise and
  the rates of jumps and losses grow by ``fast_motion_gain_per_mps`` per m/s (motion blur).

The output pose is ``p_vio = o + Ry(-phi) P'``, ``q_vio = Ry(-phi) Ry(eps) q_world``, where ``P'`` is
the accumulated erroneous displacement. Hence at t0 the true world pose and the VIO pose differ by the
rigid yaw+translation (phi, o), which is what the ``vio-only`` baseline aligns from ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.sim.rotation import quat_about_axis, quat_multiply, rotate_about_y
from locar.sim.scenario import VioSpec


@dataclass(frozen=True)
class VioTrack:
    """One node's simulated VIO: ``position`` (T, 3) and ``orientation`` (T, 4) in its VIO frame on the
    world time grid; ``tracking`` (T,) False during tracking losses (those rows are not emitted)."""

    position: np.ndarray
    orientation: np.ndarray
    tracking: np.ndarray
    frame_yaw: float
    frame_origin: np.ndarray
    scale_error: float
    yaw_drift_rad_per_s: float
    jump_times: np.ndarray
    loss_intervals: np.ndarray  # (L, 2) start, end (s)


def _poisson_times(rng: np.random.Generator, mean_interval: float, t: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    """Event times of a Poisson process on grid ``t`` whose rate is ``intensity(t) / mean_interval``
    (events placed on the clock ``integral of intensity dt``)."""
    if mean_interval <= 0.0 or t.size < 2:
        return np.zeros(0)
    dt = float(t[1] - t[0])
    clock = np.r_[0.0, np.cumsum(intensity[1:] * dt)]
    out = []
    c = float(rng.exponential(mean_interval))
    while c < clock[-1]:
        out.append(float(np.interp(c, clock, t)))
        c += float(rng.exponential(mean_interval))
    return np.asarray(out)


def motion_stress(t: np.ndarray, position: np.ndarray, spec: VioSpec) -> np.ndarray:
    """VIO degradation factor (T,) >= 1: ``1 + fast_motion_gain_per_mps * (speed - threshold)`` above
    ``fast_motion_threshold_mps`` of horizontal speed (1 s average): motion blur and fewer tracked
    features when moving fast."""
    n = t.size
    if n < 2 or spec.fast_motion_gain_per_mps == 0.0:
        return np.ones(n)
    dt = float(t[1] - t[0])
    k = max(1, int(round(1.0 / dt)))
    step = np.r_[0.0, np.linalg.norm(np.diff(position[:, [0, 2]], axis=0), axis=1)]
    csum = np.r_[0.0, np.cumsum(step)]
    lo = np.clip(np.arange(n) - k // 2, 0, n - 1)
    hi = np.clip(np.arange(n) + k // 2, 0, n - 1)
    speed = (csum[hi + 1] - csum[lo + 1]) / np.maximum((hi - lo) * dt, dt)
    return 1.0 + spec.fast_motion_gain_per_mps * np.maximum(speed - spec.fast_motion_threshold_mps, 0.0)


def simulate_vio(t: np.ndarray, position: np.ndarray, orientation: np.ndarray, moving: np.ndarray,
                 spec: VioSpec, rng: np.random.Generator) -> VioTrack:
    """VIO of one node. ``t`` (T,) regular grid, ``position`` (T, 3) and ``orientation`` (T, 4) true world
    device poses, ``moving`` (T,) bool. Returns the node's pose in its own VIO frame."""
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    frame_yaw = float(rng.uniform(-np.pi, np.pi))
    origin = np.array([rng.uniform(-1, 1) * spec.frame_offset_m, rng.uniform(-2.0, 2.0), rng.uniform(-1, 1) * spec.frame_offset_m])
    scale = float(rng.normal(0.0, spec.scale_error_std))
    drift = np.deg2rad(spec.yaw_drift_deg_per_min) / 60.0 * rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0])

    stress = motion_stress(t, position, spec)
    jump_times = _poisson_times(rng, spec.jump_interval_s, t, stress)
    jump_idx = np.searchsorted(t, jump_times)
    yaw_rw = np.deg2rad(spec.yaw_random_walk_deg_per_sqrt_min) / np.sqrt(60.0)
    deps = rng.standard_normal(n) * yaw_rw * np.sqrt(dt) + drift * dt
    deps[0] = 0.0
    np.add.at(deps, jump_idx, rng.normal(0.0, np.deg2rad(1.0), jump_idx.size))
    eps = np.cumsum(deps)

    dp = np.zeros_like(position)
    dp[1:] = np.diff(position, axis=0)
    step = np.linalg.norm(dp[:, [0, 2]], axis=1)
    dp_err = rotate_about_y(dp, eps) * (1.0 + scale)
    vert = spec.vertical_error_factor
    axis_gain = np.array([1.0, vert, 1.0])
    white = rng.standard_normal((n, 3)) * (spec.position_random_walk_m_per_sqrt_s * np.sqrt(dt))
    dist_rw = rng.standard_normal((n, 3)) * (spec.distance_noise_fraction * np.sqrt(step))[:, None]
    bias = np.cumsum(rng.standard_normal((n, 3)) * spec.velocity_bias_walk_m_per_s_per_sqrt_s * np.sqrt(dt), axis=0)
    walking = moving.astype(float)[:, None]
    err = ((white * walking + dist_rw) * stress[:, None] + bias * dt * walking) * axis_gain
    err[0] = 0.0
    dp_err += err

    if jump_idx.size:
        direction = rng.uniform(-np.pi, np.pi, jump_idx.size)
        mag = rng.uniform(spec.jump_min_m, spec.jump_max_m, jump_idx.size)
        steps = np.stack([mag * np.cos(direction), rng.normal(0.0, 0.05, jump_idx.size), mag * np.sin(direction)], axis=1)
        np.add.at(dp_err, np.minimum(jump_idx, n - 1), steps)

    tracking = np.ones(n, dtype=bool)
    losses = []
    for start in _poisson_times(rng, spec.tracking_loss_interval_s, t, stress):
        length = rng.uniform(spec.tracking_loss_min_s, spec.tracking_loss_max_s)
        a, b = np.searchsorted(t, [start, start + length])
        if b <= a or b >= n:
            continue
        tracking[a:b] = False
        losses.append((float(t[a]), float(t[b])))
        kick = rng.standard_normal(3) * spec.tracking_loss_error_m_per_s * length * axis_gain / np.sqrt(2.0)
        dp_err[b] += kick

    accumulated = np.cumsum(dp_err, axis=0)
    p_vio = origin + rotate_about_y(accumulated, -frame_yaw)
    q_frame = quat_about_axis(-frame_yaw, 1)
    q_vio = quat_multiply(q_frame[None, :], quat_multiply(quat_about_axis(eps, 1), orientation))
    q_vio /= np.linalg.norm(q_vio, axis=1, keepdims=True)
    return VioTrack(p_vio, q_vio, tracking, frame_yaw, origin, scale, float(drift), jump_times,
                    np.asarray(losses, dtype=float).reshape(-1, 2))
