import math

import numpy as np
import pytest

from locar.core.resampling import (
    RESAMPLING_REGISTRY,
    ess_of_logweights,
    normalize_logweights,
    resample_indices,
    resample_rows,
    resampling_scheme,
    roughen_rows,
    uniforms_needed,
)
from locar.core.noise import kernel_seed, normal_table
from locar.errors import ConfigError


@pytest.mark.parametrize("name", sorted(RESAMPLING_REGISTRY))
@pytest.mark.parametrize("n_out", [50, 200])
def test_schemes_draw_in_proportion_to_weight(name, n_out):
    rng = np.random.default_rng(3)
    w = rng.random(20) ** 3
    w /= w.sum()
    scheme = resampling_scheme(name)
    counts = np.zeros(20)
    trials = 200
    for _ in range(trials):
        idx = np.empty(n_out, dtype=np.int64)
        resample_indices(w, scheme, rng.random(uniforms_needed(scheme, n_out)), n_out, idx)
        assert idx.min() >= 0 and idx.max() < 20
        counts += np.bincount(idx, minlength=20)
    np.testing.assert_allclose(counts / (trials * n_out), w, atol=0.01)


@pytest.mark.parametrize("name", ["systematic", "residual"])
def test_low_variance_schemes_keep_counts_within_one_of_expectation(name):
    rng = np.random.default_rng(4)
    w = rng.random(30)
    w /= w.sum()
    scheme = resampling_scheme(name)
    idx = np.empty(100, dtype=np.int64)
    resample_indices(w, scheme, rng.random(uniforms_needed(scheme, 100)), 100, idx)
    counts = np.bincount(idx, minlength=30)
    assert np.all(np.abs(counts - 100 * w) < 1.0 + 1e-9)


def test_unknown_scheme_is_a_config_error():
    with pytest.raises(ConfigError) as err:
        resampling_scheme("bootstrap-ish")
    assert err.value.key == "resampling"


def test_ess_and_normalization_in_log_space():
    logw = np.log(np.array([1e-300, 1e-300, 1e-300]))  # would underflow in linear space
    normalize_logweights(logw)
    assert ess_of_logweights(logw) == pytest.approx(3.0)
    logw = np.array([0.0, -np.inf, -np.inf, -np.inf])
    assert ess_of_logweights(logw) == pytest.approx(1.0)


def test_resample_rows_only_touches_listed_rows_and_can_change_size():
    rng = np.random.default_rng(5)
    parts = rng.normal(size=(3, 40, 5)).astype(np.float32)
    logw = np.log(rng.dirichlet(np.ones(40), size=3))
    before = parts.copy()
    rows = np.array([1], dtype=np.int64)
    resample_rows(parts, logw, rows, 0, rng.random((1, 1)), parts, logw)
    np.testing.assert_array_equal(parts[0], before[0])
    np.testing.assert_array_equal(parts[2], before[2])
    assert np.allclose(logw[1], -math.log(40))
    assert set(map(tuple, parts[1].tolist())) <= set(map(tuple, before[1].tolist()))
    out_p = np.empty((3, 10, 5), dtype=np.float32)
    out_w = np.empty((3, 10))
    resample_rows(parts, logw, np.arange(3, dtype=np.int64), 0, rng.random((3, 1)), out_p, out_w)
    assert np.allclose(out_w, -math.log(10))


def test_roughening_jitters_a_collapsed_set_a_little():
    parts = np.zeros((1, 200, 5), dtype=np.float32)
    parts[0, :, 3] = 1.0
    rng = np.random.default_rng(6)
    roughen_rows(parts, np.array([0], dtype=np.int64), 0.2, 0.01, 0.002, 0.001, False, normal_table(rng), kernel_seed(rng))
    assert 0.005 < parts[0, :, 0].std() < 0.02
    assert 0.001 < parts[0, :, 3].std() < 0.004
    assert np.all(parts[0, :, 4] == 0.0)
