"""What the dashboard shows, folded from the team's messages. Pure: no I/O, time passed in.

Positions are drawn in the chosen display's VIO frame (where its filter's estimates live). Ground
truth arrives in the building frame; once the display itself has a check-in, the pose pair (its
ground-truth pose, its VIO pose at that time) gives the building -> display-VIO transform (a yaw and
a translation, both frames being gravity-aligned), and every teammate's ground truth is drawn in the
display's frame beside its estimate.

"Now" (for rates over the last RATE_WINDOW_S and for ages) is the team's newest sample time, kept by a
:class:`~locar_server.dashboard.clock.TeamClock`: a sample stamped more than ``max_clock_jump_s`` ahead
of it is dropped and counted (``clock_jumps_dropped``) until CLOCK_JUMP_CONFIRMATIONS messages in a row of
its source confirm the jump, and a sample far behind it never moves it back.

What it holds is bounded, since node ids on a broker are cheap to invent: at most ``max_nodes`` nodes
(the localization server's ``max_remote_sources``), and estimates and ground truth only of those. A
message naming a new node when the table is full takes the place of the node longest unheard for more
than ``node_silent_s`` (on the dashboard host's clock), and is otherwise dropped and counted
(``node_limit_dropped``): a node heard within that time is never forgotten for a new, maybe invented,
one. Only the current check-in round is kept: the one of the round message received last (see
:meth:`_on_check_in_round`).
"""

from __future__ import annotations

import bisect
from array import array
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from locar.errors import LocarInputError
from locar.transport import validate
from locar.v1 import types_pb2
from locar_server.dashboard.clock import MAX_CLOCK_JUMP_S, TeamClock

RATE_WINDOW_S = 5.0
#: Nodes the dashboard holds (the localization server's ``max_remote_sources``).
MAX_NODES = 256
#: A node unheard this long (s, on the dashboard host's clock) gives up its place to a new node once the
#: table is full: far longer than any pause of a streaming device, short enough that the places a burst
#: of invented ids took are free again within a minute.
NODE_SILENT_S = 60.0


def _yaw_of(q) -> float:
    """Heading (rotation about +y) of a quaternion (x, y, z, w): the angle of its rotated -z axis."""
    x, y, z, w = q
    # rotated forward axis f = R @ (0, 0, -1)
    fx = -(2 * (x * z + w * y))
    fz = -(1 - 2 * (x * x + y * y))
    return math.atan2(-fx, -fz)


@dataclass
class _Node:
    kind: str = "mobile"
    online: bool | None = None
    vio_times: deque = field(default_factory=lambda: deque(maxlen=2000))
    # The VIO track, for looking up the pose at a check-in time: flat float arrays (x, y, z per sample
    # in vio_p), 40 bytes a sample where lists of tuples took about 200 (up to vio_history samples for
    # each of max_nodes nodes, which a broker's invented ids can fill).
    vio_t: array = field(default_factory=lambda: array("d"))
    vio_p: array = field(default_factory=lambda: array("d"))
    vio_yaw: array = field(default_factory=lambda: array("d"))
    range_times: deque = field(default_factory=lambda: deque(maxlen=2000))
    heard_s: float = 0.0  # when a message last named it, on the dashboard host's clock


def _check(kind: str, message) -> None:
    """The contract's checks for the payloads the views hold (LocarInputError when one fails)."""
    if kind == "vio":
        validate.check_vio(message)
    elif kind == "range":
        validate.check_range(message)
    elif kind == "estimate":
        validate.check_estimate(message)
    elif kind == "estimate_batch":
        for e in message.estimates:
            validate.check_estimate(e)
    elif kind == "ground_truth":
        validate.check_node_id(message.node_id, "ground_truth.node_id")
        validate.check_time(message.time_s, "ground_truth.time_s")
        validate.check_vec3(message.position_m, "ground_truth.position_m")
        validate.check_quaternion(message.orientation, "ground_truth.orientation")
    elif kind in ("announcement", "notice"):
        if message.node_id:
            validate.check_node_id(message.node_id, f"{kind}.node_id")
        if kind == "announcement":
            _known(types_pb2.NodeKind, message.kind, "announcement.kind")
    elif kind == "check_in_round":
        _known(types_pb2.RoundState, message.state, "check_in_round.state")
        validate.check_time(message.opened_time_s, "check_in_round.opened_time_s")
        validate.check_time(message.closes_time_s, "check_in_round.closes_time_s")
        for status in message.node_statuses:
            _known(types_pb2.CheckInStatus, status.status, "check_in_round.node_statuses.status")


def _stamp(kind: str, message) -> tuple[str, float] | None:
    """(source, time) of a message whose time stamp moves "now": the node whose clock stamped it and
    its newest sample time; None for the kinds that carry no team-clock time (the round's times and a
    notice's are the servers' wall clocks; an announcement's is not used)."""
    if kind == "vio" or kind == "ground_truth":
        return message.node_id, message.time_s
    if kind == "range":
        return message.initiator_id, message.time_s
    if kind == "estimate":
        return message.display_id, message.time_s
    if kind == "estimate_batch" and message.estimates:
        # one message is one sample of its source: its estimates alone cannot confirm a jump
        return message.display_id or message.estimates[0].display_id, max(e.time_s for e in message.estimates)
    return None


def _named_nodes(kind: str, message) -> tuple[str, ...]:
    """The nodes a message adds to the node table (an estimate batch's: per estimate, when folded)."""
    if kind in ("vio", "ground_truth", "announcement"):
        names = (message.node_id,)
    elif kind == "range":
        names = (message.initiator_id, message.responder_id)
    elif kind == "estimate":
        names = (message.display_id, message.target_id)
    elif kind == "notice" and message.kind in (types_pb2.NOTICE_KIND_PEER_JOINED, types_pb2.NOTICE_KIND_PEER_LEFT):
        names = (message.node_id,)
    else:
        names = ()
    return tuple(dict.fromkeys(n for n in names if n))  # an announcement's or notice's may be empty


def _known(enum, value: int, field: str) -> None:
    """An enum value this contract names (the views print its name; a newer one's is unknown here)."""
    if value not in enum.values():
        raise LocarInputError(field, f"unknown value {value}")


class DashboardState:
    """Thread-safe accumulator; :meth:`snapshot` returns plain JSON-able dicts."""

    def __init__(self, team: str, *, floor_height_m: float = 4.0, vio_history: int = 20_000,
                 max_clock_jump_s: float = MAX_CLOCK_JUMP_S, max_nodes: int = MAX_NODES,
                 node_silent_s: float = NODE_SILENT_S, host_clock: Callable[[], float] = time.monotonic) -> None:
        """``host_clock``: the dashboard host's clock (s) that a node's silence is measured on; not the
        team's clock, which any publisher can walk forward to make every real node look silent."""
        if max_nodes < 1:
            raise ValueError(f"max_nodes must be >= 1, got {max_nodes!r}")
        if not (math.isfinite(node_silent_s) and node_silent_s > 0):
            raise ValueError(f"node_silent_s must be finite and > 0, got {node_silent_s!r}")
        self.team = team
        self.floor_height_m = floor_height_m
        self.max_nodes = int(max_nodes)
        self.node_silent_s = float(node_silent_s)
        self._vio_history = vio_history
        self._host_clock = host_clock
        self._lock = threading.Lock()
        self._nodes: dict[str, _Node] = {}  # at most max_nodes: only _admit adds one
        self._estimates: dict[str, dict[str, dict]] = {}  # display -> target -> estimate, both in _nodes
        self._groundtruth: dict[str, dict] = {}  # node (in _nodes) -> latest pose (building frame)
        self._round: dict | None = None  # the current check-in round
        self._clock = TeamClock(max_jump_s=max_clock_jump_s)  # "now": the team's newest sample time
        self.version = 0  # bumps on every change: lets the web layer skip unchanged pushes
        # the counters below change under self._lock only: ingest runs on the MQTT thread, snapshot on the web's
        self.ignored = 0
        self.invalid = 0  # messages with a value the views cannot hold (NaN, out of bounds): dropped
        self.clock_jumps_dropped = 0  # messages stamped far ahead of "now", their jump unconfirmed: dropped
        self.node_limit_dropped = 0  # messages (a batch: estimates) naming a new node, the table full: dropped

    # -- ingestion ------------------------------------------------------------------------------------
    def ingest(self, envelope, *, source: str | None = None) -> None:
        """Fold one envelope in. ``source``: the node that published it (the MQTT topic's node), whose
        clock a jump is confirmed on; by default the node the payload names (a range's initiator)."""
        kind = envelope.WhichOneof("payload")
        handler = getattr(self, f"_on_{kind}", None)
        if handler is None:
            with self._lock:
                self.ignored += 1
                self.version += 1
            return
        try:
            _check(kind, getattr(envelope, kind))
        except LocarInputError:
            # one NaN would otherwise break every later view (the floor of a NaN height raises, an
            # infinity is no JSON a browser reads): dropped and counted, as every consumer of the topics
            with self._lock:
                self.invalid += 1
                self.version += 1
            return
        message = getattr(envelope, kind)
        stamp = _stamp(kind, message)
        named = _named_nodes(kind, message)
        with self._lock:
            # room first: a message that is not shown must not move "now" either (a batch's estimates
            # are given room one by one, after its one stamp moved "now")
            to_forget = self._room_for(named)
            if to_forget is None:
                self.node_limit_dropped += 1
                self.version += 1
                return
            if stamp is not None and not self._clock.offer(source or stamp[0], stamp[1]):
                # far ahead of "now" and not (yet) confirmed: if kept, it would set "now" for good
                # (every rate 0, every age huge) and freeze the node's drawn VIO position behind it
                self.clock_jumps_dropped += 1
                self.version += 1
                return
            self._admit(named, to_forget)
            handler(message)
            self.version += 1

    # -- the node table's bound -----------------------------------------------------------------------
    def _room_for(self, names: tuple[str, ...]) -> list[str] | None:
        """The silent nodes to forget so that ``names`` all fit in the table (longest unheard first;
        often none), or None when they do not fit: a node heard within node_silent_s keeps its place."""
        new = sum(1 for n in names if n not in self._nodes)
        short = len(self._nodes) + new - self.max_nodes
        if short <= 0:
            return []
        silent_since = self._host_clock() - self.node_silent_s
        silent = [n for n, node in self._nodes.items() if node.heard_s < silent_since and n not in names]
        if len(silent) < short:
            return None
        return sorted(silent, key=lambda n: self._nodes[n].heard_s)[:short]

    def _admit(self, names: tuple[str, ...], to_forget: list[str]) -> None:
        """Forget ``to_forget`` (from :meth:`_room_for`), add the new ``names``, and mark all heard now."""
        for node_id in to_forget:
            del self._nodes[node_id]
            self._groundtruth.pop(node_id, None)
            self._estimates.pop(node_id, None)
            for targets in self._estimates.values():
                targets.pop(node_id, None)
        heard_s = self._host_clock()
        for node_id in names:
            self._nodes.setdefault(node_id, _Node()).heard_s = heard_s

    def _on_vio(self, m) -> None:
        node = self._nodes[m.node_id]
        node.vio_times.append(m.time_s)
        if not node.vio_t or m.time_s > node.vio_t[-1]:
            o = m.orientation
            node.vio_t.append(m.time_s)
            node.vio_p.extend((m.position_m.x, m.position_m.y, m.position_m.z))
            node.vio_yaw.append(_yaw_of((o.x, o.y, o.z, o.w)))
            if len(node.vio_t) > self._vio_history:
                cut = len(node.vio_t) // 2
                del node.vio_t[:cut], node.vio_p[:3 * cut], node.vio_yaw[:cut]

    def _on_range(self, m) -> None:
        for n in (m.initiator_id, m.responder_id):
            self._nodes[n].range_times.append(m.time_s)

    def _on_estimate(self, m) -> None:
        cov = list(m.position_covariance_m2)
        sigma = math.sqrt(max(0.0, (cov[0] + cov[4] + cov[8]) / 3.0)) if len(cov) == 9 else None
        self._estimates.setdefault(m.display_id, {})[m.target_id] = {
            "x": m.position_m.x, "y": m.position_m.y, "z": m.position_m.z,
            "sigma_m": sigma, "converged": m.converged, "time_s": m.time_s,
        }

    def _on_estimate_batch(self, batch) -> None:
        for e in batch.estimates:
            names = _named_nodes("estimate", e)
            to_forget = self._room_for(names)
            if to_forget is None:
                self.node_limit_dropped += 1
                continue
            self._admit(names, to_forget)
            self._on_estimate(e)

    def _on_announcement(self, m) -> None:
        node = self._nodes.get(m.node_id)  # none for an announcement naming no node
        if node is not None:
            node.kind = types_pb2.NodeKind.Name(m.kind).removeprefix("NODE_KIND_").lower()

    def _on_notice(self, m) -> None:
        # the transport's retained status: PEER_JOINED = online, PEER_LEFT = offline (last will)
        if m.node_id and m.kind in (types_pb2.NOTICE_KIND_PEER_JOINED, types_pb2.NOTICE_KIND_PEER_LEFT):
            self._nodes[m.node_id].online = m.kind == types_pb2.NOTICE_KIND_PEER_JOINED

    def _on_ground_truth(self, m) -> None:
        o = m.orientation
        self._groundtruth[m.node_id] = {
            "time_s": m.time_s,
            "p": (m.position_m.x, m.position_m.y, m.position_m.z),
            "yaw": _yaw_of((o.x, o.y, o.z, o.w)),
        }

    def _on_check_in_round(self, m) -> None:
        """The round of the message received last is the current one. The ground-truth server holds one
        open round per team at a time and publishes every change of it (opened, a check-in, closed), so
        the last message received is of the round going on, or of the last one, closed. Its times are
        no guide: the largest ``opened_time_s`` let one message stamped far ahead stay "current" for
        good; now it is current until the next round message. Older rounds are not shown: not kept."""
        self._round = {
            "round_id": m.round_id,
            "state": types_pb2.RoundState.Name(m.state).removeprefix("ROUND_STATE_").lower(),
            "instruction": m.instruction,
            "opened_time_s": m.opened_time_s,
            "closes_time_s": m.closes_time_s,
            "nodes": [
                {"node_id": s.node_id, "status": types_pb2.CheckInStatus.Name(s.status).removeprefix("CHECK_IN_STATUS_").lower(), "detail": s.detail}
                for s in m.node_statuses
            ],
        }

    # -- views ----------------------------------------------------------------------------------------
    def _vio_at(self, node: _Node, t: float):
        if not node.vio_t:
            return None
        i = bisect.bisect_left(node.vio_t, t)
        i = min(max(i, 0), len(node.vio_t) - 1)
        if i > 0 and abs(node.vio_t[i - 1] - t) < abs(node.vio_t[i] - t):
            i -= 1
        if abs(node.vio_t[i] - t) > 0.5:
            return None
        return np.array(node.vio_p[3 * i:3 * i + 3]), node.vio_yaw[i]

    def _building_to_display(self, display: str):
        """(yaw, translation) mapping building-frame points into the display's VIO frame, or None."""
        gt = self._groundtruth.get(display)
        if gt is None:
            return None
        node = self._nodes.get(display)
        vio = None if node is None else self._vio_at(node, gt["time_s"])
        if vio is None:
            return None
        p_vio, yaw_vio = vio
        yaw = yaw_vio - gt["yaw"]
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        return rot, p_vio - rot @ np.array(gt["p"])

    def _floor(self, y: float) -> int:
        return int(math.floor((y + 0.5 * self.floor_height_m) / self.floor_height_m))

    def snapshot(self, display: str | None = None, *, now_s: float | None = None) -> dict:
        with self._lock:
            clock_now = 0.0 if self._clock.now is None else self._clock.now
            now = clock_now if now_s is None else now_s
            displays = sorted(self._estimates)
            if display is None and displays:
                display = displays[0]
            nodes = []
            for node_id in sorted(self._nodes):
                n = self._nodes[node_id]
                vio_hz = sum(1 for t in n.vio_times if now - t <= RATE_WINDOW_S) / RATE_WINDOW_S
                range_hz = sum(1 for t in n.range_times if now - t <= RATE_WINDOW_S) / RATE_WINDOW_S
                last_vio = n.vio_times[-1] if n.vio_times else None
                nodes.append({
                    "id": node_id, "kind": n.kind, "online": n.online,
                    "vio_hz": round(vio_hz, 1), "range_hz": round(range_hz, 1),
                    "last_vio_age_s": None if last_vio is None else round(max(0.0, now - last_vio), 2),
                })
            positions = []
            if display is not None:
                own = self._nodes.get(display)  # a view: asking for an unknown display adds no node
                if own is not None and own.vio_p:
                    x, y, z = own.vio_p[-3:]
                    positions.append({"id": display, "x": x, "y": y, "z": z, "floor": self._floor(y), "sigma_m": 0.0, "converged": True, "is_display": True})
                for target, e in sorted(self._estimates.get(display, {}).items()):
                    positions.append({"id": target, **{k: e[k] for k in ("x", "y", "z", "sigma_m", "converged")},
                                      "floor": self._floor(e["y"]), "is_display": False, "age_s": round(max(0.0, now - e["time_s"]), 2)})
            groundtruth = []
            transform = None if display is None else self._building_to_display(display)
            if transform is not None:
                rot, trans = transform
                for node_id, gt in sorted(self._groundtruth.items()):
                    p = rot @ np.array(gt["p"]) + trans
                    groundtruth.append({"id": node_id, "x": float(p[0]), "y": float(p[1]), "z": float(p[2]), "floor": self._floor(float(p[1])), "time_s": gt["time_s"]})
            return {
                "team": self.team, "display": display, "displays": displays, "time_s": now,
                "floor_height_m": self.floor_height_m, "nodes": nodes, "positions": positions,
                "groundtruth": groundtruth, "groundtruth_aligned": transform is not None,
                "round": self._round, "version": self.version,
                # messages not shown, by reason (the same counts as the attributes)
                "dropped": {"ignored": self.ignored, "invalid": self.invalid, "clock_jumps": self.clock_jumps_dropped,
                            "node_limit": self.node_limit_dropped},
            }
