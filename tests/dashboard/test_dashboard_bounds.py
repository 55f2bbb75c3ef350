"""What the dashboard holds stays bounded, its counters are thread-safe, and the current round is robust.

Found by review: node ids on an MQTT broker are cheap to invent, and every message naming a new one
(VIO, range, estimate, ground truth, announcement, status) added a node for good, every estimate an entry
of a display x target table, every round id a round: a client publishing for invented ids grew the
dashboard's memory without limit. The ``ignored`` and ``invalid`` counters changed outside the lock that
the web thread's snapshot takes. And the "current" round was the one opened last by its own time stamp, so
one round message stamped far ahead stayed current for good.
"""

import json
import threading
import tracemalloc

import pytest

from locar.v1 import envelope_pb2, types_pb2
from locar_server.dashboard.state import MAX_NODES, NODE_SILENT_S, DashboardState


class FakeHostClock:
    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


def vio(node, t, p=(1.0, 1.3, 2.0)):
    return envelope_pb2.Envelope(vio=types_pb2.VioSample(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]), orientation=types_pb2.Quaternion(w=1.0)))


def rng(a, b, t):
    return envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id=a, responder_id=b, time_s=t, distance_m=3.0))


def _est(display, target, t):
    return types_pb2.PeerEstimate(display_id=display, target_id=target, time_s=t, position_m=types_pb2.Vec3(x=4.0, y=1.3, z=-1.0),
                                  position_covariance_m2=[0.04, 0, 0, 0, 0.04, 0, 0, 0, 0.04], converged=True)


def estimate(display, target, t):
    return envelope_pb2.Envelope(estimate=_est(display, target, t))


def batch(display, targets, t):
    return envelope_pb2.Envelope(estimate_batch=types_pb2.EstimateBatch(
        display_id=display, time_s=t, estimates=[_est(display, target, t) for target in targets]))


def gt(node, t):
    return envelope_pb2.Envelope(ground_truth=types_pb2.GroundTruthPose(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=0.0, y=1.3, z=0.0), orientation=types_pb2.Quaternion(w=1.0)))


def announcement(node):
    return envelope_pb2.Envelope(announcement=types_pb2.NodeAnnouncement(node_id=node, kind=types_pb2.NODE_KIND_MOBILE))


def online(node):
    return envelope_pb2.Envelope(notice=types_pb2.SessionNotice(kind=types_pb2.NOTICE_KIND_PEER_JOINED, node_id=node, time_s=1.7e9))


def check_in_round(round_id, state, opened_s, closes_s=None):
    return envelope_pb2.Envelope(check_in_round=types_pb2.CheckInRound(
        round_id=round_id, state=state, opened_time_s=opened_s, closes_time_s=opened_s + 60 if closes_s is None else closes_s,
        node_statuses=[types_pb2.NodeCheckInStatus(node_id="alice", status=types_pb2.CHECK_IN_STATUS_PENDING)]))


def invented(node, t):
    """The 8 messages of every kind that name ``node`` (alone or beside alice), and alice's batch of two
    estimates, of ``node`` and of another invented node."""
    return [vio(node, t), rng("alice", node, t), rng(node, "alice", t), estimate(node, "alice", t), estimate("alice", node, t),
            gt(node, t), announcement(node), online(node)], batch("alice", [node, f"{node}-b"], t)


def _team(s, t):
    """alice and bob streaming at time t: alice's VIO, the alice-bob range and alice's estimate of bob."""
    s.ingest(vio("alice", t))
    s.ingest(rng("alice", "bob", t))
    s.ingest(estimate("alice", "bob", t))


def test_invented_node_ids_beyond_the_bound_are_dropped_and_counted_and_a_silent_node_gives_up_its_place():
    host_clock = FakeHostClock()
    s = DashboardState("t1", max_nodes=2, host_clock=host_clock)
    _team(s, 1.0)
    for i in range(500):  # the table is full: every message naming an invented node is dropped
        singles, two_in_a_batch = invented(f"x{i}", 1.0 + i / 1000)
        for envelope in (*singles, two_in_a_batch):
            s.ingest(envelope)
    snap = s.snapshot("alice")
    assert [n["id"] for n in snap["nodes"]] == ["alice", "bob"]
    assert snap["displays"] == ["alice"] and [p["id"] for p in snap["positions"]] == ["alice", "bob"]
    assert snap["groundtruth"] == [] and s.node_limit_dropped == 500 * (8 + 2)
    assert snap["dropped"] == {"ignored": 0, "invalid": 0, "clock_jumps": 0, "node_limit": 5000}
    json.dumps(snap, allow_nan=False)

    # a minute on, bob has been silent all along, alice has not: carol takes bob's place, never alice's
    s.ingest(vio("carol", 2.0))
    for k in range(int(NODE_SILENT_S)):
        host_clock.now_s += 1.0
        s.ingest(vio("alice", 2.0 + k))
    assert [n["id"] for n in s.snapshot("alice")["nodes"]] == ["alice", "bob"]  # bob silent, but not for long enough
    host_clock.now_s += 1.0
    s.ingest(vio("carol", 70.0))
    s.ingest(vio("dave", 70.0))  # alice and carol were both heard just now: no place for dave
    snap = s.snapshot("alice")
    assert [n["id"] for n in snap["nodes"]] == ["alice", "carol"]
    assert snap["positions"] == [{"id": "alice", "x": 1.0, "y": 1.3, "z": 2.0, "floor": 0, "sigma_m": 0.0, "converged": True,
                                  "is_display": True}]  # bob's estimate went with him
    assert snap["dropped"]["node_limit"] == 5000 + 2


def test_the_node_bound_is_the_localization_servers():
    from locar_server.config import ServerConfig

    assert MAX_NODES == ServerConfig().max_remote_sources == DashboardState("t1").max_nodes
    with pytest.raises(ValueError):
        DashboardState("t1", max_nodes=0)


def _invented_nodes(s, i):
    singles, two_in_a_batch = invented(f"x{i}", 1.0)
    for envelope in (*singles, two_in_a_batch):
        s.ingest(envelope)


def _invented_round(s, i):
    s.ingest(check_in_round(f"r{i}", types_pb2.ROUND_STATE_OPEN, 1.7e9 + i))


@pytest.mark.parametrize("flood", [_invented_nodes, _invented_round], ids=["node ids", "round ids"])
def test_what_invented_ids_make_it_hold_stays_bounded(flood):
    """Memory, measured: once the table is full, a thousand more invented ids add (almost) nothing."""
    s = DashboardState("t1", max_nodes=16, host_clock=FakeHostClock())
    _team(s, 1.0)
    for i in range(300):
        flood(s, i)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for i in range(300, 1300):
            flood(s, i)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 50_000, f"{grown} bytes held for 1000 invented ids"
    assert len(s.snapshot("alice")["nodes"]) <= 16


def test_the_current_round_is_the_one_received_last_not_the_one_stamped_latest():
    s = DashboardState("t1")
    # one round message stamped far ahead (a glitch; within the transport's time bound) ...
    s.ingest(check_in_round("r-glitch", types_pb2.ROUND_STATE_OPEN, 9.9e9))
    assert s.snapshot()["round"]["round_id"] == "r-glitch"
    # ... is current only until the ground-truth server's next round message, as every one after it
    s.ingest(check_in_round("r1", types_pb2.ROUND_STATE_OPEN, 1.7e9))
    assert (s.snapshot()["round"]["round_id"], s.snapshot()["round"]["state"]) == ("r1", "open")
    s.ingest(check_in_round("r1", types_pb2.ROUND_STATE_CLOSED, 1.7e9, 1.7e9 + 20))
    assert (s.snapshot()["round"]["round_id"], s.snapshot()["round"]["state"]) == ("r1", "closed")
    s.ingest(check_in_round("r2", types_pb2.ROUND_STATE_OPEN, 1.7e9 + 600))
    assert (s.snapshot()["round"]["round_id"], s.snapshot()["round"]["state"]) == ("r2", "open")


def test_a_round_time_the_page_cannot_hold_is_dropped_and_counted():
    """A NaN (or infinite) round time went into the snapshot: no JSON a browser reads, the page froze."""
    s = DashboardState("t1")
    s.ingest(check_in_round("r2", types_pb2.ROUND_STATE_OPEN, 1.7e9))
    s.ingest(check_in_round("r-nan", types_pb2.ROUND_STATE_OPEN, float("nan")))
    s.ingest(check_in_round("r-inf", types_pb2.ROUND_STATE_OPEN, 1.7e9, float("inf")))
    snap = s.snapshot()
    assert snap["round"]["round_id"] == "r2" and snap["dropped"]["invalid"] == 2
    json.dumps(snap, allow_nan=False)


@pytest.mark.parametrize("dropped", ["ignored", "invalid"])
def test_every_counter_changes_under_the_lock_a_snapshot_takes(dropped):
    """ingest runs on the MQTT thread, snapshot on the web's: while a snapshot holds the state's lock, an
    ingest of an ignored kind or an invalid value waits for it, as every other one does."""
    s = DashboardState("t1")
    envelope = (envelope_pb2.Envelope(recording_header=types_pb2.RecordingHeader(name="x")) if dropped == "ignored"
                else vio("alice", float("nan")))
    ingest = threading.Thread(target=s.ingest, args=(envelope,))
    with s._lock:  # a snapshot in progress
        ingest.start()
        ingest.join(timeout=0.2)
        assert ingest.is_alive() and getattr(s, dropped) == 0
    ingest.join(timeout=5)
    assert not ingest.is_alive() and s.snapshot()["dropped"][dropped] == 1


def test_a_nodes_full_vio_track_costs_tens_of_bytes_a_sample():
    """Up to vio_history samples per node for up to max_nodes nodes: as lists of tuples of floats that
    was about 200 bytes a sample (1 GB for 256 nodes at the default 20 000), as float arrays 40."""
    s = DashboardState("t1", vio_history=20_000)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(20_000):
            s.ingest(vio("alice", 1.0 + k / 60, (k * 1e-3, 1.3, -k * 1e-3)))
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    # 20 000 samples x 5 floats x 8 bytes = 0.8 MB, the arrays' spare capacity and the 2000-entry rate
    # window on top
    assert grown < 1.6e6, f"{grown} bytes for 20 000 VIO samples"
    pos = {p["id"]: p for p in s.snapshot("alice")["positions"]}
    assert (pos["alice"]["x"], pos["alice"]["z"]) == pytest.approx((19.999, -19.999))
