"""Range likelihoods p(z | predicted distance), in a registry of named models.

Every model is a function of the range residual e = z - ||V - D|| - b (b: configured constant bias plus,
with bias self-calibration, the particle's own bias). Models:

``paper``    the seed paper's model (section 4.1.3), exactly: 1 - P_nlos inside the band |e| <= 3 sigma_r,
             P_nlos outside (evaluated directly, no table).
``mixture``  the default: (1 - p_nlos - p_out) * LOS + p_nlos * NLOS + p_out * uniform(0, R), where
             LOS is a flat-topped Gaussian (flat over |e| <= band, Gaussian shoulders of std sigma), so that
             small correlated errors are not over-counted, NLOS is an exponentially modified Gaussian
             (walls and floors add distance, never remove it: mean excess nlos_bias_mean_m), and the uniform
             floor absorbs gross outliers (DW1000 jumps to 45-254 m).
``gaussian`` N(e; 0, sigma) with the same outlier floor, for ablations.

**Floor slabs** (``slab_nlos_prob`` > 0, with the mixture and the multi-floor height prior): a range
between devices on different floors always crosses concrete slabs, and each slab adds excess delay.
Such a range is explained by its own mixture, NLOS weight ``slab_nlos_prob`` and mean excess
``n * slab_nlos_mean_m`` for ``n`` slabs, where ``n = round(|dy| / floor_height_m)`` is read from the
hypothesis's own vertical offset dy. The same-floor mixture above keeps its parameters. Every kernel
that scores a range (weights, teammates' ranges, window re-seeding) calls :func:`range_loglik_vertical`.

Continuous models are tabulated once on a fine grid in e (step <= sigma/20) and read with linear
interpolation inside the kernels, which keeps the per-particle cost to a few nanoseconds.
Tempering of repeated same-pair ranges is an exponent alpha in (0, 1] applied by the filter (see
:class:`PairTempering`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from locar.core.config import FilterConfig
from locar.errors import ConfigError

MODEL_PAPER = 0
MODEL_TABLE = 1
#: Slab counts that get their own range model; ranges through more slabs use the deepest one (UWB
#: hardly reaches through four slabs, and a table per floor of a tower would cost megabytes).
MAX_SLAB_MODELS = 4


@njit(cache=True, inline="always")
def range_loglik(model_id, params, table, e):
    """log p(e) for one residual e (m). params/table as built by :func:`build_range_likelihood`."""
    if model_id == MODEL_PAPER:
        if abs(e) <= params[0]:
            return params[1]
        return params[2]
    x = (e - params[0]) * params[1]
    if not x > 0.0:  # a NaN reads the table's edge, not memory before it (int(NaN) is negative)
        return table[0]
    n = table.shape[0]
    if x >= n - 1:
        return table[n - 1]
    i = int(x)
    f = x - i
    return table[i] * (1.0 - f) + table[i + 1] * f


@njit(cache=True, inline="always")
def range_loglik_vertical(model_id, params, tables, inv_slab_height, e, dy):
    """log p(e) for a residual e (m) of a range whose ends are dy (m) apart vertically.

    ``tables`` (L + 1, n): row 0 the same-floor model, row n the model of n slabs crossed (n =
    round(|dy| * inv_slab_height), capped at L <= MAX_SLAB_MODELS); inv_slab_height = 0 always reads row 0.
    """
    if model_id == MODEL_PAPER:  # no table (and no slab model)
        if abs(e) <= params[0]:
            return params[1]
        return params[2]
    # No branch on the slab count and no row views: this runs once per particle per range.
    row = min(max(int(abs(dy) * inv_slab_height + 0.5), 0), tables.shape[0] - 1)
    x = (e - params[0]) * params[1]
    if not x > 0.0:  # NaN: the table's edge, as in range_loglik
        return tables[row, 0]
    n = tables.shape[1]
    if x >= n - 1:
        return tables[row, n - 1]
    i = int(x)
    f = x - i
    return tables[row, i] * (1.0 - f) + tables[row, i + 1] * f


@njit(cache=True, nogil=True)
def range_loglik_many(model_id, params, table, residuals):
    """Vectorised :func:`range_loglik` over a (N,) float64 array of residuals (for tests and fitting)."""
    out = np.empty(residuals.shape[0])
    for i in range(residuals.shape[0]):
        out[i] = range_loglik(model_id, params, table, residuals[i])
    return out


@dataclass(frozen=True)
class RangeLikelihood:
    """A built range model: ``model_id``/``params``/``table`` feed the numba kernels.

    ``offset_m`` is the configured constant bias subtracted from every range before the model.
    ``tables`` (L + 1, n): ``table`` in row 0, then the models of ranges crossing 1..L floor slabs on the
    same grid; ``inv_slab_height`` (1/m) turns a vertical offset into a row, 0 when the slab model is off
    (see the module docstring; then ``tables`` is ``table`` alone).
    """

    name: str
    model_id: int
    params: np.ndarray
    table: np.ndarray
    offset_m: float
    tables: np.ndarray
    inv_slab_height: float

    def logpdf(self, residual_m: np.ndarray) -> np.ndarray:
        """log density of residuals e = z - d - offset (m), shape preserved."""
        r = np.asarray(residual_m, dtype=np.float64)
        return range_loglik_many(self.model_id, self.params, self.table, r.ravel()).reshape(r.shape)

    def logpdf_vertical(self, residual_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """log density of residuals whose ranges span vertical offsets ``dy_m`` (m), broadcast together."""
        r, dy = np.broadcast_arrays(np.asarray(residual_m, dtype=np.float64), np.asarray(dy_m, dtype=np.float64))
        out = _loglik_vertical_many(self.model_id, self.params, self.tables, self.inv_slab_height,
                                    np.ascontiguousarray(r).ravel(), np.ascontiguousarray(dy).ravel())
        return out.reshape(r.shape)

    @property
    def nbytes(self) -> int:
        return int(self.params.nbytes + self.tables.nbytes)


@njit(cache=True, nogil=True)
def _loglik_vertical_many(model_id, params, tables, inv_slab_height, residuals, dys):
    out = np.empty(residuals.shape[0])
    for i in range(residuals.shape[0]):
        out[i] = range_loglik_vertical(model_id, params, tables, inv_slab_height, residuals[i], dys[i])
    return out


def _log_flat_gaussian(e: np.ndarray, sigma: float, band: float) -> np.ndarray:
    excess = np.maximum(np.abs(e) - band, 0.0) / sigma
    return -0.5 * excess**2 - math.log(2.0 * band + math.sqrt(2.0 * math.pi) * sigma)


@njit(cache=True, nogil=True)
def _log_exgauss(e: np.ndarray, sigma: float, mean_excess: float) -> np.ndarray:
    """log of the exponentially modified Gaussian (Gaussian std sigma at 0 + Exp(mean_excess)) at each
    residual of ``e`` (N,) float64. Compiled: a filter tabulates it on about 25 000 residuals per slab
    model when it is built, which took 40-50 ms in Python; numba calls the same C library ``erfc`` as
    ``math.erfc``, so the tables are the same to the bit."""
    lam = 1.0 / mean_excess
    out = np.empty_like(e)
    for i in range(e.shape[0]):
        ei = e[i]
        x = (lam * sigma * sigma - ei) / (math.sqrt(2.0) * sigma)
        head = math.log(lam / 2.0) + lam / 2.0 * (lam * sigma * sigma - 2.0 * ei)
        c = math.erfc(x)
        if c > 1e-300:
            out[i] = head + math.log(c)
        else:  # asymptotic erfc(x) ~ exp(-x^2) / (x sqrt(pi)) for large x
            out[i] = head - x * x - math.log(x * math.sqrt(math.pi))
    return out


def _log_gaussian(e: np.ndarray, sigma: float) -> np.ndarray:
    return -0.5 * (e / sigma) ** 2 - math.log(math.sqrt(2.0 * math.pi) * sigma)


def _tabulate(config: FilterConfig, log_density) -> tuple[np.ndarray, np.ndarray]:
    sigma = config.range_sigma_m
    step = min(sigma / 20.0, 0.005)
    lo = -(config.range_band_m + 15.0 * sigma + 1.0)
    hi = max(40.0, 40.0 * config.nlos_bias_mean_m)
    grid = np.arange(lo, hi + step, step)
    table = log_density(grid)
    params = np.array([lo, 1.0 / step], dtype=np.float64)
    return params, table.astype(np.float64)


def _mixture(config: FilterConfig) -> tuple[int, np.ndarray, np.ndarray]:
    w_out = config.outlier_prob
    w_nlos = config.nlos_prob
    w_los = 1.0 - w_out - w_nlos
    floor = w_out / config.outlier_range_m

    def log_density(e: np.ndarray) -> np.ndarray:
        parts = [np.log(floor) + np.zeros_like(e) if floor > 0 else np.full_like(e, -np.inf)]
        parts.append(math.log(w_los) + _log_flat_gaussian(e, config.range_sigma_m, config.range_band_m))
        if w_nlos > 0:
            parts.append(math.log(w_nlos) + _log_exgauss(e, config.range_sigma_m, config.nlos_bias_mean_m))
        return np.logaddexp.reduce(np.stack(parts), axis=0)

    params, table = _tabulate(config, log_density)
    return MODEL_TABLE, params, table


def _slab_tables(config: FilterConfig, params: np.ndarray, size: int) -> np.ndarray:
    """(L, size), L = min(floor_levels, MAX_SLAB_MODELS): the mixture for ranges crossing 1..L slabs, on
    the grid of params."""
    grid = params[0] + np.arange(size) / params[1]
    w_out = config.outlier_prob
    w_nlos = config.slab_nlos_prob
    w_los = 1.0 - w_out - w_nlos
    floor = w_out / config.outlier_range_m
    count = min(config.floor_levels, MAX_SLAB_MODELS)
    tables = np.empty((count, size))
    for level in range(count):
        parts = [np.log(floor) + np.zeros_like(grid) if floor > 0 else np.full_like(grid, -np.inf),
                 math.log(w_nlos) + _log_exgauss(grid, config.range_sigma_m, config.slab_nlos_mean_m * (level + 1))]
        if w_los > 0:
            parts.append(math.log(w_los) + _log_flat_gaussian(grid, config.range_sigma_m, config.range_band_m))
        tables[level] = np.logaddexp.reduce(np.stack(parts), axis=0)
    return tables


def slab_model_enabled(config: FilterConfig) -> bool:
    """Whether ranges across floors get their own model: the mixture, a multi-floor prior, several floors."""
    return (config.slab_nlos_prob > 0.0 and config.range_model == "mixture" and config.height_prior == "multi_floor"
            and config.floor_levels > 0)


def _gaussian(config: FilterConfig) -> tuple[int, np.ndarray, np.ndarray]:
    floor = config.outlier_prob / config.outlier_range_m

    def log_density(e: np.ndarray) -> np.ndarray:
        g = math.log(1.0 - config.outlier_prob) + _log_gaussian(e, config.range_sigma_m)
        return np.logaddexp(g, np.log(floor)) if floor > 0 else g

    params, table = _tabulate(config, log_density)
    return MODEL_TABLE, params, table


def _paper(config: FilterConfig) -> tuple[int, np.ndarray, np.ndarray]:
    p = config.nlos_prob
    params = np.array([3.0 * config.range_sigma_m, math.log(1.0 - p), math.log(p)], dtype=np.float64)
    return MODEL_PAPER, params, np.zeros(1, dtype=np.float64)


RANGE_MODEL_REGISTRY = {"mixture": _mixture, "paper": _paper, "gaussian": _gaussian}


def build_range_likelihood(config: FilterConfig) -> RangeLikelihood:
    """Build the model named by ``config.range_model``; unknown names raise ConfigError."""
    try:
        builder = RANGE_MODEL_REGISTRY[config.range_model]
    except KeyError:
        raise ConfigError(
            "range_model", f"unknown range model {config.range_model!r}; choose one of {sorted(RANGE_MODEL_REGISTRY)}"
        ) from None
    model_id, params, table = builder(config)
    if slab_model_enabled(config):
        tables = np.vstack([table[None, :], _slab_tables(config, params, table.shape[0])])
        inv_slab_height = 1.0 / config.floor_height_m
    else:
        tables = np.ascontiguousarray(table[None, :])
        inv_slab_height = 0.0
    # ``table`` is row 0 of ``tables`` (a view), so the same-floor model is stored once.
    return RangeLikelihood(config.range_model, model_id, params, tables[0], config.range_bias_m, tables, inv_slab_height)


class PairTempering:
    """Exponent for repeated ranges of one pair: alpha = max(alpha_min, 1 / n).

    n is a count of this pair's recent ranges that decays with elapsed time (time constant
    ``correlation_s``) and with the pair's motion (``decorrelation_m`` of path, display + target): ranges
    taken in quick succession from nearly the same geometry share most of their error (multipath, NLOS
    excess), so together they carry about one range's worth of information.
    """

    def __init__(self, correlation_s: float, decorrelation_m: float, alpha_min: float, enabled: bool = True):
        self.correlation_s = correlation_s
        self.decorrelation_m = decorrelation_m
        self.alpha_min = alpha_min
        self.enabled = enabled
        self.count = 0.0
        self.t_last = -math.inf

    def exponent(self, t: float, moved_m: float) -> float:
        """Register one range at time t (s) after ``moved_m`` of relative motion; return its exponent."""
        if not self.enabled:
            return 1.0
        if math.isfinite(self.t_last):
            decay = math.exp(-max(t - self.t_last, 0.0) / self.correlation_s - max(moved_m, 0.0) / self.decorrelation_m)
        else:
            decay = 0.0
        self.count = self.count * decay + 1.0
        self.t_last = t
        return max(self.alpha_min, 1.0 / self.count)
