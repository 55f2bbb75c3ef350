"""A field session through the ground-truth server becomes a recording that locar.eval scores.

Three walkers with perfect VIO (their VIO frames yawed and shifted from the building frame) and exact
ranges; every 5 s a round: each stops at a tag 1 m in front of it and checks in, one after the other
(0.6 s apart), and waits until the round is complete. The exported recording's ground truth must equal
the truth -- the measured check-ins and the rows synchronized to each round's last check-in -- and the
vio-only baseline, aligned at the first check-in, must then score (near) zero error, with every pair
scored at every round thanks to the synchronized rows.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from gt_helpers import CAMERA, Client, intrinsics_proto
from locar.groundtruth.geometry import look_at_arkit, matrix_to_quat, quat_to_matrix
from locar.groundtruth.render import project_points
from locar.groundtruth.tagmap import parse_tag_map
from locar.io.recording import read_recording
from locar.v1 import envelope_pb2, types_pb2
from locar_server.groundtruth import GroundTruthConfig, GroundTruthServerThread
from locar_server.groundtruth_export import export_recording

NODES = ("u1", "u2", "u3")
ROUND_TIMES = (5.0, 10.0, 15.0)
STAGGER_S = 0.6  # node i checks in at round time + i * STAGGER_S
PAUSES = tuple((t - 0.1, t + 1.5) for t in ROUND_TIMES)  # everyone stands still at the tags


def _walked_time(t: float) -> float:
    """Time spent walking up to t (pauses removed)."""
    return t - sum(max(0.0, min(t, b) - a) for a, b in PAUSES)


def _check_in_time(node_index: int, round_time: float) -> float:
    return round_time + node_index * STAGGER_S


def _truth(node_index: int, t: float):
    """Camera pose (ARKit) of a walker at time t: walking a circle of radius 4 m, looking ahead."""
    phase = 2.0 * math.pi * node_index / len(NODES)
    angle = phase + 0.08 * _walked_time(t)
    center = np.array([10.0 + 6.0 * node_index, 1.4, 10.0])
    position = center + 4.0 * np.array([math.cos(angle), 0.0, math.sin(angle)])
    heading = np.array([-math.sin(angle), 0.0, math.cos(angle)])  # direction of travel
    rotation = look_at_arkit(position, position + heading + [0.0, -0.15, 0.0])
    return position, rotation


def _vio_frame(node_index: int):
    yaw = 0.7 * (node_index + 1)
    r = quat_to_matrix([0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)])
    return r, np.array([node_index * 3.0, 0.0, -2.0])


def _vio_sample(node_index, node, t):
    position, rotation = _truth(node_index, t)
    r, offset = _vio_frame(node_index)
    p, q = r @ position + offset, matrix_to_quat(r @ rotation)
    return envelope_pb2.Envelope(vio=types_pb2.VioSample(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
        orientation=types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]), tracking_state=types_pb2.TRACKING_STATE_NORMAL))


def _tag_map():
    """One tag per (node, check-in instant), 1 m in front of the walker, its normal 30 degrees off the
    line of sight (how users are told to hold the device: square-on views are the weak case)."""
    tags, ids = [], {}
    for i, node in enumerate(NODES):
        for t in ROUND_TIMES:
            position, rotation = _truth(i, _check_in_time(i, t))
            forward = -rotation[:, 2]
            center = position + forward
            side = 0.5 * np.cross([0.0, 1.0, 0.0], forward)
            facing = -forward * math.cos(math.radians(30)) + side / np.linalg.norm(side) * math.sin(math.radians(30))
            right = np.cross([0.0, 1.0, 0.0], facing)
            right /= np.linalg.norm(right)
            up = np.cross(facing, right)
            h = 0.1651 / 2
            corners = [center - right * h + up * h, center + right * h + up * h, center + right * h - up * h, center - right * h - up * h]
            ids[(node, t)] = len(tags)
            tags.append({"id": len(tags), "corners": [c.tolist() for c in corners]})
    return {"name": "eval-session", "tags": tags}, ids


def test_exported_session_is_scored_by_eval_against_the_check_ins(tmp_path):
    from locar.eval.runner import evaluate

    tag_data, ids = _tag_map()
    (tmp_path / "tags.json").write_text(json.dumps(tag_data))
    tag_map = parse_tag_map(tag_data)
    config = GroundTruthConfig(tag_map=str(tmp_path / "tags.json"), db=str(tmp_path / "gt.sqlite"),
                               tokens={"alpha": ("alpha-token",)}, active_window_s=3600.0)
    rng = np.random.default_rng(4)
    with GroundTruthServerThread(config) as srv:
        c = Client(srv.port)
        envs = []
        for k in range(0, 401):  # 20 s at 20 Hz
            t = 0.05 * k
            envs += [_vio_sample(i, node, t) for i, node in enumerate(NODES)]
            if k % 4 == 2:
                for a in range(len(NODES)):
                    for b in range(a + 1, len(NODES)):
                        d = float(np.linalg.norm(_truth(a, t)[0] - _truth(b, t)[0]))
                        envs.append(envelope_pb2.Envelope(range=types_pb2.RangeSample(
                            initiator_id=NODES[a], responder_id=NODES[b], time_s=t, distance_m=d)))
        assert c.log(envs).dropped_count == 0
        time.sleep(0.3)
        for t in ROUND_TIMES:
            opened = c.open_round(duration_s=60.0)
            assert [s.node_id for s in opened.node_statuses] == list(NODES)
            for i, node in enumerate(NODES):
                t_check_in = _check_in_time(i, t)
                position, rotation = _truth(i, t_check_in)
                tag = tag_map.tags[ids[(node, t)]]
                corners = project_points(tag.corners, position, rotation, CAMERA) + rng.normal(0.0, 0.1, (4, 2))
                msg = types_pb2.CheckIn(node_id=node, time_s=t_check_in, tag_id=tag.id, intrinsics=intrinsics_proto())
                for x, y in corners:
                    msg.corners_px.add(x=float(x), y=float(y))
                response = c.check_in(msg)
                assert response.status == types_pb2.CHECK_IN_STATUS_ACCEPTED, response.detail
            assert c.get_round(opened.round_id).close_reason == "complete"
        c.close()
    export_recording(config.db, tmp_path / "rec")
    export_recording(config.db, tmp_path / "unsynced", sync_rounds=False)
    rec = read_recording(tmp_path / "rec")
    assert sorted(rec.ids_of_kind("mobile")) == list(NODES)
    measured = len(NODES) * len(ROUND_TIMES)
    assert len(read_recording(tmp_path / "unsynced").groundtruth) == measured
    # Synchronized: each round's check-ins all moved to its last check-in's instant.
    assert len(rec.groundtruth) == measured
    for t in ROUND_TIMES:
        t_sync = _check_in_time(len(NODES) - 1, t)
        assert sorted(rec.groundtruth.node[np.isclose(rec.groundtruth.t, t_sync)].tolist()) == list(NODES)
    for row in range(len(rec.groundtruth)):
        node, t = rec.groundtruth.node[row], rec.groundtruth.t[row]
        true_position, _ = _truth(NODES.index(node), t)
        assert np.linalg.norm(rec.groundtruth.position[row] - true_position) < 0.02

    scores = evaluate(tmp_path / "rec", methods=["vio-only"]).to_json()["methods"]["vio-only"]
    unsynced = evaluate(tmp_path / "unsynced", methods=["vio-only"]).to_json()["methods"]["vio-only"]
    # Synchronized rows: every ordered pair of the 3 walkers is scored at every round's sync instant.
    assert scores["samples"] >= len(ROUND_TIMES) * len(NODES) * (len(NODES) - 1) > unsynced["samples"]
    assert scores["error_3d_m"]["p90"] < 0.05
