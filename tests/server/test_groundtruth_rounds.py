"""Round and node-track logic on its own (no network, explicit clocks)."""

import math

import numpy as np

from locar.groundtruth.geometry import quat_to_matrix
from locar.v1 import types_pb2
from locar_server.groundtruth_rounds import ACCEPTED, PENDING, REJECTED, NodeRoundStatus, NodeTrack, Round


def _round():
    return Round("r1", "alpha", 1000.0, 1060.0, "go", {"a": NodeRoundStatus(assigned_tag_id=3), "b": NodeRoundStatus()})


def test_round_closes_when_everyone_is_accepted_and_accepted_is_final():
    r = _round()
    assert r.record("b", False, 5.0, "tag_too_small: move closer", now_s=1001.0)
    assert r.nodes["b"].status == REJECTED and r.is_open
    assert r.record("a", True, 6.0, "", now_s=1002.0)
    assert not r.record("a", False, 7.0, "late failure", now_s=1003.0)  # accepted stays accepted
    assert not r.record("zz", True, 7.0, "", now_s=1003.0)  # not a participant
    assert r.record("b", True, 8.0, "", now_s=1004.0)
    assert r.state == "closed" and r.close_reason == "complete" and r.closes_s == 1004.0
    assert not r.record("b", True, 9.0, "", now_s=1005.0)


def test_round_proto_round_trip_keeps_assignments_and_statuses():
    r = _round()
    r.record("a", True, 6.0, "", now_s=1002.0)
    msg = r.to_proto()
    assert msg.state == types_pb2.ROUND_STATE_OPEN
    statuses = {s.node_id: s for s in msg.node_statuses}
    assert statuses["a"].assigned_tag_id == 3 and not statuses["b"].HasField("assigned_tag_id")
    back = Round.from_proto(types_pb2.CheckInRound.FromString(msg.SerializeToString()))
    assert back.nodes["a"].status == ACCEPTED and back.nodes["b"].status == PENDING
    assert back.nodes["a"].assigned_tag_id == 3 and back.nodes["b"].assigned_tag_id is None
    back.close(1010.0, "operator", cancel=True)
    assert back.to_proto().state == types_pb2.ROUND_STATE_CANCELLED


def test_track_maps_later_vio_into_the_building_frame():
    track = NodeTrack()
    yaw = 1.1
    r_wv = quat_to_matrix([0, math.sin(yaw / 2), 0, math.cos(yaw / 2)])
    offset = np.array([5.0, 0.0, -2.0])
    tilt = quat_to_matrix([math.sin(0.1), 0, 0, math.cos(0.1)])
    for k in range(20):
        track.add_vio(float(k), [0.3 * k, 1.4, 0.1 * k], [math.sin(0.1), 0, 0, math.cos(0.1)])
    track.add_vio(5.5, [0, 0, 0], [0, 0, 0, 1])  # out of order: ignored
    p_v, r_v = track.vio_at(4.1)
    np.testing.assert_allclose(p_v, [1.2, 1.4, 0.4])
    np.testing.assert_allclose(track.vio_at(4.6)[0], [1.5, 1.4, 0.5])  # nearest sample, within 0.5 s
    assert track.vio_at(19.7) is None and track.vio_at(100.0) is None
    # The check-in at t=4 saw the camera at r_wv @ p_v + offset.
    track.align(r_wv @ p_v + offset, r_wv @ tilt, p_v, r_v)
    position, rotation = track.predicted_world_pose(10.0)
    np.testing.assert_allclose(position, r_wv @ np.array([3.0, 1.4, 1.0]) + offset, atol=1e-9)
    np.testing.assert_allclose(rotation, r_wv @ tilt, atol=1e-9)
    assert NodeTrack().predicted_world_pose() is None
