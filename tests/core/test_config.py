import pytest

from locar.core.config import FilterConfig
from locar.errors import ConfigError


def test_defaults_are_valid_and_frozen():
    cfg = FilterConfig()
    assert cfg.range_model == "mixture"
    assert cfg.resampling == "systematic"
    with pytest.raises(Exception):
        cfg.range_sigma_m = 0.2  # type: ignore[misc]


def test_from_dict_rejects_unknown_keys_naming_them():
    with pytest.raises(ConfigError) as err:
        FilterConfig.from_dict({"range_sigma_m": 0.2, "range_sigma": 0.3})
    assert err.value.key == "range_sigma"


def test_from_dict_accepts_a_fitted_range_model_fragment():
    cfg = FilterConfig.from_dict(
        {"range_model": "mixture", "range_sigma_m": 0.12, "range_bias_m": 0.3, "nlos_prob": 0.1,
         "nlos_bias_mean_m": 0.5, "outlier_prob": 0.01}
    )
    assert cfg.range_bias_m == 0.3 and cfg.range_sigma_m == 0.12


@pytest.mark.parametrize(
    "key,value",
    [
        ("range_sigma_m", 0.0), ("range_sigma_m", float("nan")), ("range_model", "laplace"),
        ("resampling", "multinomialish"), ("height_prior", "two_floors"), ("display_particles", 0),
        ("target_particles", 2.5), ("adaptive_particles", 1), ("nlos_prob", 1.2), ("outlier_prob", -0.1),
        ("target_particles_min", 10_000), ("resample_threshold", 0.0), ("recovery_alpha_slow", 0.5),
        ("reorder_window_s", -1.0), ("floor_levels", -1), ("tempering_min_exponent", 0.0),
        ("slab_nlos_prob", 1.0), ("slab_nlos_prob", -0.1), ("slab_nlos_mean_m", 0.0),
        ("team_reseed", 1), ("team_reseed_period_s", -1.0), ("team_reseed_max_ranges", 4),
        # found by a QA pass: an int beyond the float range raised OverflowError, and sizes asked for
        # gigabytes (1e6 display particles; lookup tables gridded by a 1e-6 m sigma or a 1e9 m band)
        ("range_sigma_m", 10**400), ("display_particles", 1_000_000), ("target_particles", 10**6),
        ("independent_particles", 10**8), ("range_sigma_m", 1e-6), ("range_band_m", 1e9),
        ("nlos_bias_mean_m", 1e5), ("height_sigma_m", 1e-7), ("floor_levels", 1000), ("floor_height_m", 1e20),
        ("display_noise_scale", 1e39), ("vio_sigma_per_sqrt_m", 1e39), ("drift_sigma_per_sqrt_s", 1.0),
    ],
)
def test_invalid_values_raise_config_error_naming_the_key(key, value):
    with pytest.raises(ConfigError) as err:
        FilterConfig.from_dict({key: value})
    assert err.value.key == key


def test_paper_model_needs_a_sensible_floor():
    with pytest.raises(ConfigError) as err:
        FilterConfig(range_model="paper", nlos_prob=0.0)
    assert err.value.key == "nlos_prob"


def test_replace_validates():
    cfg = FilterConfig().replace(range_sigma_m=0.2)
    assert cfg.range_sigma_m == 0.2
    with pytest.raises(ConfigError):
        FilterConfig().replace(nonsense=1)
    with pytest.raises(ConfigError):
        FilterConfig().replace(range_sigma_m=-1.0)


def test_to_dict_round_trips():
    cfg = FilterConfig(range_model="paper", nlos_prob=0.1)
    assert FilterConfig.from_dict(cfg.to_dict()) == cfg
