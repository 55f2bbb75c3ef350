import numpy as np

from eval_synthetic import make_recording
from locar.eval.replay import build_streams, stream_seed
from locar.sim import NetworkModel


def test_display_streams_follow_the_replay_rules():
    rec = make_recording(mobile=3, static=1, beacons=2, duration_s=20.0)
    net = NetworkModel(latency_s=0.1, jitter_s=0.03, drop_rate=0.1, vio_rate_hz=10.0)
    s = build_streams(rec, "m0", net, np.random.default_rng(0))
    assert np.all(np.diff(s.arrival) >= 0)
    nodes = np.array(s.node, dtype=object)
    own = (s.kind == 0) & (nodes == "m0")
    # own VIO: every 60 Hz sample, local (arrival == source time)
    assert own.sum() == int((rec.vio.node == "m0").sum())
    np.testing.assert_array_equal(s.arrival[own], s.t[own])
    # teammates: shared at 10 Hz, delayed by the network, ~10 % lost
    mate = (s.kind == 0) & (nodes == "m1")
    assert 150 <= mate.sum() <= 195
    assert np.all(s.arrival[mate] > s.t[mate])
    assert 0.05 < np.mean(s.arrival[mate] - s.t[mate]) < 0.15
    assert s.shared_vio == 2 * 201 and 0 < s.dropped_vio < 0.2 * s.shared_vio
    # ranges: only those m0 took part in, never with beacons, local
    rng_rows = s.kind == 1
    assert set(nodes[rng_rows]) <= {"m1", "m2", "s0"}
    np.testing.assert_array_equal(s.arrival[rng_rows], s.t[rng_rows])
    r = rec.ranges
    involved = ((r.initiator == "m0") | (r.responder == "m0"))
    peer = np.where(r.initiator == "m0", r.responder, r.initiator)
    assert rng_rows.sum() == int((involved & ~np.char.startswith(peer.astype(str), "b")).sum())
    # teammates' ranges: those m0 did not take part in, between two localized nodes one of which is a
    # teammate (a static tag has no phone to share them), never with beacons, delayed, ~10 % lost
    between = s.kind == 2
    others = np.array(s.other, dtype=object)
    pairs = {(a, b) for a, b in zip(nodes[between], others[between])}
    assert pairs and all("m0" not in p and not any(x.startswith("b") for x in p) for p in pairs)
    assert all(a.startswith("m") or b.startswith("m") for a, b in pairs)
    assert np.all(s.arrival[between] > s.t[between])
    a, b = r.initiator.astype(str), r.responder.astype(str)
    eligible = ~involved & ~np.char.startswith(a, "b") & ~np.char.startswith(b, "b")
    eligible &= np.char.startswith(a, "m") | np.char.startswith(b, "m")
    assert s.shared_ranges == between.sum() and 0.8 * eligible.sum() < between.sum() < eligible.sum()
    assert all(o is None for o in others[~between])


def test_stream_seeds_are_distinct_and_stable():
    assert stream_seed(0, 1, 2) == stream_seed(0, 1, 2)
    assert len({stream_seed(s, d, k) for s in range(3) for d in range(3) for k in (1, 2)}) == 18


def test_network_of_a_recording_comes_from_its_meta():
    from dataclasses import replace

    import pytest

    from locar.errors import ConfigError
    from locar.eval.network import network_of_recording

    rec = make_recording(duration_s=2.0)
    assert network_of_recording(rec) == NetworkModel()
    net = network_of_recording(replace(rec, meta={"network": {"latency_s": 0.2, "jitter_s": 0.01,
                                                              "drop_rate": 0.0, "vio_rate_hz": 5.0}}))
    assert net == NetworkModel(0.2, 0.01, 0.0, 5.0)
    with pytest.raises(ConfigError, match="meta.network"):
        network_of_recording(replace(rec, meta={"network": {"drop_rate": 3.0}}))
