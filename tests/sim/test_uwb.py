import dataclasses
from pathlib import Path

import numpy as np
import pytest

from locar.sim.building import Crossings
from locar.sim.scenario import UwbSpec
from locar.sim.uwb import correlated_normal, draw_ranges, link_failure_probability


def _cross(m, drywall=0, concrete=0, slabs=0):
    return Crossings(np.full(m, drywall), np.full(m, concrete), np.full(m, slabs))


def _draw(spec, crossings, m=20000, seed=0, true=8.0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 600, m))
    ini = rng.integers(0, 6, m)
    res = (ini + 1 + rng.integers(0, 5, m)) % 6
    return draw_ranges(t, ini, res, np.full(m, true), crossings, spec, rng)


def test_nlos_bias_is_never_negative_and_never_shortens_a_range_beyond_noise():
    spec = UwbSpec()
    for crossing in [_cross(20000), _cross(20000, drywall=2), _cross(20000, concrete=1, slabs=1), _cross(20000, slabs=2)]:
        d = _draw(spec, crossing)
        assert (d.bias_m >= 0).all()
        assert (d.antenna_m == 0).all()
        valid = ~d.outlier
        # the reported range minus the noise is never shorter than the truth
        assert (d.range_m[valid] - d.noise_m[valid] >= d.true_m[valid] - 1e-12).all()
        # and the noise itself is bounded like a Gaussian: hardly any range below truth - 4 sigma
        sigma = spec.sigma_m * (1 + spec.sigma_growth_per_10m * 0.8) * (spec.nlos_sigma_factor if crossing.obstructed[0] else 1.0)
        assert np.mean(d.range_m < d.true_m - 4 * sigma) < 1e-3
        # outliers are long, never short
        assert (d.range_m[d.outlier] >= d.true_m[d.outlier] + spec.outlier_min_m).all()


def test_bias_grows_with_walls_concrete_and_slabs_and_with_the_scale():
    spec = UwbSpec(outlier_rate=0.0)
    means = [float(np.mean(_draw(spec, c).range_m - 8.0)) for c in
             (_cross(20000), _cross(20000, drywall=1), _cross(20000, drywall=3), _cross(20000, concrete=1), _cross(20000, slabs=2))]
    assert abs(means[0]) < 0.02
    assert means[0] < means[1] < means[2]
    assert means[1] < means[3] < means[4]
    doubled = float(np.mean(_draw(dataclasses.replace(spec, nlos_bias_scale=2.0), _cross(20000, concrete=1)).bias_m))
    assert doubled / float(np.mean(_draw(spec, _cross(20000, concrete=1)).bias_m)) > 1.8
    # heavy tail: exponential-like (std about equal to the mean)
    b = _draw(spec, _cross(20000, concrete=1)).bias_m
    assert 0.8 < b.std() / b.mean() < 1.2


def test_outlier_rate_and_antenna_delay():
    spec = UwbSpec(outlier_rate=0.01)
    d = _draw(spec, _cross(50000), m=50000)
    assert 0.008 < d.outlier.mean() < 0.012
    rng = np.random.default_rng(1)
    antenna = np.array([0.1, 0.2, 0.3])
    t = np.arange(300.0)
    r = draw_ranges(t, np.zeros(300, int), np.full(300, 2), np.full(300, 5.0), _cross(300), UwbSpec(outlier_rate=0.0), rng, antenna)
    assert np.allclose(r.antenna_m, 0.4)
    assert abs(np.mean(r.range_m) - 5.4) < 0.05


def test_consecutive_ranges_of_a_pair_are_correlated():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 200.0, 0.5)
    x = correlated_normal(t, np.zeros(t.size, int), 3.0, rng)
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert abs(lag1 - np.exp(-0.5 / 3.0)) < 0.1
    assert abs(x.std() - 1.0) < 0.2
    y = correlated_normal(t, np.arange(t.size), 3.0, rng)  # every sample its own group: white
    assert abs(np.corrcoef(y[:-1], y[1:])[0, 1]) < 0.15


def test_failure_probability_rises_with_distance_and_obstruction_and_is_one_beyond_range():
    spec = UwbSpec()
    d = np.array([2.0, 10.0, 20.0, 29.0, 31.0])
    p_los = link_failure_probability(d, _cross(5), spec)
    assert np.all(np.diff(p_los) >= 0) and p_los[0] < 0.05 and p_los[-1] == 1.0
    p_nlos = link_failure_probability(d, _cross(5, concrete=2, slabs=1), spec)
    assert np.all(p_nlos >= p_los) and p_nlos[1] > 0.5
    # heavy NLOS shortens the usable range well below max_range_m
    grid = np.linspace(1, 30, 300)
    usable = grid[link_failure_probability(grid, _cross(300, concrete=1, slabs=1), spec) < 0.5].max()
    assert usable < 0.5 * spec.max_range_m


TIERS_CSV = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "tiers-uwb-cooperative-mrs" / "processed" / "20221011_processed.csv"


@pytest.mark.slow
def test_noise_correlation_matches_real_tiers_ranges():
    """The per-pair OU noise decays like the real DS-TWR errors of the TIERS cooperative-MRS set."""
    if not TIERS_CSV.exists():
        pytest.skip(f"real dataset not present at {TIERS_CSV}")
    from locar.sim import simulate_detailed
    from locar.sim.calibration import error_autocorrelation, tiers_processed_errors

    lags = (1.0, 2.0, 4.0)
    t, key, err = tiers_processed_errors(str(TIERS_CSV))
    real = error_autocorrelation(t, key, err, lags, tol_s=0.03)
    from locar.sim import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "nlos-los-1floor.toml")  # mostly LOS
    d = simulate_detailed(scenario, duration_s=600.0)
    r = d.recording.ranges
    los = ~d.crossings.obstructed & ~d.ranges.outlier
    pair = np.array([f"{min(a, b)}-{max(a, b)}" for a, b in zip(r.initiator, r.responder)], dtype=object)
    sim = error_autocorrelation(r.t[los], pair[los], d.ranges.noise_m[los], lags, tol_s=0.03)
    assert np.allclose(sim, real, atol=0.1), (sim, real)
