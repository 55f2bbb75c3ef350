"""Helpers of the ground-truth server tests: a tag map on disk, check-in messages, a gRPC stub."""

from __future__ import annotations

import json

import grpc
import numpy as np

from locar.groundtruth.geometry import look_at_arkit, matrix_to_quat
from locar.groundtruth.render import project_points, render_tag_view
from locar.groundtruth.solve import Intrinsics
from locar.groundtruth.tagmap import parse_tag_map
from locar.v1 import groundtruth_service_pb2 as gt_pb2, groundtruth_service_pb2_grpc as gt_grpc, types_pb2

TAG_SIZE_M = 0.1651
CAMERA = Intrinsics(fx=725.0, fy=725.0, cx=480.0, cy=270.0, width=960, height=540)
TOKENS = {"alpha": ("alpha-token",), "bravo": ("bravo-token",)}
TAG_MAP = {
    "name": "test-building",
    "family": "tag36h11",
    "default_size_m": TAG_SIZE_M,
    "tags": [
        # Ground floor, one tag facing +z at x=0 and one facing -z at x=10; first floor (y=5.5) one.
        {"id": 1, "position": [0.0, 1.5, 0.0], "orientation": [0, 0, 0, 1]},
        {"id": 2, "position": [10.0, 1.5, 0.0], "orientation": [0, 1, 0, 0]},
        {"id": 5, "position": [0.0, 5.5, 0.0], "orientation": [0, 0, 0, 1]},
    ],
}


def write_tag_map(path) -> str:
    path.write_text(json.dumps(TAG_MAP))
    return str(path)


def tag_map():
    return parse_tag_map(TAG_MAP)


def camera_pose_facing(tag_id: int, offset=(0.2, -0.1, 1.0)):
    """An ARKit camera pose ``offset`` (tag frame, m) in front of tag ``tag_id``, looking at it."""
    tag = tag_map().tags[tag_id]
    position = tag.position + tag.rotation @ np.asarray(offset, float)
    return position, look_at_arkit(position, tag.position)


def corners_check_in(node: str, t: float, tag_id: int, position, rotation, *, round_id: str = "", vio=None) -> types_pb2.CheckIn:
    tag = tag_map().tags[tag_id]
    corners = project_points(tag.corners, position, rotation, CAMERA)
    msg = types_pb2.CheckIn(node_id=node, time_s=t, round_id=round_id, tag_id=tag_id, tag_family="tag36h11",
                            tag_size_m=TAG_SIZE_M, intrinsics=intrinsics_proto())
    for x, y in corners:
        msg.corners_px.add(x=float(x), y=float(y))
    if vio is not None:
        p, r = vio
        q = matrix_to_quat(r)
        msg.vio_from_camera.position_m.CopyFrom(types_pb2.Vec3(x=p[0], y=p[1], z=p[2]))
        msg.vio_from_camera.orientation.CopyFrom(types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
    return msg


def image_check_in(node: str, t: float, tag_id: int, position, rotation, rng) -> types_pb2.CheckIn:
    import cv2

    view = render_tag_view(tag_map().tags[tag_id], position, rotation, CAMERA, rng=rng)
    ok, png = cv2.imencode(".png", view.image)
    assert ok
    return types_pb2.CheckIn(node_id=node, time_s=t, tag_family="tag36h11", intrinsics=intrinsics_proto(), image=png.tobytes())


def intrinsics_proto() -> types_pb2.CameraIntrinsics:
    return types_pb2.CameraIntrinsics(fx_px=CAMERA.fx, fy_px=CAMERA.fy, cx_px=CAMERA.cx, cy_px=CAMERA.cy,
                                      width_px=CAMERA.width, height_px=CAMERA.height)


def vio_envelope(node: str, t: float, position, rotation):
    from locar.v1 import envelope_pb2

    q = matrix_to_quat(rotation)
    return envelope_pb2.Envelope(vio=types_pb2.VioSample(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=position[0], y=position[1], z=position[2]),
        orientation=types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]), tracking_state=types_pb2.TRACKING_STATE_NORMAL))


class Client:
    """A synchronous GroundTruthService client with a team token."""

    def __init__(self, port: int, token: str | None = "alpha-token") -> None:
        self.channel = grpc.insecure_channel(f"127.0.0.1:{port}", options=[("grpc.max_send_message_length", 32 << 20)])
        self.stub = gt_grpc.GroundTruthServiceStub(self.channel)
        self.metadata = [("authorization", f"Bearer {token}")] if token else []

    def check_in(self, msg, team: str = "alpha", timeout: float = 10.0) -> gt_pb2.CheckInResponse:
        return self.stub.CheckIn(gt_pb2.CheckInRequest(team_id=team, check_in=msg), metadata=self.metadata, timeout=timeout)

    def open_round(self, team: str = "alpha", duration_s: float = 30.0, node_ids=(), instruction: str = ""):
        return self.stub.OpenRound(gt_pb2.OpenRoundRequest(team_id=team, duration_s=duration_s, node_ids=list(node_ids),
                                                           instruction=instruction), metadata=self.metadata, timeout=10).round

    def get_round(self, round_id: str, team: str = "alpha"):
        return self.stub.GetRound(gt_pb2.GetRoundRequest(team_id=team, round_id=round_id), metadata=self.metadata, timeout=10).round

    def close_round(self, round_id: str, team: str = "alpha", cancel: bool = False):
        return self.stub.CloseRound(gt_pb2.CloseRoundRequest(team_id=team, round_id=round_id, cancel=cancel),
                                    metadata=self.metadata, timeout=10).round

    def log(self, envelopes, team: str = "alpha"):
        requests = (gt_pb2.LogTelemetryRequest(team_id=team, envelope=e) for e in envelopes)
        return self.stub.LogTelemetry(requests, metadata=self.metadata, timeout=20)

    def close(self) -> None:
        self.channel.close()
