"""Resampling schemes (a registry: systematic default, stratified, residual), ESS, and roughening.

All schemes take normalised weights and pre-drawn uniforms, so randomness comes from the caller's explicit
``numpy.random.Generator`` and the kernels stay deterministic. Schemes can change the particle count
(n_out != n_in), which the adaptive particle count uses to shrink and grow target sets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from locar.core.noise import xorshift_step

from locar.errors import ConfigError

SYSTEMATIC, STRATIFIED, RESIDUAL = 0, 1, 2
RESAMPLING_REGISTRY: dict[str, int] = {"systematic": SYSTEMATIC, "stratified": STRATIFIED, "residual": RESIDUAL}


def resampling_scheme(name: str) -> int:
    """Kernel id of a scheme by name; unknown names raise ConfigError."""
    try:
        return RESAMPLING_REGISTRY[name]
    except KeyError:
        raise ConfigError("resampling", f"unknown scheme {name!r}; choose one of {sorted(RESAMPLING_REGISTRY)}") from None


def uniforms_needed(scheme: int, n_out: int) -> int:
    """How many U(0,1) draws one call of :func:`resample_indices` consumes."""
    return 1 if scheme == SYSTEMATIC else n_out


@njit(cache=True, nogil=True)
def _ordered_positions_select(weights, positions, out_idx):
    """Inverse-CDF selection of sorted positions in [0, 1)."""
    n_in = weights.shape[0]
    cumulative = 0.0
    j = 0
    cumulative = weights[0]
    for i in range(positions.shape[0]):
        while positions[i] >= cumulative and j < n_in - 1:
            j += 1
            cumulative += weights[j]
        out_idx[i] = j


@njit(cache=True, nogil=True)
def resample_indices(weights, scheme, uniforms, n_out, out_idx):
    """Fill out_idx (n_out,) int64 with ancestor indices drawn from weights (n_in,), sum 1.

    systematic: positions (u + i) / n; stratified: (u_i + i) / n; residual: floor(n w_i) copies of each,
    the remainder drawn systematically from the residual weights (uniforms[0]).
    """
    if scheme == RESIDUAL:
        n_in = weights.shape[0]
        residual = np.empty(n_in)
        filled = 0
        for i in range(n_in):
            c = int(math.floor(n_out * weights[i]))
            for _ in range(c):
                if filled < n_out:
                    out_idx[filled] = i
                    filled += 1
            residual[i] = n_out * weights[i] - c
        rest = n_out - filled
        if rest > 0:
            total = residual.sum()
            if total <= 0.0:
                for i in range(n_in):
                    residual[i] = 1.0 / n_in
            else:
                for i in range(n_in):
                    residual[i] /= total
            positions = np.empty(rest)
            for i in range(rest):
                positions[i] = (uniforms[0] + i) / rest
            tail = np.empty(rest, dtype=np.int64)
            _ordered_positions_select(residual, positions, tail)
            for i in range(rest):
                out_idx[filled + i] = tail[i]
        return
    positions = np.empty(n_out)
    for i in range(n_out):
        u = uniforms[0] if scheme == SYSTEMATIC else uniforms[i]
        positions[i] = (u + i) / n_out
    _ordered_positions_select(weights, positions, out_idx)


@njit(cache=True, nogil=True)
def ess_of_logweights(logw):
    """Effective sample size 1 / sum w^2 of normalised log-weights (n,)."""
    s = 0.0
    for i in range(logw.shape[0]):
        w = math.exp(logw[i])
        s += w * w
    return 1.0 / s if s > 0.0 else 0.0


@njit(cache=True, nogil=True)
def normalize_logweights(logw):
    """In place: shift so that logsumexp(logw) = 0; returns the log of the previous sum."""
    mx = -np.inf
    for i in range(logw.shape[0]):
        if logw[i] > mx:
            mx = logw[i]
    if not np.isfinite(mx):
        v = -math.log(logw.shape[0])
        for i in range(logw.shape[0]):
            logw[i] = v
        return -np.inf
    s = 0.0
    for i in range(logw.shape[0]):
        s += math.exp(logw[i] - mx)
    lse = mx + math.log(s)
    for i in range(logw.shape[0]):
        logw[i] -= lse
    return lse


@njit(cache=True, nogil=True)
def resample_rows(parts, logw, rows, scheme, uniforms, out_parts, out_logw):
    """Resample the target sets of display particles ``rows`` (in place when out_* are parts/logw).

    parts: (M, K, D) float32, logw: (M, K) float64 normalised per row; out_parts: (M, Kout, D),
    out_logw: (M, Kout). uniforms: (len(rows), U) float64. After resampling weights are uniform.
    """
    k_in = parts.shape[1]
    k_out = out_parts.shape[1]
    dims = parts.shape[2]
    w = np.empty(k_in)
    idx = np.empty(k_out, dtype=np.int64)
    row_buf = np.empty((k_out, dims), dtype=parts.dtype)
    flat = -math.log(k_out)
    for r in range(rows.shape[0]):
        m = rows[r]
        for k in range(k_in):
            w[k] = math.exp(logw[m, k])
        total = w.sum()
        for k in range(k_in):
            w[k] /= total
        resample_indices(w, scheme, uniforms[r], k_out, idx)
        for j in range(k_out):
            for d in range(dims):
                row_buf[j, d] = parts[m, idx[j], d]
        for j in range(k_out):
            for d in range(dims):
                out_parts[m, j, d] = row_buf[j, d]
            out_logw[m, j] = flat


@njit(cache=True, nogil=True)
def roughen_rows(parts, rows, coefficient, min_pos, min_theta, min_bias, rough_bias, table, seed):
    """Roughening after resampling (Gordon et al.): jitter each dimension of the listed rows by
    coefficient * spread * K^(-1/4), floored, where spread is the set's std (circular for theta).

    parts: (M, K, STATE_DIM) float32 (dims 0-4 roughened, the drift rate not) with equal weights in the listed rows; table/seed: the noise source
    (``locar.core.noise``).
    """
    k_count = parts.shape[1]
    scale = coefficient * k_count ** (-0.25)
    two_pi = 2.0 * math.pi
    state = np.uint64(seed) | np.uint64(1)
    mask = np.uint64(table.shape[0] - 1)
    sig = np.empty(5)
    for r in range(rows.shape[0]):
        m = rows[r]
        for d in range(3):
            mean = 0.0
            for k in range(k_count):
                mean += parts[m, k, d]
            mean /= k_count
            var = 0.0
            for k in range(k_count):
                dv = parts[m, k, d] - mean
                var += dv * dv
            sig[d] = max(scale * math.sqrt(var / k_count), min_pos)
        # Circular spread from an even subsample of at most 64 particles (trig dominates the cost).
        stride = max(1, k_count // 64)
        cs = 0.0
        sn = 0.0
        used = 0
        for k in range(0, k_count, stride):
            cs += math.cos(parts[m, k, 3])
            sn += math.sin(parts[m, k, 3])
            used += 1
        resultant = math.sqrt(cs * cs + sn * sn) / used
        resultant = min(max(resultant, 1e-12), 1.0)
        sig[3] = max(scale * math.sqrt(-2.0 * math.log(resultant)), min_theta)
        sig[4] = 0.0
        if rough_bias:
            mean = 0.0
            for k in range(k_count):
                mean += parts[m, k, 4]
            mean /= k_count
            var = 0.0
            for k in range(k_count):
                dv = parts[m, k, 4] - mean
                var += dv * dv
            sig[4] = max(scale * math.sqrt(var / k_count), min_bias)
        for k in range(k_count):
            state, rnd = xorshift_step(state)
            parts[m, k, 0] += sig[0] * table[(rnd >> np.uint64(48)) & mask]
            parts[m, k, 1] += sig[1] * table[(rnd >> np.uint64(32)) & mask]
            parts[m, k, 2] += sig[2] * table[(rnd >> np.uint64(16)) & mask]
            th = parts[m, k, 3] + sig[3] * table[rnd & mask]
            parts[m, k, 3] = (th + math.pi) % two_pi - math.pi
            if rough_bias:
                state, rnd = xorshift_step(state)
                b = parts[m, k, 4] + sig[4] * table[rnd & mask]
                parts[m, k, 4] = b if b > 0.0 else -b
