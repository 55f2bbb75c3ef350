"""The dashboard's "now" (rates, ages) is the team's newest sample time; one far-future stamp may not set it.

Found by review: "now" was the newest time stamp ever seen, so one VIO, range, estimate or ground-truth
message stamped far ahead (a glitch, a device's broken clock, a stamp just below the transport's time
bound) made every rate read 0 and every age huge for the rest of the session, for the whole team.
The rule is the gRPC server's for a source's clock: a jump of more than MAX_CLOCK_JUMP_S ahead is taken
only once CLOCK_JUMP_CONFIRMATIONS messages in a row of its source confirm it.
"""

import json
import math

import pytest

from locar.v1 import envelope_pb2, types_pb2
from locar_server.dashboard.clock import CLOCK_JUMP_CONFIRMATIONS, MAX_CLOCK_JUMP_S, TeamClock
from locar_server.dashboard.state import DashboardState

GLITCH_P = (77.0, 1.3, -77.0)  # where a glitched message puts its node: must never be drawn


def vio(node, t, p=(1.0, 1.3, 2.0)):
    return envelope_pb2.Envelope(vio=types_pb2.VioSample(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]), orientation=types_pb2.Quaternion(w=1.0)))


def rng(a, b, t, d=3.0):
    return envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id=a, responder_id=b, time_s=t, distance_m=d))


def _est(display, target, t, p):
    return types_pb2.PeerEstimate(display_id=display, target_id=target, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
                                  position_covariance_m2=[0.04, 0, 0, 0, 0.04, 0, 0, 0, 0.04], converged=True)


def estimate(display, target, t, p=(4.0, 1.3, -1.0)):
    return envelope_pb2.Envelope(estimate=_est(display, target, t, p))


def batch(display, targets, t, p=(4.0, 1.3, -1.0)):
    return envelope_pb2.Envelope(estimate_batch=types_pb2.EstimateBatch(
        display_id=display, time_s=t, estimates=[_est(display, target, t, p) for target in targets]))


def gt(node, t, p=(0.0, 1.3, 0.0)):
    return envelope_pb2.Envelope(ground_truth=types_pb2.GroundTruthPose(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]), orientation=types_pb2.Quaternion(w=1.0)))


def _team(s, t0, t1):
    """alice's VIO at 60 Hz, the alice-bob ranges at 10 Hz and alice's estimate of bob at 10 Hz over [t0, t1)."""
    for k in range(round((t1 - t0) * 60)):
        t = t0 + k / 60
        s.ingest(vio("alice", t))
        if k % 6 == 0:
            s.ingest(rng("alice", "bob", t))
            s.ingest(estimate("alice", "bob", t))
    return t0 + (round((t1 - t0) * 60) - 1) / 60


def _healthy(snap, now):
    """The snapshot of a team streaming until ``now``: the glitch changed nothing shown."""
    assert snap["time_s"] == pytest.approx(now)
    nodes = {n["id"]: n for n in snap["nodes"]}
    assert nodes["alice"]["vio_hz"] == pytest.approx(60, abs=0.5)
    assert nodes["alice"]["range_hz"] == pytest.approx(10, abs=0.5) and nodes["bob"]["range_hz"] == pytest.approx(10, abs=0.5)
    assert nodes["alice"]["last_vio_age_s"] < 0.05
    pos = {p["id"]: p for p in snap["positions"]}
    assert (pos["alice"]["x"], pos["alice"]["z"]) == (1.0, 2.0)  # its newest real VIO, not the glitch's
    assert (pos["bob"]["x"], pos["bob"]["z"]) == (4.0, -1.0) and pos["bob"]["age_s"] < 0.2
    json.dumps(snap, allow_nan=False)


GLITCHES = {
    "vio 1e9 s ahead": lambda now: vio("alice", now + 1e9, GLITCH_P),
    "vio just below the time bound": lambda now: vio("alice", 9.999999e9, GLITCH_P),
    "range 1e9 s ahead": lambda now: rng("alice", "bob", now + 1e9),
    "range from a node never seen": lambda now: rng("tag-9", "bob", now + 1e9),
    "estimate 1e9 s ahead": lambda now: estimate("alice", "bob", now + 1e9, GLITCH_P),
    "estimate batch 1e9 s ahead": lambda now: batch("alice", ["bob", "carol", "dave"], now + 1e9, GLITCH_P),
    "ground truth 1e9 s ahead": lambda now: gt("alice", now + 1e9),
}


@pytest.mark.parametrize("glitch", list(GLITCHES))
def test_one_far_future_stamp_is_dropped_and_counted_and_does_not_move_now(glitch):
    s = DashboardState("t1")
    last = _team(s, 0.0, 5.0)
    s.ingest(GLITCHES[glitch](last))
    assert s.snapshot("alice")["time_s"] == pytest.approx(last)
    last = _team(s, 5.0, 7.0)
    snap = s.snapshot("alice")
    _healthy(snap, last)
    assert s.clock_jumps_dropped == 1 and snap["dropped"] == {"ignored": 0, "invalid": 0, "clock_jumps": 1, "node_limit": 0}
    assert not any(p["x"] == GLITCH_P[0] for p in snap["positions"])


def test_neither_far_future_nor_far_past_stamps_nor_other_clocks_move_now_and_an_explicit_now_rules():
    s = DashboardState("t1")
    last = _team(s, 1000.0, 1005.0)
    s.ingest(vio("alice", last + 1e9, GLITCH_P))
    # far behind "now" (a stale retained copy, a glitch): taken as a sample, "now" does not go back
    s.ingest(vio("bob", 3.0))
    s.ingest(rng("bob", "alice", -5e9))
    s.ingest(estimate("bob", "alice", 1.0))
    # times on the servers' wall clocks (a round's, a notice's) are not the team's session clock
    s.ingest(envelope_pb2.Envelope(check_in_round=types_pb2.CheckInRound(
        round_id="r1", state=types_pb2.ROUND_STATE_OPEN, opened_time_s=1.7e9, closes_time_s=1.7e9 + 60)))
    s.ingest(envelope_pb2.Envelope(notice=types_pb2.SessionNotice(
        kind=types_pb2.NOTICE_KIND_PEER_JOINED, node_id="bob", time_s=1.7e9)))
    snap = s.snapshot("alice")
    assert snap["time_s"] == pytest.approx(last)
    nodes = {n["id"]: n for n in snap["nodes"]}
    assert nodes["alice"]["vio_hz"] == pytest.approx(60, abs=0.5) and nodes["bob"]["online"] is True
    assert snap["round"]["round_id"] == "r1" and snap["dropped"]["clock_jumps"] == 1
    # an explicit now still rules: 2.5 s after the team's last sample, half the window is left
    later = s.snapshot("alice", now_s=last + 2.5)
    assert later["time_s"] == last + 2.5
    assert {n["id"]: n for n in later["nodes"]}["alice"]["vio_hz"] == pytest.approx(30, abs=0.5)
    assert {n["id"]: n for n in later["nodes"]}["alice"]["last_vio_age_s"] == pytest.approx(2.5, abs=0.01)


def test_a_confirmed_clock_jump_of_a_device_is_followed():
    """alice's app restarts on a new session clock 1000 s ahead: once CLOCK_JUMP_CONFIRMATIONS samples in a
    row of hers confirm it, "now" follows (a teammate still on the old clock does not break her row)."""
    s = DashboardState("t1")
    last = _team(s, 0.0, 5.0)
    for k in range(CLOCK_JUMP_CONFIRMATIONS - 1):
        s.ingest(vio("alice", 1000.0 + k / 60, GLITCH_P))
        s.ingest(vio("bob", last + k / 60))  # interleaved, on the old clock
        assert s.snapshot("alice")["time_s"] == pytest.approx(last + k / 60)
    assert s.clock_jumps_dropped == CLOCK_JUMP_CONFIRMATIONS - 1
    s.ingest(vio("alice", 1000.0 + (CLOCK_JUMP_CONFIRMATIONS - 1) / 60))
    assert s.snapshot("alice")["time_s"] == pytest.approx(1000.0 + (CLOCK_JUMP_CONFIRMATIONS - 1) / 60)
    last = _team(s, 1000.0 + CLOCK_JUMP_CONFIRMATIONS / 60, 1006.0)
    snap = s.snapshot("alice")
    _healthy(snap, last)
    assert snap["dropped"]["clock_jumps"] == CLOCK_JUMP_CONFIRMATIONS - 1


def test_a_jump_is_confirmed_only_by_messages_in_a_row_of_its_source_that_agree():
    s = DashboardState("t1")
    last = _team(s, 0.0, 5.0)
    # a broken clock glitching every other sample: each glitch is a new jump, never confirmed
    for k in range(10):
        s.ingest(vio("alice", 1e9 + k / 60, GLITCH_P))
        s.ingest(vio("alice", last + (k + 1) / 60))
    assert s.snapshot("alice")["time_s"] == pytest.approx(last + 10 / 60) and s.clock_jumps_dropped == 10
    # far-future stamps in a row that disagree with each other (each not within MAX_CLOCK_JUMP_S after the last)
    for t in (1e9, 3e9, 2e9, 2e9 + 10 * MAX_CLOCK_JUMP_S):
        s.ingest(vio("alice", t, GLITCH_P))
    assert s.snapshot("alice")["time_s"] == pytest.approx(last + 10 / 60) and s.clock_jumps_dropped == 14
    # one batch is one message of its display, however many estimates it holds: it confirms nothing alone
    s.ingest(batch("bob", [f"n{i}" for i in range(2 * CLOCK_JUMP_CONFIRMATIONS)], 5e9, GLITCH_P))
    snap = s.snapshot("alice")
    assert snap["time_s"] == pytest.approx(last + 10 / 60) and snap["dropped"]["clock_jumps"] == 15
    assert "bob" not in snap["displays"]


def test_the_publishing_node_is_the_source_a_jump_is_confirmed_on():
    """Ranges of alice's board published by bob (the MQTT topic's node) are stamped by bob's clock: bob's
    jump is confirmed by bob's messages even while alice keeps publishing hers on the old clock."""
    s = DashboardState("t1")
    for k in range(50):
        s.ingest(rng("alice", "bob", k / 10), source="alice")
    for k in range(CLOCK_JUMP_CONFIRMATIONS):
        s.ingest(rng("alice", "bob", 4.95 + k / 100), source="alice")
        s.ingest(rng("alice", "bob", 2000.0 + k / 10), source="bob")
    assert s.snapshot()["time_s"] == pytest.approx(2000.0 + (CLOCK_JUMP_CONFIRMATIONS - 1) / 10)
    assert s.clock_jumps_dropped == CLOCK_JUMP_CONFIRMATIONS - 1


def test_the_team_clock_alone():
    clock = TeamClock(max_held_sources=4)
    assert clock.now is None and clock.offer("a", 1.7e9)  # the first sample has nothing to jump from
    assert clock.offer("a", 1.7e9 - 1e6) and clock.now == 1.7e9  # far behind: taken, "now" stays
    assert clock.offer("a", 1.7e9 + MAX_CLOCK_JUMP_S) and clock.now == 1.7e9 + MAX_CLOCK_JUMP_S  # not beyond the bound
    now = clock.now
    # node ids are cheap to invent: what is held for them stays bounded
    for i in range(100):
        assert not clock.offer(f"n{i}", now + 1e6)
    assert clock.held_sources == 4 and clock.now == now
    for k in range(1, CLOCK_JUMP_CONFIRMATIONS):  # the newest held source can still confirm
        assert clock.offer("n99", now + 1e6 + k) is (k == CLOCK_JUMP_CONFIRMATIONS - 1)
    assert clock.now == now + 1e6 + CLOCK_JUMP_CONFIRMATIONS - 1 and clock.held_sources == 3
    with pytest.raises(ValueError):
        TeamClock(max_jump_s=math.nan)


def test_the_bounds_are_the_servers_and_the_estimators():
    from locar.localizer import CLOCK_JUMP_CONFIRMATIONS as ESTIMATOR_CONFIRMATIONS
    from locar.localizer import MAX_CLOCK_JUMP_S as ESTIMATOR_JUMP_S
    from locar_server.config import ServerConfig
    from locar_server.localization import CLOCK_JUMP_CONFIRMATIONS as SERVER_CONFIRMATIONS

    assert MAX_CLOCK_JUMP_S == ServerConfig().max_clock_skew_s == ESTIMATOR_JUMP_S
    assert CLOCK_JUMP_CONFIRMATIONS == SERVER_CONFIRMATIONS == ESTIMATOR_CONFIRMATIONS
