"""The ground-truth (logging) server: AprilTag check-ins, synchronized rounds, session telemetry.

Paper section 5.3: users are periodically guided to surveyed AprilTags; each phone's tag detection is
turned into a world-frame camera pose and sent to a central logging service. This module is that
service:

- ``GroundTruthCore`` (asyncio): solves check-ins (corners + intrinsics, an image, or an app-solved
  tag pose) against the surveyed tag map, runs rounds, keeps node tracks, logs telemetry, and writes
  everything to SQLite (:mod:`locar_server.gt_store`) *before* it answers.
- ``GroundTruthServicer``: the gRPC face (``locar.v1.GroundTruthService``), bearer-token auth per
  team, errors as status codes.
- an MQTT bridge (:class:`locar.transport.mqtt.MqttTransport`): check-ins arrive on
  ``locar/v1/{team}/{node}/checkin`` (QoS 1); telemetry on ``.../vio``, ``.../range``,
  ``.../estimate`` is logged; round states are published retained on
  ``locar/v1/{team}/{server_id}/round`` and check-in outcomes on ``locar/v1/{team}/{node}/groundtruth``.

``create_server(address, config)`` builds and starts it (port 0 picks a free port);
``GroundTruthServerThread`` runs one in a background thread (tests, embedding).
"""

from __future__ import annotations

import asyncio
import copy
import logging
import math
import threading
import time
import tomllib
from collections import defaultdict
from collections.abc import AsyncIterator, Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import grpc
import numpy as np

from locar.errors import ConfigError, LocarError, LocarInputError
from locar.groundtruth.geometry import quat_to_matrix
from locar.groundtruth.solve import (
    REASON_NOT_DETECTED,
    REASON_UNKNOWN_TAG,
    CheckInSolution,
    Intrinsics,
    PosePrior,
    Thresholds,
    solve_check_in,
    solve_from_camera_pose,
)
from locar.groundtruth.tagmap import TagMap, load_tag_map
from locar.transport import validate
from locar.v1 import envelope_pb2, groundtruth_service_pb2 as gt_pb2, groundtruth_service_pb2_grpc as gt_grpc, types_pb2
from locar_server.auth import TokenTable, bearer_token
from locar_server.binding import NO_PORT_SHARING
from locar_server.groundtruth_rounds import STATE_CANCELLED, NodeRoundStatus, NodeTrack, Round, new_round_id
from locar_server.gt_store import GroundTruthStore, StoreError, node_position_json

log = logging.getLogger(__name__)

SERVICE_NAME = "locar.v1.GroundTruthService"
MAX_ROUND_DURATION_S = 24 * 3600.0
AUTO_ROUND_GRACE_S = 1.0  # a team's first scheduled round waits this long after its first phone is heard
_KIND_NAMES = {types_pb2.NODE_KIND_MOBILE: "mobile", types_pb2.NODE_KIND_STATIC: "static", types_pb2.NODE_KIND_BEACON: "beacon"}


class UnknownTagError(LocarInputError):
    """A check-in names a tag id that the surveyed map does not have (gRPC NOT_FOUND)."""


class RoundNotFoundError(LocarError):
    def __init__(self, round_id: str) -> None:
        super().__init__(f"round {round_id!r} does not exist in this team")
        self.round_id = round_id


class PreconditionError(LocarError):
    """The request is valid but the server's state does not allow it (gRPC FAILED_PRECONDITION)."""


@dataclass(frozen=True)
class GroundTruthConfig:
    """Tunables of the ground-truth server. Times in seconds.

    tag_map: path of the surveyed tag map (TOML/JSON). db: SQLite path. synchronous: "FULL" (fsync at
    every commit, the default) or "NORMAL" (see gt_store). tokens: team -> bearer tokens;
    allow_anonymous accepts calls without a token (development only). round_interval_s: open a round
    for every team with active nodes this often (0 = only by RPC); round_duration_s: its deadline.
    active_window_s: a node seen within this window counts as active. telemetry_flush_s: telemetry
    batches are committed this often. broker_*: MQTT bridge (optional); server_id: this server's node
    id in round topics. tls_cert/tls_key (PEM paths): serve TLS (with tls_client_ca: require client
    certificates). max_message_bytes: largest request (image check-ins). max_nodes_per_team: nodes a
    team's telemetry and check-ins may make known; data of further new ids is dropped and counted
    (``telemetry_dropped_nodes``), since every known active node joins the team's rounds.
    """

    tag_map: str = ""
    db: str = "groundtruth.sqlite"
    address: str = "127.0.0.1:50061"
    synchronous: str = "FULL"
    tokens: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    allow_anonymous: bool = False
    round_interval_s: float = 0.0
    round_duration_s: float = 60.0
    active_window_s: float = 30.0
    telemetry_flush_s: float = 0.2
    max_telemetry_buffer: int = 100_000
    max_nodes_per_team: int = 1024
    broker_url: str = ""
    broker_username: str = ""
    broker_password: str = ""
    broker_ca_file: str = ""
    server_id: str = "groundtruth"
    tls_cert: str = ""
    tls_key: str = ""
    tls_client_ca: str = ""
    max_message_bytes: int = 16 * 1024 * 1024
    thresholds: Thresholds = field(default_factory=Thresholds)

    def __post_init__(self) -> None:
        for name in ("round_interval_s", "round_duration_s", "active_window_s", "telemetry_flush_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(name, f"must be a finite number >= 0, got {value!r}")
        if self.round_duration_s <= 0:
            raise ConfigError("round_duration_s", "must be > 0")
        for name in ("max_telemetry_buffer", "max_nodes_per_team"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(name, f"must be a whole number >= 1, got {value!r}")
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ConfigError("tls_cert", "TLS needs both tls_cert and tls_key")
        if self.synchronous.upper() not in ("FULL", "NORMAL", "EXTRA"):
            raise ConfigError("synchronous", "must be FULL, NORMAL or EXTRA")
        for team, tokens in self.tokens.items():
            if not team or not tokens or not all(isinstance(t, str) and t for t in tokens):
                raise ConfigError(f"teams.{team}", "each team needs at least one non-empty token")


_CONFIG_KEYS = {f.name for f in fields(GroundTruthConfig)} - {"tokens", "thresholds"}
_THRESHOLD_KEYS = {f.name for f in fields(Thresholds)}


def load_config(path: str | Path | None = None, **overrides: Any) -> GroundTruthConfig:
    """Config from a TOML file (``[groundtruth]`` keys, ``[teams]`` tokens, ``[thresholds]``) plus overrides.

    Unknown keys raise ConfigError naming them. ``overrides`` with value None are ignored.
    """
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise ConfigError("config", f"cannot read {p}: {err}", source=p) from err
    unknown = set(data) - {"groundtruth", "teams", "thresholds"}
    if unknown:
        raise ConfigError(sorted(unknown)[0], "unknown section (allowed: groundtruth, teams, thresholds)", source=path)
    section = dict(data.get("groundtruth", {}))
    for key in section:
        if key not in _CONFIG_KEYS:
            raise ConfigError(f"groundtruth.{key}", f"unknown key (allowed: {sorted(_CONFIG_KEYS)})", source=path)
    thresholds = dict(data.get("thresholds", {}))
    for key in thresholds:
        if key not in _THRESHOLD_KEYS:
            raise ConfigError(f"thresholds.{key}", f"unknown key (allowed: {sorted(_THRESHOLD_KEYS)})", source=path)
    tokens: dict[str, tuple[str, ...]] = {}
    for team, value in data.get("teams", {}).items():
        tokens[str(team)] = (value,) if isinstance(value, str) else tuple(value)
    section.update({k: v for k, v in overrides.items() if v is not None and k != "tokens"})
    if overrides.get("tokens"):
        tokens.update(overrides["tokens"])
    return GroundTruthConfig(tokens=tokens, thresholds=Thresholds(**thresholds), **section)


def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], float)


def _quat(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], float)


def _check_pose(pose, field: str) -> None:
    validate.check_vec3(pose.position_m, f"{field}.position_m")
    validate.check_quaternion(pose.orientation, f"{field}.orientation")


class GroundTruthCore:
    """State and logic of the server; every coroutine runs on one asyncio loop."""

    def __init__(self, config: GroundTruthConfig, *, tag_map: TagMap | None = None, clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self.clock = clock
        self.tag_map = tag_map if tag_map is not None else load_tag_map(config.tag_map)
        self.store = GroundTruthStore(config.db, synchronous=config.synchronous)
        # One thread owns the SQLite connection: writes are serialized without locks on the loop.
        self._db = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gt-db")
        self._solver = ThreadPoolExecutor(max_workers=2, thread_name_prefix="gt-solve")
        self.rounds: dict[str, Round] = {}
        self.tracks: dict[tuple[str, str], NodeTrack] = defaultdict(NodeTrack)
        self._team_locks: dict[str, asyncio.Lock] = defaultdict(asyncio.Lock)
        self._watchers: dict[str, set[asyncio.Queue]] = defaultdict(set)
        self._round_listeners: list[Callable[[Round], None]] = []
        self._telemetry: dict[str, list] = {"vio": [], "ranges": [], "estimates": [], "nodes": []}
        self.stats = defaultdict(int)
        self._tasks: list[asyncio.Task] = []
        self._last_auto_round: dict[str, float] = {}
        self._team_first_active: dict[str, float] = {}
        for round_id, _team, blob in self.store.load_rounds():
            msg = types_pb2.CheckInRound()
            msg.ParseFromString(blob)
            self.rounds[round_id] = Round.from_proto(msg)
        self._restore_tracks()

    def _track(self, team: str, node: str) -> NodeTrack | None:
        """``node``'s track, made if new; None (dropped, counted) when the team has ``max_nodes_per_team``
        nodes already: ids in telemetry are cheap to invent, and every known node joins the rounds."""
        track = self.tracks.get((team, node))
        if track is None:
            known = sum(1 for (t, _node) in self.tracks if t == team)
            if known >= self.config.max_nodes_per_team:
                self.stats["telemetry_dropped_nodes"] += 1
                return None
            track = self.tracks[(team, node)]
        return track

    def _restore_tracks(self) -> None:
        """After a restart: last accepted check-in position per node (VIO history is gone)."""
        for row in self.store.check_ins():
            if row.accepted and row.position is not None:
                track = self.tracks[(row.team, row.node)]
                track.last_check_in_position = np.asarray(row.position, float)

    # -- lifecycle ----------------------------------------------------------------------------------

    async def start(self) -> None:
        self._tasks.append(asyncio.create_task(self._flush_loop(), name="gt-telemetry-flush"))
        self._tasks.append(asyncio.create_task(self._round_loop(), name="gt-rounds"))

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            try:
                await task
            except asyncio.CancelledError:
                pass
        self._tasks.clear()
        await self.flush_telemetry()
        for queues in self._watchers.values():
            for q in queues:
                _offer(q, None)
        await asyncio.get_running_loop().run_in_executor(self._db, self.store.close)
        self._db.shutdown(wait=True)
        self._solver.shutdown(wait=True)

    async def _db_call(self, fn, *args, **kwargs):
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._db, lambda: fn(*args, **kwargs))

    # -- check-ins ----------------------------------------------------------------------------------

    async def check_in(self, team: str, msg: types_pb2.CheckIn) -> gt_pb2.CheckInResponse:
        """Validate, solve, store (committed), count in a round; returns the response."""
        validate.check_node_id(msg.node_id, "check_in.node_id")
        validate.check_time(msg.time_s, "check_in.time_s")
        if msg.tag_family and msg.tag_family != self.tag_map.family:
            raise LocarInputError("check_in.tag_family", f"{msg.tag_family!r} is not the map's family {self.tag_map.family!r}")
        if msg.HasField("vio_from_camera"):
            _check_pose(msg.vio_from_camera, "check_in.vio_from_camera")
        if msg.round_id:
            self.get_round(team, msg.round_id)  # NOT_FOUND before any work
        track = self.tracks.get((team, msg.node_id)) or NodeTrack()
        if msg.HasField("vio_from_camera"):
            vio_pose = (_vec(msg.vio_from_camera.position_m), quat_to_matrix(_quat(msg.vio_from_camera.orientation)))
        else:
            vio_pose = track.vio_at(msg.time_s)
        predicted = track.predicted_world_pose(msg.time_s)
        prior = PosePrior(
            vio_rotation=None if vio_pose is None else vio_pose[1],
            predicted_position=None if predicted is None else predicted[0],
            predicted_rotation=None if predicted is None else predicted[1],
        )
        solution = await self._solve(msg, prior)
        # Only a well-formed check-in makes a node known (and active): garbage must not join rounds.
        track = self._track(team, msg.node_id)
        if track is not None:
            track.last_seen_s = max(track.last_seen_s, self.clock())
        self.stats["check_ins"] += 1
        self.stats["accepted" if solution.accepted else "rejected"] += 1
        return await self._record(team, msg, solution, vio_pose)

    async def _solve(self, msg: types_pb2.CheckIn, prior: PosePrior) -> CheckInSolution:
        has_corners = len(msg.corners_px) > 0
        if has_corners or msg.image:
            if not msg.HasField("intrinsics"):
                raise LocarInputError("check_in.intrinsics", "required with corners_px or image")
            k = msg.intrinsics
            intrinsics = Intrinsics(k.fx_px, k.fy_px, k.cx_px, k.cy_px, k.width_px, k.height_px, tuple(k.distortion))
            try:
                intrinsics.validate()
            except LocarInputError as err:
                raise LocarInputError(f"check_in.{err.field}", err.reason) from err
        loop = asyncio.get_running_loop()
        if has_corners:
            tag = self._tag(msg.tag_id)
            corners = [(c.x, c.y) for c in msg.corners_px]
            try:
                return await loop.run_in_executor(
                    self._solver, lambda: solve_check_in(corners, intrinsics, tag, prior=prior, thresholds=self.config.thresholds)
                )
            except LocarInputError as err:
                raise LocarInputError(f"check_in.{err.field}", err.reason) from err
        if msg.image:
            return await loop.run_in_executor(self._solver, lambda: self._solve_image(bytes(msg.image), intrinsics, prior))
        if msg.HasField("camera_from_tag"):
            _check_pose(msg.camera_from_tag, "check_in.camera_from_tag")
            tag = self._tag(msg.tag_id)
            rotation = quat_to_matrix(_quat(msg.camera_from_tag.orientation))
            return solve_from_camera_pose(rotation, _vec(msg.camera_from_tag.position_m), tag, thresholds=self.config.thresholds)
        raise LocarInputError("check_in.corners_px", "a check-in needs corners_px (+ intrinsics), an image, or camera_from_tag")

    def _tag(self, tag_id: int):
        tag = self.tag_map.get(int(tag_id))
        if tag is None:
            raise UnknownTagError("check_in.tag_id", f"tag {tag_id} is not in the surveyed tag map {self.tag_map.name!r}")
        return tag

    def _solve_image(self, data: bytes, intrinsics: Intrinsics, prior: PosePrior) -> CheckInSolution:
        from locar.groundtruth.detect import decode_image, detect_tags

        try:
            image = decode_image(data)
        except LocarInputError as err:
            raise LocarInputError("check_in.image", err.reason) from err
        if intrinsics.width and intrinsics.height and image.shape != (intrinsics.height, intrinsics.width):
            raise LocarInputError(
                "check_in.image",
                f"image is {image.shape[1]}x{image.shape[0]} but intrinsics say {intrinsics.width}x{intrinsics.height}",
            )
        detections = detect_tags(image)
        if not detections:
            return CheckInSolution(False, REASON_NOT_DETECTED, "no tag36h11 tag found in the image", -1)
        surveyed = [d for d in detections if d.tag_id in self.tag_map]
        if not surveyed:
            ids = ", ".join(str(d.tag_id) for d in detections)
            return CheckInSolution(False, REASON_UNKNOWN_TAG, f"tags {ids} seen, none of them is surveyed", detections[0].tag_id)

        def side(d) -> float:
            return float(np.linalg.norm(np.roll(d.corners_px, -1, axis=0) - d.corners_px, axis=1).min())

        best = max(surveyed, key=side)
        return solve_check_in(best.corners_px, intrinsics, self.tag_map.tags[best.tag_id], prior=prior,
                              thresholds=self.config.thresholds)

    async def _record(self, team: str, msg: types_pb2.CheckIn, solution: CheckInSolution, vio_pose) -> gt_pb2.CheckInResponse:
        async with self._team_locks[team]:
            target = self._round_for(team, msg.node_id, msg.round_id)
            updated = None
            if target is not None:
                updated = copy.deepcopy(target)
                if not updated.record(msg.node_id, solution.accepted, msg.time_s, f"{solution.reason}: {solution.detail}",
                                      now_s=self.clock()):
                    updated = None
            counted_round = target.round_id if target is not None and target.is_open and msg.node_id in target.nodes else ""
            stored_request = types_pb2.CheckIn()
            stored_request.CopyFrom(msg)
            stored_request.ClearField("image")  # the pose and its numbers are kept; megabytes of pixels are not
            round_blob = None
            if updated is not None:
                round_blob = (updated.round_id, updated.team, updated.to_proto().state, updated.opened_s, updated.closes_s,
                              updated.to_proto().SerializeToString())
            try:
                _row_id, inserted = await self._db_call(
                    self.store.insert_check_in,
                    team=team, node=msg.node_id, time_s=msg.time_s, round_id=counted_round,
                    tag_id=solution.tag_id if solution.tag_id >= 0 else None, accepted=solution.accepted,
                    reason=solution.reason, detail=solution.detail, position=solution.position,
                    orientation=solution.orientation, reprojection_error_px=solution.reprojection_error_px,
                    ambiguity_ratio=solution.ambiguity_ratio, ambiguous=solution.ambiguous,
                    resolved_by=solution.resolved_by, tag_side_px=solution.tag_side_px, distance_m=solution.distance_m,
                    request=stored_request.SerializeToString(), round_message=round_blob,
                )
            except StoreError:
                self.stats["store_errors"] += 1
                raise
            # Committed: now the in-memory state may follow (a duplicate changed nothing).
            if not inserted:
                self.stats["duplicates"] += 1
            if updated is not None and inserted:
                self.rounds[updated.round_id] = updated
                self._notify(updated)
        track = self.tracks.get((team, msg.node_id)) if solution.accepted else None
        if track is not None:  # (None: a node beyond max_nodes_per_team; its check-in is stored all the same)
            track.last_check_in_position = solution.position
            if vio_pose is not None:
                track.align(solution.position, solution.rotation, vio_pose[0], vio_pose[1])
        response = gt_pb2.CheckInResponse(
            status=types_pb2.CHECK_IN_STATUS_ACCEPTED if solution.accepted else types_pb2.CHECK_IN_STATUS_REJECTED,
            detail=solution.detail,
            round_id=counted_round,
            reason=solution.reason,
            reprojection_error_px=solution.reprojection_error_px if math.isfinite(solution.reprojection_error_px) else 0.0,
            ambiguous=solution.ambiguous,
        )
        if solution.accepted:
            q = solution.orientation
            response.ground_truth.CopyFrom(
                types_pb2.GroundTruthPose(
                    node_id=msg.node_id, time_s=msg.time_s,
                    position_m=types_pb2.Vec3(x=solution.position[0], y=solution.position[1], z=solution.position[2]),
                    orientation=types_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                )
            )
        return response

    def _round_for(self, team: str, node: str, round_id: str) -> Round | None:
        if round_id:
            found = self.rounds.get(round_id)
            if found is None or found.team != team:
                raise RoundNotFoundError(round_id)
            return found
        open_rounds = [r for r in self.rounds.values() if r.team == team and r.is_open and node in r.nodes]
        return max(open_rounds, key=lambda r: r.opened_s) if open_rounds else None

    # -- rounds -------------------------------------------------------------------------------------

    def active_nodes(self, team: str) -> list[str]:
        now = self.clock()
        return sorted(
            node
            for (t, node), track in self.tracks.items()
            if t == team and track.kind in ("", "mobile") and now - track.last_seen_s <= self.config.active_window_s
        )

    async def open_round(self, team: str, *, instruction: str = "", duration_s: float = 0.0, node_ids=()) -> Round:
        duration = float(duration_s) if duration_s else self.config.round_duration_s
        if not math.isfinite(duration) or duration <= 0 or duration > MAX_ROUND_DURATION_S:
            raise LocarInputError("duration_s", f"must be in (0, {MAX_ROUND_DURATION_S:.0f}] seconds, got {duration_s!r}")
        nodes = list(dict.fromkeys(node_ids))
        for i, node in enumerate(nodes):
            validate.check_node_id(node, f"node_ids[{i}]")
        if len(instruction) > 1000:
            raise LocarInputError("instruction", "at most 1000 characters")
        async with self._team_locks[team]:
            still_open = [r for r in self.rounds.values() if r.team == team and r.is_open]
            if still_open:
                raise PreconditionError(f"round {still_open[0].round_id} is still open; close it first")
            if not nodes:
                nodes = self.active_nodes(team)
            if not nodes:
                raise PreconditionError(
                    f"team {team!r} has no active node (none seen in the last {self.config.active_window_s:.0f} s); name node_ids"
                )
            now = self.clock()
            statuses = {}
            for node in nodes:
                predicted = self.tracks[(team, node)].predicted_world_pose() if (team, node) in self.tracks else None
                tag_id = self.tag_map.nearest(predicted[0]).id if predicted is not None else None
                statuses[node] = NodeRoundStatus(assigned_tag_id=tag_id)
            text = instruction or "Go to the nearest AprilTag and hold your device facing it until it checks in."
            new = Round(new_round_id(team, now), team, now, now + duration, text, statuses)
            await self._save_round(new)
            self.rounds[new.round_id] = new
        self.stats["rounds_opened"] += 1
        self._notify(new)
        return new

    async def close_round(self, team: str, round_id: str, *, cancel: bool = False, reason: str = "operator") -> Round:
        async with self._team_locks[team]:
            found = self.rounds.get(round_id)
            if found is None or found.team != team:
                raise RoundNotFoundError(round_id)
            if not found.is_open:
                if cancel and found.state != STATE_CANCELLED:
                    # Closing again is a no-op, but a cancel that changes nothing would leave the check-ins
                    # the operator meant to discard in the export without a word.
                    raise PreconditionError(f"round {round_id} is already closed ({found.close_reason}); a closed "
                                            "round's check-ins are kept and it cannot be cancelled any more")
                return found
            updated = copy.deepcopy(found)
            updated.close(self.clock(), reason, cancel=cancel)
            await self._save_round(updated)
            self.rounds[round_id] = updated
        self._notify(updated)
        return updated

    def get_round(self, team: str, round_id: str) -> Round:
        found = self.rounds.get(round_id)
        if found is None or found.team != team:
            raise RoundNotFoundError(round_id)
        return found

    async def _save_round(self, r: Round) -> None:
        msg = r.to_proto()
        await self._db_call(self.store.save_round, r.round_id, r.team, msg.state, r.opened_s, r.closes_s, msg.SerializeToString())

    async def expire_rounds(self) -> None:
        now = self.clock()
        for r in [r for r in self.rounds.values() if r.is_open and now >= r.closes_s]:
            await self.close_round(r.team, r.round_id, reason="timeout")

    async def _round_loop(self) -> None:
        while True:
            try:
                await self.expire_rounds()
                if self.config.round_interval_s > 0:
                    await self._auto_open()
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - the timer must survive a failed write and try again
                log.exception("round timer failed")
            await asyncio.sleep(0.1)

    async def _auto_open(self) -> None:
        now = self.clock()
        teams = {team for (team, _node) in self.tracks}
        for team in sorted(teams):
            if now - self._last_auto_round.get(team, -math.inf) < self.config.round_interval_s:
                continue
            if any(r.team == team and r.is_open for r in self.rounds.values()) or not self.active_nodes(team):
                continue
            # A team's first scheduled round waits a moment after its first phone appears, so the phones
            # that connect together are all in it (not just whichever was heard first).
            first = self._team_first_active.setdefault(team, now)
            if now - first < AUTO_ROUND_GRACE_S:
                continue
            self._last_auto_round[team] = now
            try:
                await self.open_round(team, instruction="Scheduled check-in: go to the nearest AprilTag.")
            except PreconditionError:
                pass

    def watch(self, team: str) -> asyncio.Queue:
        """A queue receiving every round change of ``team`` (starting with the open rounds); None = end."""
        q: asyncio.Queue = asyncio.Queue(maxsize=256)
        for r in sorted(self.rounds.values(), key=lambda r: r.opened_s):
            if r.team == team and r.is_open:
                _offer(q, r)
        self._watchers[team].add(q)
        return q

    def unwatch(self, team: str, q: asyncio.Queue) -> None:
        self._watchers[team].discard(q)

    def add_round_listener(self, fn: Callable[[Round], None]) -> None:
        self._round_listeners.append(fn)

    def _notify(self, r: Round) -> None:
        snapshot = copy.deepcopy(r)
        for q in list(self._watchers.get(r.team, ())):
            if not _offer(q, snapshot):
                self.stats["watch_dropped"] += 1
        for fn in self._round_listeners:
            try:
                fn(snapshot)
            except Exception:  # noqa: BLE001 - a listener (MQTT publish) must not break the round logic
                log.exception("round listener failed")

    # -- telemetry ----------------------------------------------------------------------------------

    def observe(self, team: str, envelope: envelope_pb2.Envelope) -> bool:
        """Log one telemetry envelope (vio, range, estimate(s), announcement); False if dropped."""
        buf = self._telemetry
        if sum(len(v) for v in buf.values()) >= self.config.max_telemetry_buffer:
            self.stats["telemetry_dropped_full"] += 1
            return False
        now = self.clock()
        case = envelope.WhichOneof("payload")
        try:
            if case == "vio":
                v = envelope.vio
                validate.check_vio(v)
                p, q = v.position_m, v.orientation
                track = self._track(team, v.node_id)
                if track is None:
                    return False
                buf["vio"].append((team, v.node_id, v.time_s, p.x, p.y, p.z, q.x, q.y, q.z, q.w, int(v.tracking_state)))
                track.last_seen_s = max(track.last_seen_s, now)
                if v.tracking_state != types_pb2.TRACKING_STATE_NOT_AVAILABLE:
                    track.add_vio(v.time_s, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
                buf["nodes"].append((team, v.node_id, "", None, 1, now))
            elif case == "range":
                r = envelope.range
                validate.check_range(r)
                buf["ranges"].append((
                    team, r.initiator_id, r.responder_id, r.time_s, r.distance_m,
                    r.rssi_dbm if r.HasField("rssi_dbm") else None, r.quality if r.HasField("quality") else None,
                    int(r.nlos_hint),
                ))
                for node in (r.initiator_id, r.responder_id):
                    buf["nodes"].append((team, node, "", None, 1, now))
            elif case in ("estimate", "estimate_batch"):
                estimates = [envelope.estimate] if case == "estimate" else list(envelope.estimate_batch.estimates)
                for e in estimates:
                    validate.check_node_id(e.display_id, "estimate.display_id")
                    validate.check_node_id(e.target_id, "estimate.target_id")
                    validate.check_time(e.time_s, "estimate.time_s")
                    validate.check_vec3(e.position_m, "estimate.position_m")
                    if not math.isfinite(e.yaw_offset_rad):
                        raise LocarInputError("estimate.yaw_offset_rad", "must be finite")
                for e in estimates:
                    p = e.position_m
                    buf["estimates"].append((team, e.display_id, e.target_id, e.time_s, p.x, p.y, p.z, e.yaw_offset_rad,
                                             int(e.converged), e.SerializeToString()))
            elif case == "announcement":
                a = envelope.announcement
                validate.check_node_id(a.node_id, "announcement.node_id")
                kind = _KIND_NAMES.get(a.kind, "")
                position = None
                if a.kind == types_pb2.NODE_KIND_BEACON and a.HasField("position_m"):
                    validate.check_vec3(a.position_m, "announcement.position_m")
                    position = node_position_json(_vec(a.position_m))
                scored = a.scored if a.HasField("scored") else True
                track = self._track(team, a.node_id)
                if track is None:
                    return False
                buf["nodes"].append((team, a.node_id, kind, position, int(scored), now))
                track.kind = kind or track.kind
                track.last_seen_s = max(track.last_seen_s, now)
            else:
                self.stats["telemetry_dropped_kind"] += 1
                return False
        except LocarInputError as err:
            self.stats["telemetry_dropped_invalid"] += 1
            log.debug("dropping invalid %s from team %s: %s", case, team, err)
            return False
        self.stats["telemetry_logged"] += 1
        return True

    async def flush_telemetry(self) -> None:
        batch = self._telemetry
        if not any(batch.values()):
            return
        self._telemetry = {"vio": [], "ranges": [], "estimates": [], "nodes": []}
        try:
            await self._db_call(self.store.log_telemetry, **batch)
        except StoreError:
            self.stats["telemetry_lost"] += sum(len(v) for v in batch.values())
            log.exception("telemetry batch lost")

    async def _flush_loop(self) -> None:
        while True:
            await asyncio.sleep(self.config.telemetry_flush_s)
            await self.flush_telemetry()


def _offer(q: asyncio.Queue, item) -> bool:
    """Put without blocking; when full drop the oldest (a slow watcher only loses history)."""
    try:
        q.put_nowait(item)
        return True
    except asyncio.QueueFull:
        try:
            q.get_nowait()
        except asyncio.QueueEmpty:
            pass
        q.put_nowait(item)
        return False


# -- gRPC -------------------------------------------------------------------------------------------


class GroundTruthServicer(gt_grpc.GroundTruthServiceServicer):
    """``locar.v1.GroundTruthService`` over a :class:`GroundTruthCore`: auth, conversion, status codes."""

    def __init__(self, core: GroundTruthCore) -> None:
        self.core = core
        self._tokens = TokenTable(core.config.tokens)

    async def _team(self, context: grpc.aio.ServicerContext, requested: str) -> str:
        token = bearer_token(context.invocation_metadata())
        if token is None:
            if self.core.config.allow_anonymous:
                if not requested:
                    await context.abort(grpc.StatusCode.INVALID_ARGUMENT, "team_id: required")
                return requested
            await context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing 'authorization: Bearer <team token>' metadata")
        team = self._tokens.team_for(token)
        if team is None:
            await context.abort(grpc.StatusCode.UNAUTHENTICATED, "unknown team token")
        if requested and requested != team:
            await context.abort(grpc.StatusCode.PERMISSION_DENIED, f"this token belongs to another team, not {requested!r}")
        return team

    async def _call(self, context, coro):
        try:
            return await coro
        except UnknownTagError as err:
            await context.abort(grpc.StatusCode.NOT_FOUND, str(err))
        except LocarInputError as err:
            await context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(err))
        except RoundNotFoundError as err:
            await context.abort(grpc.StatusCode.NOT_FOUND, str(err))
        except PreconditionError as err:
            await context.abort(grpc.StatusCode.FAILED_PRECONDITION, str(err))
        except StoreError as err:
            # Not committed, hence not acknowledged: the client should retry.
            await context.abort(grpc.StatusCode.UNAVAILABLE, f"check-in not stored: {err}")

    async def CheckIn(self, request, context):
        team = await self._team(context, request.team_id)
        if not request.HasField("check_in"):
            await context.abort(grpc.StatusCode.INVALID_ARGUMENT, "check_in: required")
        return await self._call(context, self.core.check_in(team, request.check_in))

    async def OpenRound(self, request, context):
        team = await self._team(context, request.team_id)
        r = await self._call(
            context,
            self.core.open_round(team, instruction=request.instruction, duration_s=request.duration_s, node_ids=list(request.node_ids)),
        )
        return gt_pb2.OpenRoundResponse(round=r.to_proto())

    async def CloseRound(self, request, context):
        team = await self._team(context, request.team_id)
        r = await self._call(context, self.core.close_round(team, request.round_id, cancel=request.cancel))
        return gt_pb2.CloseRoundResponse(round=r.to_proto())

    async def GetRound(self, request, context):
        team = await self._team(context, request.team_id)

        async def get():
            return self.core.get_round(team, request.round_id)

        r = await self._call(context, get())
        return gt_pb2.GetRoundResponse(round=r.to_proto())

    async def WatchRounds(self, request, context) -> AsyncIterator[gt_pb2.WatchRoundsResponse]:
        team = await self._team(context, request.team_id)
        q = self.core.watch(team)
        try:
            while True:
                item = await q.get()
                if item is None:
                    return
                yield gt_pb2.WatchRoundsResponse(round=item.to_proto())
        finally:
            self.core.unwatch(team, q)

    async def LogTelemetry(self, request_iterator, context):
        team = None
        logged = dropped = 0
        async for request in request_iterator:
            if team is None:
                team = await self._team(context, request.team_id)
            elif request.team_id and request.team_id != team:
                await context.abort(grpc.StatusCode.PERMISSION_DENIED, "one stream carries one team's telemetry")
            if self.core.observe(team, request.envelope):
                logged += 1
            else:
                dropped += 1
        return gt_pb2.LogTelemetryResponse(logged_count=logged, dropped_count=dropped)


class GroundTruthServer:
    """A running ground-truth server: gRPC (+ health, reflection) and the optional MQTT bridge."""

    def __init__(self, config: GroundTruthConfig, *, tag_map: TagMap | None = None, clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self.core = GroundTruthCore(config, tag_map=tag_map, clock=clock)
        self.port: int | None = None
        self._server: grpc.aio.Server | None = None
        self.bridge = None

    async def start(self, address: str | None = None) -> int:
        from grpc_health.v1 import health, health_pb2, health_pb2_grpc
        from grpc_reflection.v1alpha import reflection

        options = [
            ("grpc.max_receive_message_length", self.config.max_message_bytes),
            ("grpc.max_send_message_length", 4 * 1024 * 1024),
            ("grpc.keepalive_time_ms", 20_000),
            ("grpc.keepalive_timeout_ms", 10_000),
            ("grpc.http2.min_ping_interval_without_data_ms", 5_000),
            NO_PORT_SHARING,
        ]
        server = grpc.aio.server(options=options)
        gt_grpc.add_GroundTruthServiceServicer_to_server(GroundTruthServicer(self.core), server)
        self._health = health.aio.HealthServicer() if hasattr(health, "aio") else health.HealthServicer()
        health_pb2_grpc.add_HealthServicer_to_server(self._health, server)
        reflection.enable_server_reflection(
            (gt_pb2.DESCRIPTOR.services_by_name["GroundTruthService"].full_name, reflection.SERVICE_NAME), server
        )
        from locar_server.binding import add_port, check_listen_address, server_credentials

        c = self.config
        check_listen_address(address or c.address)
        if c.tls_cert and not c.tls_key:
            raise ConfigError("tls_key", "TLS needs both tls_cert and tls_key")
        credentials = server_credentials(c.tls_cert, c.tls_key, c.tls_client_ca) if c.tls_cert else None
        self.port = add_port(server, address or c.address, credentials)
        await self.core.start()
        await server.start()
        status = health_pb2.HealthCheckResponse.SERVING
        for name in ("", SERVICE_NAME):
            result = self._health.set(name, status)
            if asyncio.iscoroutine(result):
                await result
        self._server = server
        if self.config.broker_url:
            from locar_server.groundtruth_mqtt import GroundTruthMqttBridge

            bridge = GroundTruthMqttBridge(self.core, asyncio.get_running_loop())
            try:
                await asyncio.get_running_loop().run_in_executor(None, bridge.start)
            except BaseException:
                await self.stop(0.0)  # no half-started server: the caller sees the broker error only
                raise
            self.bridge = bridge
        log.info("ground-truth server on port %d (db %s, %d tags)", self.port, self.config.db, len(self.core.tag_map.tags))
        return self.port

    async def stop(self, grace_s: float = 2.0) -> None:
        if self.bridge is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.bridge.stop)
        if self._server is not None:
            await self._server.stop(grace_s)
        await self.core.stop()

    async def wait(self) -> None:
        if self._server is not None:
            await self._server.wait_for_termination()


async def create_server(address: str, config: GroundTruthConfig, **kwargs: Any) -> tuple[GroundTruthServer, int]:
    """Build and start a ground-truth server on ``address`` (``host:0`` picks a free port)."""
    server = GroundTruthServer(config, **kwargs)
    port = await server.start(address)
    return server, port


class GroundTruthServerThread:
    """Run a :class:`GroundTruthServer` on its own event loop in a background thread.

    ``start()`` returns the port once the server listens; ``stop()`` shuts it down. ``call(coro_fn)``
    runs a coroutine function on the server's loop (tests use it to inspect the core).
    """

    def __init__(self, config: GroundTruthConfig, *, address: str = "127.0.0.1:0", **kwargs: Any) -> None:
        self.config = config
        self.address = address
        self.kwargs = kwargs
        self.server: GroundTruthServer | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.port: int | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="groundtruth-server", daemon=True)
        self._stop: asyncio.Event | None = None

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self.loop = loop
        try:
            loop.run_until_complete(self._main())
        finally:
            loop.close()

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        try:
            self.server, self.port = await create_server(self.address, self.config, **self.kwargs)
        except BaseException as err:  # noqa: BLE001 - reported to the starting thread
            self._error = err
            self._ready.set()
            return
        self._ready.set()
        await self._stop.wait()
        await self.server.stop(0.5)

    def start(self, timeout_s: float = 20.0) -> int:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError("ground-truth server did not start")
        if self._error is not None:
            raise self._error
        return int(self.port)

    def call(self, coro_fn, timeout_s: float = 10.0):
        return asyncio.run_coroutine_threadsafe(coro_fn(), self.loop).result(timeout_s)

    def stop(self) -> None:
        if self.loop is not None and self._stop is not None and self._thread.is_alive():
            self.loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=15.0)

    def __enter__(self) -> "GroundTruthServerThread":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
