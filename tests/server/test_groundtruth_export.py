"""A logged field session exported as a recording that the recording reader accepts."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gt_helpers import TOKENS, Client, camera_pose_facing, corners_check_in, vio_envelope, write_tag_map
from locar.cli.main import main
from locar.errors import RecordingError
from locar.io.recording import read_recording
from locar.v1 import envelope_pb2, types_pb2
from locar_server.groundtruth import GroundTruthConfig, GroundTruthServerThread
from locar_server.groundtruth_export import export_recording


def _session(tmp_path):
    config = GroundTruthConfig(tag_map=write_tag_map(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"), tokens=TOKENS)
    with GroundTruthServerThread(config) as srv:
        c = Client(srv.port)
        envs = []
        for k in range(50):
            t = 100.0 + 0.1 * k
            for node, x0 in (("phone-a", 0.0), ("phone-b", 5.0)):
                envs.append(vio_envelope(node, t, [x0 + 0.05 * k, 1.4, 1.0], np.eye(3)))
            envs.append(envelope_pb2.Envelope(range=types_pb2.RangeSample(
                initiator_id="phone-a", responder_id="phone-b", time_s=t + 0.01, distance_m=5.0, rssi_dbm=-80.0)))
            envs.append(envelope_pb2.Envelope(range=types_pb2.RangeSample(
                initiator_id="phone-a", responder_id="tag-9", time_s=t + 0.02, distance_m=2.0)))
        envs.append(envs[0])  # a duplicate (same sample seen twice) is written once
        envs.append(envelope_pb2.Envelope(estimate=types_pb2.PeerEstimate(
            display_id="phone-a", target_id="phone-b", time_s=104.0, position_m=types_pb2.Vec3(x=5, y=0, z=0), converged=True)))
        assert c.log(envs).dropped_count == 0
        position, rotation = camera_pose_facing(1)
        accepted = [c.check_in(corners_check_in("phone-a", t, 1, position, rotation)) for t in (101.0, 103.0)]
        far, far_r = camera_pose_facing(1, (0, 0, 9.0))
        rejected = c.check_in(corners_check_in("phone-b", 102.0, 1, far, far_r))
        # A cancelled round's check-ins are discarded from the ground truth.
        r = c.open_round(node_ids=["phone-b", "phone-c"])
        cancelled = c.check_in(corners_check_in("phone-b", 104.0, 1, position, rotation, round_id=r.round_id))
        c.close_round(r.round_id, cancel=True)
        bravo = Client(srv.port, token="bravo-token")
        bravo.check_in(corners_check_in("phone-z", 101.0, 1, position, rotation), team="bravo")
        time.sleep(0.4)
        c.close()
        bravo.close()
    assert all(a.status == types_pb2.CHECK_IN_STATUS_ACCEPTED for a in accepted)
    assert rejected.status == types_pb2.CHECK_IN_STATUS_REJECTED
    assert cancelled.status == types_pb2.CHECK_IN_STATUS_ACCEPTED
    return config, position


def test_export_writes_a_recording_the_reader_accepts(tmp_path):
    config, position = _session(tmp_path)
    summary = export_recording(config.db, tmp_path / "rec", team="alpha")
    rec = read_recording(tmp_path / "rec")
    assert {n.id: n.kind for n in rec.nodes} == {"phone-a": "mobile", "phone-b": "mobile", "tag-9": "static"}
    assert len(rec.vio) == 100 and len(rec.ranges) == 100
    assert summary.groundtruth_rows == 2 and len(rec.groundtruth) == 2
    np.testing.assert_allclose(rec.groundtruth.t, [101.0, 103.0])
    np.testing.assert_allclose(rec.groundtruth.position, [position, position], atol=1e-6)
    assert set(rec.groundtruth.node.tolist()) == {"phone-a"}
    lines = (tmp_path / "rec" / "checkins.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and "tag_too_small" in lines[2]
    assert len((tmp_path / "rec" / "estimates.csv").read_text().splitlines()) == 2
    with pytest.raises(RecordingError, match="choose one with --team"):
        export_recording(config.db, tmp_path / "rec2")
    with pytest.raises(RecordingError, match="no data of team"):
        export_recording(config.db, tmp_path / "rec2", team="charlie")


def test_cli_export(tmp_path, capsys):
    config, _ = _session(tmp_path)
    assert main(["groundtruth", "export", "--db", config.db, "--out", str(tmp_path / "cli-rec"), "--team", "bravo"]) == 0
    assert "1 ground-truth poses" in capsys.readouterr().out
    rec = read_recording(tmp_path / "cli-rec")
    assert rec.node_ids == ["phone-z"] and len(rec.groundtruth) == 1
    assert main(["groundtruth", "export", "--db", str(tmp_path / "missing.sqlite"), "--out", str(tmp_path / "x")]) == 1
