"""Check-in rounds and what the ground-truth server knows about each node (pure logic, no I/O).

A round: the operator (RPC) or a timer opens it for a team; every active node of the team is told to go
to the surveyed tag nearest its last known position; each node's status goes PENDING -> ACCEPTED (a
high-confidence check-in; later ones do not undo it) or REJECTED (may retry until the deadline); the
round closes "complete" when every node is ACCEPTED, "timeout" at its deadline, or "operator" when
closed early. Times are on the server's session clock (seconds), passed in explicitly.

Node knowledge: the last VIO samples (a short history, to find the VIO pose at a check-in's time), and
from the last accepted check-in the alignment ``world_from_vio`` (yaw + translation: both frames are
gravity-aligned), which maps later VIO poses into the building frame. That predicted pose picks the
nearest tag and disambiguates IPPE flips of the next check-in.
"""

from __future__ import annotations

import math
import uuid
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from locar.groundtruth.geometry import quat_to_matrix
from locar.v1 import types_pb2

STATE_OPEN = "open"
STATE_CLOSED = "closed"
STATE_CANCELLED = "cancelled"
_STATE_TO_PROTO = {
    STATE_OPEN: types_pb2.ROUND_STATE_OPEN,
    STATE_CLOSED: types_pb2.ROUND_STATE_CLOSED,
    STATE_CANCELLED: types_pb2.ROUND_STATE_CANCELLED,
}
_PROTO_TO_STATE = {v: k for k, v in _STATE_TO_PROTO.items()}
PENDING, ACCEPTED, REJECTED = "pending", "accepted", "rejected"
_STATUS_TO_PROTO = {
    PENDING: types_pb2.CHECK_IN_STATUS_PENDING,
    ACCEPTED: types_pb2.CHECK_IN_STATUS_ACCEPTED,
    REJECTED: types_pb2.CHECK_IN_STATUS_REJECTED,
}
_PROTO_TO_STATUS = {v: k for k, v in _STATUS_TO_PROTO.items()}


@dataclass
class NodeRoundStatus:
    status: str = PENDING
    time_s: float = 0.0
    detail: str = ""
    assigned_tag_id: int | None = None


@dataclass
class Round:
    """One round of one team (mutable; owned by the server's event loop)."""

    round_id: str
    team: str
    opened_s: float
    closes_s: float
    instruction: str
    nodes: dict[str, NodeRoundStatus]
    state: str = STATE_OPEN
    close_reason: str = ""

    @property
    def is_open(self) -> bool:
        return self.state == STATE_OPEN

    @property
    def complete(self) -> bool:
        return bool(self.nodes) and all(s.status == ACCEPTED for s in self.nodes.values())

    def record(self, node: str, accepted: bool, time_s: float, detail: str, *, now_s: float) -> bool:
        """Count a check-in of ``node`` taken at ``time_s`` (the device's session clock) and received at
        ``now_s`` (the server clock of ``opened_s``/``closes_s``); True if the round's state changed
        (it closes when complete)."""
        status = self.nodes.get(node)
        if status is None or not self.is_open or status.status == ACCEPTED:
            return False
        status.status = ACCEPTED if accepted else REJECTED
        status.time_s = float(time_s)
        status.detail = "" if accepted else detail
        if self.complete:
            self.close(now_s, "complete")
        return True

    def close(self, now_s: float, reason: str, *, cancel: bool = False) -> None:
        self.state = STATE_CANCELLED if cancel else STATE_CLOSED
        self.close_reason = reason
        self.closes_s = min(self.closes_s, max(now_s, self.opened_s))

    def to_proto(self) -> types_pb2.CheckInRound:
        msg = types_pb2.CheckInRound(
            round_id=self.round_id,
            team_id=self.team,
            state=_STATE_TO_PROTO[self.state],
            opened_time_s=self.opened_s,
            closes_time_s=self.closes_s,
            instruction=self.instruction,
            close_reason=self.close_reason,
        )
        for node in sorted(self.nodes):
            s = self.nodes[node]
            entry = msg.node_statuses.add(node_id=node, status=_STATUS_TO_PROTO[s.status], time_s=s.time_s, detail=s.detail)
            if s.assigned_tag_id is not None:
                entry.assigned_tag_id = s.assigned_tag_id
        return msg

    @staticmethod
    def from_proto(msg: types_pb2.CheckInRound) -> "Round":
        nodes = {
            s.node_id: NodeRoundStatus(
                _PROTO_TO_STATUS.get(s.status, PENDING), s.time_s, s.detail,
                s.assigned_tag_id if s.HasField("assigned_tag_id") else None,
            )
            for s in msg.node_statuses
        }
        return Round(msg.round_id, msg.team_id, msg.opened_time_s, msg.closes_time_s, msg.instruction, nodes,
                     _PROTO_TO_STATE.get(msg.state, STATE_CLOSED), msg.close_reason)


def new_round_id(team: str, now_s: float) -> str:
    return f"{team}-{int(now_s)}-{uuid.uuid4().hex[:8]}"


@dataclass
class NodeTrack:
    """What the server knows about one node of one team."""

    last_seen_s: float = -math.inf
    kind: str = ""
    # (time_s, position (3,), rotation (3,3) camera->VIO) of the recent VIO samples, time-ordered.
    vio: deque = field(default_factory=lambda: deque(maxlen=1200))
    # From the last accepted check-in: world_from_vio as (yaw rotation (3,3), translation (3,)).
    world_from_vio: tuple[np.ndarray, np.ndarray] | None = None
    last_check_in_position: np.ndarray | None = None

    def add_vio(self, t: float, position, orientation) -> None:
        if self.vio and t < self.vio[-1][0]:
            return  # out of order: keep the history sorted; the telemetry log still has it
        self.vio.append((float(t), np.asarray(position, float), quat_to_matrix(orientation)))

    def vio_at(self, t: float, max_gap_s: float = 0.5):
        """(position, rotation) of the VIO sample nearest ``t`` within ``max_gap_s``, else None."""
        if not self.vio:
            return None
        times = [s[0] for s in self.vio]
        i = bisect_left(times, t)
        best = min((j for j in (i - 1, i) if 0 <= j < len(times)), key=lambda j: abs(times[j] - t))
        if abs(times[best] - t) > max_gap_s:
            return None
        return self.vio[best][1], self.vio[best][2]

    def align(self, world_position, world_rotation, vio_position, vio_rotation) -> None:
        """Remember world_from_vio from one check-in (camera pose in both frames)."""
        r = np.asarray(world_rotation) @ np.asarray(vio_rotation).T
        yaw = math.atan2(r[0, 2] - r[2, 0], r[0, 0] + r[2, 2])  # best rotation about +y
        c, s = math.cos(yaw), math.sin(yaw)
        r_yaw = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        self.world_from_vio = (r_yaw, np.asarray(world_position) - r_yaw @ np.asarray(vio_position))

    def predicted_world_pose(self, t: float | None = None):
        """(position, rotation|None) in the building frame at ``t`` (latest VIO if None), else None."""
        if self.world_from_vio is not None and self.vio:
            sample = self.vio[-1][1:] if t is None else self.vio_at(t)
            if sample is not None:
                r_yaw, offset = self.world_from_vio
                return r_yaw @ sample[0] + offset, r_yaw @ sample[1]
        if self.last_check_in_position is not None:
            return self.last_check_in_position, None
        return None
