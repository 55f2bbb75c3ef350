"""RelativeLocalizer: the embeddable estimator API (what integrators and the server use).

One instance runs on (or for) one display. Feed it every node's VIO, the display's ranges and its
teammates' shared ranges; ask it where each peer is relative to the display::

    loc = RelativeLocalizer("alice", config=FilterConfig(), seed=0)
    loc.add_vio("alice", t, position, orientation)      # the display's own VIO (60 Hz)
    loc.add_vio("bob", t, position, orientation)        # shared by bob (10 Hz, ~100 ms late)
    loc.add_range("bob", t, 4.2)                        # a range between alice and bob
    loc.add_range_between("bob", "carol", t, 6.1, reported_by="bob")  # bob's range to carol, shared by bob
    est = loc.estimate("bob")                           # PeerEstimate | None
    loc.add_teammate_estimates("bob", bob_own_estimates)  # what bob's filter publishes (team fusion)
    publish(loc.own_estimates())                        # this filter's own estimates, for the teammates

Events may arrive out of order: they wait in a reorder buffer and are processed in timestamp order once
older than (newest time seen - reorder_window_s). An event older than what was already processed is
dropped and counted (``stats()["late_dropped"]``); so is one more than ``MAX_CLOCK_JUMP_S`` ahead of the
newest time until the events after it confirm the jump (``stats()["clock_jumps_dropped"]``). Bad input raises LocarInputError naming the field and
leaves the state untouched (every check happens before anything is stored).
"""

from __future__ import annotations

import hashlib
import heapq
import logging
import math
from typing import Any

import numpy as np

from locar.clock_jumps import CLOCK_JUMP_CONFIRMATIONS, MAX_CLOCK_JUMP_S, held_jump
from locar.core.config import FilterConfig
from locar.core.estimate import PeerEstimate, display_frame_kernel
from locar.core.frames import wrap_angle
from locar.core.motion import NodeTrack
from locar.core.rbpf import CollaborativeRBPF, TargetSet, mixture_of_moments
from locar.core.team_fusion import TeamViews, alignment_row_from_floats, finite_floats, fuse_estimate
from locar.errors import ConfigError, LocarInputError
from locar.limits import MAX_ABS_COVARIANCE_M2, MAX_ABS_POSITION_M, MAX_ABS_TIME_S

log = logging.getLogger(__name__)

METHODS: tuple[str, ...] = ("locar", "independent")
MAX_RANGE_M = 300.0
QUATERNION_NORM_TOLERANCE = 1e-3
MIN_UPDATES_FOR_CONVERGED = 10
PEER_BURST_S = 2.0  # the teammates' range budget absorbs bursts of this many seconds' worth
# Both boards of an exchange report it (docs/driver.md), so a range between the display and a teammate can
# arrive twice: from the display's board and, shared, from the teammate's. A range to the same peer from
# another reporter within this time (s) and distance (m) is taken for that copy. With boards that report
# only what they initiate, it can be a distinct exchange instead (each board polls every 100 ms); dropping
# it loses a range of the same geometry 50 ms away, which the pair tempering would mostly discount anyway.
DUPLICATE_WINDOW_S = 0.05
DUPLICATE_DISTANCE_M = 0.3
_RECENT_DIRECT = 8  # direct ranges remembered per peer for the duplicate check
# Team fusion keeps the newest published estimate per (teammate, target); these bound what a misbehaving
# or oversized team can make it hold.
MAX_TEAMMATES = 256
MAX_TEAMMATE_TARGETS = 256
# An event (or a teammate's estimate) more than MAX_CLOCK_JUMP_S ahead of the newest event time is taken
# only when CLOCK_JUMP_CONFIRMATIONS events in a row confirm the jump (locar.clock_jumps); until then it
# is dropped and counted (stats()["clock_jumps_dropped"]).

_VIO, _RANGE, _PEER_RANGE = 0, 1, 2  # processing order for equal timestamps: VIO first, then ranges


def _check_node(field: str, node: Any) -> str:
    if not isinstance(node, str) or not node:
        raise LocarInputError(field, f"node ids are non-empty strings, got {node!r}")
    return node


def _number(field: str, value: Any, what: str) -> float:
    """``float(value)``; bools, text and non-numbers raise LocarInputError(field, "<what>, got ...")."""
    if isinstance(value, (bool, str, bytes, bytearray)):  # float("5") would take text for a number
        raise LocarInputError(field, f"{what}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond the float range
        raise LocarInputError(field, f"{what}, got {value!r}") from None


def _check_time(t: Any, field: str = "t") -> float:
    value = _number(field, t, "time must be a number of seconds")
    if not -MAX_ABS_TIME_S <= value <= MAX_ABS_TIME_S:  # NaN fails it too
        raise LocarInputError(field, f"time must be finite and within +-{MAX_ABS_TIME_S:g} s, got {value}")
    return value


def _check_vector(field: str, value: Any, length: int, bound: float = MAX_ABS_POSITION_M) -> list[float]:
    """``value`` as a list of ``length`` finite floats within +-``bound``, or LocarInputError(field, ...)."""
    # The common cases first, at VIO rate for every node: Python floats, or a float64 array of the shape.
    if type(value) in (list, tuple) and len(value) == length and all(type(v) is float for v in value):
        values = list(value)
    elif type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (length,):
        values = value.tolist()
    else:
        try:
            arr = np.array(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond the float range
            raise LocarInputError(field, f"expected {length} numbers, got {value!r}") from None
        if arr.shape != (length,):
            raise LocarInputError(field, f"expected shape ({length},), got {arr.shape}")
        values = arr.tolist()
    # A plain loop: for 3 or 4 values it costs a third of a numpy reduction, and this runs twice per VIO
    # sample. NaN fails the comparison as infinities do.
    for v in values:
        if not -bound <= v <= bound:
            raise LocarInputError(field, f"values must be finite and within +-{bound:g}, got {values}")
    return values


def _check_distance(distance_m: Any) -> float:
    d = _number("distance_m", distance_m, "must be a number of metres")
    if not math.isfinite(d) or d < 0.0 or d > MAX_RANGE_M:
        raise LocarInputError("distance_m", f"must be within [0, {MAX_RANGE_M:g}] m, got {d}")
    return d


def _check_quality(quality: dict) -> None:
    for key in ("rssi_dbm", "quality"):
        if key in quality and quality[key] is not None:
            value = quality[key]
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(
                    _number(key, value, "must be a finite number")):
                raise LocarInputError(key, f"must be a finite number, got {value!r}")
    hint = quality.get("nlos_hint")
    if hint is not None and not (isinstance(hint, str) and hint in ("los", "nlos")):
        raise LocarInputError("nlos_hint", f"must be None, 'los' or 'nlos', got {hint!r}")


class RelativeLocalizer:
    """Estimates every peer relative to the display ``self_id``.

    method: "locar" (collaborative RBPF) or "independent" (one PF per target, display = its VIO, with
    the same particle budget per target). seed: seeds the filter's only ``numpy.random.Generator``.
    """

    def __init__(
        self,
        self_id: str,
        config: FilterConfig | None = None,
        seed: int | np.random.Generator | None = 0,
        method: str = "locar",
    ) -> None:
        _check_node("self_id", self_id)
        if config is None:
            config = FilterConfig()
        if not isinstance(config, FilterConfig):
            raise ConfigError("config", f"expected a FilterConfig, got {type(config).__name__}")
        if method not in METHODS:
            raise ConfigError("method", f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
        self.self_id = self_id
        self.config = config
        self.method = method
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        # An ensemble's extra members get their own streams spawned from the seed (spawning draws nothing,
        # so member 0 is exactly the single filter a one-member configuration runs).
        rngs = [rng, *rng.spawn(config.ensemble_members - 1)] if config.ensemble_members > 1 else [rng]
        self.members = [self._build_filter(config, method, member_rng) for member_rng in rngs]
        self.filter = self.members[0]
        self._tracks: dict[str, NodeTrack] = {}
        self._mobile: set[str] = set()  # nodes that sent VIO (queued or processed)
        self._static: set[str] = set()
        self._queue: list[tuple] = []
        self._seq = 0
        self._newest = -math.inf
        self._clock_jump: tuple[float, int] | None = None  # a jump ahead being confirmed: (newest t, events)
        self._clock_behind: tuple[float, int] | None = None  # events far behind the newest time: (t, events)
        self._processed_until = -math.inf
        self._display_baseline = 0.0
        self._counts = {
            "vio_received": 0, "ranges_received": 0, "events_processed": 0, "late_dropped": 0,
            "ranges_before_vio": 0, "ranges_ignored": 0, "peer_ranges_received": 0, "peer_ranges_unused": 0,
            "peer_ranges_over_budget": 0, "duplicate_ranges": 0,
            "teammate_estimates_received": 0, "teammate_estimates_stale": 0, "teammate_estimates_unusable": 0,
            "clock_jumps_dropped": 0,
        }
        # teammate -> target -> the frame alignment its newest published estimate implies (team fusion)
        self._teammate_views = TeamViews()
        # peer -> the last direct ranges queued, (t, distance, reporter), for the duplicate check
        self._recent_direct: dict[str, list[tuple[float, float, str]]] = {}
        self._peer_tokens = config.peer_range_budget_hz
        self._peer_budget_t = -math.inf

    @staticmethod
    def _build_filter(config: FilterConfig, method: str, rng: np.random.Generator) -> CollaborativeRBPF:
        if method == "locar":
            return CollaborativeRBPF(
                config, rng, display_particles=config.display_particles, target_particles=config.target_particles,
                target_particles_min=config.target_particles_min, display_noise=True,
            )
        # Same particle budget per target as the RBPF (M * K), shrinking in the same proportion.
        budget = config.independent_particles or config.display_particles * config.target_particles
        ratio = config.target_particles_min / config.target_particles
        return CollaborativeRBPF(
            config, rng, display_particles=1, target_particles=budget,
            target_particles_min=max(1, int(round(budget * ratio))), display_noise=False,
        )

    def _target_ids(self) -> set[str]:
        # Members can differ in which targets they hold: a target first placed from a teammate's range
        # waits until that teammate's set is tight, which is each member's own state.
        if len(self.members) == 1:
            return set(self.filter.targets)
        return set().union(*(f.targets for f in self.members))

    def _sets_of(self, peer: str) -> list[tuple[CollaborativeRBPF, TargetSet]]:
        return [(f, f.targets[peer]) for f in self.members if peer in f.targets]

    # -- input ----------------------------------------------------------------------------------------

    def add_vio(
        self, node: str, t: float, position: Any, orientation: Any, tracking: bool = True, relocalized: bool = False
    ) -> None:
        """One VIO sample of ``node`` (the display itself or a peer), in that node's own VIO frame.

        t: s; position: (3,) m; orientation: (4,) unit quaternion (qx, qy, qz, qw), y up.
        tracking=False marks a sample taken while VIO tracking was lost (its pose is not used);
        relocalized=True says the VIO frame jumped just before this sample (handled as a reset).
        """
        _check_node("node", node)
        t = _check_time(t)
        p = _check_vector("position", position, 3)
        qx, qy, qz, qw = _check_vector("orientation", orientation, 4, bound=2.0)  # the norm is checked next
        # In floats, summed in order: this runs at VIO rate for every node. It is what `q.dot(q)` gave here
        # before (the same bits on 200 000 random near-unit quaternions; OpenBLAS sums four terms in order).
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise LocarInputError("orientation", f"quaternion must have unit norm (got {norm:.6f}); normalise it")
        if not isinstance(tracking, (bool, np.bool_)):
            raise LocarInputError("tracking", f"must be True or False, got {tracking!r}")
        if not isinstance(relocalized, (bool, np.bool_)):
            raise LocarInputError("relocalized", f"must be True or False, got {relocalized!r}")
        if node in self._static:
            raise LocarInputError("node", f"{node!r} was declared a static peer and cannot send VIO")
        self._counts["vio_received"] += 1
        if node != self.self_id:
            self._mobile.add(node)
        unit_q = (qx / norm, qy / norm, qz / norm, qw / norm)
        self._push(t, _VIO, node, (p, unit_q, bool(tracking), bool(relocalized)))

    def add_range(self, peer: str, t: float, distance_m: float, **quality: Any) -> None:
        """A range (m) measured at time t (s) between the display and ``peer`` by the display's own board.

        Optional quality fields (rssi_dbm, quality, nlos_hint) are validated when given; other keywords
        are accepted and ignored (recordings may carry extra columns).
        """
        t, d = self._check_direct_range(peer, t, distance_m, quality)
        self._queue_direct(peer, t, d, self.self_id)

    def add_range_between(self, initiator: str, responder: str, t: float, distance_m: float, *,
                          reported_by: str | None = None, **quality: Any) -> bool:
        """A range sample as streamed (initiator, responder); returns True when queued.

        reported_by: the node whose device reported the range (None: the display's own board). A range
        between two peers (a teammate's own range, shared over the network) is used when
        ``config.peer_ranges`` is on and both peers are known (they sent VIO or are declared static);
        otherwise it is ignored and counted (``stats()["ranges_ignored"]``). A range the display took part
        in is a direct range (:meth:`add_range`); when its reporter differs from that of a direct range to
        the same peer within ``DUPLICATE_WINDOW_S`` and ``DUPLICATE_DISTANCE_M``, it is the other board's
        report of the same exchange: dropped, counted (``stats()["duplicate_ranges"]``), False returned."""
        _check_node("initiator", initiator)
        _check_node("responder", responder)
        if reported_by is not None:
            _check_node("reported_by", reported_by)
        if initiator == self.self_id or responder == self.self_id:
            peer = responder if initiator == self.self_id else initiator
            t, d = self._check_direct_range(peer, t, distance_m, quality)
            return self._queue_direct(peer, t, d, reported_by or self.self_id)
        else:
            if (not self.config.peer_ranges or initiator == responder
                    or not self._is_known(initiator) or not self._is_known(responder)):
                self._counts["ranges_ignored"] += 1
                return False
            t = _check_time(t)
            d = _check_distance(distance_m)
            _check_quality(quality)
            self._counts["peer_ranges_received"] += 1
            self._push(t, _PEER_RANGE, initiator, (responder, d))
            return True

    def _queue_direct(self, peer: str, t: float, d: float, reporter: str) -> bool:
        """Queue a validated direct range unless it is another board's report of one already queued."""
        recent = self._recent_direct.setdefault(peer, [])
        for t_other, d_other, by in recent:
            if by != reporter and abs(t - t_other) <= DUPLICATE_WINDOW_S and abs(d - d_other) <= DUPLICATE_DISTANCE_M:
                self._counts["duplicate_ranges"] += 1
                return False
        recent.append((t, d, reporter))
        if len(recent) > _RECENT_DIRECT:
            del recent[0]
        self._counts["ranges_received"] += 1
        self._push(t, _RANGE, peer, d)
        return True

    def _check_direct_range(self, peer: str, t: Any, distance_m: Any, quality: dict[str, Any]) -> tuple[float, float]:
        """Validate a range between the display and ``peer``; returns (t, distance) as floats."""
        _check_node("peer", peer)
        if peer == self.self_id:
            raise LocarInputError("peer", f"a range from {peer!r} to itself is meaningless")
        if peer not in self._mobile and peer not in self._static:
            raise LocarInputError(
                "peer", f"unknown peer {peer!r}: send its VIO first or declare it with add_static_peer()"
            )
        t = _check_time(t)
        d = _check_distance(distance_m)
        _check_quality(quality)
        return t, d

    def _is_known(self, node: str) -> bool:
        return node in self._mobile or node in self._static

    def add_static_peer(self, node: str) -> None:
        """Declare ``node`` a static peer (a UWB tag at an unknown, fixed position: zero motion)."""
        _check_node("node", node)
        if node == self.self_id:
            raise LocarInputError("node", "the display cannot be its own static peer")
        if node in self._mobile:
            raise LocarInputError("node", f"{node!r} already sent VIO; a static peer has none")
        self._static.add(node)

    def add_teammate_estimates(self, teammate: str, estimates: Any) -> None:
        """What ``teammate``'s filter published: an iterable of its own :class:`PeerEstimate` (from its
        ``own_estimates()``, positions in its VIO frame), for team fusion (``locar.core.team_fusion``).

        The newest estimate per target is kept; an older one than that is dropped and counted
        (``teammate_estimates_stale``), as is one that cannot give a frame alignment, such as a mobile
        target's estimate without ``target_vio_position`` (``teammate_estimates_unusable``). A malformed
        entry (not a PeerEstimate, a non-finite or wrongly shaped value) raises LocarInputError and
        nothing of the call is stored. The filter itself never sees these estimates.
        """
        _check_node("teammate", teammate)
        if teammate == self.self_id:
            raise LocarInputError("teammate", "the display's own estimates are not a teammate's")
        if isinstance(estimates, PeerEstimate):
            estimates = [estimates]
        try:
            entries = list(estimates)
        except TypeError:
            raise LocarInputError("estimates", f"expected an iterable of PeerEstimate, got {type(estimates).__name__}") from None
        # Every field is checked once, as the floats the alignment is then built from (a display takes in
        # every teammate's estimate of every node each second: at 50 users, 2 400 entries a second).
        checked = []
        for est in entries:
            if not isinstance(est, PeerEstimate):
                raise LocarInputError("estimates", f"expected PeerEstimate entries, got {type(est).__name__}")
            _check_node("estimates.target", est.target)
            t = _check_time(est.t, "estimates.t")
            position = finite_floats(est.position, 3, MAX_ABS_POSITION_M)
            if position is None:
                raise LocarInputError("estimates.position",
                                      f"expected 3 finite numbers within +-{MAX_ABS_POSITION_M:g} m, got {est.position!r}")
            covariance = finite_floats(est.covariance, 9, MAX_ABS_COVARIANCE_M2)
            if covariance is None:
                raise LocarInputError("estimates.covariance", f"expected a finite 3x3 matrix with entries within "
                                      f"+-{MAX_ABS_COVARIANCE_M2:g} m^2, got {est.covariance!r}")
            yaw = _number("estimates.yaw_offset", est.yaw_offset, "an angle in radians")
            spread = _number("estimates.yaw_spread", est.yaw_spread, "an angle in radians")
            if not (math.isfinite(yaw) and math.isfinite(spread) and spread >= 0.0):
                raise LocarInputError("estimates.yaw_offset", f"yaw offset and spread must be finite, spread >= 0; got {yaw}, {spread}")
            target_vio = None
            if est.target_vio_position is not None:
                target_vio = finite_floats(est.target_vio_position, 3, MAX_ABS_POSITION_M)
                if target_vio is None:
                    raise LocarInputError("estimates.target_vio_position", f"expected 3 finite numbers within "
                                          f"+-{MAX_ABS_POSITION_M:g} m, got {est.target_vio_position!r}")
            checked.append((est, t, position, covariance, yaw, spread, target_vio))
        views = self._teammate_views
        if teammate not in views and len(views) >= MAX_TEAMMATES:
            raise LocarInputError("teammate", f"more than {MAX_TEAMMATES} teammates publish estimates")
        for est, t, position, covariance, yaw, spread, target_vio in checked:
            self._counts["teammate_estimates_received"] += 1
            if est.target == teammate:
                self._counts["teammate_estimates_unusable"] += 1
                continue
            previous_t = views.newest_time(teammate, est.target)
            if previous_t is not None and t <= previous_t:
                self._counts["teammate_estimates_stale"] += 1
                continue
            if self._newest > -math.inf and t > self._newest + MAX_CLOCK_JUMP_S:
                # kept, a far-future estimate would make every real one after it stale
                self._counts["teammate_estimates_unusable"] += 1
                continue
            row = alignment_row_from_floats(t, position, covariance, yaw, spread, target_vio,
                                            static=est.target in self._static)
            if row is None or (previous_t is None and views.targets_of(teammate) >= MAX_TEAMMATE_TARGETS):
                self._counts["teammate_estimates_unusable"] += 1
                continue
            if not views.offer_row(teammate, est.target, row):  # the views hold max_nodes nodes already
                self._counts["teammate_estimates_unusable"] += 1

    def flush(self, until_t: float | None = None) -> None:
        """Process every queued event with time <= until_t (all of them when None), ignoring the window."""
        limit = math.inf if until_t is None else _check_time(until_t)
        self._drain(limit)

    def _push(self, t: float, kind: int, node: str, payload: Any) -> None:
        if t < self._processed_until:
            self._counts["late_dropped"] += 1
            return
        if self._newest > -math.inf and t > self._newest + MAX_CLOCK_JUMP_S:
            # One glitched stamp far ahead would become the newest time: the reorder window would close
            # behind it and the glitch, processed last, would read as hours of motion. A real jump (the
            # app paused) is confirmed by the events that follow it.
            held = held_jump(self._clock_jump, t, MAX_CLOCK_JUMP_S)
            if held[1] < CLOCK_JUMP_CONFIRMATIONS:
                self._clock_jump = held
                self._counts["clock_jumps_dropped"] += 1
                return
        self._clock_jump = None
        if t < self._newest - MAX_CLOCK_JUMP_S:
            self._behind_newest(t)
        else:
            self._clock_behind = None
        self._seq += 1
        heapq.heappush(self._queue, (t, kind, node, self._seq, payload))
        if t > self._newest:
            self._newest = t
        self._drain(self._newest - self.config.reorder_window_s)

    def _behind_newest(self, t: float) -> None:
        """An event far behind the newest time but not late: nothing was processed past it, so the newest
        time came from events alone far ahead (a glitched stamp that arrived first, e.g. a retained MQTT
        message). Once CLOCK_JUMP_CONFIRMATIONS such events in a row agree, those events are the glitch:
        they are dropped and counted, and the newest time is taken again from what is left."""
        held = self._clock_behind
        count = held[1] + 1 if held is not None and abs(t - held[0]) <= MAX_CLOCK_JUMP_S else 1
        if count < CLOCK_JUMP_CONFIRMATIONS:
            self._clock_behind = (t, count)
            return
        self._clock_behind = None
        horizon = t + MAX_CLOCK_JUMP_S
        kept = [event for event in self._queue if event[0] <= horizon]
        self._counts["clock_jumps_dropped"] += len(self._queue) - len(kept)
        heapq.heapify(kept)
        self._queue = kept
        self._newest = max([t, self._processed_until] + [event[0] for event in kept])

    def _drain(self, limit: float) -> None:
        queue = self._queue
        while queue and queue[0][0] <= limit:
            t, kind, node, _, payload = heapq.heappop(queue)
            self._processed_until = t
            self._counts["events_processed"] += 1
            if kind == _VIO:
                self._process_vio(node, t, *payload)
            elif kind == _RANGE:
                self._process_range(node, t, payload)
            else:
                self._process_peer_range(node, payload[0], t, payload[1])

    # -- processing -----------------------------------------------------------------------------------

    def _track(self, node: str) -> NodeTrack:
        track = self._tracks.get(node)
        if track is None:
            c = self.config
            track = NodeTrack(
                max_speed=c.vio_max_speed_mps, min_jump=c.vio_reset_min_jump_m, loss_speed=c.tracking_loss_speed_mps,
                extrapolation_max_s=c.extrapolation_max_s,
            )
            self._tracks[node] = track
        return track

    def _process_vio(self, node: str, t: float, p: list[float], q: tuple[float, ...], tracking: bool,
                     relocalized: bool) -> None:
        track = self._track(node)
        track.add(t, p, q, tracking, relocalized)

    def _update_baseline(self) -> None:
        # How far (horizontally) the display travelled from where it started, from its anchored VIO
        # displacements (resets excluded); invariant to the VIO frame's yaw and origin. Updated at range
        # time: bearing is only observable at the places where ranges were taken.
        pos = self.filter.display_cumulative
        self._display_baseline = max(self._display_baseline, math.hypot(pos[0], pos[2]))

    def _process_range(self, peer: str, t: float, distance: float) -> None:
        static = peer in self._static
        target_track = self._tracks.get(peer)
        if not static and (target_track is None or not target_track.started):
            self._counts["ranges_before_vio"] += 1
            return
        display_track = self._tracks.get(self.self_id)
        display_path = 0.0
        if display_track is not None and display_track.started:
            disp = display_track.take(t)
            for member in self.members:
                member.move_display(disp)
            display_path = disp.path_m
            self._update_baseline()
        target_disp = None if static else target_track.take(t)
        for member in self.members:
            member.update(peer, t, distance, target_disp, display_path)

    def _process_peer_range(self, a: str, b: str, t: float, distance: float) -> None:
        # Cost cap: a token bucket over event time (deterministic), refilled at peer_range_budget_hz.
        rate = self.config.peer_range_budget_hz
        if math.isfinite(self._peer_budget_t):
            self._peer_tokens = min(PEER_BURST_S * rate, self._peer_tokens + (t - self._peer_budget_t) * rate)
        self._peer_budget_t = t
        if self._peer_tokens < 1.0:
            self._counts["peer_ranges_over_budget"] += 1
            return
        # At least one peer needs particles, and a mobile peer VIO up to now; otherwise the range cannot be
        # placed and is counted as unused. (A peer without particles yet is initialized from the other's.)
        tracks = []
        for node in (a, b):
            if node in self._static:
                tracks.append(None)
                continue
            track = self._tracks.get(node)
            if track is None or not track.started:
                self._counts["peer_ranges_unused"] += 1
                return
            tracks.append(track)
        known = self._target_ids()
        if a not in known and b not in known:
            self._counts["peer_ranges_unused"] += 1
            return
        self._peer_tokens -= 1.0
        disp_a, disp_b = (None if tr is None else tr.take(t) for tr in tracks)
        used = [member.update_between(a, b, t, distance, disp_a, disp_b) for member in self.members]
        if not any(used):
            self._counts["peer_ranges_unused"] += 1

    # -- output ---------------------------------------------------------------------------------------

    def _estimate_time(self) -> float:
        return self._processed_until

    def estimate(self, peer: str) -> PeerEstimate | None:
        """The current estimate of ``peer`` (None before its first processed range): the filter's own,
        fused with the teammates' published estimates when there are any (``locar`` with team_fusion;
        ``sources`` says how many went in). This is what a display draws."""
        own = self.own_estimate(peer)
        if own is None or not self._teammate_views or self.method != "locar" or not self.config.team_fusion:
            return own
        return self._fused(own)

    def _fused(self, own: PeerEstimate) -> PeerEstimate:
        """``own`` combined with the teammates' views of the display and of its target (team fusion)."""
        frame = self.display_frame()
        if frame is None:
            return own
        c = self.config
        return fuse_estimate(own, self.self_id, frame[0], frame[1], own.target in self._static,
                             self._teammate_views, c.team_fusion_max_age_s, c.team_fusion_floor_m2,
                             c.team_fusion_min_teammates)

    def display_frame(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The display's VIO position (3,) at the estimates' time and its last orientation (3, 3, device
        to VIO frame), the frame ``own_estimates()`` are drawn in; None before its first VIO sample. What
        an outside fusion stage (``locar.core.team_fusion.fuse_estimate``) needs besides the estimates."""
        track = self._tracks.get(self.self_id)
        if track is None or not track.started:
            return None
        return track.position_at(self._estimate_time()), track.rotation_last

    def own_estimate(self, peer: str) -> PeerEstimate | None:
        """This display's filter's estimate of ``peer``, without team fusion (None before its first
        processed range): what a display publishes to its teammates."""
        _check_node("peer", peer)
        sets = self._sets_of(peer)
        if not sets:
            return None
        ts = sets[0][1]
        t = self._estimate_time()
        display_track = self._tracks.get(self.self_id)
        display_started = display_track is not None and display_track.started
        d_display = display_track.peek(t) if display_started else np.zeros(3)
        target_track = self._tracks.get(peer)
        d_target = target_track.peek(t) if (target_track is not None and not ts.static) else np.zeros(3)
        moments = mixture_of_moments([member.moments(member_set, d_target, d_display) for member, member_set in sets])
        c = self.config
        if display_started:
            anchor = display_track.anchor_yaw
            position, covariance, camera = np.empty(3), np.empty((3, 3)), np.empty(3)
            display_frame_kernel(moments.mean, moments.covariance, anchor, display_track.position_at(t),
                                 *display_track.q_last, position, covariance, camera)
        else:  # the internal frame is the display's VIO frame until its first sample anchors it
            anchor, camera = 0.0, None
            position, covariance = moments.mean.copy(), moments.covariance.copy()
        if ts.static:
            yaw_offset = 0.0
        else:
            yaw_offset = wrap_angle(anchor + moments.theta - target_track.anchor_yaw)
        converged = (
            len(sets) == len(self.members)
            and all(s.updates + s.peer_updates >= MIN_UPDATES_FOR_CONVERGED for _, s in sets)
            and self._display_baseline >= c.min_display_baseline_m
            and moments.spread < c.converged_position_m
            and (ts.static or moments.yaw_spread < c.converged_yaw_rad)
            and not (c.reseed_interval > 0 and any(s.ambiguous for _, s in sets))
        )
        return PeerEstimate(
            target=peer,
            t=t,
            position=position,
            yaw_offset=yaw_offset,
            covariance=covariance,
            yaw_spread=moments.yaw_spread,
            converged=bool(converged),
            position_camera=camera,
            range_bias=moments.bias + c.range_bias_m if c.estimate_range_bias else None,
            target_vio_position=None if ts.static else target_track.position_at(t),
        )

    def estimates(self) -> dict[str, PeerEstimate]:
        """Estimates of every peer that has one, by id (fused with the teammates', see :meth:`estimate`)."""
        return self._every(self.estimate)

    def own_estimates(self) -> dict[str, PeerEstimate]:
        """This filter's own estimates of every peer that has one, by id: what to publish to teammates
        (never the fused ones, which would count a teammate's estimate twice when it fuses them back)."""
        return self._every(self.own_estimate)

    def _every(self, estimate_of) -> dict[str, PeerEstimate]:
        out = {}
        for peer in sorted(self._target_ids()):
            est = estimate_of(peer)
            if est is not None:
                out[peer] = est
        return out

    def relative_to_display(self, peer: str) -> np.ndarray | None:
        """(3,) m, ``peer`` in the display's camera frame (x right, y up, looking along -z), or None."""
        est = self.estimate(peer)
        return None if est is None else est.position_camera

    def stats(self) -> dict[str, Any]:
        """Counters (events, drops, resamples, resets) and the filter's memory.

        With an ensemble (``ensemble_members`` > 1) the filter's counters are those of its first member,
        except the work and the memory (``particle_updates``, ``particles_per_target``, ``memory_bytes``),
        which add up every member's."""
        f = self.filter.counters
        out: dict[str, Any] = dict(self._counts)
        out.update(
            method=self.method,
            queued=len(self._queue),
            processed_until=self._processed_until,
            ranges_applied=f.ranges_applied,
            peer_ranges_applied=f.peer_ranges_applied,
            targets_initialized_from_peers=f.targets_initialized_from_peers,
            targets=len(self._target_ids()),
            display_resamples=f.display_resamples,
            target_resamples=f.target_resamples,
            particles_injected=f.particles_injected,
            particle_updates=sum(member.counters.particle_updates for member in self.members),
            adaptive_shrinks=f.shrinks,
            adaptive_grows=f.grows,
            window_reseeds=f.reseeds,
            team_reseeds=f.team_reseeds,
            vio_resets=sum(tr.resets for tr in self._tracks.values()),
            tracking_losses=sum(tr.tracking_losses for tr in self._tracks.values()),
            display_baseline_m=self._display_baseline,
            particles_per_target={
                peer: sum(ts.particles_per_set * member.m_count for member, ts in self._sets_of(peer))
                for peer in sorted(self._target_ids())
            },
            memory_bytes=sum(member.nbytes for member in self.members),
            ensemble_members=len(self.members),
        )
        return out

    def state_fingerprint(self) -> str:
        """A digest of the whole mutable state (filter arrays, tracks, queue, counters); equal digests mean
        equal states. For tests that check bad input leaves the state untouched."""
        h = hashlib.sha256()
        for member in self.members:
            for arr in member.state_arrays():
                h.update(np.ascontiguousarray(arr).tobytes())
        for node in sorted(self._tracks):
            h.update(node.encode())
            h.update(repr(self._tracks[node].snapshot()).encode())
        h.update(repr(sorted(self._mobile)).encode())
        h.update(repr(sorted(self._static)).encode())
        h.update(repr([(e[0], e[1], e[2], e[3]) for e in sorted(self._queue, key=lambda e: e[:4])]).encode())
        h.update(repr((self._seq, self._newest, self._processed_until, sorted(self._counts.items()))).encode())
        h.update(repr((self._peer_tokens, self._peer_budget_t, sorted(self._recent_direct.items()))).encode())
        for member in self.members:
            h.update(repr(member.rng.bit_generator.state).encode())
        h.update(self._teammate_views.digest().encode())
        return h.hexdigest()
