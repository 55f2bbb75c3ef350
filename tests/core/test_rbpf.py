"""Statistical acceptance tests of the estimator on small synthetic worlds (seeded, deterministic)."""

import math

import numpy as np
import pytest

from locar.core.config import FilterConfig
from locar.core.frames import wrap_angle
from locar.core.motion import STATE_DIM, Displacement
from locar.core.range_models import build_range_likelihood
from locar.core.rbpf import HISTORY, CollaborativeRBPF
from locar.localizer import RelativeLocalizer
from synthetic_world import World, feed, mobile_loop, random_walk_drift, static_node

# The synthetic worlds range in line of sight with 0.1 m noise: configure the range model to match, as a
# user would with a fitted model (the defaults are tuned for the NLOS-heavy 3-floor reference scenario).
LOS = dict(range_sigma_m=0.1, nlos_prob=0.1, nlos_bias_mean_m=0.8)
# Their VIO does not drift either (unless a test adds drift): the display particles get the plain motion
# noise, as for VIO that barely drifts. The default, twice that, is for phones' drifting VIO; the
# drifting-display test below measures both.
NO_DRIFT = dict(display_noise_scale=1.0)
SMALL = dict(display_particles=8, target_particles=128, target_particles_min=64, **LOS, **NO_DRIFT)


def _camera_error(loc, world, peer):
    est = loc.estimate(peer)
    return float(np.linalg.norm(est.position_camera - world.truth_camera(peer, est.t)))


@pytest.mark.parametrize("method", ["locar", "independent"])
def test_display_walking_a_loop_locates_a_static_tag(method):
    t = np.arange(0.0, 60.0, 1 / 60)
    errors = []
    for seed in range(3):
        display = mobile_loop("D", t, (0.0, 0.0), 3.0, 30.0, wobble=0.1, frame_yaw=0.3 * seed)
        tag = static_node("T", t, (4.0 - seed, 1.25, 2.0 + seed))
        world = World("D", {"D": display, "T": tag}, duration=60.0)
        loc = RelativeLocalizer("D", FilterConfig(**SMALL), seed=seed, method=method)
        loc.add_static_peer("T")
        feed(loc, world.events(np.random.default_rng(seed)))
        loc.flush()
        assert loc.estimate("T").converged
        errors.append(_camera_error(loc, world, "T"))
    assert max(errors) < 0.3, errors


def test_unknown_yaw_offset_of_a_moving_target_converges():
    t = np.arange(0.0, 60.0, 1 / 60)
    for seed in range(3):
        display = mobile_loop("D", t, (0.0, 0.0), 3.0, 25.0, wobble=0.1)
        target = mobile_loop("B", t, (5.0, 3.0), 2.5, 20.0, phase=1.0, frame_yaw=2.0 + seed, frame_offset=(3, 0, -7))
        world = World("D", {"D": display, "B": target}, duration=60.0)
        loc = RelativeLocalizer("D", FilterConfig(display_particles=16, target_particles=128, target_particles_min=64, **LOS,
                                                  **NO_DRIFT), seed=seed)
        feed(loc, world.events(np.random.default_rng(200 + seed), vio_every=6))  # peer VIO shared at 10 Hz
        loc.flush()
        est = loc.estimate("B")
        true_offset = (target.yaw[0] + target.frame_yaw) - (display.yaw[0] + display.frame_yaw)
        assert abs(math.degrees(wrap_angle(est.yaw_offset - true_offset))) < 5.0
        assert est.converged and est.yaw_spread < math.radians(10)
        assert _camera_error(loc, world, "B") < 0.3


def _four_tag_errors(drift_sigma_per_sqrt_s: float, seeds, arms) -> dict[str, list[float]]:
    """Mean camera-frame error after 30 s, per arm and seed, in a world of 4 static tags around a display
    walking a 4 m loop whose VIO drifts as a position random walk (drift_sigma_per_sqrt_s, m per sqrt(s)).
    Arms: "locar" and "independent" with their defaults, "plain": locar with the plain motion noise on its
    display particles (display_noise_scale 1). The world's random draws do not depend on the drift."""
    duration = 90.0
    t = np.arange(0.0, duration, 1 / 60)
    mean_error = {arm: [] for arm in arms}
    for seed in seeds:
        rng = np.random.default_rng(100 + seed)
        display = mobile_loop("D", t, (0.0, 0.0), 4.0, 40.0, wobble=0.2)
        display.drift_pos = random_walk_drift(rng, len(t), 1 / 60, drift_sigma_per_sqrt_s)
        tags = {
            f"T{j}": static_node(f"T{j}", t, (6 * math.cos(1.6 * j + 0.3), 1.0 + 0.2 * j, 6 * math.sin(1.6 * j + 0.3)))
            for j in range(4)
        }
        world = World("D", {"D": display, **tags}, duration=duration, range_rate_hz=2.5)
        events = world.events(rng)
        for arm in arms:
            cfg = FilterConfig(display_particles=16, target_particles=128, target_particles_min=64, **LOS,
                               **(NO_DRIFT if arm == "plain" else {}))
            loc = RelativeLocalizer("D", cfg, seed=seed, method="locar" if arm == "plain" else arm)
            for tag in tags:
                loc.add_static_peer(tag)
            errors = []
            for k, event in enumerate(events):
                feed(loc, [event])
                if event[0] == "range" and event[1] > 30.0 and k % 37 == 0:
                    errors.append(_camera_error(loc, world, event[2]))
            mean_error[arm].append(float(np.mean(errors)))
    return mean_error


@pytest.mark.slow
def test_collaborative_beats_independent_with_drifting_display_vio_and_four_tags():
    mean_error = _four_tag_errors(0.08, range(3), ("locar", "independent", "plain"))
    assert np.mean(mean_error["locar"]) < 0.8 * np.mean(mean_error["independent"]), mean_error
    # The default display noise (twice the motion noise) follows the display's drift better, on every seed.
    assert all(a < b for a, b in zip(mean_error["locar"], mean_error["plain"])), mean_error
    assert np.mean(mean_error["locar"]) < 0.9 * np.mean(mean_error["plain"]), mean_error


@pytest.mark.slow
def test_the_default_display_noise_costs_little_where_the_display_does_not_drift():
    # The other side of the trade-off: the same world without drift, where the plain noise is the matched
    # setting (measured 0.249 against 0.211 m over these seeds: 18 % more).
    mean_error = _four_tag_errors(0.0, range(6), ("locar", "plain"))
    assert np.mean(mean_error["locar"]) < 1.35 * np.mean(mean_error["plain"]), mean_error
    assert np.mean(mean_error["locar"]) < 0.3, mean_error


def test_a_tag_one_floor_up_is_placed_better_with_the_slab_model():
    # Ranges through a slab read long (exponential excess, mean 1.2 m). Up and down are equally likely
    # here (the display never takes the stairs), so the horizontal error is what is compared.
    duration = 120.0
    t = np.arange(0.0, duration, 1 / 60)
    errors = {True: [], False: []}
    for seed in range(4):
        rng = np.random.default_rng(300 + seed)
        display = mobile_loop("D", t, (0.0, 0.0), 3.0, 30.0, wobble=0.1, frame_yaw=0.4 * seed)
        tag = static_node("T", t, (5.0 - seed, 1.3 + 4.0, 3.0 + seed))
        world = World("D", {"D": display, "T": tag}, duration=duration, range_rate_hz=2.0)
        events = [(e[0], e[1], e[2], e[3] + rng.exponential(1.2)) if e[0] == "range" else e for e in world.events(rng)]
        for slab_model in errors:
            cfg = FilterConfig(display_particles=8, target_particles=128, target_particles_min=64, floor_height_m=4.0,
                               floor_levels=2, slab_nlos_prob=0.9 if slab_model else 0.0, **NO_DRIFT)
            loc = RelativeLocalizer("D", cfg, seed=seed)
            loc.add_static_peer("T")
            horizontal = []
            for k, event in enumerate(events):
                feed(loc, [event])
                if event[0] == "range" and event[1] > 60.0 and k % 17 == 0:
                    est = loc.estimate("T")
                    e = est.position_camera - world.truth_camera("T", est.t)
                    horizontal.append(math.hypot(e[0], e[2]))
            errors[slab_model].append(float(np.mean(horizontal)))
    assert all(a < b for a, b in zip(errors[True], errors[False])), errors
    assert np.mean(errors[True]) < 0.6 * np.mean(errors[False]), errors


def test_a_display_that_never_moves_reports_not_converged():
    t = np.arange(0.0, 40.0, 1 / 60)
    display = static_node("D", t, (0.0, 1.3, 0.0))
    display.static = False
    target = mobile_loop("B", t, (5.0, 0.0), 2.0, 15.0)
    world = World("D", {"D": display, "B": target}, duration=40.0)
    loc = RelativeLocalizer("D", FilterConfig(**SMALL), seed=1)
    feed(loc, world.events(np.random.default_rng(1), vio_every=6))
    loc.flush()
    est = loc.estimate("B")
    assert est is not None and not est.converged
    assert loc.stats()["display_baseline_m"] < 0.1


def _apply_ranges(filt, n_targets, rng):
    for i in range(n_targets):
        filt.update(f"T{i}", 0.0, 5.0 + i, None, 0.0)
    for step in range(1, 20):
        filt.move_display(Displacement(np.array([0.1, 0.0, 0.0]), 0.1, 0.1, 0.0, 0.0, False))
        for i in range(n_targets):
            filt.update(f"T{i}", 0.1 * step, 5.0 + i + rng.normal(0, 0.1), None, 0.1)


def test_memory_is_linear_in_targets_and_adaptive_counts_shrink():
    cfg = FilterConfig(display_particles=8, target_particles=128, target_particles_min=32)
    sizes = []
    for n in (1, 2, 4):
        filt = CollaborativeRBPF(cfg, np.random.default_rng(0), display_particles=8, target_particles=128,
                                 target_particles_min=32, display_noise=True)
        base = filt.nbytes
        _apply_ranges(filt, n, np.random.default_rng(1))
        sizes.append(sum(ts.nbytes for ts in filt.targets.values()))
        assert filt.nbytes >= base
    per_target = [s / n for s, n in zip(sizes, (1, 2, 4))]
    assert max(per_target) <= 128 * 8 * (STATE_DIM * 4 + 8) + HISTORY * 8 * 8  # particles + range window
    assert np.ptp(per_target) <= 0.5 * max(per_target)


def test_independent_is_the_same_filter_with_one_display_particle():
    loc = RelativeLocalizer("D", FilterConfig(**SMALL), method="independent")
    assert loc.filter.m_count == 1 and not loc.filter.display_noise
    assert loc.filter.k_max == SMALL["display_particles"] * SMALL["target_particles"]


@pytest.mark.slow
def test_range_bias_self_calibration_recovers_an_uncalibrated_antenna_delay():
    """Boards 0.4 m long on every range: with the bias dimension the error drops and the bias is found."""
    duration = 60.0
    t = np.arange(0.0, duration, 1 / 60)
    errors = {False: [], True: []}
    biases = []
    for seed in range(2):
        display = mobile_loop("D", t, (0.0, 0.0), 3.0, 25.0, wobble=0.1)
        target = mobile_loop("B", t, (5.0, 3.0), 2.5, 20.0, phase=1.0, frame_yaw=2.0 + seed)
        tag = static_node("T", t, (-3.0, 1.2, 4.0))
        world = World("D", {"D": display, "B": target, "T": tag}, duration=duration)
        events = [(e[0], e[1], e[2], e[3] + 0.4) if e[0] == "range" else e
                  for e in world.events(np.random.default_rng(seed), vio_every=6)]
        for estimate_bias in (False, True):
            cfg = FilterConfig(display_particles=16, target_particles=128, target_particles_min=64,
                               estimate_range_bias=estimate_bias, **LOS, **NO_DRIFT)
            loc = RelativeLocalizer("D", cfg, seed=seed)
            loc.add_static_peer("T")
            feed(loc, events)
            loc.flush()
            for peer in ("B", "T"):
                errors[estimate_bias].append(_camera_error(loc, world, peer))
                if estimate_bias:
                    biases.append(loc.estimate(peer).range_bias)
                else:
                    assert loc.estimate(peer).range_bias is None
    assert np.mean(errors[True]) < 0.6 * np.mean(errors[False]), errors
    assert abs(np.median(biases) - 0.4) < 0.15, biases


@pytest.mark.slow
def test_range_bias_self_calibration_costs_little_with_calibrated_boards():
    """Half of the bias prior sits at exactly 0, so calibrated boards keep (nearly) their accuracy."""
    duration = 60.0
    t = np.arange(0.0, duration, 1 / 60)
    errors = {False: [], True: []}
    biases = []
    for seed in range(2):
        display = mobile_loop("D", t, (0.0, 0.0), 3.0, 25.0, wobble=0.1)
        target = mobile_loop("B", t, (5.0, 3.0), 2.5, 20.0, phase=1.0, frame_yaw=2.0 + seed)
        tag = static_node("T", t, (-3.0, 1.2, 4.0))
        world = World("D", {"D": display, "B": target, "T": tag}, duration=duration)
        events = world.events(np.random.default_rng(seed), vio_every=6)
        for estimate_bias in (False, True):
            cfg = FilterConfig(display_particles=16, target_particles=128, target_particles_min=64,
                               estimate_range_bias=estimate_bias, **LOS, **NO_DRIFT)
            loc = RelativeLocalizer("D", cfg, seed=seed)
            loc.add_static_peer("T")
            feed(loc, events)
            loc.flush()
            for peer in ("B", "T"):
                errors[estimate_bias].append(_camera_error(loc, world, peer))
                if estimate_bias:
                    biases.append(loc.estimate(peer).range_bias)
    assert np.mean(errors[True]) < 0.25, errors
    assert np.median(biases) < 0.2, biases


@pytest.mark.parametrize("range_model", ["mixture", "paper"])
def test_the_range_update_weighs_each_particle_by_the_range_models_own_likelihood_to_the_bit(range_model):
    """The weight kernel reads the range and height tables itself (see its docstring): it must give each
    particle exactly alpha * log p(range) + the height term - the floor penalty that the models' own
    functions give, then normalise each set."""
    from locar.core.initialization import build_height_prior
    from locar.core.rbpf import range_update_kernel

    config = FilterConfig(range_model=range_model, **({"nlos_prob": 0.3} if range_model == "paper" else {}))
    lk = build_range_likelihood(config)
    height = build_height_prior(config)
    assert height.weight > 0.0 and (range_model == "paper" or lk.tables.shape[0] > 1)  # every branch is read
    rng = np.random.default_rng(11)
    m_count, k_count = 6, 64
    parts = np.zeros((m_count, k_count, STATE_DIM), dtype=np.float32)
    parts[..., 0] = rng.uniform(-20.0, 20.0, (m_count, k_count))
    parts[..., 1] = rng.uniform(-12.0, 12.0, (m_count, k_count))  # past the height table at both ends
    parts[..., 2] = rng.uniform(-20.0, 20.0, (m_count, k_count))
    parts[..., 4] = rng.exponential(0.2, (m_count, k_count))
    display_pos = rng.normal(0.0, 1.0, (m_count, 3))
    display_bias = rng.uniform(0.0, 0.1, m_count)
    logw = rng.normal(0.0, 1.0, (m_count, k_count))
    alpha, y_lo, y_hi, penalty = 0.7, -7.0, 6.0, 2.0
    expected = logw.copy()
    # Residuals inside the range table, then mostly before its near end, then all past its far end.
    for zi in (12.0, 0.5, 300.0):
        for m in range(m_count):
            rel = parts[m, :, :3].astype(np.float64) - display_pos[m]
            dy = rel[:, 1]
            residual = (zi - display_bias[m]) - np.sqrt((rel**2).sum(axis=1)) - parts[m, :, 4]
            ll = alpha * lk.logpdf_vertical(residual, dy)
            ll = ll + height.weight * _height_loglik(height, dy)
            ll = np.where((dy < y_lo) | (dy > y_hi), ll - penalty, ll)
            row = (expected[m] + ll).tolist()
            top = max(row)
            total = 0.0
            for v in row:  # the kernel's order of summation
                total += math.exp(v - top)
            expected[m] = np.array(row) - (top + math.log(total))
        marginal, ess = np.empty(m_count), np.empty(m_count)
        range_update_kernel(parts, logw, display_pos, display_bias, zi, lk.model_id, lk.params, lk.tables,
                            lk.inv_slab_height, alpha, height.params, height.table, height.weight, y_lo, y_hi,
                            penalty, marginal, ess)
        np.testing.assert_array_equal(logw, expected)


def test_a_nan_particle_reads_the_tables_edge_and_never_memory_outside_them():
    """int(NaN) is the most negative integer in compiled code: as a table index it would read (or crash
    on) memory before the table. Inputs are bounded so that no particle becomes NaN (locar.limits); the
    weight kernel and the models' table reads hold even if one does, and finite particles keep their
    exact weights."""
    from locar.core.initialization import build_height_prior
    from locar.core.range_models import range_loglik, range_loglik_vertical
    from locar.core.rbpf import range_update_kernel

    config = FilterConfig()
    lk = build_range_likelihood(config)
    height = build_height_prior(config)
    parts = np.zeros((2, 4, STATE_DIM), dtype=np.float32)
    parts[:, :, 0] = 3.0
    parts[0, 1, 1] = np.nan  # the height: slab row and height table
    parts[1, 2, 0] = np.nan  # the distance: range table
    parts[1, 3, 4] = np.inf  # the bias
    logw = np.full((2, 4), -math.log(4.0))
    marginal, ess = np.empty(2), np.empty(2)
    range_update_kernel(parts, logw, np.zeros((2, 3)), np.zeros(2), 3.0, lk.model_id, lk.params, lk.tables,
                        lk.inv_slab_height, 1.0, height.params, height.table, height.weight, -7.0, 6.0, 2.0,
                        marginal, ess)
    assert np.isfinite(logw[0]).all() and np.isfinite(logw[1, :3]).all()
    assert range_loglik(lk.model_id, lk.params, lk.tables[0], math.nan) == lk.tables[0, 0]
    assert range_loglik_vertical(lk.model_id, lk.params, lk.tables, lk.inv_slab_height, math.nan,
                                 math.nan) == lk.tables[0, 0]


def _height_loglik(height, dy):
    from locar.core.range_models import MODEL_TABLE, range_loglik_many

    return range_loglik_many(MODEL_TABLE, height.params, height.table, np.ascontiguousarray(dy))
