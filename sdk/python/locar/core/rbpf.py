"""The collaborative Rao-Blackwellized particle filter (paper 4.2, design.md 3.2) and its kernels.

State, internal frame (the display's VIO frame re-anchored at its first heading, see ``motion``):

- display particles: ``display_pos`` (M, 3) float64, log-weights ``display_logw`` (M,), normalised;
- per target i: ``parts`` (M, K_i, 7) float32 (x, y, z, theta, bias, drift rate u_x, u_z; see
  ``motion.STATE_DIM``), log-weights ``logw`` (M, K_i) float64, normalised per display particle (row).

A range z to target i at time t: move the display particles by the display's VIO since the previous range
(any target), move target i's particles by its VIO since *its* previous range (lazy motion: other targets
wait, which is exact because, given the display, they are independent of it), then inside every display
particle m update the target weights w_mk *= p(z | V_mk, D_m)^alpha and multiply the display weight
W_m *= sum_k w_mk p(z | V_mk, D_m)^alpha (the set's marginal likelihood). Sets and display particles are
resampled when their ESS/N drops below the threshold; display resampling copies the target sets.
A range between two targets (a teammate's, :meth:`CollaborativeRBPF.update_between`) reweights each of the
two sets against draws of the other's set inside the same display particle.

The ``independent`` baseline is this class with M = 1 and no display noise: the display is its VIO, and
each target set is then an ordinary, independent particle filter with K particles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from locar.core.noise import kernel_seed, normal_table, xorshift_step

from locar.core.config import FilterConfig
from locar.core.initialization import build_height_prior, sample_shell
from locar.core.motion import STATE_DIM, Displacement, drift_particles, motion_noise, move_target_particles
from locar.core.range_models import (
    MODEL_PAPER, PairTempering, build_range_likelihood, range_loglik_vertical,
)
from locar.core.reseed import _window_cost, best_hypotheses, even_subsample, team_search
from locar.core.resampling import (
    normalize_logweights,
    resample_rows,
    resampling_scheme,
    roughen_rows,
    uniforms_needed,
)


def _bias_prior(rng: np.random.Generator, config: FilterConfig, size) -> np.ndarray:
    """Draws of one node's share of a pair's range bias: half exactly 0 (calibrated boards must not lose
    accuracy), half uniform on [0, range_bias_prior_max_m / 2]."""
    values = rng.uniform(0.0, 0.5 * config.range_bias_prior_max_m, size=size)
    return np.where(rng.random(size) < 0.5, 0.0, values)


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@njit(cache=True, nogil=True)
def _normalize_row(logw, m, mx, marginal, ess):
    """Normalise row m of logw (its maximum is mx) in place; marginal[m] = the row's log-sum-exp before
    normalising, ess[m] = its effective sample size."""
    k_count = logw.shape[1]
    s = 0.0
    s2 = 0.0
    for k in range(k_count):
        w = math.exp(logw[m, k] - mx)
        s += w
        s2 += w * w
    lse = mx + math.log(s)
    marginal[m] = lse
    for k in range(k_count):
        logw[m, k] -= lse
    ess[m] = s * s / s2


@njit(cache=True, nogil=True)
def range_update_kernel(
    parts, logw, display_pos, display_bias, z, model_id, params, tables, inv_slab_height, alpha, h_params,
    h_table, h_weight, y_lo, y_hi, y_penalty, marginal, ess
):
    """Weight update of one target's sets for one range (in place).

    parts (M, K, STATE_DIM) float32; logw (M, K) float64 normalised per row; display_pos (M, 3) float64;
    display_bias (M,) the display particles' own range-bias share (m, zeros unless self-calibrating);
    z: range (m) minus the configured constant bias; model_id, params, tables, inv_slab_height: the range likelihood
    (:class:`~locar.core.range_models.RangeLikelihood`); alpha: tempering exponent; h_*: height prior table
    and its exponent; a particle whose vertical offset to the display lies outside [y_lo, y_hi] (the floor
    levels the building allows, see ``floor_constraint``) loses y_penalty nats. Writes marginal (M,) = log sum_k w_mk p(z|mk)^alpha (+ height term) and ess (M,).

    The two table reads are :func:`~locar.core.range_models.range_loglik_vertical` and
    :func:`~locar.core.range_models.range_loglik` written out (the same operations, so the same bits;
    a test holds them equal). Inlined as calls, each would pass its arrays to the inlined body, and
    numba's reference-count pruning does not remove those counts once both reads share this loop: four
    atomic reference-count calls per particle, measured as a third of the kernel's time.
    """
    m_count, k_count = parts.shape[0], parts.shape[1]
    paper = model_id == MODEL_PAPER
    last_row = tables.shape[0] - 1
    n_table = tables.shape[1]
    n_height = h_table.shape[0]
    for m in range(m_count):
        d0 = display_pos[m, 0]
        d1 = display_pos[m, 1]
        d2 = display_pos[m, 2]
        zm = z - display_bias[m]
        mx = -np.inf
        for k in range(k_count):
            dx = parts[m, k, 0] - d0
            dy = parts[m, k, 1] - d1
            dz = parts[m, k, 2] - d2
            predicted = math.sqrt(dx * dx + dy * dy + dz * dz)
            e = zm - predicted - parts[m, k, 4]
            if paper:
                range_ll = params[1] if abs(e) <= params[0] else params[2]
            else:
                # max(.., 0) and "not x > 0": a NaN (int(NaN) is the most negative int) reads an edge of
                # the table instead of memory before it; finite inputs read what they always read.
                row = min(max(int(abs(dy) * inv_slab_height + 0.5), 0), last_row)
                x = (e - params[0]) * params[1]
                if not x > 0.0:
                    range_ll = tables[row, 0]
                elif x >= n_table - 1:
                    range_ll = tables[row, n_table - 1]
                else:
                    i = int(x)
                    f = x - i
                    range_ll = tables[row, i] * (1.0 - f) + tables[row, i + 1] * f
            ll = alpha * range_ll
            if h_weight > 0.0:
                x = (dy - h_params[0]) * h_params[1]
                if not x > 0.0:
                    height_ll = h_table[0]
                elif x >= n_height - 1:
                    height_ll = h_table[n_height - 1]
                else:
                    i = int(x)
                    f = x - i
                    height_ll = h_table[i] * (1.0 - f) + h_table[i + 1] * f
                ll += h_weight * height_ll
            if dy < y_lo or dy > y_hi:
                ll -= y_penalty
            v = logw[m, k] + ll
            logw[m, k] = v
            if v > mx:
                mx = v
        _normalize_row(logw, m, mx, marginal, ess)


@njit(cache=True, nogil=True)
def estimate_kernel(parts, logw, display_logw, display_pos, d_target, d_display, moving, out):
    """Weighted moments of the display-to-target vector.

    The pending (not yet applied) displacements are added without noise: d_target (3,) in the target's
    anchored frame, rotated by each particle's theta when ``moving``; d_display (3,) internal frame.
    out (15,): [0:3] mean, [3:12] second moments E[r r^T] row-major, [12] E[cos theta], [13] E[sin theta],
    [14] E[bias].
    """
    for i in range(out.shape[0]):
        out[i] = 0.0
    m_count, k_count = parts.shape[0], parts.shape[1]
    for m in range(m_count):
        wm = math.exp(display_logw[m])
        if wm == 0.0:
            continue
        e0 = display_pos[m, 0] + d_display[0]
        e1 = display_pos[m, 1] + d_display[1]
        e2 = display_pos[m, 2] + d_display[2]
        for k in range(k_count):
            w = wm * math.exp(logw[m, k])
            th = parts[m, k, 3]
            c = math.cos(th)
            s = math.sin(th)
            x = parts[m, k, 0] - e0
            y = parts[m, k, 1] - e1
            z = parts[m, k, 2] - e2
            if moving:
                x += d_target[0] * c + d_target[2] * s
                y += d_target[1]
                z += d_target[2] * c - d_target[0] * s
            out[0] += w * x
            out[1] += w * y
            out[2] += w * z
            out[3] += w * x * x
            out[4] += w * x * y
            out[5] += w * x * z
            out[7] += w * y * y
            out[8] += w * y * z
            out[11] += w * z * z
            out[12] += w * c
            out[13] += w * s
            out[14] += w * parts[m, k, 4]
    out[6] = out[4]
    out[9] = out[5]
    out[10] = out[8]


@njit(cache=True, nogil=True)
def sample_set_positions(parts, logw, uniforms, out):
    """Per display particle m, draw S particles of a target set by systematic resampling.

    parts (M, K, STATE_DIM) float32, logw (M, K) normalised per row, uniforms (M,) in [0, 1); out (M, S, 4):
    (x, y, z, bias) of the drawn particles."""
    m_count, k_count = parts.shape[0], parts.shape[1]
    s_count = out.shape[1]
    for m in range(m_count):
        cumulative = math.exp(logw[m, 0])
        k = 0
        for s in range(s_count):
            u = (s + uniforms[m]) / s_count
            while cumulative < u and k < k_count - 1:
                k += 1
                cumulative += math.exp(logw[m, k])
            out[m, s, 0] = parts[m, k, 0]
            out[m, s, 1] = parts[m, k, 1]
            out[m, s, 2] = parts[m, k, 2]
            out[m, s, 3] = parts[m, k, 4]


@njit(cache=True, nogil=True)
def peer_range_kernel(parts, logw, others, z, model_id, params, tables, inv_slab_height, alpha, marginal, ess):
    """Weight update of one target's sets for a range z between it and another target (in place).

    Inside display particle m the other target's position is unknown but described by its own set there:
    the likelihood of particle k is the mean over S draws of that set (``others`` (M, S, 4): x, y, z, bias,
    from :func:`sample_set_positions`), p(z | V_k) ~ 1/S sum_s p(z - |V_k - O_s| - b_k - b_s), raised to
    alpha. Writes marginal (M,) = log sum_k w_mk p(z | V_mk)^alpha and ess (M,)."""
    m_count, k_count = parts.shape[0], parts.shape[1]
    s_count = others.shape[1]
    log_s = math.log(s_count)
    for m in range(m_count):
        mx = -np.inf
        for k in range(k_count):
            px = parts[m, k, 0]
            py = parts[m, k, 1]
            pz = parts[m, k, 2]
            zk = z - parts[m, k, 4]
            # Mean of the densities in the linear domain (the mixture's outlier floor keeps them far above
            # underflow; the floor on acc covers models without one).
            acc = 0.0
            for s in range(s_count):
                dx = px - others[m, s, 0]
                dy = py - others[m, s, 1]
                dz = pz - others[m, s, 2]
                acc += math.exp(range_loglik_vertical(
                    model_id, params, tables, inv_slab_height,
                    zk - others[m, s, 3] - math.sqrt(dx * dx + dy * dy + dz * dz), dy))
            v = logw[m, k] + alpha * (math.log(max(acc, 1e-300)) - log_s)
            logw[m, k] = v
            if v > mx:
                mx = v
        _normalize_row(logw, m, mx, marginal, ess)


HISTORY = 256  # ranges kept per target for window re-seeding
TEAM_HISTORY = 1024  # ranges kept (direct and teammates') for team re-seeding


@njit(cache=True, nogil=True)
def perturb_sets(parts, display_pos, sigma_pos, sigma_vertical, sigma_yaw, table, seed):
    """Widen every set around its display particle (in place): rotate each relative position by a
    heading error d ~ N(0, sigma_yaw) about +y (adding d to theta) and jitter it by N(0, sigma_pos^2)
    (sigma_vertical for y). parts (M, K, STATE_DIM) float32, display_pos (M, 3); table/seed: noise source."""
    m_count, k_count = parts.shape[0], parts.shape[1]
    state = np.uint64(seed) | np.uint64(1)
    mask = np.uint64(table.shape[0] - 1)
    for m in range(m_count):
        for k in range(k_count):
            state, r = xorshift_step(state)
            delta = sigma_yaw * table[r & mask]
            c = math.cos(delta)
            s = math.sin(delta)
            rx = parts[m, k, 0] - display_pos[m, 0]
            rz = parts[m, k, 2] - display_pos[m, 2]
            parts[m, k, 0] = display_pos[m, 0] + rx * c + rz * s + sigma_pos * table[(r >> np.uint64(48)) & mask]
            parts[m, k, 1] += sigma_vertical * table[(r >> np.uint64(32)) & mask]
            parts[m, k, 2] = display_pos[m, 2] + rz * c - rx * s + sigma_pos * table[(r >> np.uint64(16)) & mask]
            th = parts[m, k, 3] + delta
            parts[m, k, 3] = (th + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, nogil=True)
def set_moments_kernel(parts, logw, out):
    """Per display particle m, weighted moments of its target set (weights normalised per row).

    out (M, 12): [0:3] E_m[p], [3:9] E_m[p p^T] as (xx, xy, xz, yy, yz, zz), [9] E_m[cos theta],
    [10] E_m[sin theta], [11] E_m[bias]; p in the internal frame. The circular moments come from an even
    subsample of at most 128 particles per set (reweighted), as the trigonometry dominates the cost.
    """
    m_count, k_count = parts.shape[0], parts.shape[1]
    stride = max(1, k_count // 128)
    for m in range(m_count):
        # Sums in locals (in registers: out may alias logw as far as the compiler knows), each in the
        # order of k, so the result is what accumulating into out[m] directly gives.
        s_x = s_y = s_z = 0.0
        s_xx = s_xy = s_xz = s_yy = s_yz = s_zz = 0.0
        s_b = 0.0
        s_c = s_s = wc = 0.0
        next_circular = 0  # the subsample's next k: a counter, not a modulo per particle
        for k in range(k_count):
            w = math.exp(logw[m, k])
            x = parts[m, k, 0]
            y = parts[m, k, 1]
            z = parts[m, k, 2]
            s_x += w * x
            s_y += w * y
            s_z += w * z
            s_xx += w * x * x
            s_xy += w * x * y
            s_xz += w * x * z
            s_yy += w * y * y
            s_yz += w * y * z
            s_zz += w * z * z
            s_b += w * parts[m, k, 4]
            if k == next_circular:
                th = parts[m, k, 3]
                s_c += w * math.cos(th)
                s_s += w * math.sin(th)
                wc += w
                next_circular += stride
        out[m, 0] = s_x
        out[m, 1] = s_y
        out[m, 2] = s_z
        out[m, 3] = s_xx
        out[m, 4] = s_xy
        out[m, 5] = s_xz
        out[m, 6] = s_yy
        out[m, 7] = s_yz
        out[m, 8] = s_zz
        out[m, 9] = s_c / wc if wc > 0.0 else s_c
        out[m, 10] = s_s / wc if wc > 0.0 else s_s
        out[m, 11] = s_b


@njit(cache=True, nogil=True)
def combine_moments(cache, display_logw, display_pos, d_target, d_display, moving, out):
    """Moments of the display-to-target vector from per-set moments (see :func:`set_moments_kernel`).

    The pending target displacement d_target (anchored target frame) is rotated by each set's mean
    rotation; d_display (internal frame) shifts every display particle. out (16,): [0:3] mean,
    [3:12] covariance row-major (symmetrized), [12] E[cos theta], [13] E[sin theta], [14] E[bias],
    [15] circular mean of theta (0 for a static target). Finished here rather than in numpy: an estimate
    is read at every display frame, and a dozen small array operations cost three times this kernel.
    """
    for i in range(out.shape[0]):
        out[i] = 0.0
    m_count = cache.shape[0]
    total = 0.0
    for m in range(m_count):
        total += math.exp(display_logw[m])
    ep = np.empty(3)
    dm = np.empty(3)
    dd = np.empty(3)
    sec = np.empty((3, 3))
    for m in range(m_count):
        w = math.exp(display_logw[m]) / total
        cs = cache[m, 9]
        sn = cache[m, 10]
        for i in range(3):
            ep[i] = cache[m, i]
            dd[i] = display_pos[m, i] + d_display[i]
        sec[0, 0] = cache[m, 3]
        sec[0, 1] = cache[m, 4]
        sec[0, 2] = cache[m, 5]
        sec[1, 1] = cache[m, 6]
        sec[1, 2] = cache[m, 7]
        sec[2, 2] = cache[m, 8]
        sec[1, 0] = sec[0, 1]
        sec[2, 0] = sec[0, 2]
        sec[2, 1] = sec[1, 2]
        if moving:
            dm[0] = cs * d_target[0] + sn * d_target[2]
            dm[1] = d_target[1]
            dm[2] = cs * d_target[2] - sn * d_target[0]
        else:
            dm[0] = 0.0
            dm[1] = 0.0
            dm[2] = 0.0
        for i in range(3):
            for j in range(3):
                sec[i, j] += ep[i] * dm[j] + dm[i] * ep[j] + dm[i] * dm[j]
        for i in range(3):
            ep[i] += dm[i]
        for i in range(3):
            out[i] += w * (ep[i] - dd[i])
            for j in range(3):
                out[3 + 3 * i + j] += w * (sec[i, j] - ep[i] * dd[j] - dd[i] * ep[j] + dd[i] * dd[j])
        out[12] += w * cs
        out[13] += w * sn
        out[14] += w * cache[m, 11]
    # Covariance E[r r^T] - mean mean^T, then symmetrized: the same operations, in the same order, as
    # 0.5 * (cov + cov.T) on cov = second - outer(mean, mean).
    for i in range(3):
        for j in range(3):
            sec[i, j] = out[3 + 3 * i + j] - out[i] * out[j]
    for i in range(3):
        for j in range(3):
            out[3 + 3 * i + j] = 0.5 * (sec[i, j] + sec[j, i])
    out[15] = math.atan2(out[13], out[12]) if moving else 0.0


@dataclass
class TargetSet:
    """One target's particle sets (one per display particle) and its bookkeeping."""

    parts: np.ndarray
    logw: np.ndarray
    static: bool
    tempering: PairTempering
    w_slow: float = 0.0
    w_fast: float = 0.0
    updates: int = 0
    last_t: float = -math.inf
    resamples: int = 0
    injected: int = 0
    # Window of recent ranges for re-seeding: z, display mean position, target's cumulative VIO, time.
    cumulative: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hist_z: np.ndarray = field(default_factory=lambda: np.zeros(HISTORY))
    hist_display: np.ndarray = field(default_factory=lambda: np.zeros((HISTORY, 3)))
    hist_cumulative: np.ndarray = field(default_factory=lambda: np.zeros((HISTORY, 3)))
    hist_t: np.ndarray = field(default_factory=lambda: np.full(HISTORY, -np.inf))
    hist_count: int = 0
    ambiguous: bool = True
    reseeds: int = 0
    cumulative_y_min: float = 0.0
    cumulative_y_max: float = 0.0
    last_reseed_t: float = -math.inf
    pending_reset: bool = False
    moment_cache: np.ndarray | None = None  # (M, 12) per-set moments; None when stale
    peer_updates: int = 0  # teammates' ranges applied to this target

    @property
    def particles_per_set(self) -> int:
        return int(self.parts.shape[1])

    @property
    def nbytes(self) -> int:
        return int(
            self.parts.nbytes + self.logw.nbytes + self.hist_z.nbytes + self.hist_display.nbytes
            + self.hist_cumulative.nbytes + self.hist_t.nbytes
        )

    def record(self, t: float, z: float, display_mean: np.ndarray) -> None:
        i = self.hist_count % HISTORY
        self.hist_z[i] = z
        self.hist_display[i] = display_mean
        self.hist_cumulative[i] = self.cumulative
        self.hist_t[i] = t
        self.hist_count += 1


@dataclass(frozen=True)
class TargetMoments:
    """Estimate of one target in the internal frame: mean (3,) and covariance (3, 3) of the
    display-to-target vector, circular mean ``theta`` and spread ``yaw_spread`` (rad), mean ``bias`` (m),
    and ``spread`` (m), the square root of the covariance's trace."""

    mean: np.ndarray
    covariance: np.ndarray
    theta: float
    yaw_spread: float
    bias: float
    spread: float


def mixture_of_moments(members: list[TargetMoments]) -> TargetMoments:
    """The equal-weight mixture of several filters' estimates of one target (an ensemble's output).

    Mean and covariance are the mixture's (the members' covariances plus the spread of their means); the
    yaw is the circular mean of the members' mean resultant vectors, each of length exp(-spread^2 / 2) (the
    wrapped-normal relation that ``yaw_spread`` was derived from), so a member that is unsure of the yaw
    counts for less of the direction and widens the spread."""
    if len(members) == 1:
        return members[0]
    n = len(members)
    means = np.stack([m.mean for m in members])
    mean = means.mean(axis=0)
    dev = means - mean
    covariance = sum(m.covariance for m in members) / n + dev.T @ dev / n
    cos_sum = sin_sum = 0.0
    for m in members:
        length = math.exp(-0.5 * m.yaw_spread * m.yaw_spread)
        cos_sum += length * math.cos(m.theta)
        sin_sum += length * math.sin(m.theta)
    resultant = math.hypot(cos_sum, sin_sum) / n
    yaw_spread = math.sqrt(-2.0 * math.log(min(max(resultant, 1e-12), 1.0)))
    trace = float(np.trace(covariance))
    return TargetMoments(mean=mean, covariance=covariance, theta=math.atan2(sin_sum, cos_sum), yaw_spread=yaw_spread,
                         bias=sum(m.bias for m in members) / n, spread=math.sqrt(max(trace, 0.0)))


@dataclass
class FilterCounters:
    ranges_applied: int = 0
    targets_initialized: int = 0
    display_resamples: int = 0
    target_resamples: int = 0
    particles_injected: int = 0
    particle_updates: int = 0
    shrinks: int = 0
    grows: int = 0
    reseeds: int = 0
    team_reseeds: int = 0
    peer_ranges_applied: int = 0
    targets_initialized_from_peers: int = 0
    extra: dict = field(default_factory=dict)


class CollaborativeRBPF:
    """M display particles, each carrying a K-particle set per target.

    rng: the only random source. display_noise=False with display_particles=1 gives the independent
    baseline (display = its VIO). target_particles / target_particles_min: set size while uncertain /
    once converged (adaptive particle count; equal when adaptation is off).
    """

    def __init__(
        self,
        config: FilterConfig,
        rng: np.random.Generator,
        *,
        display_particles: int,
        target_particles: int,
        target_particles_min: int,
        display_noise: bool,
    ) -> None:
        self.config = config
        self.rng = rng
        self.m_count = display_particles
        self.k_max = target_particles
        self.k_min = min(target_particles_min, target_particles) if config.adaptive_particles else target_particles
        self.display_noise = display_noise
        self.display_pos = np.zeros((display_particles, 3))
        self.display_logw = np.full(display_particles, -math.log(display_particles))
        self.noise_table = normal_table(rng)
        self.likelihood = build_range_likelihood(config)
        self.height = build_height_prior(config)
        self.scheme = resampling_scheme(config.resampling)
        self.targets: dict[str, TargetSet] = {}
        self.counters = FilterCounters()
        # Range-bias self-calibration: half of the prior goes to the display's own antenna delay, shared by
        # every target (so every range informs it), half to each target's.
        self.display_bias = np.zeros(display_particles)
        if config.estimate_range_bias:
            self.display_bias = _bias_prior(rng, config, display_particles)
        self.display_cumulative = np.zeros(3)
        self.display_y_min = 0.0
        self.display_y_max = 0.0
        self._marginal = np.empty(display_particles)
        self._ess = np.empty(display_particles)
        self._peer_tempering: dict[tuple[str, str], PairTempering] = {}
        # Team window (direct and teammates' ranges) for team re-seeding: per range its time, z, both ends
        # (-1 the display, else an index into _team_ids) and each end's position (display) or cumulative VIO.
        self._team_ids: list[str] = []
        self._team_index: dict[str, int] = {}
        self._team_t = np.full(TEAM_HISTORY, -np.inf)
        self._team_z = np.zeros(TEAM_HISTORY)
        self._team_ends = np.zeros((TEAM_HISTORY, 2), dtype=np.int64)
        self._team_c = np.zeros((TEAM_HISTORY, 2, 3))
        self._team_count = 0
        self._last_team_reseed_t = -math.inf

    # -- motion ---------------------------------------------------------------------------------------

    def move_display(self, disp: Displacement) -> None:
        """Move every display particle by the display's displacement (internal frame), with VIO noise.

        Extra uncertainty from a display VIO reset or tracking loss is not given to the few display
        particles (M of them could not resolve it) but to every target set, around each display particle:
        relative positions are rotated by a random heading error and jittered, so each target re-converges
        with its own K particles."""
        if (disp.extra_pos_var > 0.0 or disp.extra_yaw_var > 0.0) and self.targets:
            sigma = math.sqrt(disp.extra_pos_var)
            sigma_yaw = math.sqrt(disp.extra_yaw_var)
            for ts in self.targets.values():
                perturb_sets(ts.parts, self.display_pos, sigma, sigma * self.config.vio_vertical_noise_ratio,
                             sigma_yaw, self.noise_table, kernel_seed(self.rng))
                ts.moment_cache = None
                ts.pending_reset = True
        self.display_pos += disp.d[None, :]
        self.display_cumulative = self.display_cumulative + disp.d
        y = float(self.display_cumulative[1])
        self.display_y_min = min(self.display_y_min, y)
        self.display_y_max = max(self.display_y_max, y)
        if self.display_noise:
            sigma, _ = self._noise(Displacement(disp.d, disp.path_m, disp.dt_s, 0.0, 0.0, False))
            sigma *= self.config.display_noise_scale
            if sigma > 0.0:
                scale = np.array([sigma, sigma * self.config.vio_vertical_noise_ratio, sigma])
                self.display_pos += scale * self.rng.standard_normal((self.m_count, 3))

    def _noise(self, disp: Displacement) -> tuple[float, float]:
        c = self.config
        return motion_noise(
            disp.path_m,
            disp.dt_s,
            sigma_per_sqrt_m=c.vio_sigma_per_sqrt_m,
            sigma_per_sqrt_s=c.vio_sigma_per_sqrt_s,
            yaw_sigma_per_sqrt_s=c.vio_yaw_sigma_per_sqrt_s,
            yaw_sigma_per_sqrt_m=c.vio_yaw_sigma_per_sqrt_m,
            extra_pos_var=disp.extra_pos_var,
            extra_yaw_var=disp.extra_yaw_var,
        )

    # -- measurement ----------------------------------------------------------------------------------

    def update(
        self,
        target_id: str,
        t: float,
        z: float,
        target_disp: Displacement | None,
        display_path_m: float,
    ) -> None:
        """Apply one range z (m) between the display and ``target_id`` at time t (s).

        target_disp: the target's displacement since its previous range (None for a static target).
        The display particles must already have been moved to time t (:meth:`move_display`).
        """
        c = self.config
        z_eff = z - self.likelihood.offset_m
        ts = self.targets.get(target_id)
        static = target_disp is None
        if ts is None:
            self._initialize(target_id, t, z_eff, static)
            return
        k_count = ts.particles_per_set
        moved = display_path_m + self._move_target(ts, target_disp, t)
        y_lo, y_hi = self.allowed_vertical_offsets(ts)
        force_inject = ts.pending_reset
        ts.pending_reset = False
        alpha = ts.tempering.exponent(t, moved)
        marginal, ess = self._marginal, self._ess
        lk = self.likelihood
        range_update_kernel(
            ts.parts, ts.logw, self.display_pos, self.display_bias, z_eff, lk.model_id, lk.params, lk.tables,
            lk.inv_slab_height, alpha, self.height.params, self.height.table, self.height.weight, y_lo, y_hi,
            c.floor_constraint_penalty, marginal, ess,
        )
        ts.moment_cache = None
        ts.updates += 1
        ts.last_t = t
        display_mean = self.display_mean()
        ts.record(t, z_eff, display_mean)
        self._team_record(t, z_eff, -1, display_mean, self._team_node(target_id), ts.cumulative)
        self.counters.ranges_applied += 1
        self.counters.particle_updates += self.m_count * k_count

        # Augmented MCL: slow and fast averages of the predictive density of this range.
        predictive = float(np.exp(self.display_logw + marginal).sum())
        if ts.updates == 1:
            ts.w_slow = ts.w_fast = predictive
        else:
            ts.w_slow += c.recovery_alpha_slow * (predictive - ts.w_slow)
            ts.w_fast += c.recovery_alpha_fast * (predictive - ts.w_fast)
        inject_fraction = 0.0
        if ts.w_slow > 0.0 and ts.updates > 20:
            ratio = ts.w_fast / ts.w_slow
            inject_fraction = c.recovery_max_fraction * min(1.0, max(0.0, 1.0 - ratio / c.recovery_ratio))
        if force_inject:
            inject_fraction = max(inject_fraction, c.recovery_max_fraction)

        # Target-level resampling, per display particle.
        self._resample_degenerate_rows(ts, ess)

        if inject_fraction > 0.0:
            self._inject(ts, z_eff, inject_fraction, static)

        # Display level: W_m *= marginal likelihood of the set.
        if self.m_count > 1:
            self.display_logw += marginal
            normalize_logweights(self.display_logw)
            w = np.exp(self.display_logw)
            if 1.0 / float(np.dot(w, w)) < c.display_resample_threshold * self.m_count:
                self._resample_display(w)

        if c.reseed_interval > 0 and ts.updates % c.reseed_interval == 0 and t - ts.last_reseed_t >= c.reseed_period_s:
            ts.last_reseed_t = t
            self._reseed(ts, t)

        if c.adaptive_particles and self.k_min < self.k_max and ts.updates % 8 == 0:
            self._adapt(ts, inject_fraction > 0.01 or force_inject)
        ts.moment_cache = None
        self._maybe_team_reseed(t)

    def _move_target(self, ts: TargetSet, target_disp: Displacement | None, t: float) -> float:
        """Bring a target's sets to time t: its own VIO displacement since it was last moved (None for a
        static target), with motion noise, and the display's heading/position drift for the time since.
        A VIO reset is remembered (``pending_reset``) until the next display range re-injects particles.
        Returns the target's path length (m)."""
        c = self.config
        path = 0.0
        changed = False
        if target_disp is not None:
            changed = True
            sigma_pos, sigma_theta = self._noise(target_disp)
            sigma_bias = c.range_bias_sigma_per_sqrt_s * math.sqrt(target_disp.dt_s) if c.estimate_range_bias else 0.0
            move_target_particles(
                ts.parts, target_disp.d, sigma_pos, sigma_pos * c.vio_vertical_noise_ratio, sigma_theta, sigma_bias,
                self.noise_table, kernel_seed(self.rng),
            )
            path = target_disp.path_m
            ts.pending_reset = ts.pending_reset or target_disp.reset
            ts.cumulative = ts.cumulative + target_disp.d
            ts.cumulative_y_min = min(ts.cumulative_y_min, float(ts.cumulative[1]))
            ts.cumulative_y_max = max(ts.cumulative_y_max, float(ts.cumulative[1]))
        since = t - ts.last_t
        # Drift rate: for mobile targets only. A static target's vector drifts only with the display's own
        # VIO, which the display particles carry for every target at once (the collaborative part); a
        # per-target rate would let each target explain it away on its own (measured: the four-tag
        # drifting-display test's locar/independent ratio went from 0.66 to 0.85).
        if since > 0.0 and c.drift_sigma_per_sqrt_s > 0.0 and not ts.static:
            drift_particles(ts.parts, since, c.drift_sigma_per_sqrt_s * math.sqrt(since), self.noise_table,
                            kernel_seed(self.rng))
            changed = True
        # The display's own heading drift rotates the world about the display, and slow position drift
        # moves it: applied lazily, for the time since this target was last brought forward.
        if since > 0.0 and (c.display_yaw_sigma_per_sqrt_s > 0.0 or c.relative_sigma_per_sqrt_s > 0.0):
            root = math.sqrt(since)
            sigma_rel = c.relative_sigma_per_sqrt_s * root
            perturb_sets(ts.parts, self.display_pos, sigma_rel, sigma_rel * c.vio_vertical_noise_ratio,
                         c.display_yaw_sigma_per_sqrt_s * root, self.noise_table, kernel_seed(self.rng))
            changed = True
        if changed:
            ts.moment_cache = None
        return path

    def update_between(
        self,
        a: str,
        b: str,
        t: float,
        z: float,
        disp_a: Displacement | None,
        disp_b: Displacement | None,
    ) -> bool:
        """Apply a range z (m) between two targets at time t (a teammate's own range, shared with the display).

        Inside each display particle the two targets' sets are independent, so the exact joint update is out
        of reach; each set is instead weighted by the range's likelihood averaged over draws of the other's
        set (``peer_range_kernel``), a one-step belief propagation. A set informs the other only once its
        spread is below ``peer_range_gate_m`` (a shell of unknown bearing would only add noise), and both
        exponents carry the pair's tempering times ``peer_range_weight``, which bounds double counting.
        disp_a / disp_b: each target's displacement since it was last moved (None when static).
        A target the display has not ranged yet is initialized on the shell of radius z around draws of the
        other's set, once that set is tight enough to inform it; returns False when nothing could be done
        (neither target has particles, or the one that has is too uncertain)."""
        c = self.config
        ta, tb = self.targets.get(a), self.targets.get(b)
        if a == b or (ta is None and tb is None):
            return False
        z_eff = z - self.likelihood.offset_m
        # The gates use each set's spread before this range's motion (the cached moments, usually fresh
        # from the last estimate): a fraction of a second of motion does not change it, and recomputing the
        # moments of every moved set would cost as much as the update.
        if ta is None or tb is None:
            known, known_disp, new, new_disp = (tb, disp_b, a, disp_a) if ta is None else (ta, disp_a, b, disp_b)
            tight = self._spread(known) < c.peer_range_gate_m
            self._move_target(known, known_disp, t)
            known.last_t = max(known.last_t, t)
            if not tight:
                return False
            self._initialize_from_peer(new, t, z_eff, new_disp is None, known)
            self._team_record(t, z_eff, self._team_node(a), self.targets[a].cumulative, self._team_node(b),
                              self.targets[b].cumulative)
            return True
        gate = c.peer_range_gate_m
        informs_a = self._spread(tb) < gate
        informs_b = self._spread(ta) < gate
        moved = self._move_target(ta, disp_a, t) + self._move_target(tb, disp_b, t)
        ta.last_t = max(ta.last_t, t)
        tb.last_t = max(tb.last_t, t)
        key = (a, b) if a < b else (b, a)
        tempering = self._peer_tempering.get(key)
        if tempering is None:
            tempering = self._peer_tempering[key] = self._new_tempering()
        alpha = c.peer_range_weight * tempering.exponent(t, moved)
        self._team_record(t, z_eff, self._team_node(a), ta.cumulative, self._team_node(b), tb.cumulative)
        self._maybe_team_reseed(t)
        if not (informs_a or informs_b):
            return True
        s_count = c.peer_range_samples
        draws_a = draws_b = None
        if informs_b:
            draws_a = np.empty((self.m_count, s_count, 4), dtype=np.float32)
            sample_set_positions(ta.parts, ta.logw, self.rng.random(self.m_count), draws_a)
        if informs_a:
            draws_b = np.empty((self.m_count, s_count, 4), dtype=np.float32)
            sample_set_positions(tb.parts, tb.logw, self.rng.random(self.m_count), draws_b)
        # The display weights are left alone: weighting them by the sets' marginals here was measured and
        # did not help (reference scenario median 0.90 -> 0.96 m).
        for ts, draws in ((ta, draws_b), (tb, draws_a)):
            if draws is None:
                continue
            ess, marginal = self._ess, self._marginal
            lk = self.likelihood
            peer_range_kernel(ts.parts, ts.logw, draws, z_eff, lk.model_id, lk.params, lk.tables,
                              lk.inv_slab_height, alpha, marginal, ess)
            ts.moment_cache = None
            ts.peer_updates += 1
            self.counters.particle_updates += self.m_count * ts.particles_per_set * s_count
            self._resample_degenerate_rows(ts, ess)
        self.counters.peer_ranges_applied += 1
        return True

    def _initialize_from_peer(self, target_id: str, t: float, z_eff: float, static: bool, anchor: TargetSet) -> None:
        """A new target's sets from a range to another target: inside each display particle, particles on
        the shell of radius z_eff around draws of the anchor's set there."""
        c = self.config
        s_count = c.peer_range_samples
        draws = np.empty((self.m_count, s_count, 4), dtype=np.float32)
        sample_set_positions(anchor.parts, anchor.logw, self.rng.random(self.m_count), draws)
        bias = _bias_prior(self.rng, c, (self.m_count, self.k_max)) if c.estimate_range_bias else None
        parts = sample_shell(self.rng, np.zeros((self.m_count, 3)), self.k_max, z_eff, c, bias=bias, static=static)
        which = np.arange(self.k_max) % s_count
        parts[..., :3] += draws[:, which, :3]
        logw = np.full((self.m_count, self.k_max), -math.log(self.k_max))
        self.targets[target_id] = TargetSet(parts=parts, logw=logw, static=static, tempering=self._new_tempering(),
                                            last_t=t)
        self.counters.targets_initialized += 1
        self.counters.targets_initialized_from_peers += 1

    def _spread(self, ts: TargetSet) -> float:
        """sqrt of the trace of a target's position covariance (m), over all display particles."""
        return self.moments(ts, np.zeros(3), np.zeros(3)).spread

    def allowed_vertical_offsets(self, ts: TargetSet) -> tuple[float, float]:
        """Range (m) of the target's vertical offset to the display that the building allows now.

        With F = floor_levels + 1 floors, a node whose VIO height went from c_min to c_max floors (relative
        to its start) started on a floor in [-c_min, F - 1 - c_max]; the offset between two nodes is then
        bounded by the combinations of both start floors plus their current levels, with half a floor of
        slack for stairs and hand-held height differences. (-inf, inf) when the prior is not multi_floor."""
        c = self.config
        if c.height_prior != "multi_floor" or not c.floor_constraint:
            return -math.inf, math.inf
        h = c.floor_height_m
        top = c.floor_levels
        d_min, d_max = round(self.display_y_min / h), round(self.display_y_max / h)
        d_now = round(float(self.display_cumulative[1]) / h)
        if ts.static:
            t_min = t_max = t_now = 0
        else:
            t_min, t_max = round(ts.cumulative_y_min / h), round(ts.cumulative_y_max / h)
            t_now = round(float(ts.cumulative[1]) / h)
        d_lo, d_hi = -d_min, top - d_max
        t_lo, t_hi = -t_min, top - t_max
        if d_lo > d_hi or t_lo > t_hi:  # more floors travelled than the building has: no constraint
            return -math.inf, math.inf
        lo = (t_lo + t_now) - (d_hi + d_now)
        hi = (t_hi + t_now) - (d_lo + d_now)
        return (lo - 0.5) * h, (hi + 0.5) * h

    def display_mean(self) -> np.ndarray:
        """(3,) weighted mean of the display particles (internal frame, m)."""
        w = np.exp(self.display_logw)
        return (w[:, None] * self.display_pos).sum(axis=0) / w.sum()

    def _height_levels(self) -> np.ndarray:
        c = self.config
        if c.height_prior == "multi_floor":
            return c.floor_height_m * np.arange(-c.floor_levels, c.floor_levels + 1, dtype=np.float64)
        return np.zeros(1)

    def _reseed(self, ts: TargetSet, t: float) -> None:
        """Window re-seeding (see ``locar.core.reseed``): score hypotheses on the recent ranges and, when
        the best beats the filter's own estimate clearly, inject particles around the best few."""
        c = self.config
        n = min(ts.hist_count, HISTORY)
        if n < c.reseed_min_ranges:
            return
        mask = ts.hist_t[:n] >= t - c.reseed_window_s if n == HISTORY else ts.hist_t[:n] >= t - c.reseed_window_s
        if int(mask.sum()) < c.reseed_min_ranges:
            return
        chosen = np.flatnonzero(mask)
        chosen = even_subsample(chosen, c.reseed_max_ranges)
        z = ts.hist_z[chosen]
        display = ts.hist_display[chosen]
        cumulative = ts.hist_cumulative[chosen]
        levels = self._height_levels()
        y_lo, y_hi = self.allowed_vertical_offsets(ts)
        if math.isfinite(y_lo):
            # Level l puts the window-mean vertical offset near l; keep the levels allowed now (+ slack).
            drift = float(ts.cumulative[1] - self.display_mean()[1]) - float(np.mean(cumulative[:, 1] - display[:, 1]))
            keep = (levels + drift >= y_lo - 1.0) & (levels + drift <= y_hi + 1.0)
            levels = levels[keep] if keep.any() else levels
        hyps = best_hypotheses(z, display, cumulative, levels, c.range_sigma_m, self.likelihood,
                               static=ts.static, count=6)
        if hyps.shape[0] and math.isfinite(y_lo):
            y_now = hyps[:, 3] + ts.cumulative[1] - self.display_mean()[1]
            hyps = hyps[(y_now >= y_lo) & (y_now <= y_hi)]
        if hyps.shape[0] == 0:
            return
        ts.ambiguous = hyps.shape[0] > 1 and hyps[1, 0] - hyps[0, 0] < c.reseed_ambiguity_nats
        # The filter's own estimate, scored on the same window.
        p0_pf, theta = self._filter_pose(ts, self.display_mean())
        anchors = display - cumulative @ _rot(theta).T
        cost_pf = _window_cost(anchors[:, 0].copy(), anchors[:, 1].copy(), anchors[:, 2].copy(), z, p0_pf[0],
                               p0_pf[1], p0_pf[2], self.likelihood.model_id, self.likelihood.params,
                               self.likelihood.tables, self.likelihood.inv_slab_height)
        gain = cost_pf - hyps[0, 0]
        if gain < c.reseed_margin_nats:
            return
        self._inject_hypotheses(ts, hyps[:3])

    def _inject_hypotheses(self, ts: TargetSet, hyps: np.ndarray) -> None:
        """Replace reseed_fraction of every set of ``ts`` by particles around hypotheses ``hyps`` (rows
        cost, theta, p0x, p0y, p0z; best first), shared out by their likelihood."""
        c = self.config
        d_mean = self.display_mean()
        fraction = c.reseed_fraction
        k_count = ts.particles_per_set
        n_inject = max(1, int(round(fraction * k_count)))
        weights = np.exp(-(hyps[:, 0] - hyps[0, 0]))
        weights /= weights.sum()
        which = self.rng.choice(hyps.shape[0], size=n_inject, p=weights)
        idx = self.rng.choice(k_count, size=n_inject, replace=False)
        fresh = np.empty((self.m_count, n_inject, STATE_DIM), dtype=np.float32)
        for h in range(hyps.shape[0]):
            sel = which == h
            if not sel.any():
                continue
            th = hyps[h, 1]
            pos_now = hyps[h, 2:5] + _rot(th) @ ts.cumulative
            count = int(sel.sum())
            offset = self.display_pos - d_mean  # keep each display particle's relative geometry
            noise = self.rng.standard_normal((self.m_count, count, 4))
            fresh[:, sel, 0] = pos_now[0] + offset[:, None, 0] + 0.3 * noise[..., 0]
            fresh[:, sel, 1] = pos_now[1] + offset[:, None, 1] + 0.1 * noise[..., 1]
            fresh[:, sel, 2] = pos_now[2] + offset[:, None, 2] + 0.3 * noise[..., 2]
            fresh[:, sel, 3] = 0.0 if ts.static else np.remainder(th + 0.03 * noise[..., 3] + math.pi, 2 * math.pi) - math.pi
        if c.estimate_range_bias:
            fresh[..., 4] = _bias_prior(self.rng, c, (self.m_count, n_inject))
        else:
            fresh[..., 4] = 0.0
        fresh[..., 5:] = 0.0
        ts.parts[:, idx, :] = fresh
        ts.logw[:, idx] = -math.log(k_count)
        lse = np.logaddexp.reduce(ts.logw, axis=1)
        ts.logw -= lse[:, None]
        ts.moment_cache = None
        ts.reseeds += 1
        self.counters.reseeds += 1

    # -- team re-seeding ------------------------------------------------------------------------------

    def _team_node(self, target_id: str) -> int:
        index = self._team_index.get(target_id)
        if index is None:
            index = self._team_index[target_id] = len(self._team_ids)
            self._team_ids.append(target_id)
        return index

    def _team_record(self, t: float, z: float, a: int, ca: np.ndarray, b: int, cb: np.ndarray) -> None:
        i = self._team_count % TEAM_HISTORY
        self._team_t[i] = t
        self._team_z[i] = z
        self._team_ends[i] = (a, b)
        self._team_c[i, 0] = ca
        self._team_c[i, 1] = cb
        self._team_count += 1

    def _maybe_team_reseed(self, t: float) -> None:
        c = self.config
        if not c.team_reseed or c.reseed_interval == 0 or t - self._last_team_reseed_t < c.team_reseed_period_s:
            return
        self._last_team_reseed_t = t
        self._team_reseed(t)

    def _filter_pose(self, ts: TargetSet, d_mean: np.ndarray) -> tuple[np.ndarray, float]:
        """The filter's own hypothesis for ``ts`` in the form the window searches score: (p0, theta), the
        target at p0 + R(theta) C for its cumulative VIO C (static targets: theta 0)."""
        moments = self.moments(ts, np.zeros(3), np.zeros(3))
        theta = 0.0 if ts.static else moments.theta
        return (moments.mean + d_mean) - _rot(theta) @ ts.cumulative, theta

    def _team_reseed(self, t: float) -> None:
        """Team re-seeding (``locar.core.reseed.team_search``): fit every target at once to the window's
        direct and teammates' ranges, from the filter's own estimates; when the fit beats them by
        reseed_margin_nats, the targets it moved get particles around it."""
        c = self.config
        n = min(self._team_count, TEAM_HISTORY)
        rows = np.flatnonzero(self._team_t[:n] >= t - c.reseed_window_s)
        if rows.size < c.reseed_min_ranges:
            return
        rows = rows[np.argsort(self._team_t[rows], kind="stable")]
        rows = even_subsample(rows, c.team_reseed_max_ranges)
        ends = self._team_ends[rows]
        present = np.unique(ends[ends >= 0])
        if present.size == 0:
            return
        sets = [self.targets[self._team_ids[k]] for k in present]
        # Re-index the ends onto the targets present in the window.
        remap = np.full(len(self._team_ids), -2, dtype=np.int64)
        remap[present] = np.arange(present.size)
        ia = np.where(ends[:, 0] < 0, -1, remap[np.maximum(ends[:, 0], 0)])
        ib = np.where(ends[:, 1] < 0, -1, remap[np.maximum(ends[:, 1], 0)])
        d_mean = self.display_mean()
        levels = self._height_levels()
        start = np.empty((present.size, 4))
        static = np.zeros(present.size, dtype=bool)
        candidates: list[np.ndarray] = []
        for i, ts in enumerate(sets):
            start[i, :3], start[i, 3] = self._filter_pose(ts, d_mean)
            static[i] = ts.static
            # Floors: the target `level` floors above the display now, as the building allows.
            y_lo, y_hi = self.allowed_vertical_offsets(ts)
            allowed = levels[(levels >= y_lo) & (levels <= y_hi)] if math.isfinite(y_lo) else levels
            candidates.append(d_mean[1] + allowed - ts.cumulative[1])
        lk = self.likelihood
        start_cost, cost, fitted = team_search(
            self._team_z[rows], ia, ib, self._team_c[rows, 0], self._team_c[rows, 1], start, static, candidates,
            c.range_sigma_m, lk, search_rows=c.reseed_max_ranges,
        )
        if start_cost - cost < c.reseed_margin_nats:
            return
        for i, ts in enumerate(sets):
            moved_m = float(np.linalg.norm((fitted[i, :3] + _rot(fitted[i, 3]) @ ts.cumulative)
                                           - (start[i, :3] + _rot(start[i, 3]) @ ts.cumulative)))
            turned = abs(math.remainder(fitted[i, 3] - start[i, 3], 2.0 * math.pi))
            if moved_m < 1.0 and turned < math.radians(10.0):
                continue
            self._inject_hypotheses(ts, np.array([[cost, fitted[i, 3], fitted[i, 0], fitted[i, 1], fitted[i, 2]]]))
            self.counters.team_reseeds += 1

    def _initialize(self, target_id: str, t: float, z_eff: float, static: bool) -> None:
        c = self.config
        bias = None
        if c.estimate_range_bias:
            bias = _bias_prior(self.rng, c, (self.m_count, self.k_max))
        parts = sample_shell(self.rng, self.display_pos, self.k_max, z_eff, c, bias=bias, static=static,
                             radius_offset=self.display_bias)
        logw = np.full((self.m_count, self.k_max), -math.log(self.k_max))
        tempering = self._new_tempering()
        tempering.exponent(t, 0.0)
        self.targets[target_id] = TargetSet(parts=parts, logw=logw, static=static, tempering=tempering, last_t=t)
        self.counters.targets_initialized += 1

    def _new_tempering(self) -> PairTempering:
        c = self.config
        return PairTempering(c.range_correlation_s, c.range_decorrelation_m, c.tempering_min_exponent, c.range_tempering)

    def _resample_degenerate_rows(self, ts: TargetSet, ess: np.ndarray) -> None:
        """Resample (at its current size) every set of ``ts`` whose ESS/K fell below resample_threshold."""
        k_count = ts.particles_per_set
        rows = np.flatnonzero(ess < self.config.resample_threshold * k_count).astype(np.int64)
        if rows.size:
            self._resample_target_rows(ts, rows, k_count)
            self.counters.target_resamples += int(rows.size)
            ts.resamples += int(rows.size)

    def _resample_target_rows(self, ts: TargetSet, rows: np.ndarray, k_out: int) -> None:
        c = self.config
        ts.moment_cache = None
        n_u = uniforms_needed(self.scheme, k_out)
        uniforms = self.rng.random((rows.size, n_u))
        if k_out == ts.particles_per_set:
            resample_rows(ts.parts, ts.logw, rows, self.scheme, uniforms, ts.parts, ts.logw)
        else:
            new_parts = np.empty((self.m_count, k_out, STATE_DIM), dtype=np.float32)
            new_logw = np.empty((self.m_count, k_out))
            resample_rows(ts.parts, ts.logw, rows, self.scheme, uniforms, new_parts, new_logw)
            ts.parts, ts.logw = new_parts, new_logw
        if c.roughening > 0.0:
            roughen_rows(
                ts.parts, rows, c.roughening, c.roughening_min_m, 0.0 if ts.static else c.roughening_min_rad,
                0.001, c.estimate_range_bias, self.noise_table, kernel_seed(self.rng),
            )
            if ts.static:
                ts.parts[rows, :, 3] = 0.0

    def _inject(self, ts: TargetSet, z_eff: float, fraction: float, static: bool) -> None:
        k_count = ts.particles_per_set
        n_inject = int(round(fraction * k_count))
        if n_inject < 1:
            return
        c = self.config
        ts.moment_cache = None
        idx = self.rng.choice(k_count, size=n_inject, replace=False)
        bias = None
        if c.estimate_range_bias:
            bias = _bias_prior(self.rng, c, (self.m_count, n_inject))
        fresh = sample_shell(self.rng, self.display_pos, n_inject, z_eff, c, bias=bias, static=static,
                             radius_offset=self.display_bias)
        ts.parts[:, idx, :] = fresh
        # Injected particles get the mean weight of their set, then the rows are renormalised.
        ts.logw[:, idx] = -math.log(k_count)
        lse = np.logaddexp.reduce(ts.logw, axis=1)
        ts.logw -= lse[:, None]
        ts.injected += n_inject
        self.counters.particles_injected += n_inject * self.m_count

    def _resample_display(self, weights: np.ndarray) -> None:
        n_u = uniforms_needed(self.scheme, self.m_count)
        idx = np.empty(self.m_count, dtype=np.int64)
        from locar.core.resampling import resample_indices

        resample_indices(weights / weights.sum(), self.scheme, self.rng.random(n_u), self.m_count, idx)
        self.display_pos = self.display_pos[idx]
        if self.config.estimate_range_bias:
            jitter = 0.01 * self.rng.standard_normal(self.m_count)
            self.display_bias = np.abs(self.display_bias[idx] + jitter)
        for ts in self.targets.values():
            ts.parts = ts.parts[idx]
            ts.logw = ts.logw[idx]
            ts.moment_cache = None if ts.moment_cache is None else ts.moment_cache[idx]
        self.display_logw = np.full(self.m_count, -math.log(self.m_count))
        self.counters.display_resamples += 1

    def _adapt(self, ts: TargetSet, uncertain_event: bool) -> None:
        c = self.config
        moments = self.moments(ts, np.zeros(3), np.zeros(3))
        spread = moments.spread
        yaw_ok = ts.static or moments.yaw_spread < 0.5 * c.converged_yaw_rad
        k = ts.particles_per_set
        all_rows = np.arange(self.m_count, dtype=np.int64)
        if k > self.k_min and spread < 0.5 * c.converged_position_m and yaw_ok and not uncertain_event:
            self._resample_target_rows(ts, all_rows, self.k_min)
            self.counters.shrinks += 1
        elif k < self.k_max and (spread > 1.5 * c.converged_position_m or uncertain_event):
            self._resample_target_rows(ts, all_rows, self.k_max)
            self.counters.grows += 1

    # -- outputs --------------------------------------------------------------------------------------

    def moments(self, ts: TargetSet, d_target: np.ndarray, d_display: np.ndarray) -> TargetMoments:
        """Moments of the display-to-target vector, with the pending displacements added.

        Per-set moments are cached until the target's particles change, so an estimate costs O(M) between
        ranges. The pending target displacement is rotated by each set's mean rotation E_m[R(theta)]
        (its spread over theta, times a fraction of a second of motion, is neglected)."""
        if ts.moment_cache is None:
            cache = np.empty((self.m_count, 12))
            set_moments_kernel(ts.parts, ts.logw, cache)
            ts.moment_cache = cache
        cache = ts.moment_cache
        out = np.empty(16)
        combine_moments(cache, self.display_logw, self.display_pos, d_target, d_display, not ts.static, out)
        values = out.tolist()
        if ts.static:
            yaw_spread = 0.0
        else:
            resultant = math.hypot(values[12], values[13])
            yaw_spread = math.sqrt(-2.0 * math.log(min(max(resultant, 1e-12), 1.0)))
        bias = values[14]
        if self.config.estimate_range_bias:  # else every display bias is 0
            bias += float(np.exp(self.display_logw) @ self.display_bias / np.exp(self.display_logw).sum())
        trace = values[3] + values[7] + values[11]
        return TargetMoments(mean=out[0:3], covariance=out[3:12].reshape(3, 3), theta=values[15],
                             yaw_spread=yaw_spread, bias=bias, spread=math.sqrt(max(trace, 0.0)))

    def target_moments(self, target_id: str, d_target: np.ndarray, d_display: np.ndarray) -> TargetMoments | None:
        ts = self.targets.get(target_id)
        if ts is None:
            return None
        return self.moments(ts, d_target, d_display)

    @property
    def nbytes(self) -> int:
        """Bytes held by the filter's arrays (particles, weights, model tables)."""
        total = self.display_pos.nbytes + self.display_logw.nbytes + self.display_bias.nbytes
        total += self._marginal.nbytes + self._ess.nbytes
        total += self.likelihood.nbytes + self.height.table.nbytes + self.noise_table.nbytes
        total += self._team_t.nbytes + self._team_z.nbytes + self._team_ends.nbytes + self._team_c.nbytes
        for ts in self.targets.values():
            total += ts.nbytes
        return int(total)

    def state_arrays(self) -> list[np.ndarray]:
        """Every array of the filter state (for snapshots in tests)."""
        arrays = [self.display_pos, self.display_logw, self.display_bias]
        for key in sorted(self.targets):
            ts = self.targets[key]
            arrays += [ts.parts, ts.logw, np.array([ts.w_slow, ts.w_fast, ts.updates, ts.tempering.count])]
        arrays += [self._team_t, self._team_z, self._team_ends, self._team_c]
        return arrays
