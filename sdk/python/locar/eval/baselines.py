"""The paper's two baselines (design.md 3.4): ``vio-only`` and ``oracle``.

Both are *absolute* methods: each node is placed in the world frame, and the relative pose of a target
follows from the two absolute estimates (target position in the display's estimated camera frame).

- ``vio-only``: dead reckoning. Each node's VIO is aligned to the world once, with its ground-truth pose
  at its first instant t0 (position + yaw; VIO is gravity-aligned so pitch/roll need no alignment), and then
  follows its VIO alone. Static tags do not move, so their known start pose stays exact.
- ``oracle``: UWB-VIO with fixed beacons at known positions. Each mobile node runs a particle filter over
  its world pose ``(x, y, z, theta)`` (theta = yaw of its VIO frame in the world) driven by its VIO motion
  and corrected by its ranges to beacons; built from the estimator's own models in :mod:`locar.core`.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from locar.eval.geometry import Trajectory, quat_to_matrix, trajectories, yaw_matrix, yaw_of_matrix
from locar.eval.methods import EvalContext, MethodRun
from locar.eval.plan import EvalPlan
from locar.io.model import Recording

log = logging.getLogger(__name__)


def align_vio_to_world(vio: Trajectory, gt: Trajectory) -> tuple[float, float, np.ndarray, np.ndarray] | None:
    """The rigid alignment of a VIO track to the world at the first instant both exist.

    Returns ``(t0, yaw, vio_position_t0 (3,), world_position_t0 (3,))`` such that
    ``world(t) = R_y(yaw) (vio(t) - vio_position_t0) + world_position_t0`` and
    ``R_world(t) = R_y(yaw) R_vio(t)``; None when the two never overlap.
    """
    if len(vio) == 0 or len(gt) == 0:
        return None
    candidates = gt.t[(gt.t >= vio.start) & (gt.t <= vio.end)]
    if candidates.size == 0:
        return None
    t0 = float(candidates[0])
    p_vio, q_vio = vio.at(np.array([t0]))
    p_gt, q_gt = gt.at(np.array([t0]))
    r_rel = quat_to_matrix(q_gt[0]) @ quat_to_matrix(q_vio[0]).T
    return t0, float(yaw_of_matrix(r_rel)), p_vio[0], p_gt[0]


def dead_reckon(vio: Trajectory, alignment, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses (M, 3) and rotation matrices (M, 3, 3) of an aligned VIO track at ``times`` (M,);
    NaN outside the VIO span."""
    _, yaw, p_vio0, p_world0 = alignment
    pos, quat = vio.at(times)
    r_yaw = yaw_matrix(yaw)
    world_pos = (pos - p_vio0) @ r_yaw.T + p_world0
    rot = np.full((times.size, 3, 3), np.nan)
    ok = np.all(np.isfinite(quat), axis=1)
    if ok.any():
        rot[ok] = r_yaw @ quat_to_matrix(quat[ok])
    return world_pos, rot


def _camera_frame_from_rotations(d_pos: np.ndarray, d_rot: np.ndarray, g_pos: np.ndarray) -> np.ndarray:
    return np.einsum("nji,nj->ni", d_rot, g_pos - d_pos)


def run_vio_only(recording: Recording, plan: EvalPlan, context: EvalContext) -> MethodRun:
    """Dead-reckoning baseline (see the module docstring)."""
    started = time.process_time()
    vio = trajectories(recording.vio)
    gt = trajectories(recording.groundtruth)
    kinds = {n.id: n.kind for n in recording.nodes}
    alignment = {}
    for node in vio:
        if node in gt:
            alignment[node] = align_vio_to_world(vio[node], gt[node])
    est = np.full((len(plan), 3), np.nan)
    notes = []
    for d in plan.displays:
        if alignment.get(d) is None:
            notes.append(f"display {d} has no VIO overlapping its ground truth: not estimated")
            continue
        rows = plan.rows_of(d)
        d_pos, d_rot = dead_reckon(vio[d], alignment[d], plan.t[rows])
        g_pos = np.full((rows.size, 3), np.nan)
        targets = plan.target[rows]
        for g in sorted(set(targets.tolist())):
            sel = targets == g
            if kinds.get(g) == "static":
                g_pos[sel] = plan.target_position[rows[sel]]  # known start pose; a tag never moves
            elif alignment.get(g) is not None:
                g_pos[sel] = dead_reckon(vio[g], alignment[g], plan.t[rows[sel]])[0]
        est[rows] = _camera_frame_from_rotations(d_pos, d_rot, g_pos)
    displays = plan.displays
    session = recording.duration_s * max(len(displays), 1)
    return MethodRun(est, time.process_time() - started, session, tuple(notes))


# ---------------------------------------------------------------------------------------------- oracle

ORACLE_PARTICLES = 2000
# Consecutive range updates whose best particle explains the range this badly (log-likelihood) before the
# oracle re-initializes a node from the current range shell (it lost track, e.g. after a VIO jump).
ORACLE_LOST_LOGLIK = -12.0
ORACLE_LOST_UPDATES = 8
# ...or when the weighted-mean pose explains the last ORACLE_CHECK_RANGES ranges badly: more than
# ORACLE_LOST_SHORT_FRACTION of them read shorter than predicted by ORACLE_LOST_SHORT_M (impossible for a
# right pose: NLOS only adds distance), or their median reads longer by ORACLE_LOST_LONG_M.
ORACLE_LOST_SHORT_M = 0.6
ORACLE_LOST_SHORT_FRACTION = 0.3
ORACLE_LOST_LONG_M = 2.5
ORACLE_CHECK_RANGES = 30
# Initialization: a motion-compensated least-squares fix of (x, y, z, theta) from the ranges of the last
# ORACLE_INIT_WINDOW_S seconds, once there are ORACLE_INIT_RANGES of them to ORACLE_INIT_ANCHORS distinct
# anchors (static nodes: ORACLE_STATIC_ANCHORS, no motion), accepted when its median residual is small.
ORACLE_INIT_WINDOW_S = 20.0
ORACLE_INIT_RANGES = 12
ORACLE_INIT_ANCHORS = 2
ORACLE_INIT_MIN_PATH_M = 5.0  # with only two anchors, the node's own motion must fill in the geometry
ORACLE_STATIC_ANCHORS = 4
ORACLE_FIT_EVERY_S = 1.0
ORACLE_FIT_PATIENCE_S = 20.0  # after this long without a least-squares fix, initialize on the range shell
ORACLE_SHELL_FACTOR = 10
ORACLE_INIT_PER_ANCHOR = 3
ORACLE_INIT_MAX_MEDIAN_M = 0.3
# Ranges longer than the anchors' extent plus this are gross outliers (DW1000 jumps to 45-254 m).
ORACLE_RANGE_MARGIN_M = 35.0


def trilaterate(anchors: np.ndarray, ranges: np.ndarray, iterations: int = 15) -> np.ndarray:
    """Least-squares position (3,) from anchors (R, 3) m and ranges (R,) m.

    Gauss-Newton started at the anchors' centroid lowered by 1 m (a planar anchor set then resolves below
    its plane, where hand-held devices are). Robust to NLOS: while more than four ranges remain and one reads
    over 0.5 m longer than the fit, the worst such range is dropped and the fit repeated (walls only ever
    add distance)."""
    anchors = np.asarray(anchors, dtype=float)
    ranges = np.asarray(ranges, dtype=float)
    keep = np.ones(ranges.size, dtype=bool)
    while True:
        x = _gauss_newton(anchors[keep], ranges[keep], iterations)
        res = ranges - np.linalg.norm(anchors - x, axis=1)
        res[~keep] = -np.inf
        worst = int(np.argmax(res))
        if keep.sum() <= 4 or res[worst] <= 0.5:
            return x
        keep[worst] = False


def _gauss_newton(anchors: np.ndarray, ranges: np.ndarray, iterations: int) -> np.ndarray:
    x = anchors.mean(axis=0) - np.array([0.0, 1.0, 0.0])
    for _ in range(iterations):
        diff = x - anchors
        dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-6)
        res = dist - ranges
        jac = diff / dist[:, None]
        step, *_ = np.linalg.lstsq(jac.T @ jac + 1e-6 * np.eye(3), jac.T @ res, rcond=None)
        x = x - step
        if np.linalg.norm(step) < 1e-4:
            break
    return x


def fit_pose(anchors: np.ndarray, ranges: np.ndarray, offsets: np.ndarray, iterations: int = 20):
    """Motion-compensated fix: position p (3,) and heading theta of a node at the reference time from ranges
    (R,) m to anchors (R, 3) m taken when the node was at ``p + R_y(theta) offsets[i]`` (offsets (R, 3): the
    node's VIO displacement from the reference time to each range, in its anchored frame).

    Gauss-Newton, run in parallel from 8 headings x (below the anchors' centroid and below each anchor);
    residuals beyond 0.5 m down-weighted. Returns ``(p, theta, score)`` of the best start, score = median
    |residual| (inf when under 60 % of the ranges fit within 0.5 m)."""
    anchors = np.asarray(anchors, dtype=float)
    ranges = np.asarray(ranges, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    moved = float(np.max(np.linalg.norm(offsets, axis=1))) if offsets.size else 0.0
    use_heading = moved >= 0.3
    headings = np.linspace(-np.pi, np.pi, 8, endpoint=False) if use_heading else np.zeros(1)
    below = np.array([0.0, 1.0, 0.0])
    centers = np.vstack([anchors.mean(axis=0) - below, np.unique(anchors, axis=0) - below])
    x = np.array([np.append(c, h) for c in centers for h in headings])  # (S, 4)
    ox, oy, oz = offsets[:, 0], offsets[:, 1], offsets[:, 2]

    def residuals(x):
        c, s = np.cos(x[:, 3:4]), np.sin(x[:, 3:4])
        pos = np.stack([x[:, 0:1] + ox * c + oz * s, x[:, 1:2] + oy, x[:, 2:3] + oz * c - ox * s], axis=2)
        diff = pos - anchors[None]  # (S, R, 3)
        dist = np.maximum(np.linalg.norm(diff, axis=2), 1e-6)
        return dist - ranges[None], diff / dist[..., None], c, s

    for _ in range(iterations):
        res, u, c, s = residuals(x)
        dtheta = u[..., 0] * (-ox * s + oz * c) + u[..., 2] * (-oz * s - ox * c)
        jac = np.concatenate([u, (dtheta if use_heading else 0.0 * dtheta)[..., None]], axis=2)  # (S, R, 4)
        w = np.where(np.abs(res) <= 0.5, 1.0, 0.5 / np.maximum(np.abs(res), 1e-9))
        jw = jac * w[..., None]
        normal = np.einsum("sri,srj->sij", jw, jac) + 1e-6 * np.eye(4)
        step = np.linalg.solve(normal, np.einsum("sri,sr->si", jw, res)[..., None])[..., 0]
        x = x - step
        if np.max(np.abs(step)) < 1e-4:
            break
    res, _, _, _ = residuals(x)
    abs_res = np.abs(res)
    score = np.where(np.mean(abs_res < 0.5, axis=1) >= 0.6, np.median(abs_res, axis=1), np.inf)
    best = int(np.argmin(score))
    if not np.isfinite(score[best]):
        return None, 0.0, np.inf
    # Anchors on one level leave a mirror ambiguity about their plane (the same ranges from above and
    # below it): among fits as good as the best, take the lowest, since devices are carried below
    # ceiling- or wall-mounted anchors.
    near = np.flatnonzero(score <= score[best] + 0.05)
    best = int(near[np.argmin(x[near, 1])])
    return x[best, :3].copy(), float(np.arctan2(np.sin(x[best, 3]), np.cos(x[best, 3]))), float(score[best])


class _WorldPoseFilter:
    """Particle filter over one node's world pose ``(x, y, z, theta, bias)`` from the estimator's models:
    :class:`locar.core.motion.NodeTrack` accumulates the node's VIO, ``move_target_particles`` moves the
    particles (theta = yaw of the node's anchored VIO frame in the world), the configured range likelihood
    weighs ranges to anchors with known positions, and the core's systematic resampling + roughening keep
    the set healthy. ``static`` nodes do not move (and have no frame)."""

    def __init__(self, config, n: int, rng: np.random.Generator, static: bool = False) -> None:
        from locar.core.motion import NodeTrack
        from locar.core.noise import normal_table
        from locar.core.range_models import build_range_likelihood
        from locar.core.resampling import resampling_scheme, uniforms_needed

        self.config = config
        self.n = n
        self.rng = rng
        self.static = static
        self.likelihood = build_range_likelihood(config)
        self.noise_table = normal_table(rng)  # the estimator's table-driven kernel noise, from our Generator
        self.scheme = resampling_scheme(config.resampling)
        self.n_uniforms = uniforms_needed(self.scheme, n)
        self.track = None if static else NodeTrack(
            max_speed=config.vio_max_speed_mps, min_jump=config.vio_reset_min_jump_m,
            loss_speed=config.tracking_loss_speed_mps, extrapolation_max_s=config.extrapolation_max_s,
        )
        self.buffer: list[tuple[float, np.ndarray, float, np.ndarray]] = []  # t, anchor, z, VIO position
        self.waiting_since: float | None = None
        self.last_fit_t = -np.inf
        self.parts: np.ndarray | None = None
        self.logw = np.full((1, n), -np.log(n))
        self.lost = 0
        self.resets = 0
        self.recent_residuals: list[float] = []
        self.tempering: dict[tuple, object] = {}
        self.path_since_anchor: dict[tuple, float] = {}

    @property
    def initialized(self) -> bool:
        return self.parts is not None

    def add_vio(self, t: float, position, orientation) -> None:
        if self.track is not None:
            self.track.add(t, np.asarray(position, dtype=float), np.asarray(orientation, dtype=float), True)

    def _anchored_position(self) -> np.ndarray:
        """The node's latest VIO position in its anchored frame (m); zeros for static nodes."""
        if self.track is None:
            return np.zeros(3)
        return yaw_matrix(-self.track.anchor_yaw) @ self.track.p_last

    def _initialize_shell(self, anchor: np.ndarray, z: float) -> None:
        """Global initialization from one range: ORACLE_SHELL_FACTOR * n particles on the range shell
        around the anchor (uniform elevation, theta uniform); the first resampling shrinks the set to n."""
        from locar.core.initialization import sample_shell

        n_init = self.n * ORACLE_SHELL_FACTOR
        self.parts = sample_shell(self.rng, anchor[None, :].astype(float), n_init, z - self.likelihood.offset_m,
                                  self.config.replace(height_prior="none"), static=self.static)
        self.logw = np.full((1, n_init), -np.log(n_init))
        if self.track is not None:
            self.track.take(self.track.t_last)

    def _initialize(self, t: float) -> bool:
        """Place the particles from the buffered ranges (see ``fit_pose``); False while not possible yet."""
        window = np.inf if self.static else ORACLE_INIT_WINDOW_S
        self.buffer = [b for b in self.buffer if t - b[0] <= window]
        if len(self.buffer) < ORACLE_INIT_RANGES:
            return False
        anchors = np.array([b[1] for b in self.buffer])
        need = ORACLE_STATIC_ANCHORS if self.static else ORACLE_INIT_ANCHORS
        # Count only anchors seen at least ORACLE_INIT_PER_ANCHOR times: one stray range to a second anchor
        # does not make a geometry.
        _, counts = np.unique(np.round(anchors, 3), axis=0, return_counts=True)
        distinct = int(np.sum(counts >= ORACLE_INIT_PER_ANCHOR))
        if distinct < need:
            return False
        z = np.array([b[2] for b in self.buffer]) - self.likelihood.offset_m
        here = self._anchored_position()
        offsets = np.array([b[3] for b in self.buffer]) - here
        path = float(np.sum(np.linalg.norm(np.diff(offsets, axis=0), axis=1))) if len(offsets) > 1 else 0.0
        if not self.static and distinct < 3 and path < ORACLE_INIT_MIN_PATH_M:
            return False
        if t - self.last_fit_t < ORACLE_FIT_EVERY_S:
            return False
        self.last_fit_t = t
        p, theta, med = fit_pose(anchors, z, offsets)
        if p is None or med > ORACLE_INIT_MAX_MEDIAN_M:
            return False
        spread = max(0.3, 2.0 * self.config.range_sigma_m)
        parts = np.zeros((1, self.n, 5), dtype=np.float32)
        parts[0, :, :3] = p + self.rng.normal(0.0, spread, (self.n, 3))
        parts[0, :, 3] = 0.0 if self.static else theta + self.rng.normal(0.0, 0.3, self.n)
        self.parts = parts
        self.logw = np.full((1, self.n), -np.log(self.n))
        self.buffer = []
        if self.track is not None:
            self.track.take(self.track.t_last)  # motion before the fix is not needed
        return True

    def add_range(self, t: float, anchor: np.ndarray, z: float) -> None:
        from locar.core.motion import motion_noise, move_target_particles
        from locar.core.noise import kernel_seed
        from locar.core.resampling import ess_of_logweights, normalize_logweights, resample_rows, roughen_rows

        if self.parts is None:
            if self.track is None or self.track.started:
                if self.waiting_since is None:
                    self.waiting_since = t
                self.buffer.append((t, np.asarray(anchor, dtype=float), float(z), self._anchored_position()))
                if self._initialize(t):
                    self.waiting_since = None
                elif t - self.waiting_since > ORACLE_FIT_PATIENCE_S:
                    # The geometry never allowed a fix (one anchor in reach): fall back to a global
                    # shell initialization and let the filter sort the modes out.
                    self._initialize_shell(np.asarray(anchor, dtype=float), float(z))
                    self.buffer = []
                    self.waiting_since = None
            return
        cfg = self.config
        if self.track is not None and self.track.started:
            disp = self.track.take(t)
            sp, st = motion_noise(
                disp.path_m, disp.dt_s, sigma_per_sqrt_m=cfg.vio_sigma_per_sqrt_m,
                sigma_per_sqrt_s=cfg.vio_sigma_per_sqrt_s, yaw_sigma_per_sqrt_s=cfg.vio_yaw_sigma_per_sqrt_s,
                yaw_sigma_per_sqrt_m=cfg.vio_yaw_sigma_per_sqrt_m, extra_pos_var=disp.extra_pos_var,
                extra_yaw_var=disp.extra_yaw_var,
            )
            move_target_particles(
                self.parts, disp.d.astype(np.float64), sp, sp * cfg.vio_vertical_noise_ratio, st, 0.0,
                self.noise_table, kernel_seed(self.rng),
            )
            for key in self.path_since_anchor:
                self.path_since_anchor[key] += disp.path_m
        offset = self.parts[0, :, :3].astype(np.float64) - anchor[None, :]
        residual = z - self.likelihood.offset_m - np.linalg.norm(offset, axis=1)
        # The estimator's range model, slabs included: the vertical offset picks the floors crossed.
        loglik = self.likelihood.logpdf_vertical(residual, offset[:, 1])
        if float(loglik.max()) < ORACLE_LOST_LOGLIK:
            self.lost += 1
            if self.lost >= ORACLE_LOST_UPDATES:
                # Lost track (e.g. after a VIO jump): start again from a fresh least-squares fix.
                self.resets += 1
                self.lost = 0
                self.parts = None
                self.buffer = []
            return
        self.lost = 0
        w = np.exp(self.logw[0] - self.logw[0].max())
        mean_residual = float(residual @ w / w.sum())
        self.recent_residuals.append(mean_residual)
        if len(self.recent_residuals) >= ORACLE_CHECK_RANGES:
            # Walls and floors only ever lengthen a range, so a right pose sees residuals (range minus
            # predicted) above -noise, however much NLOS there is; many clearly negative residuals, or
            # a median beyond any plausible NLOS excess, mean the pose is wrong.
            recent = np.asarray(self.recent_residuals)
            bad = (np.mean(recent < -ORACLE_LOST_SHORT_M) > ORACLE_LOST_SHORT_FRACTION
                   or float(np.median(recent)) > ORACLE_LOST_LONG_M)
            self.recent_residuals = []
            if bad:
                self.resets += 1
                self.parts = None
                self.buffer = []
                return
        key = tuple(np.round(anchor, 3))
        tempering = self.tempering.get(key)
        if tempering is None:
            from locar.core.range_models import PairTempering

            tempering = self.tempering[key] = PairTempering(
                cfg.range_correlation_s, cfg.range_decorrelation_m, cfg.tempering_min_exponent, cfg.range_tempering
            )
        alpha = tempering.exponent(t, self.path_since_anchor.get(key, 0.0))
        self.path_since_anchor[key] = 0.0
        row = self.logw[0]
        row += alpha * loglik
        normalize_logweights(row)
        n_now = self.parts.shape[1]
        if ess_of_logweights(row) < cfg.resample_threshold * min(n_now, self.n):
            rows = np.zeros(1, dtype=np.int64)
            uniforms = self.rng.random((1, self.n_uniforms))
            if n_now != self.n:
                out_parts = np.empty((1, self.n, self.parts.shape[2]), dtype=self.parts.dtype)
                out_logw = np.empty((1, self.n))
                resample_rows(self.parts, self.logw, rows, self.scheme, uniforms, out_parts, out_logw)
                self.parts, self.logw = out_parts, out_logw
            else:
                resample_rows(self.parts, self.logw, rows, self.scheme, uniforms, self.parts, self.logw)
            roughen_rows(self.parts, rows, cfg.roughening, cfg.roughening_min_m,
                         0.0 if self.static else cfg.roughening_min_rad, 0.0, False, self.noise_table,
                         kernel_seed(self.rng))
            if self.static:
                self.parts[..., 3] = 0.0

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and camera rotation (3, 3) at ``t`` (after feeding VIO up to ``t``); NaN when
        not initialized."""
        if self.parts is None:
            return np.full(3, np.nan), np.full((3, 3), np.nan)
        w = np.exp(self.logw[0] - self.logw[0].max())
        w /= w.sum()
        p = self.parts[0, :, :3].astype(np.float64)
        theta = self.parts[0, :, 3].astype(np.float64)
        if self.track is None:
            return w @ p, np.full((3, 3), np.nan)
        d = self.track.peek(t)
        c, s = np.cos(theta), np.sin(theta)
        moved = p + np.stack([d[0] * c + d[2] * s, np.full_like(c, d[1]), d[2] * c - d[0] * s], axis=1)
        mean_theta = float(np.arctan2(w @ s, w @ c))
        rot = yaw_matrix(mean_theta) @ yaw_matrix(-self.track.anchor_yaw) @ self.track.rotation_last
        return w @ moved, rot


def _node_ranges(recording: Recording, node: str, anchors: dict[str, np.ndarray], max_range: float = np.inf):
    """Ranges (at most ``max_range``) between ``node`` and any of ``anchors``: times (R,), anchor ids (R,),
    ranges (R,)."""
    r = recording.ranges
    peer = np.where(r.initiator == node, r.responder, r.initiator)
    mask = ((r.initiator == node) | (r.responder == node)) & np.isin(peer, list(anchors)) & (r.range_m <= max_range)
    return r.t[mask], peer[mask], r.range_m[mask]


def _run_world_filter(filt: _WorldPoseFilter, vio: Trajectory | None, r_t, r_anchor_pos, r_z, queries: np.ndarray):
    """Feed VIO (time order), ranges and queries to one world-pose filter. Returns positions (Q, 3) and
    rotations (Q, 3, 3) at ``queries`` (sorted, unique)."""
    q_pos = np.full((queries.size, 3), np.nan)
    q_rot = np.full((queries.size, 3, 3), np.nan)
    events = np.concatenate([r_t, queries])
    kind = np.concatenate([np.zeros(r_t.size, dtype=np.int8), np.ones(queries.size, dtype=np.int8)])
    index = np.concatenate([np.arange(r_t.size), np.arange(queries.size)])
    order = np.lexsort((kind, events))
    vt = vio.t if vio is not None else np.zeros(0)
    vp = vio.position.tolist() if vio is not None else []
    vq = vio.orientation.tolist() if vio is not None else []
    iv = 0
    for e in order:
        t = float(events[e])
        while iv < vt.size and vt[iv] <= t:
            filt.add_vio(float(vt[iv]), vp[iv], vq[iv])
            iv += 1
        if kind[e] == 0:
            i = index[e]
            filt.add_range(t, r_anchor_pos[i], float(r_z[i]))
        else:
            q_pos[index[e]], q_rot[index[e]] = filt.pose(t)
    return q_pos, q_rot


def run_oracle(recording: Recording, plan: EvalPlan, context: EvalContext) -> MethodRun:
    """UWB-VIO oracle (see the module docstring). Static tags are localized the same way from their ranges
    to beacons; a tag that never ranged a beacon is localized from its ranges to the oracle's own estimates
    of the mobile nodes."""
    from locar.core.config import FilterConfig

    from locar.eval.replay import stream_seed

    config = context.filter_config if context.filter_config is not None else FilterConfig()
    n_particles = int(context.oracle_particles)
    beacons = {n.id: np.asarray(n.position, dtype=float) for n in recording.nodes
               if n.kind == "beacon" and n.position is not None}
    kinds = {n.id: n.kind for n in recording.nodes}
    if beacons:
        pts = np.array(list(beacons.values()))
        max_range = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) + ORACLE_RANGE_MARGIN_M
    else:
        max_range = np.inf
    vio = trajectories(recording.vio)
    needed = sorted(set(plan.display.tolist()) | set(plan.target.tolist()))
    mobile = [n for n in needed if kinds.get(n) == "mobile"]
    static = [n for n in needed if kinds.get(n) == "static"]
    world: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # node -> (query times, pos, rot)
    history: dict[str, Trajectory] = {}
    cpu = 0.0
    notes: list[str] = []
    resets = {}
    for index, node in enumerate(sorted(kinds)):
        if node not in mobile:
            continue
        started = time.process_time()
        rows = (plan.display == node) | (plan.target == node)
        queries = np.unique(plan.t[rows])
        r_t, r_peer, r_z = _node_ranges(recording, node, beacons, max_range)
        # Also estimate on a 1 s grid, so static tags can use this node as a moving anchor.
        grid = np.arange(np.floor(recording.start_time), recording.start_time + recording.duration_s + 1.0, 1.0)
        all_q = np.unique(np.concatenate([queries, grid]))
        filt = _WorldPoseFilter(config, n_particles, np.random.default_rng(stream_seed(context.seed, index, 7)))
        pos, rot = _run_world_filter(filt, vio.get(node), r_t, np.array([beacons[p] for p in r_peer]).reshape(-1, 3),
                                     r_z, all_q)
        cpu += time.process_time() - started
        sel = np.searchsorted(all_q, queries)
        world[node] = (queries, pos[sel], rot[sel])
        ok = np.all(np.isfinite(pos), axis=1)
        if ok.any():
            history[node] = Trajectory.from_arrays(all_q[ok], pos[ok], np.tile([0.0, 0.0, 0.0, 1.0], (ok.sum(), 1)))
        if r_t.size == 0:
            notes.append(f"{node} never ranged a beacon: not localized")
        resets[node] = filt.resets
    for index, node in enumerate(static):
        started = time.process_time()
        r_t, r_peer, r_z = _node_ranges(recording, node, beacons, max_range)
        if r_t.size >= 10:
            anchor_pos = np.array([beacons[p] for p in r_peer]).reshape(-1, 3)
        else:
            movers = {m: np.zeros(3) for m in history}
            r_t, r_peer, r_z = _node_ranges(recording, node, movers, max_range)
            anchor_pos = np.full((r_t.size, 3), np.nan)
            for m, traj in history.items():
                sel = r_peer == m
                anchor_pos[sel] = traj.at(r_t[sel])[0]
            ok = np.all(np.isfinite(anchor_pos), axis=1)
            r_t, r_z, anchor_pos = r_t[ok], r_z[ok], anchor_pos[ok]
            notes.append(f"static {node}: localized from ranges to the oracle's mobile estimates (no beacon ranges)")
        queries = np.unique(plan.t[plan.target == node])
        filt = _WorldPoseFilter(config, n_particles, np.random.default_rng(stream_seed(context.seed, 1000 + index, 7)),
                                static=True)
        pos, rot = _run_world_filter(filt, None, r_t, anchor_pos, r_z, queries)
        cpu += time.process_time() - started
        world[node] = (queries, pos, rot)
    est = np.full((len(plan), 3), np.nan)
    for d in plan.displays:
        if d not in world:
            continue
        dq, dpos, drot = world[d]
        rows = plan.rows_of(d)
        for g in sorted(set(plan.target[rows].tolist())):
            if g not in world:
                continue
            sub = rows[plan.target[rows] == g]
            gq, gpos, _ = world[g]
            di = np.searchsorted(dq, plan.t[sub])
            gi = np.searchsorted(gq, plan.t[sub])
            est[sub] = _camera_frame_from_rotations(dpos[di], drot[di], gpos[gi])
    session = recording.duration_s * max(len(plan.displays), 1)
    return MethodRun(est, cpu, session, tuple(notes), extras={"reinitializations": resets,
                                                              "particles": n_particles})
