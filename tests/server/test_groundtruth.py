"""The ground-truth server over real gRPC (port 0) with real OpenCV and a real SQLite file."""

from __future__ import annotations

import math
import sqlite3
import threading
import time

import grpc
import numpy as np
import pytest

from gt_helpers import (
    TOKENS,
    Client,
    camera_pose_facing,
    corners_check_in,
    image_check_in,
    intrinsics_proto,
    vio_envelope,
    write_tag_map,
)
from locar.errors import ConfigError
from locar.groundtruth.geometry import look_at_arkit, quat_to_matrix, rotation_angle
from locar.v1 import envelope_pb2, groundtruth_service_pb2 as gt_pb2, types_pb2
from locar_server.groundtruth import GroundTruthConfig, GroundTruthServerThread, load_config

ACCEPTED = types_pb2.CHECK_IN_STATUS_ACCEPTED
REJECTED = types_pb2.CHECK_IN_STATUS_REJECTED
PENDING = types_pb2.CHECK_IN_STATUS_PENDING


@pytest.fixture
def config(tmp_path):
    return GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"), tokens=TOKENS,
                             active_window_s=60.0)


@pytest.fixture
def server(config):
    with GroundTruthServerThread(config) as srv:
        yield srv


@pytest.fixture
def client(server):
    c = Client(server.port)
    yield c
    c.close()


def _pose(response):
    g = response.ground_truth
    return np.array([g.position_m.x, g.position_m.y, g.position_m.z]), quat_to_matrix(
        [g.orientation.x, g.orientation.y, g.orientation.z, g.orientation.w])


def _rows(db, query="SELECT node, time_s, accepted, reason FROM check_ins ORDER BY id"):
    conn = sqlite3.connect(db)
    try:
        return conn.execute(query).fetchall()
    finally:
        conn.close()


def test_rendered_image_check_ins_are_solved_to_a_few_centimetres(client, config):
    rng = np.random.default_rng(21)
    for i, (tag_id, offset) in enumerate([(1, (0.3, -0.1, 1.1)), (2, (-0.4, 0.1, 0.9)), (5, (0.1, 0.2, 1.3))]):
        position, rotation = camera_pose_facing(tag_id, offset)
        # The phone also reports its VIO pose: a yawed, shifted frame (only gravity is shared).
        yaw = quat_to_matrix([0, math.sin(0.4), 0, math.cos(0.4)])
        msg = image_check_in("phone-a", 100.0 + i, tag_id, position, rotation, rng)
        vio_p = yaw @ position + [3.0, 0.0, -1.0]
        msg.vio_from_camera.position_m.CopyFrom(types_pb2.Vec3(x=vio_p[0], y=vio_p[1], z=vio_p[2]))
        from locar.groundtruth.geometry import matrix_to_quat

        q = matrix_to_quat(yaw @ rotation)
        msg.vio_from_camera.orientation.CopyFrom(types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
        response = client.check_in(msg)
        assert response.status == ACCEPTED, response.detail
        assert response.reason == "ok"
        solved_p, solved_r = _pose(response)
        assert np.linalg.norm(solved_p - position) < 0.03
        assert math.degrees(rotation_angle(solved_r, rotation)) < 2.0
    rows = _rows(config.db)
    assert [(r[0], r[2]) for r in rows] == [("phone-a", 1)] * 3


def test_corner_check_in_is_exact_and_stored_with_its_pose(client, config):
    position, rotation = camera_pose_facing(2, (0.25, 0.0, 1.2))
    response = client.check_in(corners_check_in("phone-b", 50.0, 2, position, rotation))
    assert response.status == ACCEPTED
    solved_p, solved_r = _pose(response)
    np.testing.assert_allclose(solved_p, position, atol=1e-6)
    np.testing.assert_allclose(solved_r, rotation, atol=1e-6)
    (row,) = _rows(config.db, "SELECT node, time_s, tag_id, accepted, px, py, pz FROM check_ins")
    assert row[:4] == ("phone-b", 50.0, 2, 1)
    np.testing.assert_allclose(row[4:], position, atol=1e-6)


def test_low_confidence_and_garbage_images_are_rejected_with_a_reason(client, config):
    rng = np.random.default_rng(22)
    import cv2

    noise = rng.integers(0, 256, (540, 960), dtype=np.uint8)
    ok, png = cv2.imencode(".png", noise)
    garbage = types_pb2.CheckIn(node_id="phone-a", time_s=1.0, intrinsics=intrinsics_proto(), image=png.tobytes())
    response = client.check_in(garbage)
    assert response.status == REJECTED and response.reason == "no_tag_detected"
    # The tag 9 m away: detected, but too small to trust.
    far, rotation = camera_pose_facing(1, (0.0, 0.0, 9.0))
    response = client.check_in(corners_check_in("phone-a", 2.0, 1, far, rotation))
    assert response.status == REJECTED and response.reason == "tag_too_small"
    # A sharp image of an unsurveyed tag (id 9) is seen but useless.
    from gt_helpers import CAMERA
    from locar.groundtruth.render import render_tag_view
    from locar.groundtruth.tagmap import parse_tag_map

    stray = parse_tag_map({"tags": [{"id": 9, "size_m": 0.1651, "position": [0, 1.5, 0], "orientation": [0, 0, 0, 1]}]}).tags[9]
    near, rotation = camera_pose_facing(1, (0.1, 0.0, 1.0))
    view = render_tag_view(stray, near, rotation, CAMERA, rng=rng)
    ok, png = cv2.imencode(".png", view.image)
    response = client.check_in(types_pb2.CheckIn(node_id="phone-a", time_s=3.0, intrinsics=intrinsics_proto(), image=png.tobytes()))
    assert response.status == REJECTED and response.reason == "unknown_tag" and "9" in response.detail
    # One corner 15 px off.
    position, rotation = camera_pose_facing(1, (0.2, 0.0, 1.0))
    msg = corners_check_in("phone-a", 4.0, 1, position, rotation)
    msg.corners_px[2].x += 15.0
    response = client.check_in(msg)
    assert response.status == REJECTED and response.reason == "reprojection_error"
    assert response.reprojection_error_px > 0.6
    # Rejected check-ins are stored too (with why), and none of them is ground truth.
    reasons = [r[3] for r in _rows(config.db)]
    assert reasons == ["no_tag_detected", "tag_too_small", "unknown_tag", "reprojection_error"]


def test_malformed_input_gets_the_right_status_and_harms_nothing(server, client):
    position, rotation = camera_pose_facing(1)

    def code_of(fn):
        with pytest.raises(grpc.RpcError) as err:
            fn()
        return err.value.code(), err.value.details()

    nan = corners_check_in("phone-a", 1.0, 1, position, rotation)
    nan.corners_px[0].x = float("nan")
    assert code_of(lambda: client.check_in(nan)) == (grpc.StatusCode.INVALID_ARGUMENT, code_of(lambda: client.check_in(nan))[1])
    assert "corners_px" in code_of(lambda: client.check_in(nan))[1]
    unknown_tag = corners_check_in("phone-a", 1.0, 1, position, rotation)
    unknown_tag.tag_id = 44
    code, details = code_of(lambda: client.check_in(unknown_tag))
    assert code == grpc.StatusCode.NOT_FOUND and "44" in details
    ok = corners_check_in("phone-a", 1.0, 1, position, rotation)
    code, _ = code_of(lambda: client.check_in(ok, team="bravo"))
    assert code == grpc.StatusCode.PERMISSION_DENIED
    code, _ = code_of(lambda: Client(server.port, token=None).check_in(ok))
    assert code == grpc.StatusCode.UNAUTHENTICATED
    code, _ = code_of(lambda: Client(server.port, token="forged").check_in(ok))
    assert code == grpc.StatusCode.UNAUTHENTICATED
    no_k = corners_check_in("phone-a", 1.0, 1, position, rotation)
    no_k.ClearField("intrinsics")
    code, details = code_of(lambda: client.check_in(no_k))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "intrinsics" in details
    bad_image = types_pb2.CheckIn(node_id="phone-a", time_s=1.0, intrinsics=intrinsics_proto(), image=b"not an image")
    code, details = code_of(lambda: client.check_in(bad_image))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "image" in details
    bad_node = corners_check_in("phone/a", 1.0, 1, position, rotation)
    code, details = code_of(lambda: client.check_in(bad_node))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "node_id" in details
    other_round = corners_check_in("phone-a", 1.0, 1, position, rotation, round_id="no-such-round")
    assert code_of(lambda: client.check_in(other_round))[0] == grpc.StatusCode.NOT_FOUND
    empty = types_pb2.CheckIn(node_id="phone-a", time_s=1.0)
    assert code_of(lambda: client.check_in(empty))[0] == grpc.StatusCode.INVALID_ARGUMENT
    assert code_of(lambda: client.open_round(duration_s=-1, node_ids=["a"]))[0] == grpc.StatusCode.INVALID_ARGUMENT
    assert code_of(lambda: client.open_round(node_ids=[]))[0] == grpc.StatusCode.FAILED_PRECONDITION
    # The server still works for everyone.
    assert client.check_in(ok).status == ACCEPTED
    bravo = Client(server.port, token="bravo-token")
    assert bravo.check_in(ok, team="bravo").status == ACCEPTED


def _collect(stream, sink, stop):
    try:
        for item in stream:
            sink.append(item.round)
            if stop(item.round):
                return
    except grpc.RpcError:
        pass


def test_round_lifecycle_open_all_checked_in_closed(server, client):
    # Two phones are active (they stream VIO); a third is from another team.
    envs = [vio_envelope(node, 10.0, [0, 1.4, 0], np.eye(3)) for node in ("phone-a", "phone-b")]
    assert client.log(envs).logged_count == 2
    Client(server.port, token="bravo-token").log([vio_envelope("phone-z", 10.0, [0, 1.4, 0], np.eye(3))], team="bravo")
    time.sleep(0.05)
    watched: list = []
    stream = client.stub.WatchRounds(gt_pb2.WatchRoundsRequest(team_id="alpha"), metadata=client.metadata, timeout=20)
    watcher = threading.Thread(target=_collect, args=(stream, watched, lambda r: r.state == types_pb2.ROUND_STATE_CLOSED))
    watcher.start()
    time.sleep(0.2)
    opened = client.open_round(duration_s=30.0)
    assert opened.state == types_pb2.ROUND_STATE_OPEN
    assert [s.node_id for s in opened.node_statuses] == ["phone-a", "phone-b"]
    assert all(s.status == PENDING for s in opened.node_statuses)
    position, rotation = camera_pose_facing(1)
    response = client.check_in(corners_check_in("phone-a", 11.0, 1, position, rotation))
    assert response.status == ACCEPTED and response.round_id == opened.round_id
    # phone-b first fails (a blurred corner), then succeeds.
    bad = corners_check_in("phone-b", 12.0, 1, position, rotation)
    bad.corners_px[1].y += 20.0
    assert client.check_in(bad).status == REJECTED
    state = client.get_round(opened.round_id)
    statuses = {s.node_id: s for s in state.node_statuses}
    assert statuses["phone-a"].status == ACCEPTED and statuses["phone-b"].status == REJECTED
    assert "reprojection" in statuses["phone-b"].detail
    assert state.state == types_pb2.ROUND_STATE_OPEN
    assert client.check_in(corners_check_in("phone-b", 13.0, 1, position, rotation)).status == ACCEPTED
    closed = client.get_round(opened.round_id)
    assert closed.state == types_pb2.ROUND_STATE_CLOSED and closed.close_reason == "complete"
    watcher.join(timeout=10)
    stream.cancel()
    assert [r.state for r in watched][0] == types_pb2.ROUND_STATE_OPEN
    assert watched[-1].state == types_pb2.ROUND_STATE_CLOSED and watched[-1].close_reason == "complete"
    assert len(watched) >= 4  # open, a accepted, b rejected, b accepted (closing)
    # A check-in after the close is still ground truth, but counts in no round.
    late = client.check_in(corners_check_in("phone-b", 14.0, 1, position, rotation))
    assert late.status == ACCEPTED and late.round_id == ""


def test_round_times_out_with_the_missing_nodes_pending(client):
    opened = client.open_round(duration_s=0.4, node_ids=["phone-a", "phone-b"])
    position, rotation = camera_pose_facing(1)
    client.check_in(corners_check_in("phone-a", 1.0, 1, position, rotation, round_id=opened.round_id))
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        state = client.get_round(opened.round_id)
        if state.state != types_pb2.ROUND_STATE_OPEN:
            break
        time.sleep(0.05)
    assert state.state == types_pb2.ROUND_STATE_CLOSED and state.close_reason == "timeout"
    assert {s.node_id: s.status for s in state.node_statuses} == {"phone-a": ACCEPTED, "phone-b": PENDING}
    # Closing it again changes nothing; cancelling it now would silently keep its check-ins (found by a QA
    # pass), so it is refused.
    assert client.close_round(opened.round_id).state == types_pb2.ROUND_STATE_CLOSED
    with pytest.raises(grpc.RpcError) as err:
        client.close_round(opened.round_id, cancel=True)
    assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION and "already closed" in err.value.details()
    # A new round may open once the old one is closed; while one is open, not.
    again = client.open_round(duration_s=30.0, node_ids=["phone-a"])
    with pytest.raises(grpc.RpcError) as err:
        client.open_round(duration_s=30.0, node_ids=["phone-a"])
    assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    cancelled = client.close_round(again.round_id, cancel=True)
    assert cancelled.state == types_pb2.ROUND_STATE_CANCELLED


def test_users_are_sent_to_the_tag_nearest_their_vio_propagated_position(client):
    # phone-a checks in at tag 2 (x=10) with its VIO pose; its VIO frame is yawed and offset.
    yaw = quat_to_matrix([0, math.sin(0.8), 0, math.cos(0.8)])
    position, rotation = camera_pose_facing(2, (0.0, 0.0, 1.0))
    vio_p = yaw @ position + [1.0, 0.0, 2.0]
    response = client.check_in(corners_check_in("phone-a", 20.0, 2, position, rotation, vio=(vio_p, yaw @ rotation)))
    assert response.status == ACCEPTED
    first = client.open_round(duration_s=30, node_ids=["phone-a", "phone-new"])
    tags = {s.node_id: (s.assigned_tag_id if s.HasField("assigned_tag_id") else None) for s in first.node_statuses}
    assert tags == {"phone-a": 2, "phone-new": None}
    client.close_round(first.round_id)
    # Then it walks 10 m to the west and climbs a floor (VIO, in its own frame): tag 5 is now nearest.
    walked = position + [-10.0, 4.0, 1.0]
    client.log([vio_envelope("phone-a", 60.0, yaw @ walked + [1.0, 0.0, 2.0], yaw @ rotation)])
    time.sleep(0.05)
    second = client.open_round(duration_s=30, node_ids=["phone-a"])
    assert second.node_statuses[0].assigned_tag_id == 5


def test_config_file_and_unknown_keys(tmp_path):
    path = tmp_path / "gt.toml"
    path.write_text('[groundtruth]\ndb = "x.sqlite"\nround_interval_s = 30\n[teams]\nalpha = "t"\n[thresholds]\nmin_tag_side_px = 30\n')
    config = load_config(path, tag_map="map.json")
    assert config.db == "x.sqlite" and config.round_interval_s == 30 and config.tokens == {"alpha": ("t",)}
    assert config.thresholds.min_tag_side_px == 30 and config.tag_map == "map.json"
    path.write_text("[groundtruth]\nround_intervall_s = 30\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.key == "groundtruth.round_intervall_s"
    with pytest.raises(ConfigError):
        GroundTruthConfig(round_duration_s=0)


def test_telemetry_stream_drops_invalid_envelopes_and_counts_them(client, config):
    good = vio_envelope("phone-a", 1.0, [0, 1, 0], np.eye(3))
    nan = vio_envelope("phone-a", 1.1, [float("nan"), 1, 0], np.eye(3))
    rng = envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="phone-a", responder_id="phone-b", time_s=1.0, distance_m=3.2))
    bad_range = envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="phone-a", responder_id="phone-a", time_s=1.0, distance_m=3.2))
    result = client.log([good, nan, rng, bad_range, envelope_pb2.Envelope()])
    assert (result.logged_count, result.dropped_count) == (2, 3)
    time.sleep(0.5)  # one telemetry flush period
    assert _rows(config.db, "SELECT count(*) FROM vio")[0][0] == 1
    assert _rows(config.db, "SELECT count(*) FROM ranges")[0][0] == 1


def test_telemetry_of_more_new_ids_than_a_team_may_know_is_dropped_and_counted(tmp_path):
    """Every known active node joins its team's rounds, and ids in telemetry are free to invent: past
    max_nodes_per_team a new id's data is dropped (and counted) instead of growing the rounds."""
    config = GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"),
                               tokens=TOKENS, active_window_s=60.0, max_nodes_per_team=5)
    with GroundTruthServerThread(config) as srv:
        c = Client(srv.port)
        envelopes = [vio_envelope(f"phone-{k}", 1.0 + k, [0, 1, 0], np.eye(3)) for k in range(8)]
        envelopes.append(envelope_pb2.Envelope(announcement=types_pb2.NodeAnnouncement(
            node_id="tag-x", kind=types_pb2.NODE_KIND_STATIC)))
        envelopes.append(vio_envelope("phone-0", 20.0, [0, 1, 0], np.eye(3)))  # a known node still logs
        result = c.log(envelopes)
        c.close()
        assert (result.logged_count, result.dropped_count) == (6, 4)
        core = srv.server.core
        assert sorted(node for team, node in core.tracks if team == "alpha") == [f"phone-{k}" for k in range(5)]
        assert core.stats["telemetry_dropped_nodes"] == 4


def test_health_reflection_size_limit_and_watch_auth(server, client):
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    health = health_pb2_grpc.HealthStub(client.channel)
    for service in ("", "locar.v1.GroundTruthService"):
        assert health.Check(health_pb2.HealthCheckRequest(service=service), timeout=5).status == health_pb2.HealthCheckResponse.SERVING
    # An image beyond the 16 MiB request limit is refused before any work.
    huge = types_pb2.CheckIn(node_id="phone-a", time_s=1.0, intrinsics=intrinsics_proto(), image=b"\0" * (17 << 20))
    with pytest.raises(grpc.RpcError) as err:
        client.check_in(huge)
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    # Watching another team's rounds is refused.
    stream = client.stub.WatchRounds(gt_pb2.WatchRoundsRequest(team_id="bravo"), metadata=client.metadata, timeout=5)
    with pytest.raises(grpc.RpcError) as err:
        next(iter(stream))
    assert err.value.code() == grpc.StatusCode.PERMISSION_DENIED
    # A telemetry stream claiming two teams is cut.
    from locar.v1 import groundtruth_service_pb2 as pb

    def mixed():
        yield pb.LogTelemetryRequest(team_id="alpha", envelope=vio_envelope("phone-a", 1.0, [0, 1, 0], np.eye(3)))
        yield pb.LogTelemetryRequest(team_id="bravo", envelope=vio_envelope("phone-a", 2.0, [0, 1, 0], np.eye(3)))

    with pytest.raises(grpc.RpcError) as err:
        client.stub.LogTelemetry(mixed(), metadata=client.metadata, timeout=5)
    assert err.value.code() == grpc.StatusCode.PERMISSION_DENIED
    position, rotation = camera_pose_facing(1)
    assert client.check_in(corners_check_in("phone-a", 5.0, 1, position, rotation)).status == ACCEPTED


def test_serve_cli_refuses_a_bad_setup(tmp_path, capsys):
    from locar.cli.main import main

    assert main(["groundtruth", "serve", "--db", str(tmp_path / "x.sqlite"), "--token", "a=b"]) == 1
    assert "--tag-map" in capsys.readouterr().err
    tags = write_tag_map(tmp_path / "tags.json")
    assert main(["groundtruth", "serve", "--tag-map", tags, "--db", str(tmp_path / "x.sqlite")]) == 1
    assert "no team tokens" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"tags": [{"id": 1, "size_m": 0.1, "corners": [[0,0,0],[1,0,0],[1,1,0],[0,1,0]]}]}')
    assert main(["groundtruth", "serve", "--tag-map", str(bad), "--db", str(tmp_path / "x.sqlite"), "--token", "a=b"]) == 1
    assert "tags[0].size_m" in capsys.readouterr().err


def test_tls_with_bearer_token(tmp_path, config):
    import dataclasses
    import subprocess

    from locar.v1 import groundtruth_service_pb2_grpc as gt_grpc

    key, cert = tmp_path / "server.key", tmp_path / "server.crt"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
         "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"],
        check=True, capture_output=True,
    )
    with pytest.raises(ConfigError):
        dataclasses.replace(config, tls_cert=str(cert))
    tls = dataclasses.replace(config, tls_cert=str(cert), tls_key=str(key))
    with GroundTruthServerThread(tls) as srv:
        channel = grpc.secure_channel(f"localhost:{srv.port}", grpc.ssl_channel_credentials(root_certificates=cert.read_bytes()))
        stub = gt_grpc.GroundTruthServiceStub(channel)
        position, rotation = camera_pose_facing(1)
        request = gt_pb2.CheckInRequest(team_id="alpha", check_in=corners_check_in("phone-a", 1.0, 1, position, rotation))
        response = stub.CheckIn(request, metadata=[("authorization", "Bearer alpha-token")], timeout=10)
        assert response.status == ACCEPTED
        channel.close()
        plain = Client(srv.port)
        with pytest.raises(grpc.RpcError) as err:
            plain.check_in(request.check_in, timeout=3)
        assert err.value.code() == grpc.StatusCode.UNAVAILABLE
        plain.close()


def test_a_retried_check_in_is_stored_once(client, config):
    position, rotation = camera_pose_facing(1)
    msg = corners_check_in("phone-a", 7.0, 1, position, rotation)
    first, again = client.check_in(msg), client.check_in(msg)
    assert first.status == again.status == ACCEPTED
    assert first.ground_truth == again.ground_truth
    msg.time_s = 8.0  # a new check-in
    client.check_in(msg)
    assert [r[1] for r in _rows(config.db)] == [7.0, 8.0]


def test_operator_round_commands(server, capsys):
    from locar.cli.main import main

    common = ["--server", f"127.0.0.1:{server.port}", "--team", "alpha", "--token", "alpha-token"]
    assert main(["groundtruth", "round", "open", *common, "--node", "u1", "--node", "u2", "--duration", "30"]) == 0
    line = capsys.readouterr().out.strip()
    round_id = line.split()[0]
    assert " open until " in line and "u1 pending" in line and "u2 pending" in line
    assert main(["groundtruth", "round", "status", *common, "--round-id", round_id]) == 0
    assert capsys.readouterr().out.startswith(round_id)
    assert main(["groundtruth", "round", "watch", *common, "--count", "1"]) == 0
    assert capsys.readouterr().out.startswith(round_id)
    assert main(["groundtruth", "round", "close", *common, "--round-id", round_id]) == 0
    assert "closed (operator)" in capsys.readouterr().out
    # Errors come back as the gRPC status, exit code 1.
    assert main(["groundtruth", "round", "status", *common, "--round-id", "nope"]) == 1
    assert "NOT_FOUND" in capsys.readouterr().err
    wrong = ["--server", f"127.0.0.1:{server.port}", "--team", "alpha", "--token", "bravo-token"]
    assert main(["groundtruth", "round", "open", *wrong, "--node", "u1"]) == 1
    assert "PERMISSION_DENIED" in capsys.readouterr().err
