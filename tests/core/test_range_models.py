import math

import numpy as np
import pytest

from locar.core.config import FilterConfig
from locar.core.range_models import PairTempering, build_range_likelihood
from locar.errors import ConfigError


def test_paper_model_is_exactly_the_band_with_floor():
    cfg = FilterConfig(range_model="paper", range_sigma_m=0.1, nlos_prob=0.2)
    model = build_range_likelihood(cfg)
    e = np.array([-0.31, -0.3, -0.1, 0.0, 0.29, 0.3, 0.31, 5.0])
    got = model.logpdf(e)
    inside = math.log(0.8)
    outside = math.log(0.2)
    np.testing.assert_allclose(got, [outside, inside, inside, inside, inside, inside, outside, outside])


def test_mixture_is_a_density_with_a_positive_nlos_tail():
    cfg = FilterConfig(range_sigma_m=0.1, range_band_m=0.1, nlos_prob=0.25, nlos_bias_mean_m=0.8, outlier_prob=0.02)
    model = build_range_likelihood(cfg)
    grid = np.linspace(-3.0, 30.0, 200_001)
    density = np.exp(model.logpdf(grid))
    floor = 0.02 / cfg.outlier_range_m
    mass = np.trapezoid(density - floor, grid)
    assert mass == pytest.approx(0.98, abs=2e-3)
    # Walls add distance: a range 0.8 m long is far more likely than 0.8 m short.
    assert model.logpdf(np.array([0.8]))[0] > model.logpdf(np.array([-0.8]))[0] + 5.0
    # Flat LOS core: no preference inside the band.
    core = model.logpdf(np.array([-0.05, 0.0, 0.05]))
    assert np.ptp(core) < 0.2
    # Gross outliers are floored, never -inf.
    assert np.isfinite(model.logpdf(np.array([250.0, -50.0]))).all()


def test_the_nlos_log_density_is_the_exponentially_modified_gaussian_in_both_regimes():
    from locar.core.range_models import _log_exgauss

    sigma, mean_excess = 0.3, 3.0
    lam = 1.0 / mean_excess
    e = np.array([-6.0, -1.0, 0.0, 0.5, 3.0, 40.0])
    # the textbook form, lam/2 exp(lam/2 (lam sigma^2 - 2 e)) erfc((lam sigma^2 - e) / (sqrt 2 sigma))
    expected = [math.log(lam / 2.0) + lam / 2.0 * (lam * sigma**2 - 2.0 * x)
                + math.log(math.erfc((lam * sigma**2 - x) / (math.sqrt(2.0) * sigma))) for x in e.tolist()]
    np.testing.assert_array_equal(_log_exgauss(e, sigma, mean_excess), expected)  # the same C erfc, bit for bit
    # far below zero erfc underflows; the asymptotic form continues the curve (Gaussian decay, no -inf)
    deep = _log_exgauss(np.array([-12.0, -11.9]), 0.1, 1.0)
    assert np.isfinite(deep).all() and deep[0] < deep[1] < -6000.0


def test_gaussian_model_and_offset():
    model = build_range_likelihood(FilterConfig(range_model="gaussian", range_sigma_m=0.2, range_bias_m=0.3))
    assert model.offset_m == 0.3
    lp = model.logpdf(np.array([0.0, 0.2, 0.4]))
    # Gaussian log-density differences: -0.5, -2 (floor negligible so close)
    assert lp[0] - lp[1] == pytest.approx(0.5, abs=1e-3)
    assert lp[0] - lp[2] == pytest.approx(2.0, abs=1e-3)


def test_ranges_across_floors_have_their_own_model_per_slab_count():
    cfg = FilterConfig(floor_height_m=4.0, floor_levels=2, slab_nlos_prob=0.9, slab_nlos_mean_m=2.0)
    model = build_range_likelihood(cfg)
    e = np.array([-0.3, 0.0, 1.0, 2.5, 5.0])
    # Same floor (|dy| under half a floor): exactly the same-floor mixture.
    np.testing.assert_array_equal(model.logpdf_vertical(e, 1.9), model.logpdf(e))
    np.testing.assert_array_equal(model.logpdf_vertical(e, -1.9), model.logpdf(e))
    one_up, one_down = model.logpdf_vertical(e, 4.2), model.logpdf_vertical(e, -3.8)
    np.testing.assert_array_equal(one_up, one_down)
    # A slab makes a long range the expected case and an exact one less likely than on the same floor.
    assert one_up[3] > model.logpdf(e)[3] and one_up[1] < model.logpdf(e)[1]
    # Two slabs: longer still; beyond the building's levels the deepest model holds.
    two = model.logpdf_vertical(e, 8.0)
    assert two[4] > one_up[4] and two[1] < one_up[1]
    np.testing.assert_array_equal(model.logpdf_vertical(e, 20.0), two)
    # Each slab model is a density (the outlier floor aside), like the same-floor one.
    grid = np.linspace(-3.0, 60.0, 300_001)
    floor = cfg.outlier_prob / cfg.outlier_range_m
    for dy in (4.0, 8.0):
        mass = np.trapezoid(np.exp(model.logpdf_vertical(grid, dy)) - floor, grid)
        assert mass == pytest.approx(1.0 - cfg.outlier_prob, abs=5e-3)


@pytest.mark.parametrize("overrides", [
    {"slab_nlos_prob": 0.0}, {"floor_levels": 0}, {"height_prior": "single_floor"},
    {"range_model": "gaussian"}, {"range_model": "paper", "nlos_prob": 0.2},
])
def test_the_slab_model_is_off_where_it_does_not_apply(overrides):
    model = build_range_likelihood(FilterConfig(**overrides))
    e = np.array([-0.3, 0.0, 1.0, 2.5])
    assert model.inv_slab_height == 0.0 and model.tables.shape[0] == 1
    np.testing.assert_array_equal(model.logpdf_vertical(e, 4.0), model.logpdf(e))


def test_unknown_model_is_a_config_error():
    cfg = FilterConfig()
    object.__setattr__(cfg, "range_model", "laplace")
    with pytest.raises(ConfigError) as err:
        build_range_likelihood(cfg)
    assert err.value.key == "range_model"


def test_tempering_decays_with_repeats_and_recovers_with_time_and_motion():
    temper = PairTempering(correlation_s=1.0, decorrelation_m=1.0, alpha_min=0.1)
    alphas = [temper.exponent(0.1 * i, 0.0) for i in range(30)]
    assert alphas[0] == 1.0
    assert alphas[-1] < 0.15 and all(a >= 0.1 for a in alphas)
    assert all(b <= a + 1e-12 for a, b in zip(alphas, alphas[1:]))
    assert temper.exponent(30.0, 0.0) > 0.95  # long gap: independent again
    temper.exponent(30.1, 0.0)
    assert temper.exponent(30.2, 5.0) > 0.9  # the pair moved a lot: decorrelated
    off = PairTempering(1.0, 1.0, 0.1, enabled=False)
    assert [off.exponent(0.01 * i, 0.0) for i in range(5)] == [1.0] * 5
