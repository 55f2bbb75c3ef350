import math

import numpy as np

from locar.core.config import FilterConfig
from locar.core.initialization import build_height_prior, sample_shell
from locar.core.range_models import range_loglik_many


def _radii(parts, centers):
    return np.linalg.norm(parts[..., :3] - centers[:, None, :], axis=-1)


def test_shell_radius_band_and_uniform_theta():
    cfg = FilterConfig(range_model="paper", nlos_prob=0.2, height_prior="none")
    centers = np.array([[0.0, 0.0, 0.0], [10.0, 1.0, -3.0]])
    parts = sample_shell(np.random.default_rng(0), centers, 4000, 7.0, cfg)
    r = _radii(parts, centers)
    assert np.all(np.abs(r - 7.0) <= 3 * cfg.range_sigma_m + cfg.range_band_m + 1e-4)
    assert abs(np.mean(np.cos(parts[..., 3]))) < 0.05
    # 'none': uniform in sin(elevation) means the vertical offset is uniform in [-r, r].
    y = parts[0, :, 1]
    assert abs(np.mean(np.abs(y)) - 3.5) < 0.2


def test_single_floor_prior_keeps_targets_near_display_height():
    cfg = FilterConfig(height_prior="single_floor", height_sigma_m=0.3)
    parts = sample_shell(np.random.default_rng(1), np.zeros((1, 3)), 4000, 8.0, cfg)
    assert np.percentile(np.abs(parts[0, :, 1]), 99) < 1.0


def test_multi_floor_prior_puts_mass_on_reachable_floor_levels():
    cfg = FilterConfig(height_prior="multi_floor", floor_height_m=4.0, floor_levels=2, height_sigma_m=0.2,
                       range_sigma_m=0.1)
    parts = sample_shell(np.random.default_rng(2), np.zeros((1, 3)), 6000, 9.0, cfg)
    y = parts[0, :, 1]
    level = np.round(y / 4.0)
    assert set(np.unique(level)) == {-2.0, -1.0, 0.0, 1.0, 2.0}
    assert np.percentile(np.abs(y - 4.0 * level), 95) < 0.5
    # A 3 m range cannot reach two floors away.
    near = sample_shell(np.random.default_rng(3), np.zeros((1, 3)), 4000, 3.0, cfg)
    assert np.abs(near[0, :, 1]).max() <= 3.0 + 0.5


def test_height_prior_table_prefers_floor_multiples():
    cfg = FilterConfig(height_prior="multi_floor", floor_height_m=4.0, floor_levels=2, height_sigma_m=0.3)
    prior = build_height_prior(cfg)
    lp = range_loglik_many(1, prior.params, prior.table, np.array([0.0, 2.0, 4.0, -8.0, 30.0]))
    assert lp[0] > lp[1] + 3 and lp[2] > lp[1] + 3 and lp[3] > lp[1] + 3
    assert np.isfinite(lp).all()
    assert build_height_prior(FilterConfig(height_prior="none")).weight == 0.0


def test_bias_is_taken_off_the_radius():
    cfg = FilterConfig(range_model="paper", nlos_prob=0.2, height_prior="none", range_sigma_m=0.1)
    bias = np.full((1, 500), 0.5)
    parts = sample_shell(np.random.default_rng(4), np.zeros((1, 3)), 500, 5.0, cfg, bias=bias, static=True)
    r = _radii(parts, np.zeros((1, 3)))
    assert np.all(np.abs(r - 4.5) <= 0.4 + 1e-4)
    assert np.all(parts[0, :, 4] == np.float32(0.5))
    assert np.all(parts[0, :, 3] == 0.0)
    assert math.isclose(float(np.median(r)), 4.5, abs_tol=0.05)
