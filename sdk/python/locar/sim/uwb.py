"""UWB DS-TWR range error model.

For one exchange between nodes i and j at true distance d, with ``n_d`` drywall walls, ``n_c`` concrete
walls and ``n_s`` slabs on the straight path (see :meth:`Building.crossings`):

    range = d + noise + bias + antenna_i + antenna_j          (or an outlier, see below)

- ``noise`` ~ zero-mean, std ``sigma(d) = sigma_m * (1 + sigma_growth_per_10m * d / 10)``, times
  ``nlos_sigma_factor`` when the path is obstructed. A share ``noise_correlation`` of its variance is a
  per-pair Ornstein-Uhlenbeck process (correlation time ``noise_correlation_time_s``): consecutive
  ranges of one pair are correlated, as real ones are (multipath changes slowly as people move).
- ``bias`` >= 0 always (walls and floors add path length, never remove it):
  ``bias = nlos_bias_scale * (drywall_bias_m n_d + concrete_bias_m n_c + slab_bias_m n_s) * X``
  with X exponentially distributed with mean 1 (heavy-tailed, mean = std as in the IDLab figures), its
  uniform quantile driven by another per-pair OU process, so the bias persists for a few seconds.
- ``antenna_*``: per-node constant antenna-delay error (0 for calibrated boards, the default).
- gross outliers with probability ``outlier_rate``: ``d + U(outlier_min_m, outlier_max_m)``
  (DW1000 ranges jumping to tens of metres when initiators collide).

Success of an exchange (used by the MAC): the link attenuation ``20 log10(d) + losses(walls, slabs)`` is
compared with the budget ``20 log10(max_range_m)``; failure probability ``drop_base + (1 - drop_base) *
sigmoid((attenuation - budget) / drop_width_db)``, and 1 beyond ``max_range_m``. So LOS links reach
``max_range_m`` and heavy NLOS links much less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from locar.sim.building import Crossings
from locar.sim.scenario import UwbSpec

# Ranges outside this window are discarded at the source by the firmware (hardware-facts.md).
FIRMWARE_MIN_RANGE_M = -5.0
FIRMWARE_MAX_RANGE_M = 100.0


@dataclass(frozen=True)
class RangeDraw:
    """Components of simulated ranges, each (M,) metres; ``range_m`` is what the board reports."""

    range_m: np.ndarray
    true_m: np.ndarray
    noise_m: np.ndarray
    bias_m: np.ndarray
    antenna_m: np.ndarray
    outlier: np.ndarray  # bool


def link_attenuation_db(distance_m: np.ndarray, crossings: Crossings, spec: UwbSpec) -> np.ndarray:
    """Free-space-like loss relative to 1 m plus wall and slab losses (dB), (M,)."""
    d = np.maximum(np.asarray(distance_m, dtype=float), 0.5)
    return (20.0 * np.log10(d) + spec.drywall_loss_db * crossings.drywall + spec.concrete_loss_db * crossings.concrete
            + spec.slab_loss_db * crossings.slabs)


def link_failure_probability(distance_m: np.ndarray, crossings: Crossings, spec: UwbSpec) -> np.ndarray:
    """Probability that one DS-TWR exchange fails on the channel (not counting collisions), (M,)."""
    d = np.asarray(distance_m, dtype=float)
    margin = link_attenuation_db(d, crossings, spec) - 20.0 * np.log10(spec.max_range_m)
    p = spec.drop_base + (1.0 - spec.drop_base) / (1.0 + np.exp(-margin / spec.drop_width_db))
    return np.where(d > spec.max_range_m, 1.0, p)


@njit(cache=True)
def _ou_irregular(t: np.ndarray, group: np.ndarray, w: np.ndarray, tau: float) -> np.ndarray:
    """Unit-variance OU samples at irregular times; ``t``/``group`` sorted by (group, t); a new group
    restarts from the stationary distribution."""
    out = np.empty_like(w)
    for k in range(t.size):
        if k == 0 or group[k] != group[k - 1]:
            out[k] = w[k]
        else:
            a = np.exp(-(t[k] - t[k - 1]) / tau)
            out[k] = a * out[k - 1] + np.sqrt(1.0 - a * a) * w[k]
    return out


def correlated_normal(t: np.ndarray, group: np.ndarray, tau: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance Gaussian process samples (M,), independent across groups, OU-correlated in time
    within a group (``tau`` s). Inputs in any order."""
    if t.size == 0:
        return np.zeros(0)
    order = np.lexsort((t, group))
    w = rng.standard_normal(t.size)
    x = _ou_irregular(np.ascontiguousarray(t[order], dtype=np.float64), np.ascontiguousarray(group[order], dtype=np.int64), w, float(tau))
    out = np.empty_like(x)
    out[order] = x
    return out


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr

    return ndtr(x)


def draw_ranges(t: np.ndarray, initiator: np.ndarray, responder: np.ndarray, true_m: np.ndarray, crossings: Crossings,
                spec: UwbSpec, rng: np.random.Generator, antenna_bias_m: np.ndarray | None = None) -> RangeDraw:
    """Reported ranges of successful exchanges. ``t`` (M,) s, ``initiator``/``responder`` (M,) node
    indices, ``true_m`` (M,) true distances, ``antenna_bias_m`` (N,) per-node constant or None."""
    true_m = np.asarray(true_m, dtype=float)
    m = true_m.size
    lo = np.minimum(initiator, responder).astype(np.int64)
    hi = np.maximum(initiator, responder).astype(np.int64)
    pair = lo * 100003 + hi
    obstructed = crossings.obstructed
    sigma = spec.sigma_m * (1.0 + spec.sigma_growth_per_10m * true_m / 10.0)
    sigma = np.where(obstructed, sigma * spec.nlos_sigma_factor, sigma)
    rho = spec.noise_correlation
    slow = correlated_normal(t, pair, spec.noise_correlation_time_s, rng)
    noise = sigma * (np.sqrt(rho) * slow + np.sqrt(1.0 - rho) * rng.standard_normal(m))
    mean_bias = spec.nlos_bias_scale * (spec.drywall_bias_m * crossings.drywall + spec.concrete_bias_m * crossings.concrete
                                        + spec.slab_bias_m * crossings.slabs)
    u = _normal_cdf(correlated_normal(t, pair, spec.noise_correlation_time_s, rng))
    bias = mean_bias * -np.log1p(-np.clip(u, 0.0, 1.0 - 1e-12))
    if antenna_bias_m is None:
        antenna = np.zeros(m)
    else:
        antenna = antenna_bias_m[initiator] + antenna_bias_m[responder]
    outlier = rng.random(m) < spec.outlier_rate
    gross = true_m + rng.uniform(spec.outlier_min_m, spec.outlier_max_m, m)
    reported = np.where(outlier, gross, true_m + noise + bias + antenna)
    return RangeDraw(reported, true_m, noise, bias, antenna, outlier)
