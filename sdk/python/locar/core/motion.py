"""VIO motion model (paper eq. 2-5, design.md 3.1) and lazy accumulation of a node's VIO.

Particles of a target live in the estimator's *internal frame*: the display's VIO frame re-anchored at the
display's first VIO heading. A target's displacement is taken in its own VIO frame re-anchored at *its*
first heading, so each particle's yaw offset theta is relative between two anchored frames. Anchoring makes
every computation invariant to the arbitrary yaw of each device's VIO frame (frame invariance), and lets a
VIO reset (the frame jumps) be absorbed by moving the anchor rather than the particles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from locar.core.noise import xorshift_step

from locar.core.frames import matrix_of_quaternion, rot_y, wrap_angle

# Particle layout of a target set, shape (M, K, STATE_DIM) float32: position, yaw offset, range bias and
# the horizontal drift rate of the display-to-target vector (m/s, internal frame; see ``drift_particles``).
X, Y, Z, THETA, BIAS, DRIFT_X, DRIFT_Z = 0, 1, 2, 3, 4, 5, 6
STATE_DIM = 7


@njit(cache=True, nogil=True)
def move_target_particles(parts, d, sigma_pos, sigma_vertical, sigma_theta, sigma_bias, table, seed):
    """Apply one accumulated VIO displacement to every particle of a target (in place).

    parts: (M, K, STATE_DIM) float32 (x, y, z, theta, bias, ...), internal frame, m, rad.
    d: (3,) float64, the target's displacement (dx, dy, dz) in its anchored VIO frame, m.
    sigma_pos / sigma_vertical / sigma_theta / sigma_bias: noise stds of this step (horizontal, vertical,
        yaw, bias), already scaled to path and time. table/seed: the noise source (``locar.core.noise``).
    x += dx cos(theta) + dz sin(theta); y += dy; z += dz cos(theta) - dx sin(theta) (paper eq. 2-4).
    """
    m_count, k_count = parts.shape[0], parts.shape[1]
    two_pi = 2.0 * math.pi
    state = np.uint64(seed) | np.uint64(1)
    mask = np.uint64(table.shape[0] - 1)
    for m in range(m_count):
        for k in range(k_count):
            state, r = xorshift_step(state)
            n0 = table[(r >> np.uint64(48)) & mask]
            n1 = table[(r >> np.uint64(32)) & mask]
            n2 = table[(r >> np.uint64(16)) & mask]
            n3 = table[r & mask]
            th = parts[m, k, 3]
            c = math.cos(th)
            s = math.sin(th)
            parts[m, k, 0] += d[0] * c + d[2] * s + sigma_pos * n0
            parts[m, k, 1] += d[1] + sigma_vertical * n1
            parts[m, k, 2] += d[2] * c - d[0] * s + sigma_pos * n2
            th = th + sigma_theta * n3
            if th > math.pi:
                th -= two_pi
            elif th <= -math.pi:
                th += two_pi
            parts[m, k, 3] = th
            if sigma_bias > 0.0:
                state, r = xorshift_step(state)
                b = parts[m, k, 4] + sigma_bias * table[r & mask]
                parts[m, k, 4] = b if b > 0.0 else -b  # reflect: a range bias is never negative


@njit(cache=True, nogil=True)
def drift_particles(parts, dt, sigma_drift, table, seed):
    """Move every particle by its own drift rate for dt seconds, then random-walk the rate (in place).

    VIO's error is not white: a slowly varying velocity bias makes each node's dead reckoning drift in one
    direction for minutes. The display's and the target's biases together move the display-to-target vector
    at a rate (u_x, u_z) (parts[..., 5:7], m/s) that the particles carry and the ranges select.
    sigma_drift: std of the rate's random walk over dt (m/s)."""
    m_count, k_count = parts.shape[0], parts.shape[1]
    state = np.uint64(seed) | np.uint64(1)
    mask = np.uint64(table.shape[0] - 1)
    for m in range(m_count):
        for k in range(k_count):
            parts[m, k, 0] += parts[m, k, 5] * dt
            parts[m, k, 2] += parts[m, k, 6] * dt
            state, r = xorshift_step(state)
            parts[m, k, 5] += sigma_drift * table[(r >> np.uint64(48)) & mask]
            parts[m, k, 6] += sigma_drift * table[(r >> np.uint64(16)) & mask]


def motion_noise(
    path_m: float,
    dt_s: float,
    *,
    sigma_per_sqrt_m: float,
    sigma_per_sqrt_s: float,
    yaw_sigma_per_sqrt_s: float,
    yaw_sigma_per_sqrt_m: float,
    extra_pos_var: float = 0.0,
    extra_yaw_var: float = 0.0,
) -> tuple[float, float]:
    """Position and yaw noise stds (m, rad) of one lazy step: a random walk in path length and time."""
    path_m = max(path_m, 0.0)
    dt_s = max(dt_s, 0.0)
    var_pos = sigma_per_sqrt_m**2 * path_m + sigma_per_sqrt_s**2 * dt_s + extra_pos_var
    var_yaw = yaw_sigma_per_sqrt_s**2 * dt_s + yaw_sigma_per_sqrt_m**2 * path_m + extra_yaw_var
    return math.sqrt(var_pos), math.sqrt(var_yaw)


def _yaw_of_quaternion_components(x: float, y: float, z: float, w: float) -> float:
    """Same as ``frames.yaw_of_matrix(quaternion_to_matrix(q))``, on scalars (called at VIO rate)."""
    r02 = 2.0 * (x * z + y * w)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r20 = 2.0 * (x * z - y * w)
    if math.hypot(r02, r22) >= math.hypot(r00, r20):
        return math.atan2(r02, r22)
    return math.atan2(-r20, r00)


@dataclass
class Displacement:
    """What a node did since its particles were last moved.

    d: (3,) m in the node's anchored frame; path_m: path length; dt_s: elapsed time;
    extra_pos_var / extra_yaw_var: added variance from resets and tracking losses (m^2, rad^2);
    reset: a VIO reset or a tracking gap happened in between (the filter may inject particles).
    """

    d: np.ndarray
    path_m: float
    dt_s: float
    extra_pos_var: float
    extra_yaw_var: float
    reset: bool


class NodeTrack:
    """Accumulates one node's VIO between range updates (lazy motion, design.md 3.3).

    Feed every VIO sample with :meth:`add`; :meth:`take` returns the displacement up to a range's time
    (extrapolated from the last sample by the last velocity, at most ``extrapolation_max_s``) and marks it
    consumed; :meth:`peek` does the same without consuming (for estimates).
    A silence of more than ``gap_s`` between samples is handled as a tracking loss (uncertainty grows with
    its length). A step faster than ``max_speed`` (and longer than ``min_jump``), or a heading step of more than
    0.35 rad + 8 rad/s * dt, is a VIO reset: the frame jumped. It is not motion: the jump is absorbed
    into the anchor (position and heading), so later displacements stay consistent, and variance is added.
    """

    def __init__(
        self,
        *,
        max_speed: float,
        min_jump: float,
        loss_speed: float,
        extrapolation_max_s: float,
        gap_s: float = 1.0,
    ) -> None:
        self.gap_s = gap_s
        self.max_speed = max_speed
        self.min_jump = min_jump
        self.loss_speed = loss_speed
        self.extrapolation_max_s = extrapolation_max_s
        self.anchor_yaw: float | None = None
        self.t_last = -math.inf
        self._p_last_xyz = (0.0, 0.0, 0.0)  # Python floats: numpy scalars would cost more than the arithmetic
        self.yaw_last = 0.0
        self.q_last = (0.0, 0.0, 0.0, 1.0)
        self._velocity_xyz = (0.0, 0.0, 0.0)  # floats, as the last position: set at every sample
        self.p_consumed = np.zeros(3)
        self.t_consumed = -math.inf
        self.path_since = 0.0
        self.extrapolated_len = 0.0
        self.extra_pos_var = 0.0
        self.extra_yaw_var = 0.0
        self.reset_pending = False
        self.tracking = True
        self.resets = 0
        self.tracking_losses = 0
        self.samples = 0

    @property
    def started(self) -> bool:
        return self.anchor_yaw is not None

    def add(
        self, t: float, position: np.ndarray, orientation: np.ndarray, tracking: bool, relocalized: bool = False
    ) -> None:
        """One VIO sample: t (s), position (3,) m and orientation (4,) quaternion in the node's VIO frame.

        relocalized: the tracker says its frame jumped since the previous sample (ARKit relocalization),
        so the step is absorbed as a reset whether or not it looks implausible.
        """
        self.samples += 1
        if not tracking:
            if self.tracking and self.started:
                self.tracking_losses += 1
            self.tracking = False
            return
        qx, qy, qz, qw = float(orientation[0]), float(orientation[1]), float(orientation[2]), float(orientation[3])
        yaw = _yaw_of_quaternion_components(qx, qy, qz, qw)
        px, py, pz = float(position[0]), float(position[1]), float(position[2])
        if not self.started:
            self.anchor_yaw = yaw
            self.t_last, self.yaw_last, self.q_last = t, yaw, (qx, qy, qz, qw)
            self._p_last_xyz = (px, py, pz)
            self.p_consumed = self.p_last
            self.t_consumed = t
            self.tracking = True
            return
        dt = t - self.t_last if t > self.t_last else 0.0
        # A silent gap (no samples at all, e.g. a tracking loss the tracker did not report) counts as a loss.
        regained_silently = dt > self.gap_s
        lx, ly, lz = self._p_last_xyz
        sx, sy, sz = px - lx, py - ly, pz - lz
        step_len = math.sqrt(sx * sx + sy * sy + sz * sz)
        dyaw = wrap_angle(yaw - self.yaw_last)
        regained = not self.tracking or regained_silently
        if regained_silently and self.tracking:
            self.tracking_losses += 1
        implausible = (
            relocalized or step_len > max(self.min_jump, self.max_speed * dt) or abs(dyaw) > 0.35 + 8.0 * dt
        )
        if implausible:
            p = np.array([px, py, pz])
            # The frame jumped: new = R(dyaw) old + offset, with the node itself (almost) still.
            expected = self.velocity * min(dt, self.extrapolation_max_s)
            r = rot_y(dyaw)
            offset = p - r @ (self.p_last + expected)
            self.p_consumed = r @ self.p_consumed + offset
            self.anchor_yaw = wrap_angle(self.anchor_yaw + dyaw)
            self.extra_pos_var += (0.3 * step_len) ** 2 + (self.loss_speed * dt if regained else 0.0) ** 2
            self.extra_yaw_var += 0.05**2 + (0.2 * abs(dyaw)) ** 2
            self.reset_pending = True
            self.resets += 1
            self._velocity_xyz = (0.0, 0.0, 0.0)
            self.path_since += float(np.linalg.norm(expected))
        else:
            if regained:
                self.extra_pos_var += (self.loss_speed * dt) ** 2
                self.extra_yaw_var += (0.02 * dt) ** 2
                self.reset_pending = self.reset_pending or dt > 1.0
            self.path_since += step_len
            if 0.0 < dt <= 0.5:
                self._velocity_xyz = (sx / dt, sy / dt, sz / dt)
            else:
                self._velocity_xyz = (0.0, 0.0, 0.0)
        self.tracking = True
        self.t_last, self.yaw_last, self.q_last = t, yaw, (qx, qy, qz, qw)
        self._p_last_xyz = (px, py, pz)

    @property
    def p_last(self) -> np.ndarray:
        """(3,) VIO position (m) of the last good sample."""
        return np.array(self._p_last_xyz)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) VIO velocity (m/s) of the last good step; zero after a reset or a long gap."""
        return np.array(self._velocity_xyz)

    @property
    def rotation_last(self) -> np.ndarray:
        """(3, 3) orientation of the last good sample (device -> VIO frame)."""
        return matrix_of_quaternion(*self.q_last)

    def position_at(self, t: float) -> np.ndarray:
        """(3,) VIO position (m) at time t: the last good sample, extrapolated at most extrapolation_max_s."""
        ahead = self._ahead(t)
        lx, ly, lz = self._p_last_xyz
        vx, vy, vz = self._velocity_xyz
        return np.array([lx + vx * ahead, ly + vy * ahead, lz + vz * ahead])

    def _ahead(self, t: float) -> float:
        """How far (s) the last good sample is extrapolated to time t: none while tracking is lost."""
        return min(max(t - self.t_last, 0.0), self.extrapolation_max_s) if self.tracking else 0.0

    def peek(self, t: float) -> np.ndarray:
        """(3,) displacement (anchored frame, m) since the last :meth:`take`, without consuming it."""
        if not self.started:
            return np.zeros(3)
        # rot_y(-anchor) @ (position_at(t) - p_consumed), on floats: an estimate peeks twice per frame.
        ahead = self._ahead(t)
        lx, ly, lz = self._p_last_xyz
        vx, vy, vz = self._velocity_xyz
        cx, cy, cz = self.p_consumed.tolist()
        dx, dy, dz = lx + vx * ahead - cx, ly + vy * ahead - cy, lz + vz * ahead - cz
        c, s = math.cos(self.anchor_yaw), math.sin(self.anchor_yaw)
        return np.array([c * dx - s * dz, dy, s * dx + c * dz])

    def take(self, t: float) -> Displacement:
        """Consume the displacement up to time ``t`` (s)."""
        p_est = self.position_at(t)
        # The rotation stays numpy's (its product does not round as three float expressions do); the
        # norms are sqrt(x x + y y + z z) in floats, which is what np.linalg.norm computes for 3 values.
        d = rot_y(-self.anchor_yaw) @ (p_est - self.p_consumed) if self.started else np.zeros(3)
        (ex, ey, ez), (lx, ly, lz) = p_est.tolist(), self._p_last_xyz
        ax, ay, az = ex - lx, ey - ly, ez - lz
        ahead = math.sqrt(ax * ax + ay * ay + az * az)
        dx, dy, dz = d.tolist()
        path = max(self.path_since + ahead - self.extrapolated_len, math.sqrt(dx * dx + dy * dy + dz * dz))
        out = Displacement(
            d=d,
            path_m=path,
            dt_s=max(t - self.t_consumed, 0.0) if math.isfinite(self.t_consumed) else 0.0,
            extra_pos_var=self.extra_pos_var,
            extra_yaw_var=self.extra_yaw_var,
            reset=self.reset_pending,
        )
        self.p_consumed = p_est
        self.t_consumed = max(t, self.t_consumed)
        self.path_since = 0.0
        self.extrapolated_len = ahead
        self.extra_pos_var = 0.0
        self.extra_yaw_var = 0.0
        self.reset_pending = False
        return out

    def snapshot(self) -> tuple:
        return (
            self.anchor_yaw, self.t_last, self.p_last, self.yaw_last, self.q_last,
            self.velocity, self.p_consumed.copy(), self.t_consumed, self.path_since,
            self.extrapolated_len, self.extra_pos_var, self.extra_yaw_var, self.reset_pending,
            self.tracking, self.resets, self.tracking_losses, self.samples,
        )
