"""Fit the estimator's range likelihood to ranges paired with true distances.

The densities are the ones of :mod:`locar.core.range_models` (same parameters, same formulas, evaluated
here in closed form instead of from the filter's table), as functions of the residual
``e = z - d - range_bias_m`` (measured range, true distance, bias; metres):

- ``mixture``: ``(1 - p_nlos - p_out) * flat-topped Gaussian(sigma, band) + p_nlos * exGaussian(sigma,
  nlos_bias_mean_m) + p_out / outlier_range_m``;
- ``gaussian``: ``(1 - p_out) * N(0, sigma) + p_out / outlier_range_m``;
- ``paper``: not a density (``1 - P_nlos`` inside ``|e| <= 3 sigma``, ``P_nlos`` outside), so it is fitted by
  coverage: ``sigma`` = 1.4826 MAD of the residuals about the bias, ``P_nlos`` = fraction outside the band.

Maximum likelihood with scipy (L-BFGS-B, bounded, a few fixed starts: deterministic). Goodness of fit:
mean log-likelihood per sample, the Kolmogorov-Smirnov distance between the model's CDF and the empirical
one, and a quantile table. The result is a config fragment for :meth:`FilterConfig.from_dict`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace

import numpy as np

from locar.datasets.range_tables import RangePairs
from locar.errors import DatasetError

QUANTILES = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
OUTLIER_RANGE_M = 300.0
# UWB ranges are < 300 m (the localizer's MAX_RANGE_M): residuals beyond this are not measurements and are
# dropped (and counted) before fitting or judging a model.
MAX_RESIDUAL_M = 300.0
# The CDF grid never holds more points than this, whatever the residuals' span.
MAX_CDF_GRID = 400_001
FIT_MODELS = ("mixture", "gaussian", "paper")
# Bounds of the mixture's parameters: bias, sigma, band, nlos_prob, nlos_bias_mean, outlier_prob.
_MIXTURE_BOUNDS = [(-1.0, 2.0), (0.005, 2.0), (0.0, 1.0), (0.0, 0.9), (0.03, 10.0), (1e-6, 0.2)]


def log_flat_gaussian(e: np.ndarray, sigma: float, band: float) -> np.ndarray:
    excess = np.maximum(np.abs(e) - band, 0.0) / sigma
    return -0.5 * excess**2 - math.log(2.0 * band + math.sqrt(2.0 * math.pi) * sigma)


def log_exgauss(e: np.ndarray, sigma: float, mean_excess: float) -> np.ndarray:
    """log density of N(0, sigma) + Exp(mean mean_excess) at e (vectorized, stable in both tails)."""
    from scipy.special import erfc, erfcx

    lam = 1.0 / mean_excess
    x = (lam * sigma * sigma - e) / (math.sqrt(2.0) * sigma)
    head = math.log(lam / 2.0) + lam / 2.0 * (lam * sigma * sigma - 2.0 * e)
    with np.errstate(divide="ignore"):
        log_erfc = np.where(x < 0.0, np.log(erfc(np.minimum(x, 0.0))), np.log(erfcx(np.maximum(x, 0.0))) - x * x)
    return head + log_erfc


def log_gaussian(e: np.ndarray, sigma: float) -> np.ndarray:
    return -0.5 * (e / sigma) ** 2 - math.log(math.sqrt(2.0 * math.pi) * sigma)


def logpdf(model: str, params: dict[str, float], e: np.ndarray) -> np.ndarray:
    """log p(e) of residuals e = z - d (bias NOT yet removed: this subtracts ``range_bias_m``)."""
    e = np.asarray(e, dtype=float) - params["range_bias_m"]
    sigma = params["range_sigma_m"]
    p_out = params.get("outlier_prob", 0.0)
    floor = p_out / params.get("outlier_range_m", OUTLIER_RANGE_M)
    with np.errstate(divide="ignore"):
        log_floor = np.log(floor) if floor > 0 else -np.inf
        if model == "gaussian":
            return np.logaddexp(math.log(1.0 - p_out) + log_gaussian(e, sigma), log_floor)
        if model == "mixture":
            p_nlos = params["nlos_prob"]
            parts = [
                np.full_like(e, log_floor),
                math.log(max(1.0 - p_nlos - p_out, 1e-300)) + log_flat_gaussian(e, sigma, params["range_band_m"]),
            ]
            if p_nlos > 0:
                parts.append(math.log(p_nlos) + log_exgauss(e, sigma, params["nlos_bias_mean_m"]))
            return np.logaddexp.reduce(np.stack(parts), axis=0)
    raise DatasetError(f"no density for range model {model!r}; densities exist for mixture and gaussian")


def model_cdf(model: str, params: dict[str, float], e: np.ndarray) -> np.ndarray:
    """CDF of the model at the residuals ``e`` (N,), by numerical integration on a fine grid."""
    sigma = params["range_sigma_m"]
    e = np.asarray(e, dtype=float)
    bound = MAX_RESIDUAL_M + 1.0  # beyond it the CDF is flat (0 or its end value): np.interp clamps
    lo = min(float(np.min(e)), params["range_bias_m"] - params.get("range_band_m", 0.0) - 15 * sigma) - 1.0
    hi = float(np.max(e)) + 1e-9
    lo, hi = max(lo, -bound), min(max(hi, lo + 1e-6), bound)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        lo, hi = -bound, bound
    n = int(min(MAX_CDF_GRID - 1, math.ceil((hi - lo) / min(sigma / 20.0, 0.005)))) + 1
    grid, step = np.linspace(lo, hi, max(n, 2), retstep=True)
    dens = np.exp(logpdf(model, params, grid))
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * step)])
    return np.interp(e, grid, cdf)


@dataclass(frozen=True)
class PairBias:
    pair: str
    n: int
    median_m: float
    sigma_m: float


@dataclass(frozen=True)
class RangeFit:
    """A fitted range model and its goodness of fit.

    ``params`` are FilterConfig fields; ``loglik_per_sample`` mean log density (nats; NaN for ``paper``);
    ``ks`` Kolmogorov-Smirnov distance (NaN for ``paper``); ``quantiles`` rows (q, empirical, model);
    ``coverage`` for ``paper``: fraction of residuals inside the 3-sigma band.
    """

    model: str
    params: dict[str, float]
    n: int
    loglik_per_sample: float
    ks: float
    quantiles: list[tuple[float, float, float]]
    source: str
    pair_biases: list[PairBias] = field(default_factory=list)
    coverage: float | None = None
    node_biases: dict[str, float] | None = None
    dropped_beyond_bound: int = 0

    def config_fragment(self) -> dict[str, float | str]:
        return {"range_model": self.model, **self.params}

    def to_toml(self) -> str:
        lines = [
            f"# Range model fitted by `locar fit-range-model` on {self.source} ({self.n} ranges).",
            f"# mean log-likelihood per sample {self.loglik_per_sample:.4f}, KS distance {self.ks:.4f}.",
        ]
        if self.node_biases:
            lines.append("# Ranges were corrected by per-node biases first (calibrated boards):")
            lines.append("# " + ", ".join(f"{k} {v:+.3f} m" for k, v in self.node_biases.items()))
        lines.append("# Load with FilterConfig.from_dict(tomllib.load(f)).")
        for k, v in self.config_fragment().items():
            lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {float(v):.6g}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        return {
            "model": self.model, "source": self.source, "n": self.n, "params": self.params,
            "loglik_per_sample": self.loglik_per_sample, "ks": self.ks,
            "quantiles": [{"q": q, "empirical_m": a, "model_m": b} for q, a, b in self.quantiles],
            "coverage": self.coverage, "node_biases": self.node_biases,
            "dropped_beyond_bound": self.dropped_beyond_bound,
            "pair_biases": [vars(p) for p in self.pair_biases],
        }


def pair_biases(pairs: RangePairs) -> list[PairBias]:
    keys = pairs.pair_keys()
    out = []
    for k in sorted(set(keys.tolist())):
        e = pairs.error_m[keys == k]
        med = float(np.median(e))
        out.append(PairBias(k, int(e.size), round(med, 4), round(float(1.4826 * np.median(np.abs(e - med))), 4)))
    return out


def _quantile_table(model: str, params: dict[str, float], e: np.ndarray) -> list[tuple[float, float, float]]:
    grid = np.linspace(np.min(e) - 1.0, np.max(e) + 1.0, 20001)
    cdf = model_cdf(model, params, grid)
    rows = []
    for q in QUANTILES:
        rows.append((q, round(float(np.quantile(e, q)), 4), round(float(np.interp(q, cdf, grid)), 4)))
    return rows


def ks_distance(model: str, params: dict[str, float], e: np.ndarray) -> float:
    x = np.sort(e)
    cdf = model_cdf(model, params, x)
    n = x.size
    upper = np.arange(1, n + 1) / n
    lower = np.arange(0, n) / n
    return float(max(np.max(upper - cdf), np.max(cdf - lower)))


def drop_beyond_bound(pairs: RangePairs) -> tuple[RangePairs, int]:
    """``pairs`` without the rows whose range, true distance or residual is beyond ``MAX_RESIDUAL_M``
    (or not finite): no UWB measurement; and how many were dropped."""
    with np.errstate(invalid="ignore", over="ignore"):
        ok = (
            np.isfinite(pairs.error_m) & (np.abs(pairs.error_m) <= MAX_RESIDUAL_M)
            & (np.abs(pairs.range_m) <= MAX_RESIDUAL_M) & (np.abs(pairs.true_m) <= MAX_RESIDUAL_M)
        )
    if ok.all():
        return pairs, 0
    return pairs.subset(ok), int((~ok).sum())


def evaluate(model: str, params: dict[str, float], pairs: RangePairs) -> RangeFit:
    """Goodness of fit of given parameters (no fitting) on ``pairs`` (rows beyond ``MAX_RESIDUAL_M``
    dropped and counted in ``dropped_beyond_bound``)."""
    pairs, dropped = drop_beyond_bound(pairs)
    return dc_replace(_evaluate(model, params, pairs), dropped_beyond_bound=dropped)


def _evaluate(model: str, params: dict[str, float], pairs: RangePairs) -> RangeFit:
    e = pairs.error_m
    if e.size < 10:
        raise DatasetError(f"{pairs.source}: {e.size} ranges are too few to judge a range model (need 10)")
    if model == "paper":
        inside = np.abs(e - params["range_bias_m"]) <= 3.0 * params["range_sigma_m"]
        return RangeFit(model, params, int(e.size), math.nan, math.nan, [], pairs.source, pair_biases(pairs),
                        coverage=float(inside.mean()))
    ll = float(np.mean(logpdf(model, params, e)))
    return RangeFit(
        model, params, int(e.size), ll, ks_distance(model, params, e), _quantile_table(model, params, e),
        pairs.source, pair_biases(pairs),
    )


def _round(params: dict[str, float]) -> dict[str, float]:
    return {k: float(f"{v:.5g}") for k, v in params.items()}


def fit_range_model(pairs: RangePairs, model: str = "mixture", *, max_samples: int = 20000) -> RangeFit:
    """Fit ``model`` ("mixture", "gaussian" or "paper") to ``pairs`` by maximum likelihood.

    ``max_samples``: the optimizer sees an evenly strided subset of at most this many residuals
    (deterministic); the reported figures use all of them.
    """
    from scipy.optimize import minimize

    if model not in FIT_MODELS:
        raise DatasetError(f"unknown range model {model!r}; choose one of {', '.join(FIT_MODELS)}")
    pairs, dropped = drop_beyond_bound(pairs)
    e_all = pairs.error_m
    if e_all.size < 10:
        raise DatasetError(
            f"{pairs.source}: {e_all.size} ranges are too few to fit a range model (need 10)"
            + (f"; {dropped} rows beyond {MAX_RESIDUAL_M:g} m were dropped as no UWB measurement" if dropped else "")
        )
    stride = max(1, e_all.size // max_samples)
    e = e_all[::stride]
    med = float(np.median(e))
    mad = float(1.4826 * np.median(np.abs(e - med))) or 0.01
    if model == "paper":
        params = {"range_bias_m": med, "range_sigma_m": max(mad, 0.005)}
        outside = float(np.mean(np.abs(e_all - med) > 3.0 * params["range_sigma_m"]))
        params["nlos_prob"] = min(max(outside, 1e-3), 0.49)
        return dc_replace(_evaluate("paper", _round(params), pairs), dropped_beyond_bound=dropped)
    if model == "gaussian":
        def unpack(x):
            return {"range_bias_m": x[0], "range_sigma_m": x[1], "outlier_prob": x[2],
                    "outlier_range_m": OUTLIER_RANGE_M}
        starts = [[med, mad, 0.01], [float(np.mean(e)), float(np.std(e)) or 0.01, 1e-4]]
        bounds = [_MIXTURE_BOUNDS[0], _MIXTURE_BOUNDS[1], _MIXTURE_BOUNDS[5]]
    else:
        def unpack(x):
            return {"range_bias_m": x[0], "range_sigma_m": x[1], "range_band_m": x[2], "nlos_prob": x[3],
                    "nlos_bias_mean_m": x[4], "outlier_prob": x[5], "outlier_range_m": OUTLIER_RANGE_M}
        q10 = float(np.quantile(e, 0.1))
        starts = [
            [med, mad, 0.0, 0.2, 0.3, 0.01],
            [q10 + mad, 0.5 * mad, mad, 0.4, max(med - q10, 0.05), 0.01],
            [med, mad, 0.5 * mad, 0.05, 1.0, 1e-3],
        ]
        bounds = _MIXTURE_BOUNDS

    def objective(x):
        if model == "mixture" and x[3] + x[5] >= 0.95:
            return 1e6
        value = -float(np.mean(logpdf(model, unpack(x), e)))
        return value if math.isfinite(value) else 1e6

    best = None
    for x0 in starts:
        x0 = [min(max(v, lo), hi) for v, (lo, hi) in zip(x0, bounds)]
        res = minimize(objective, x0, method="L-BFGS-B", bounds=bounds)
        if best is None or res.fun < best.fun:
            best = res
    return dc_replace(_evaluate(model, _round(unpack(best.x)), pairs), dropped_beyond_bound=dropped)


def subtract_node_biases(pairs: RangePairs, biases: dict[str, float]) -> RangePairs:
    """Ranges corrected by per-node biases: ``z - b_i - b_j`` (nodes without a bias: 0)."""
    corr = np.array([biases.get(a, 0.0) + biases.get(b, 0.0) for a, b in zip(pairs.initiator, pairs.responder)])
    return RangePairs(pairs.t, pairs.initiator, pairs.responder, pairs.range_m - corr, pairs.true_m, pairs.source,
                      pairs.extras)
