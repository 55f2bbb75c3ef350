"""Ensembles of independently seeded filters (``FilterConfig.ensemble_members``) and their mixture output."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from locar.core.config import FilterConfig
from locar.core.rbpf import TargetMoments, mixture_of_moments
from locar.errors import ConfigError
from locar.localizer import RelativeLocalizer

sys.path.insert(0, str(Path(__file__).parent / "core"))
from synthetic_world import World, feed, mobile_loop, static_node  # noqa: E402

SMALL = FilterConfig(display_particles=8, target_particles=64, target_particles_min=32, range_sigma_m=0.1,
                     nlos_prob=0.1, nlos_bias_mean_m=0.8)


def _events(duration=20.0, seed=0):
    t = np.arange(0.0, duration, 1 / 60)
    display = mobile_loop("D", t, (0.0, 0.0), 3.0, 20.0, wobble=0.1)
    target = mobile_loop("B", t, (4.0, 2.0), 2.0, 15.0, phase=0.5, frame_yaw=1.0)
    tag = static_node("T", t, (-3.0, 1.0, 4.0))
    world = World("D", {"D": display, "B": target, "T": tag}, duration=duration)
    return world, world.events(np.random.default_rng(seed), vio_every=3)


def _run(events, config, seed=0):
    loc = RelativeLocalizer("D", config=config, seed=seed)
    loc.add_static_peer("T")
    feed(loc, events)
    loc.flush()
    return loc


def _moments(mean, cov_diag, theta=0.0, yaw_spread=0.1, bias=0.0):
    cov = np.diag(np.asarray(cov_diag, dtype=float))
    return TargetMoments(mean=np.asarray(mean, dtype=float), covariance=cov, theta=theta, yaw_spread=yaw_spread,
                         bias=bias, spread=math.sqrt(float(np.trace(cov))))


def test_mixture_of_moments_is_the_equal_weight_mixture():
    a = _moments([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], theta=math.pi - 0.1, bias=0.2)
    b = _moments([2.0, 0.0, -2.0], [0.3, 0.2, 0.1], theta=-math.pi + 0.1, bias=0.4)
    m = mixture_of_moments([a, b])
    np.testing.assert_allclose(m.mean, [1.0, 0.0, -1.0])
    # Mean of the covariances plus the spread of the means: (+-1, 0, -+1) about the mixture's mean.
    expected = np.diag([0.2, 0.2, 0.2]) + np.array([[1.0, 0.0, -1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 1.0]])
    np.testing.assert_allclose(m.covariance, expected)
    assert m.spread == pytest.approx(math.sqrt(2.6))
    assert m.bias == pytest.approx(0.3)
    # Headings either side of the +-pi seam average to pi, not to 0.
    assert abs(abs(m.theta) - math.pi) < 1e-9
    assert m.yaw_spread == pytest.approx(math.sqrt(-2.0 * math.log(math.exp(-0.005) * math.cos(0.1))))
    assert mixture_of_moments([a]) is a


def test_a_member_unsure_of_the_heading_pulls_the_mixture_less():
    sure = _moments([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], theta=0.0, yaw_spread=0.05)
    unsure = _moments([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], theta=1.0, yaw_spread=1.5)
    m = mixture_of_moments([sure, unsure])
    assert 0.0 < m.theta < 0.25
    assert m.yaw_spread > sure.yaw_spread


@pytest.mark.parametrize("value", [0, 9, 2.0, True])
def test_ensemble_size_is_validated(value):
    with pytest.raises(ConfigError) as err:
        FilterConfig(ensemble_members=value)
    assert err.value.key == "ensemble_members"


def test_the_first_member_is_exactly_the_single_filter():
    """Spawning the members' streams draws nothing from the seed's, and no member touches another."""
    _, events = _events()
    single = _run(events, SMALL)
    ensemble = _run(events, SMALL.replace(ensemble_members=3))
    assert len(ensemble.members) == 3 and ensemble.filter is ensemble.members[0]
    for a, b in zip(single.filter.state_arrays(), ensemble.members[0].state_arrays(), strict=True):
        np.testing.assert_array_equal(a, b)
    # The other members ran on their own streams.
    assert not np.array_equal(ensemble.members[0].display_pos, ensemble.members[1].display_pos)
    assert not np.array_equal(ensemble.members[1].display_pos, ensemble.members[2].display_pos)


def test_ensemble_output_is_the_mixture_of_its_members_and_is_deterministic():
    world, events = _events()
    config = SMALL.replace(ensemble_members=3)
    loc = _run(events, config)
    assert loc.state_fingerprint() == _run(events, config).state_fingerprint()
    t = loc._processed_until
    d_display = loc._tracks["D"].peek(t)
    for peer in ("B", "T"):
        d_target = np.zeros(3) if peer == "T" else loc._tracks[peer].peek(t)
        members = [m.target_moments(peer, d_target, d_display) for m in loc.members]
        mixture = mixture_of_moments(members)
        est = loc.estimate(peer)
        # The estimate turns the mixture into the display's VIO frame (a rotation): same covariance
        # eigenvalues, and its spread covers the members' disagreement.
        np.testing.assert_allclose(np.linalg.eigvalsh(est.covariance), np.linalg.eigvalsh(mixture.covariance),
                                   atol=1e-9)
        spread_of_means = np.stack([m.mean for m in members]).std(axis=0)
        assert np.all(np.diag(mixture.covariance) >= spread_of_means**2 - 1e-12)
        assert np.linalg.norm(est.position_camera - world.truth_camera(peer, est.t)) < 1.0


def test_ensemble_stats_add_up_the_members_work_and_memory():
    _, events = _events(duration=10.0)
    single = _run(events, SMALL)
    ensemble = _run(events, SMALL.replace(ensemble_members=2))
    s1, s2 = single.stats(), ensemble.stats()
    assert s1["ensemble_members"] == 1 and s2["ensemble_members"] == 2
    assert s2["ranges_applied"] == s1["ranges_applied"]  # the first member's: every member saw every range
    assert s2["memory_bytes"] == sum(m.nbytes for m in ensemble.members)
    assert s2["particle_updates"] == sum(m.counters.particle_updates for m in ensemble.members)
    assert s2["particle_updates"] > s1["particle_updates"]
    assert set(s2["particles_per_target"]) == {"B", "T"}


def test_the_state_fingerprint_covers_every_member():
    _, events = _events(duration=6.0)
    loc = _run(events, SMALL.replace(ensemble_members=2))
    before = loc.state_fingerprint()
    loc.members[1].display_pos[0, 0] += 1.0
    assert loc.state_fingerprint() != before
