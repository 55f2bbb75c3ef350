"""RelativeLocalizer: input validation, reorder buffer, frame invariance, VIO faults."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from locar.core.config import FilterConfig
from locar.core.estimate import PeerEstimate
from locar.errors import ConfigError, LocarInputError
from locar.localizer import RelativeLocalizer

sys.path.insert(0, str(Path(__file__).parent / "core"))
from synthetic_world import World, feed, mobile_loop, rot_y, static_node  # noqa: E402

# LOS ranges with 0.1 m noise and VIO without drift in these worlds: the range model and the display
# particles' noise are configured to match (the defaults are tuned for the NLOS-heavy reference scenario,
# whose phones' VIO drifts; tests/core/test_rbpf.py measures the display noise in a drifting world).
SMALL = FilterConfig(display_particles=12, target_particles=128, target_particles_min=64, range_sigma_m=0.1,
                     nlos_prob=0.1, nlos_bias_mean_m=0.8, display_noise_scale=1.0)
UNIT_Q = [0.0, 0.0, 0.0, 1.0]


def _world(duration=30.0, frame_yaws=(0.0, 0.0), offsets=((0, 0, 0), (0, 0, 0))):
    t = np.arange(0.0, duration, 1 / 60)
    display = mobile_loop("D", t, (0.0, 0.0), 3.0, 20.0, wobble=0.1, frame_yaw=frame_yaws[0], frame_offset=offsets[0])
    target = mobile_loop("B", t, (4.0, 2.0), 2.0, 15.0, phase=0.5, frame_yaw=frame_yaws[1], frame_offset=offsets[1])
    tag = static_node("T", t, (-3.0, 1.0, 4.0))
    return World("D", {"D": display, "B": target, "T": tag}, duration=duration)


def _run(events, *, seed=0, method="locar", config=SMALL):
    loc = RelativeLocalizer("D", config=config, seed=seed, method=method)
    loc.add_static_peer("T")
    feed(loc, events)
    loc.flush()
    return loc


@pytest.fixture(scope="module")
def primed():
    """A localizer that has processed a few seconds (so the state is non-trivial) and its remaining events."""
    world = _world(duration=12.0)
    events = world.events(np.random.default_rng(0), vio_every=2)
    loc = RelativeLocalizer("D", config=SMALL, seed=0)
    loc.add_static_peer("T")
    feed(loc, events[: len(events) // 2])
    return loc


def test_basic_api_and_outputs():
    world = _world()
    loc = _run(world.events(np.random.default_rng(1), vio_every=2))
    ests = loc.estimates()
    assert set(ests) == {"B", "T"}
    for peer, est in ests.items():
        assert est.position.shape == (3,) and est.covariance.shape == (3, 3)
        assert np.allclose(est.covariance, est.covariance.T)
        np.testing.assert_array_equal(loc.relative_to_display(peer), est.position_camera)
        assert np.linalg.norm(est.position_camera - world.truth_camera(peer, est.t)) < 0.6
    assert ests["T"].yaw_offset == 0.0
    assert loc.estimate("nobody") is None and loc.relative_to_display("nobody") is None
    s = loc.stats()
    assert s["late_dropped"] == 0 and s["queued"] == 0 and s["ranges_applied"] > 100
    assert s["memory_bytes"] > 0


def test_constructor_rejects_bad_method_and_config():
    with pytest.raises(ConfigError):
        RelativeLocalizer("D", method="magic")
    with pytest.raises(ConfigError):
        RelativeLocalizer("D", config={"range_sigma_m": 0.1})  # type: ignore[arg-type]
    with pytest.raises(LocarInputError):
        RelativeLocalizer("")


def test_reordered_events_inside_the_window_give_exactly_the_sorted_result():
    world = _world(duration=20.0)
    events = world.events(np.random.default_rng(2), vio_every=2)
    sorted_loc = _run(events, seed=5)
    # Deliver each event with a random delay below the window: arrival order changes, nothing is late.
    rng = np.random.default_rng(9)
    delays = rng.uniform(0.0, 0.24, size=len(events))
    arrival = sorted(range(len(events)), key=lambda i: events[i][1] + delays[i])
    shuffled = [events[i] for i in arrival]
    assert shuffled != events
    loc = _run(shuffled, seed=5)
    assert loc.stats()["late_dropped"] == 0
    for peer in ("B", "T"):
        a, b = sorted_loc.estimate(peer), loc.estimate(peer)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert a.yaw_offset == b.yaw_offset
    assert sorted_loc.state_fingerprint() == loc.state_fingerprint()


@pytest.mark.parametrize("form", ["list", "tuple", "float32 array", "strided view", "numpy scalars"])
def test_vio_in_any_accepted_form_gives_exactly_the_state_of_float64_arrays(form):
    """add_vio takes lists or tuples of Python floats and float64 arrays without building an array; every
    other accepted form goes through numpy. Each must leave the state a float64 array would."""
    world = _world(duration=8.0)
    events = world.events(np.random.default_rng(4), vio_every=2)

    def convert(v):
        v = np.asarray(v, dtype=np.float64)
        if form == "list":
            return v.tolist()
        if form == "tuple":
            return tuple(v.tolist())
        if form == "float32 array":  # rounded to float32 first, so compare against the same values
            return v.astype(np.float32)
        if form == "strided view":
            return np.repeat(v, 2)[::2]
        return [np.float64(x) for x in v]

    def expected(v):
        v = np.asarray(v, dtype=np.float64)
        return v.astype(np.float32).astype(np.float64) if form == "float32 array" else v

    converted = [(e[0], e[1], e[2], convert(e[3]), convert(e[4])) if e[0] == "vio" else e for e in events]
    reference = [(e[0], e[1], e[2], expected(e[3]), expected(e[4])) if e[0] == "vio" else e for e in events]
    assert _run(converted, seed=3).state_fingerprint() == _run(reference, seed=3).state_fingerprint()


def test_late_events_are_counted_not_applied():
    world = _world(duration=10.0)
    events = world.events(np.random.default_rng(3), vio_every=2)
    loc = _run(events, seed=1)
    before = loc.state_fingerprint()
    late_range = [e for e in events if e[0] == "range" and e[2] == "B"][5]
    loc.add_range("B", late_range[1], late_range[3] + 3.0)
    loc.add_vio("B", 1.0, [9.0, 9.0, 9.0], UNIT_Q)
    s = loc.stats()
    assert s["late_dropped"] == 2 and s["queued"] == 0
    # Only counters changed: the filter state is identical.
    np.testing.assert_array_equal(loc.filter.display_pos, _run(events, seed=1).filter.display_pos)
    assert before != loc.state_fingerprint()  # counters are part of the fingerprint
    loc.flush()
    assert loc.stats()["ranges_applied"] == _run(events, seed=1).stats()["ranges_applied"]


def test_flush_until_processes_only_up_to_that_time():
    loc = RelativeLocalizer("D", config=SMALL)
    for i in range(30):
        loc.add_vio("D", i * 0.01, [0.0, 0.0, 0.0], UNIT_Q)
    assert loc.stats()["queued"] > 0
    loc.flush(until_t=0.1)
    assert loc.stats()["processed_until"] == pytest.approx(0.1)
    loc.flush()
    assert loc.stats()["queued"] == 0


def test_frame_invariance_rotating_and_translating_every_vio_frame():
    """Each node's VIO frame gets a different yaw and origin: camera-frame estimates are unchanged, the
    VIO-frame outputs transform with the display's frame."""
    base = _world(duration=25.0)
    moved = _world(duration=25.0, frame_yaws=(1.1, -2.3), offsets=((5.0, -1.0, 3.0), (-7.0, 2.0, 11.0)))
    a = _run(base.events(np.random.default_rng(4), vio_every=2), seed=3)
    b = _run(moved.events(np.random.default_rng(4), vio_every=2), seed=3)
    for peer in ("B", "T"):
        ea, eb = a.estimate(peer), b.estimate(peer)
        np.testing.assert_allclose(eb.position_camera, ea.position_camera, atol=1e-6)
        r = rot_y(-1.1)  # the display's VIO frame was rotated by -1.1 relative to the base world's
        np.testing.assert_allclose(eb.position, r @ ea.position + np.array([5.0, -1.0, 3.0]), atol=1e-6)
        np.testing.assert_allclose(eb.covariance, r @ ea.covariance @ r.T, atol=1e-8)
    # yaw offset = heading of B's VIO frame minus the display's: both frames moved (-2.3 and +1.1 rad).
    d_yaw = math.remainder(b.estimate("B").yaw_offset - a.estimate("B").yaw_offset - (-2.3 - 1.1), 2 * math.pi)
    assert abs(d_yaw) < 1e-6


def test_vio_reset_and_tracking_loss_are_survived():
    world = _world(duration=40.0)
    events = world.events(np.random.default_rng(5), vio_every=2)
    faulty = []
    for e in events:
        if e[0] == "vio" and e[2] == "B" and e[1] > 20.0:
            # B's VIO relocalizes at t = 20 s: its frame jumps by 1.5 m and 0.4 rad.
            p = rot_y(0.4) @ e[3] + np.array([1.5, 0.0, -0.5])
            yaw = 0.4
            q = _rotate_quat(e[4], yaw)
            e = ("vio", e[1], e[2], p, q)
        if e[0] == "vio" and e[2] == "D" and 25.0 < e[1] < 26.5:
            faulty.append(("lost", e[1], e[2], e[3], e[4]))
            continue
        faulty.append(e)
    loc = RelativeLocalizer("D", config=SMALL, seed=2)
    loc.add_static_peer("T")
    for e in faulty:
        if e[0] == "lost":
            loc.add_vio(e[2], e[1], [1e3, 1e3, 1e3], UNIT_Q, tracking=False)
        elif e[0] == "vio":
            loc.add_vio(e[2], e[1], e[3], e[4])
        else:
            loc.add_range(e[2], e[1], e[3])
    loc.flush()
    s = loc.stats()
    assert s["vio_resets"] >= 1 and s["tracking_losses"] == 1
    for peer in ("B", "T"):
        est = loc.estimate(peer)
        assert np.linalg.norm(est.position_camera - world.truth_camera(peer, est.t)) < 0.6


def _rotate_quat(q, yaw):
    a = np.array([0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)])
    ax, ay, az, aw = a
    bx, by, bz, bw = q
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def test_ranges_between_unknown_peers_or_with_peer_ranges_off_are_ignored_and_counted():
    loc = RelativeLocalizer("D", config=SMALL)
    loc.add_static_peer("T")
    assert loc.add_range_between("X", "Y", 0.0, 3.0) is False  # nobody knows X or Y
    assert loc.add_range_between("T", "X", 0.0, 3.0) is False
    assert loc.add_range_between("T", "D", 0.0, 3.0) is True
    assert loc.stats()["ranges_ignored"] == 2 and loc.stats()["ranges_received"] == 1
    off = RelativeLocalizer("D", config=SMALL.replace(peer_ranges=False))
    off.add_static_peer("T")
    off.add_static_peer("U")
    assert off.add_range_between("T", "U", 0.0, 3.0) is False
    assert off.stats()["ranges_ignored"] == 1


def test_both_boards_reports_of_one_exchange_are_used_once():
    """Each board reports every exchange it takes part in, so B's shared report of a D-B exchange is a
    copy of what D's own board reported: dropped and counted whichever arrives first."""
    loc = RelativeLocalizer("D", config=SMALL)
    for node in ("D", "B"):
        loc.add_vio(node, 0.0, [0.0, 0.0, 0.0], UNIT_Q)
    loc.add_range("B", 1.00, 3.00)                                                   # D's board
    assert loc.add_range_between("B", "D", 1.02, 3.04, reported_by="B") is False   # B's report of it
    assert loc.add_range_between("D", "B", 1.40, 3.20, reported_by="B") is True    # one D's board missed
    assert loc.add_range_between("B", "D", 1.41, 3.22) is False                      # ... reported late by D
    assert loc.add_range_between("B", "D", 1.60, 3.20, reported_by="B") is True    # alone
    assert loc.add_range_between("B", "D", 1.61, 4.30, reported_by="B") is True    # same reporter: two exchanges
    assert loc.add_range_between("B", "D", 1.62, 5.50) is True                       # a metre off: another exchange
    loc.add_range("B", 2.00, 3.30)
    loc.add_range("B", 2.01, 3.30)                                                   # the same board twice: kept
    stats = loc.stats()
    assert stats["duplicate_ranges"] == 2 and stats["ranges_received"] == 7
    loc.flush()
    assert loc.stats()["events_processed"] == 2 + 7  # the two VIO samples and the ranges kept


def _peer_range_world(seed: int):
    """Display D and teammate B walk loops; the display hears tag T only in the first 3 s (its set is
    still a shell of unknown bearing), but B ranges T at 4 Hz and shares those ranges."""
    t = np.arange(0.0, 60.0, 1 / 60)
    display = mobile_loop("D", t, (0.0, 0.0), 3.0, 20.0, wobble=0.1)
    mate = mobile_loop("B", t, (9.0, 1.0), 2.5, 14.0, phase=1.0)
    tag = static_node("T", t, (6.0, 1.0, 7.0))
    world = World("D", {"D": display, "B": mate, "T": tag}, duration=60.0)
    rng = np.random.default_rng(seed)
    events = [e for e in world.events(rng, vio_every=2) if not (e[0] == "range" and e[2] == "T" and e[1] > 3.0)]
    events += world.ranges_between(rng, "B", "T", 4.0)
    events.sort(key=lambda e: (e[1], 0 if e[0] == "vio" else 1))
    return world, events


def test_teammate_ranges_sharpen_a_target_the_display_rarely_hears():
    # Team re-seeding is off in both arms: it re-fits the tag from the display's first 3 s of ranges even
    # without teammates' ranges (0.7-1.0 m on these seeds), which would hide what this test measures.
    errors = {True: [], False: [], "defaults": []}
    for seed in range(4):
        world, events = _peer_range_world(seed)
        for on in (True, False, "defaults"):
            config = SMALL if on == "defaults" else SMALL.replace(peer_ranges=on, team_reseed=False)
            loc = _run(events, seed=seed, config=config)
            est = loc.estimate("T")
            errors[on].append(float(np.linalg.norm(est.position_camera - world.truth_camera("T", est.t))))
            if on:
                assert loc.stats()["peer_ranges_applied"] > 100
    # Without them the tag stays on its shell (metres off); with them it is placed from B's loop.
    assert min(errors[False]) > 1.5 and np.mean(errors[True]) < 0.5 * np.mean(errors[False]), errors
    assert np.mean(errors["defaults"]) < 0.5 * np.mean(errors[False]), errors


def test_team_reseeding_refits_a_target_from_ranges_that_stopped():
    """The display hears the tag only in its first 3 s: too few ranges for the per-target window search,
    which runs on a target's own ranges as they come. The team search runs on the clock (every
    team_reseed_period_s, on anyone's range) and re-fits the tag from those first ranges."""
    errors = {True: [], False: []}
    for seed in range(4):
        world, events = _peer_range_world(seed)
        for on in (True, False):
            loc = _run(events, seed=seed, config=SMALL.replace(peer_ranges=False, team_reseed=on))
            est = loc.estimate("T")
            errors[on].append(float(np.linalg.norm(est.position_camera - world.truth_camera("T", est.t))))
            assert (loc.stats()["team_reseeds"] > 0) == on
    assert np.mean(errors[True]) < 0.5 * np.mean(errors[False]), errors


@pytest.mark.parametrize("distance", [float("nan"), -1.0, 301.0, "far"])
def test_bad_teammate_range_raises_and_leaves_state_untouched(distance):
    loc = RelativeLocalizer("D", config=SMALL)
    loc.add_static_peer("T")
    loc.add_static_peer("U")
    before = loc.state_fingerprint()
    with pytest.raises(LocarInputError) as err:
        loc.add_range_between("T", "U", 1.0, distance)
    assert err.value.field == "distance_m"
    assert loc.state_fingerprint() == before


def test_a_target_the_display_never_ranged_is_placed_from_a_teammates_ranges():
    world, events = _peer_range_world(0)
    events = [e for e in events if not (e[0] == "range" and e[2] == "T")]
    loc = _run(events, seed=0)
    assert loc.stats()["targets_initialized_from_peers"] == 1
    est = loc.estimate("T")
    assert est is not None and np.linalg.norm(est.position_camera - world.truth_camera("T", est.t)) < 2.0


def test_teammate_range_before_either_peer_has_particles_changes_nothing():
    loc = RelativeLocalizer("D", config=SMALL)
    loc.add_static_peer("T")
    loc.add_static_peer("U")
    assert loc.add_range_between("T", "U", 1.0, 4.0) is True
    loc.flush()
    assert loc.stats()["peer_ranges_unused"] == 1 and loc.stats()["peer_ranges_applied"] == 0


BAD_CALLS = [
    ("add_vio", ("D", float("nan"), [0, 0, 0], UNIT_Q), {}, "t"),
    ("add_vio", ("D", 1.0, [0, float("inf"), 0], UNIT_Q), {}, "position"),
    ("add_vio", ("D", 1.0, [0, 0], UNIT_Q), {}, "position"),
    ("add_vio", ("D", 1.0, [[0, 0, 0]], UNIT_Q), {}, "position"),
    ("add_vio", ("D", 1.0, [0, 0, 0], [0, 0, 0, 2.0]), {}, "orientation"),
    ("add_vio", ("D", 1.0, [0, 0, 0], [0, 0, 1.0]), {}, "orientation"),
    ("add_vio", ("D", 1.0, [0, 0, 0], ["a", 0, 0, 1]), {}, "orientation"),
    ("add_vio", ("D", 1.0, [10**400, 0, 0], UNIT_Q), {}, "position"),  # an int beyond the float range
    ("add_vio", ("D", 10**400, [0, 0, 0], UNIT_Q), {}, "t"),
    # finite but absurd: a 1e50 m position is infinite as the particles' float32, a 1e200 s time
    # overflows the tracker's variance arithmetic (locar.limits)
    ("add_vio", ("D", 1.0, [1e50, 0, 0], UNIT_Q), {}, "position"),
    ("add_vio", ("D", 1.0, [0, -1.5e5, 0], UNIT_Q), {}, "position"),
    ("add_vio", ("D", 1e200, [0, 0, 0], UNIT_Q), {}, "t"),
    ("add_vio", ("D", 1.0, [0, 0, 0], UNIT_Q), {"tracking": "yes"}, "tracking"),
    ("add_vio", (3, 1.0, [0, 0, 0], UNIT_Q), {}, "node"),
    ("add_vio", ("T", 1.0, [0, 0, 0], UNIT_Q), {}, "node"),
    ("add_range", ("B", 1.0, -0.1), {}, "distance_m"),
    ("add_range", ("B", 1.0, 300.5), {}, "distance_m"),
    ("add_range", ("B", 1.0, float("nan")), {}, "distance_m"),
    ("add_range", ("B", 1.0, "far"), {}, "distance_m"),
    ("add_range", ("B", 1.0, 10**400), {}, "distance_m"),
    ("add_range", ("B", float("inf"), 3.0), {}, "t"),
    ("add_range", ("B", 1.0, 3.0), {"rssi_dbm": float("nan")}, "rssi_dbm"),
    ("add_range", ("B", 1.0, 3.0), {"quality": 10**400}, "quality"),  # an int beyond the float range
    ("add_range", ("B", 1.0, 3.0), {"nlos_hint": "maybe"}, "nlos_hint"),
    ("add_range", ("B", 1.0, 3.0), {"nlos_hint": np.zeros(2)}, "nlos_hint"),
    ("add_range", ("B", "1.0", 3.0), {}, "t"),  # text is not a time, even when it reads as one
    ("add_range", ("B", 1.0, "3.0"), {}, "distance_m"),
    ("own_estimate", (["B"],), {}, "peer"),
    ("estimate", (7,), {}, "peer"),
    ("add_range", ("B", 1e300, 3.0), {}, "t"),
    ("add_range_between", ("B", "T", 1e300, 3.0), {}, "t"),
    ("add_range_between", ("B", "T", 1.0, 3.0), {"rssi_dbm": 10**400}, "rssi_dbm"),
    ("add_range", ("nobody", 1.0, 3.0), {}, "peer"),
    ("add_range", ("D", 1.0, 3.0), {}, "peer"),
    ("add_range_between", ("B", "D", 1.0, 3.0), {"reported_by": ""}, "reported_by"),
    ("add_range_between", ("B", "D", 1.0, 3.0), {"reported_by": 7}, "reported_by"),
    ("add_range_between", ("B", "D", 1.0, -1.0), {"reported_by": "B"}, "distance_m"),
    ("add_range_between", ("nobody", "D", 1.0, 3.0), {"reported_by": "nobody"}, "peer"),
    ("add_static_peer", ("D",), {}, "node"),
    ("add_static_peer", ("B",), {}, "node"),
    ("flush", (float("nan"),), {}, "t"),
]


@pytest.mark.parametrize("method,args,kwargs,field", BAD_CALLS)
def test_bad_input_raises_naming_the_field_and_leaves_state_untouched(primed, method, args, kwargs, field):
    before = primed.state_fingerprint()
    with pytest.raises(LocarInputError) as err:
        getattr(primed, method)(*args, **kwargs)
    assert err.value.field == field
    assert primed.state_fingerprint() == before


finite = st.floats(-1e3, 1e3, allow_nan=False)
anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3), st.none(),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    node=st.sampled_from(["D", "B", "T", "", "nobody"]),
    t=st.one_of(finite, anything),
    position=st.one_of(st.lists(finite, min_size=3, max_size=3), anything),
    orientation=st.one_of(st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4), anything),
    distance=st.one_of(st.floats(-10, 400), st.sampled_from([math.nan, math.inf, -math.inf]), anything),
)
def test_property_any_rejected_input_leaves_the_state_untouched(primed, node, t, position, orientation, distance):
    for call in (
        lambda: primed.add_vio(node, t, position, orientation),
        lambda: primed.add_range(node, t, distance),
    ):
        before = primed.state_fingerprint()
        try:
            call()
        except LocarInputError:
            assert primed.state_fingerprint() == before
        # Accepted input may change the state; either way nothing else may escape.


def test_one_far_future_stamp_is_dropped_and_leaves_every_estimate_as_without_it():
    """A glitched stamp 1e6 s ahead would become the newest time: the reorder window would close behind
    it, and processed last it would read as days of motion. It is dropped and counted, and the filter's
    estimates are those of the same stream without it, to the bit."""
    events = _world(duration=12.0).events(np.random.default_rng(3), vio_every=2)
    cut = len(events) // 2
    clean = _run(events)
    glitched = RelativeLocalizer("D", config=SMALL, seed=0)
    glitched.add_static_peer("T")
    feed(glitched, events[:cut])
    glitched.add_vio("B", events[cut][1] + 1e6, [0.0, 0.0, 0.0], UNIT_Q)
    glitched.add_range("T", events[cut][1] + 1e6, 3.0)  # two of them: still fewer than three in a row
    feed(glitched, events[cut:])
    glitched.flush()
    s = glitched.stats()
    assert s["clock_jumps_dropped"] == 2 and s["late_dropped"] == clean.stats()["late_dropped"]
    assert s["events_processed"] == clean.stats()["events_processed"]
    for peer in ("B", "T"):
        np.testing.assert_array_equal(glitched.estimate(peer).position, clean.estimate(peer).position)
    # a teammate's estimate stamped as far ahead is not kept (it would make every real one stale)
    future = PeerEstimate("D", glitched.stats()["processed_until"] + 1e6, np.zeros(3), 0.1, np.eye(3), 0.05,
                          False, None, target_vio_position=np.zeros(3))
    glitched.add_teammate_estimates("B", [future])
    assert glitched.stats()["teammate_estimates_unusable"] == 1


def test_a_far_future_stamp_that_arrives_first_is_dropped_once_the_stream_behind_it_is_confirmed():
    """The first event sets the clock, so a glitch that comes first (a retained MQTT message) has no
    newest time to be compared with: the events far behind it, three in a row, show it up. It is dropped
    and the estimates are those of the clean stream, to the bit."""
    events = _world(duration=12.0).events(np.random.default_rng(3), vio_every=2)
    clean = _run(events)
    loc = RelativeLocalizer("D", config=SMALL, seed=0)
    loc.add_static_peer("T")
    loc.add_vio("B", 9e9, [0.0, 0.0, 0.0], UNIT_Q)
    feed(loc, events)
    loc.flush()
    s = loc.stats()
    assert s["clock_jumps_dropped"] == 1 and s["processed_until"] == clean.stats()["processed_until"]
    assert s["events_processed"] == clean.stats()["events_processed"]
    for peer in ("B", "T"):
        np.testing.assert_array_equal(loc.estimate(peer).position, clean.estimate(peer).position)


def test_a_real_jump_of_the_clock_is_taken_once_three_events_in_a_row_confirm_it():
    """The app paused for 100 s: its first events after the pause wait for confirmation, then the stream
    goes on at the new time."""
    events = _world(duration=12.0).events(np.random.default_rng(3), vio_every=2)
    loc = RelativeLocalizer("D", config=SMALL, seed=0)
    loc.add_static_peer("T")
    feed(loc, events)
    later = [(e[0], e[1] + 100.0, *e[2:]) for e in events[-60:]]
    processed_alone = _run(events).stats()["events_processed"]
    feed(loc, later)
    loc.flush()
    s = loc.stats()
    assert s["clock_jumps_dropped"] == 2
    assert s["processed_until"] == later[-1][1]
    assert s["events_processed"] == processed_alone + len(later) - 2  # every other event went through
    assert loc.estimate("B").t == later[-1][1]


def test_teammate_ranges_beyond_the_budget_are_counted_and_dropped():
    """A burst of 100 teammate ranges within 1 s: the token bucket (3/s; it starts with one second's worth
    and holds at most two) lets 3 + 0.99 s x 3/s of them through."""
    world, events = _peer_range_world(0)
    events = [e for e in events if e[0] != "between" and e[1] < 10.0]
    loc = _run(events, seed=0)
    before = loc.stats()
    burst = [("between", 10.0 + 0.01 * k, "B", "T", 6.0) for k in range(100)]
    feed(loc, burst)
    loc.flush()
    s = loc.stats()
    used = s["peer_ranges_received"] - before["peer_ranges_received"] - (s["peer_ranges_over_budget"] - before["peer_ranges_over_budget"])
    assert s["peer_ranges_received"] - before["peer_ranges_received"] == 100
    assert used == 5, s


# -- team fusion: a teammate's published estimates --------------------------------------------------


def _fusion_world(seed: int):
    """Display D hears tag T only in its first 3 s; teammate B ranges D and T throughout. Both VIO frames
    are turned and shifted from the world, so the alignment between them is not the identity."""
    t = np.arange(0.0, 60.0, 1 / 60)
    display = mobile_loop("D", t, (0.0, 0.0), 3.0, 20.0, wobble=0.1, frame_yaw=0.7, frame_offset=(1.0, 0.0, -2.0))
    mate = mobile_loop("B", t, (9.0, 1.0), 2.5, 14.0, phase=1.0, frame_yaw=-2.0, frame_offset=(3.0, 0.2, 1.0))
    nodes = {"D": display, "B": mate, "T": static_node("T", t, (6.0, 1.0, 7.0))}
    rng = np.random.default_rng(seed)
    d_events = [e for e in World("D", nodes, duration=60.0).events(rng, vio_every=2)
                if not (e[0] == "range" and e[2] == "T" and e[1] > 3.0)]
    b_events = World("B", nodes, duration=60.0).events(rng, vio_every=2)
    return World("D", nodes, duration=60.0), d_events, b_events


def _teammate(events, seed):
    mate = RelativeLocalizer("B", config=SMALL, seed=seed)
    mate.add_static_peer("T")
    feed(mate, events)
    mate.flush()
    return mate


def test_a_teammates_published_estimates_place_a_target_the_display_rarely_hears():
    # Without teammates' ranges or team re-seeding the display keeps the tag on its 3 s shell; B's own
    # filter, which ranges the tag, places it, and B's estimates of D and of T say where T is from D.
    # One teammate: the default needs two teammates' views (team_fusion_min_teammates), so this world
    # asks for one.
    alone = SMALL.replace(peer_ranges=False, team_reseed=False, team_fusion_min_teammates=1)
    for seed in range(2):
        world, d_events, b_events = _fusion_world(seed)
        published = list(_teammate(b_events, seed).own_estimates().values())
        assert {e.target for e in published} == {"D", "T"} and all(e.sources == 1 for e in published)
        loc = _run(d_events, seed=seed, config=alone)
        own = loc.estimate("T")
        before = loc.state_fingerprint()
        loc.add_teammate_estimates("B", published)
        assert loc.state_fingerprint() != before and loc.stats()["teammate_estimates_received"] == 2
        fused = loc.estimate("T")
        own_error = np.linalg.norm(own.position_camera - world.truth_camera("T", own.t))
        fused_error = np.linalg.norm(fused.position_camera - world.truth_camera("T", fused.t))
        assert own_error > 1.5 and fused_error < 0.5 * own_error, (seed, own_error, fused_error)
        assert fused.sources == 2 and loc.estimates()["T"].sources == 2
        # What the display publishes stays its filter's own
        np.testing.assert_array_equal(loc.own_estimate("T").position, own.position)
        assert loc.own_estimates()["T"].sources == 1
        # B's estimate of D also gives a second view of B itself
        assert loc.estimate("B").sources == 2
        for off in (_run(d_events, seed=seed, config=alone.replace(team_fusion=False)),
                    _run(d_events, seed=seed, config=alone, method="independent"),
                    _run(d_events, seed=seed, config=alone.replace(team_fusion_min_teammates=2))):
            off.add_teammate_estimates("B", published)
            assert off.estimate("T").sources == 1 and off.estimate("B").sources == 1


def test_teammate_estimates_older_than_the_held_ones_are_counted_and_unusable_ones_skipped():
    _, d_events, b_events = _fusion_world(0)
    mate = _teammate(b_events, 0)
    published = mate.own_estimates()
    loc = _run(d_events, config=SMALL.replace(team_fusion_min_teammates=1))
    loc.add_teammate_estimates("B", published.values())
    older = PeerEstimate(**{**published["D"].__dict__, "t": published["D"].t - 1.0})
    without_vio = PeerEstimate(**{**published["D"].__dict__, "t": published["D"].t + 1.0, "target_vio_position": None})
    itself = PeerEstimate(**{**published["D"].__dict__, "target": "B"})
    before = loc.estimate("B").position
    loc.add_teammate_estimates("B", [older, without_vio, itself])
    s = loc.stats()
    assert s["teammate_estimates_stale"] == 1 and s["teammate_estimates_unusable"] == 2
    np.testing.assert_array_equal(loc.estimate("B").position, before)


def _bad_estimates():
    good = PeerEstimate("D", 5.0, np.zeros(3), 0.1, np.eye(3), 0.05, False, None, target_vio_position=np.zeros(3))
    nan = np.array([0.0, np.nan, 0.0])
    return [
        ("B", [{"target": "D"}], "estimates"),
        ("B", 7, "estimates"),
        ("B", [PeerEstimate(**{**good.__dict__, "position": nan})], "estimates.position"),
        ("B", [PeerEstimate(**{**good.__dict__, "covariance": np.eye(2)})], "estimates.covariance"),
        ("B", [PeerEstimate(**{**good.__dict__, "covariance": "wide"})], "estimates.covariance"),
        ("B", [PeerEstimate(**{**good.__dict__, "t": math.inf})], "estimates.t"),
        ("B", [PeerEstimate(**{**good.__dict__, "t": 1e200})], "estimates.t"),
        # finite but absurd: 1e200 m would overflow the alignment's arithmetic (locar.limits)
        ("B", [PeerEstimate(**{**good.__dict__, "position": np.array([1e200, 0.0, 0.0])})], "estimates.position"),
        ("B", [PeerEstimate(**{**good.__dict__, "covariance": np.eye(3) * 1e20})], "estimates.covariance"),
        ("B", [PeerEstimate(**{**good.__dict__, "target_vio_position": [0.0, 0.0, 2e5]})],
         "estimates.target_vio_position"),
        ("B", [PeerEstimate(**{**good.__dict__, "yaw_offset": math.nan})], "estimates.yaw_offset"),
        ("B", [PeerEstimate(**{**good.__dict__, "yaw_spread": -0.1})], "estimates.yaw_offset"),
        ("B", [PeerEstimate(**{**good.__dict__, "target_vio_position": [1.0, 2.0]})], "estimates.target_vio_position"),
        ("B", [PeerEstimate(**{**good.__dict__, "target": ""})], "estimates.target"),
        ("D", [good], "teammate"),
        ("", [good], "teammate"),
        # one bad entry refuses the whole call: the good one before it is not stored either
        ("B", [good, PeerEstimate(**{**good.__dict__, "position": nan})], "estimates.position"),
    ]


@pytest.mark.parametrize("teammate,estimates,field", _bad_estimates())
def test_bad_teammate_estimates_raise_naming_the_field_and_leave_state_untouched(primed, teammate, estimates, field):
    before = primed.state_fingerprint()
    with pytest.raises(LocarInputError) as err:
        primed.add_teammate_estimates(teammate, estimates)
    assert err.value.field == field
    assert primed.state_fingerprint() == before
