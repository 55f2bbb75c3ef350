import math

import numpy as np
import pytest

from locar.v1 import envelope_pb2, types_pb2
from locar_server.dashboard.state import DashboardState


def _quat_yaw(yaw):
    # rotation about +y by yaw
    return types_pb2.Quaternion(x=0, y=math.sin(yaw / 2), z=0, w=math.cos(yaw / 2))


def vio(node, t, p, yaw=0.0):
    return envelope_pb2.Envelope(vio=types_pb2.VioSample(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]), orientation=_quat_yaw(yaw)))


def estimate(display, target, t, p, var=0.04, converged=True):
    return envelope_pb2.Envelope(estimate=types_pb2.PeerEstimate(
        display_id=display, target_id=target, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
        position_covariance_m2=[var, 0, 0, 0, var, 0, 0, 0, var], converged=converged))


def gt(node, t, p, yaw=0.0):
    return envelope_pb2.Envelope(ground_truth=types_pb2.GroundTruthPose(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]), orientation=_quat_yaw(yaw)))


def test_rates_positions_and_floors():
    s = DashboardState("t1", floor_height_m=4.0)
    for k in range(300):  # 60 Hz for 5 s
        s.ingest(vio("alice", k / 60, (1.0, 1.3, 2.0)))
    for k in range(50):
        s.ingest(envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="alice", responder_id="bob", time_s=k / 10, distance_m=3)))
    s.ingest(estimate("alice", "bob", 4.9, (4.0, 5.3, -1.0)))
    snap = s.snapshot("alice")
    nodes = {n["id"]: n for n in snap["nodes"]}
    assert nodes["alice"]["vio_hz"] == pytest.approx(60, abs=0.5)
    assert nodes["alice"]["range_hz"] == pytest.approx(10, abs=0.5)
    assert nodes["bob"]["range_hz"] == pytest.approx(10, abs=0.5)
    pos = {p["id"]: p for p in snap["positions"]}
    assert pos["alice"]["is_display"] and pos["alice"]["floor"] == 0
    assert pos["bob"]["floor"] == 1 and pos["bob"]["sigma_m"] == pytest.approx(0.2)
    assert snap["displays"] == ["alice"]


def test_ground_truth_is_drawn_in_the_display_vio_frame_after_its_check_in():
    # The display's VIO frame is the building frame rotated by 90 deg about y and shifted.
    yaw_off = math.pi / 2
    R = np.array([[math.cos(yaw_off), 0, math.sin(yaw_off)], [0, 1, 0], [-math.sin(yaw_off), 0, math.cos(yaw_off)]])
    shift = np.array([5.0, 0.0, -2.0])
    to_vio = lambda p: R @ np.asarray(p) + shift  # noqa: E731
    s = DashboardState("t1")
    alice_world = np.array([2.0, 1.3, 3.0])
    s.ingest(vio("alice", 10.0, to_vio(alice_world), yaw=0.3 + yaw_off))
    s.ingest(gt("alice", 10.0, alice_world, yaw=0.3))
    bob_world = np.array([-4.0, 1.2, 7.0])
    s.ingest(gt("bob", 10.0, bob_world))
    s.ingest(estimate("alice", "bob", 10.0, to_vio(bob_world) + 0.3))
    snap = s.snapshot("alice")
    assert snap["groundtruth_aligned"]
    g = {x["id"]: x for x in snap["groundtruth"]}
    assert np.allclose([g["bob"]["x"], g["bob"]["y"], g["bob"]["z"]], to_vio(bob_world), atol=1e-9)


def test_rounds_and_unknown_payloads():
    s = DashboardState("t1")
    s.ingest(envelope_pb2.Envelope(check_in_round=types_pb2.CheckInRound(
        round_id="r1", state=types_pb2.ROUND_STATE_OPEN, instruction="go to the nearest tag", opened_time_s=1, closes_time_s=61,
        node_statuses=[types_pb2.NodeCheckInStatus(node_id="alice", status=types_pb2.CHECK_IN_STATUS_ACCEPTED)])))
    s.ingest(envelope_pb2.Envelope(recording_header=types_pb2.RecordingHeader(name="x")))
    snap = s.snapshot()
    assert snap["round"]["state"] == "open" and snap["round"]["nodes"][0]["status"] == "accepted"
    assert s.ignored == 1


def test_a_value_the_views_cannot_hold_is_dropped_and_counted_and_a_view_changes_nothing():
    """Found by a QA pass: one estimate with a NaN height made every later snapshot raise (the floor of
    NaN), an infinity gave JSON a browser refuses, and asking for the view of any display added that
    display to the node table for good."""
    import json

    s = DashboardState("t1")
    s.ingest(vio("alice", 1.0, (1.0, 1.3, 2.0)))
    s.ingest(estimate("alice", "bob", 1.0, (4.0, 1.3, -1.0)))
    for bad in (estimate("alice", "bob", 2.0, (4.0, math.nan, -1.0)), estimate("alice", "carol", 2.0, (math.inf, 0, 0)),
                vio("alice", math.nan, (0.0, 0.0, 0.0)), gt("alice", 3.0, (0.0, math.nan, 0.0)),
                envelope_pb2.Envelope(announcement=types_pb2.NodeAnnouncement(node_id="tag", kind=99))):
        s.ingest(bad)
    assert s.invalid == 5
    snap = s.snapshot("alice")
    json.dumps(snap, allow_nan=False)  # every number finite
    assert {p["id"]: p["x"] for p in snap["positions"]} == {"alice": 1.0, "bob": 4.0}
    before = sorted(n["id"] for n in snap["nodes"])
    s.snapshot("NaN")
    s.snapshot("x" * 7000)
    assert sorted(n["id"] for n in s.snapshot("alice")["nodes"]) == before == ["alice", "bob"]


def test_the_web_layer_answers_a_malformed_request_target_with_400():
    """``GET http://[::1/`` made urlsplit raise inside the connection handler: the client got no answer."""
    import asyncio

    from locar_server.dashboard.web import DashboardServer

    async def main():
        server = DashboardServer(DashboardState("t1"))
        port = await server.start()
        try:
            answers = []
            for target in ("http://[::1/", "/api/state"):
                reader, writer = await asyncio.open_connection("127.0.0.1", port)
                writer.write(f"GET {target} HTTP/1.1\r\nHost: x\r\n\r\n".encode())
                await writer.drain()
                answers.append((await asyncio.wait_for(reader.readline(), 5)).decode())
                writer.close()
            return answers
        finally:
            await server.stop()

    bad, good = asyncio.run(main())
    assert bad.startswith("HTTP/1.1 400") and good.startswith("HTTP/1.1 200")
