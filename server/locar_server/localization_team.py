"""A team's shared event stream and the per-phone filters of ``locar serve`` (no I/O, no asyncio).

Every phone of a team sends VIO and ranges; every connected phone has its own ``RelativeLocalizer``
(display = that phone). The server must give each filter its teammates' data *in time order* and make the
result reproducible, so the team merges its sources by a watermark:

- each local phone's newest sample time is tracked; the team watermark W is the minimum over the phones
  that are not stalled (silent for less than ``stall_timeout_s`` of wall time; a phone that joined but
  sent nothing yet counts as -inf, so streaming may start in any order). Silent joiners together hold
  the team back for at most ``stall_timeout_s`` at a time and about a tenth of the time in the long
  run (a leaky bucket, ``SILENT_HOLD_REFILL``): a phone stuck in a join-and-drop loop, or ids invented
  to join and say nothing, would otherwise freeze its teammates' estimates for as long as it goes on;
- events with ``t < W`` are released sorted by ``(t, source, sequence)``; later ones wait;
- each phone filter takes its released events (its own VIO; teammates' VIO thinned to
  ``peer_vio_rate_hz``; ranges it is an end of, and its teammates' ranges) and, on its
  estimate grid ``t_k = k / rate_hz``, adds the events with ``t <= t_k``, calls ``flush(until_t=t_k)``
  and reads ``estimates()``: one estimate batch per tick.

So the calls each filter sees depend only on the data and the rate, never on network timing (as long as no
phone stalls): an offline ``RelativeLocalizer`` fed the same sorted events on the same grid produces the same
estimates bit for bit. Remote sources (other server instances, field devices over MQTT) join the merge but
not the watermark; while a team has them, release is held back by ``remote_hold_s`` to keep their
(broker-delayed) samples in order. Events older than what was already released are "late": still fed to the
filters (whose own reorder window copes with small delays) and counted. A remote teammate's published
estimates (``EstimatesEvent``) are merged the same way but go to the team's fusion only
(``fuse_team_ticks``), never to a filter.
"""

from __future__ import annotations

import hashlib
import heapq
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from locar.core.team_fusion import TeamViews, alignment_of, fuse_estimate
from locar.errors import LocarInputError

log = logging.getLogger(__name__)


def phone_seed(base_seed: int, team: str, node: str) -> int:
    """Deterministic seed of one phone's filter: blake2b of (base seed, team, node), 63 bits."""
    digest = hashlib.blake2b(f"{int(base_seed)}\x00{team}\x00{node}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & ((1 << 63) - 1)


def first_tick_index(t: float, rate_hz: float) -> int:
    """Index k of the first estimate tick ``k / rate_hz`` at or after time ``t``."""
    k = math.ceil(t * rate_hz)
    # ceil of a product can be off by one ulp; make the defining inequality exact.
    while k / rate_hz < t:
        k += 1
    while (k - 1) / rate_hz >= t:
        k -= 1
    return k


@dataclass(frozen=True, slots=True)
class VioEvent:
    """A VIO pose of ``node`` in its own VIO frame: position (3,) m, orientation (qx, qy, qz, qw)."""

    t: float
    node: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    tracking: bool = True
    relocalized: bool = False


@dataclass(frozen=True, slots=True)
class RangeEvent:
    """A UWB range between ``initiator`` and ``responder``, metres; ``quality`` as add_range kwargs
    (``rssi_dbm``, ``quality``, ``nlos_hint`` = "los" | "nlos"). ``reported_by``: the node whose device
    sent it, so that a phone's filter can tell its own board's report of an exchange from a teammate's
    copy (``RelativeLocalizer.add_range_between``)."""

    t: float
    initiator: str
    responder: str
    distance_m: float
    quality: tuple[tuple[str, float], ...] = ()
    reported_by: str = ""  # the source that sent it (set by TeamState.push); "" = unknown


@dataclass(frozen=True, slots=True)
class EstimatesEvent:
    """A remote teammate's published own estimates (one ``EstimateBatch`` from MQTT: a field device or a
    phone of another server instance) at time ``t``: ``estimates`` a tuple of PeerEstimate in that
    teammate's VIO frame. Team fusion only: no filter sees them (``locar.core.team_fusion``)."""

    t: float
    node: str
    estimates: tuple


Event = VioEvent | RangeEvent | EstimatesEvent


@dataclass(slots=True)
class Source:
    """One node feeding the team: its newest sample time and when it last spoke (monotonic wall s)."""

    node: str
    local: bool
    latest_t: float = -math.inf
    last_wall: float = 0.0
    sequence: int = 0
    events: int = 0
    late: int = 0
    shed: int = 0
    remote_refused: int = 0


class EstimatePacer:
    """Which ticks' estimates are published on MQTT: at most one per display per ``period_s`` of data
    time, as a field device publishes its own once a second (an alignment changes slowly, and every
    receiver takes in every entry). Used by the one thread that processes the team's ticks."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}

    def due(self, display: str, t: float) -> bool:
        """True (and ``t`` remembered) when ``display``'s tick at ``t`` is to be published."""
        if t - self._last.get(display, -math.inf) < self.period_s - 1e-9:
            return False
        self._last[display] = t
        return True


@dataclass
class TickOutput:
    """Estimates of one phone's filter at one tick: ``estimates`` maps target -> PeerEstimate (fused with
    the teammates' by :func:`fuse_team_ticks`). ``own``: the filter's own estimates, and ``frame`` the
    display's VIO position and orientation they were drawn in (``RelativeLocalizer.display_frame``);
    None for a localizer without them."""

    display: str
    t: float
    estimates: dict[str, Any]
    own: dict[str, Any] | None = None
    frame: tuple | None = None


def _offer(views: TeamViews, teammate: str, estimates: Any, static_nodes: set[str]) -> None:
    """A teammate's own estimates into ``views`` (its estimate of itself, or one that gives no alignment,
    is skipped; an older one than the view held is refused by ``TeamViews.offer``)."""
    for estimate in estimates:
        if estimate.target == teammate:
            continue
        alignment = alignment_of(estimate, static=estimate.target in static_nodes)
        if alignment is not None:
            views.offer(teammate, estimate.target, alignment)


def fuse_team_ticks(ticks: list[TickOutput], views: TeamViews, static_nodes: set[str], configs: dict[str, Any],
                    remote: list[EstimatesEvent] | tuple = ()) -> list[TickOutput]:
    """Team fusion of one batch of ticks of a team's phones (``locar.core.team_fusion``), in time order.

    At each tick time, the remote teammates' published estimates (``remote``, sorted by time) up to that
    time and every phone's own estimates of that time are offered to ``views`` (a ``TeamViews`` kept
    across batches) first, then each phone's estimates are fused with them, using its filter's
    ``configs[display]`` (a ``FilterConfig``; fusion off, or no config, leaves its estimates as they are).
    Remote estimates after the last tick are offered at the end, for the next batch. Every phone's ticks
    and every released remote batch before a batch's end are in the batch, so the result depends on the
    data and the estimate grid only, as the filters' estimates do. Returns the ticks sorted by (time,
    display)."""
    ordered = sorted(ticks, key=lambda tick: (tick.t, tick.display))
    out: list[TickOutput] = []
    start = 0
    next_remote = 0
    while start < len(ordered):
        end = start
        while end < len(ordered) and ordered[end].t == ordered[start].t:
            end += 1
        group = ordered[start:end]
        while next_remote < len(remote) and remote[next_remote].t <= group[0].t:
            _offer(views, remote[next_remote].node, remote[next_remote].estimates, static_nodes)
            next_remote += 1
        for tick in group:
            _offer(views, tick.display, (tick.own or {}).values(), static_nodes)
        for tick in group:
            config = configs.get(tick.display)
            if tick.own is None or tick.frame is None or config is None or not config.team_fusion:
                out.append(tick)
                continue
            position, rotation = tick.frame
            fused = {target: fuse_estimate(est, tick.display, position, rotation, target in static_nodes, views,
                                           config.team_fusion_max_age_s, config.team_fusion_floor_m2,
                                           config.team_fusion_min_teammates)
                     for target, est in tick.own.items()}
            out.append(replace(tick, estimates=fused))
        start = end
    for event in remote[next_remote:]:
        _offer(views, event.node, event.estimates, static_nodes)
    return out


class PhoneFilter:
    """One connected phone's RelativeLocalizer with its estimate grid."""

    def __init__(self, node: str, localizer: Any, rate_hz: float, *, max_catchup_ticks: int = 50,
                 peer_vio_rate_hz: float = 0.0) -> None:
        self.node = node
        self.localizer = localizer
        self.rate_hz = float(rate_hz)
        # Teammates' VIO is thinned to this rate (0 = every sample): the filter moves particles only when
        # a range arrives, from the accumulated displacement, so 10 Hz (what field devices share) loses
        # nothing measurable and costs a sixth of 60 Hz. The phone's own VIO always goes in at full rate.
        self.peer_vio_period_s = 1.0 / peer_vio_rate_hz if peer_vio_rate_hz > 0 else 0.0
        self._last_peer_vio_t: dict[str, float] = {}
        config = getattr(localizer, "config", None)
        self.uses_teammate_ranges = bool(getattr(config, "peer_ranges", False))
        self.events_thinned = 0
        self.max_catchup_ticks = max_catchup_ticks
        self.next_tick: int | None = None
        self.events_fed = 0
        self.events_refused = 0
        self.ticks = 0
        self.skipped_ticks = 0

    def wants(self, event: Event) -> bool:
        """Whether this filter takes ``event`` (updates the thinning state; call once per event, in order).

        Ranges: those this phone is an end of, and its teammates' ranges when its filter uses them
        (``FilterConfig.peer_ranges``). VIO: the phone's own always; a teammate's when at least one thinning
        period after that teammate's previous kept sample.
        """
        if isinstance(event, RangeEvent):
            return self.node in (event.initiator, event.responder) or self.uses_teammate_ranges
        if event.node == self.node or self.peer_vio_period_s == 0.0 or event.relocalized or not event.tracking:
            # Own VIO, no thinning, or a sample that marks a reset / tracking loss: always kept.
            if event.node != self.node and self.peer_vio_period_s:
                self._last_peer_vio_t[event.node] = event.t
            return True
        last = self._last_peer_vio_t.get(event.node, -math.inf)
        if event.t - last >= self.peer_vio_period_s - 1e-9:
            self._last_peer_vio_t[event.node] = event.t
            return True
        self.events_thinned += 1
        return False

    def _tick(self, out: list[TickOutput]) -> None:
        assert self.next_tick is not None
        t_k = self.next_tick / self.rate_hz
        self.localizer.flush(until_t=t_k)
        own_estimates = getattr(self.localizer, "own_estimates", None)
        if own_estimates is None:
            out.append(TickOutput(self.node, t_k, dict(self.localizer.estimates())))
        else:
            # The team's fusion stage (TeamState.process) fuses these with the teammates' of the same tick.
            own = dict(own_estimates())
            out.append(TickOutput(self.node, t_k, own, own=own, frame=self.localizer.display_frame()))
        self.ticks += 1
        self.next_tick += 1

    def _catch_up_to(self, t: float, out: list[TickOutput]) -> None:
        """Emit every tick ``t_k < t`` (all events up to t_k are in), skipping the middle of a long gap."""
        assert self.next_tick is not None
        last = first_tick_index(t, self.rate_hz) - 1
        if last - self.next_tick >= self.max_catchup_ticks:
            # A gap in the data (or a stalled team): a few ticks at its end instead of hundreds in a row.
            skip = last - self.next_tick - (self.max_catchup_ticks - 1)
            self.skipped_ticks += skip
            self.next_tick += skip
        while self.next_tick <= last:
            self._tick(out)

    def feed(self, events: list[Event], until_t: float) -> list[TickOutput]:
        """Feed released events (sorted) and emit every tick ``t_k < until_t``."""
        out: list[TickOutput] = []
        for event in events:
            if not self.wants(event):
                continue
            if self.next_tick is None:
                self.next_tick = first_tick_index(event.t, self.rate_hz)
            # Ticks strictly before this event are complete: every event with t <= t_k is in.
            self._catch_up_to(event.t, out)
            if add_event(self.localizer, self.node, event):
                self.events_fed += 1
            else:
                self.events_refused += 1
        if self.next_tick is not None and math.isfinite(until_t):
            self._catch_up_to(until_t, out)
        return out


def fusion_config(localizer: Any) -> Any:
    """The localizer's FilterConfig when it fuses its teammates' estimates (method ``locar``,
    ``team_fusion`` on), else None."""
    config = getattr(localizer, "config", None)
    if getattr(localizer, "method", None) != "locar" or not getattr(config, "team_fusion", False):
        return None
    return config


def add_event(localizer: Any, display: str, event: Event) -> bool:
    """Hand one event to ``localizer`` (display = ``display``) the way the server does.

    Returns False when the localizer refused it (e.g. a range to a peer whose VIO it has not seen yet,
    or a distance beyond its limit); the caller counts those.
    """
    try:
        if isinstance(event, VioEvent):
            if event.relocalized:
                localizer.add_vio(event.node, event.t, event.position, event.orientation, tracking=event.tracking, relocalized=True)
            else:
                localizer.add_vio(event.node, event.t, event.position, event.orientation, tracking=event.tracking)
            return True
        return bool(localizer.add_range_between(event.initiator, event.responder, event.t, event.distance_m,
                                                reported_by=event.reported_by or None, **dict(event.quality)))
    except LocarInputError as err:
        log.debug("filter of %s refused %s: %s", display, type(event).__name__, err)
        return False


def _declare_static(phone: PhoneFilter, node: str) -> None:
    if node == phone.node:
        return
    try:
        phone.localizer.add_static_peer(node)
    except LocarInputError as err:  # e.g. the node already sent VIO: it is mobile, not a tag
        log.debug("filter of %s refused static peer %s: %s", phone.node, node, err)


@dataclass
class ReleaseStats:
    released: int = 0
    late: int = 0
    forced: int = 0
    shed: int = 0
    remote_refused: int = 0
    # Releases in which a silent joiner would have held the team back but its hold budget was spent.
    silent_hold_capped: int = 0


#: Seconds of silent-joiner hold the budget regains per second without one (see the module docstring).
SILENT_HOLD_REFILL = 0.1


class TeamState:
    """Sources, pending events and local phone filters of one team. Not thread-safe: the server calls
    ``push``/``release``/``add_phone``/``remove_phone`` from its event loop and ``process`` from one
    worker at a time."""

    def __init__(
        self,
        team: str,
        *,
        make_localizer: Callable[..., Any],
        stall_timeout_s: float = 1.0,
        remote_hold_s: float = 0.15,
        max_pending_events: int = 100_000,
        max_catchup_ticks: int = 50,
        peer_vio_rate_hz: float = 0.0,
        max_lag_s: float = 0.0,
        max_remote_sources: int = 256,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.team = team
        self.make_localizer = make_localizer
        self.stall_timeout_s = stall_timeout_s
        self.remote_hold_s = remote_hold_s
        self.max_pending_events = max_pending_events
        self.max_catchup_ticks = max_catchup_ticks
        self.peer_vio_rate_hz = peer_vio_rate_hz
        self.max_lag_s = max_lag_s
        self.max_remote_sources = max_remote_sources
        self.clock = clock
        self.static_nodes: set[str] = set()
        self.sources: dict[str, Source] = {}
        self.phones: dict[str, PhoneFilter] = {}
        self._pending: list[tuple[float, str, int, Event, float]] = []
        self.released_until = -math.inf
        self.stats = ReleaseStats()
        # Silent joiners' hold budget (seconds, at most stall_timeout_s) and when it was last settled.
        self._silent_budget_s = stall_timeout_s
        self._silent_settled = clock()
        self._silent_holding = False
        self._silent_spent = False
        self.filter_cpu_s = 0.0
        self.created_wall = time.time()
        # The newest own estimate of every local phone per target: what each phone's estimates are fused with.
        self.team_views = TeamViews()

    # -- membership ------------------------------------------------------------------------------

    def add_phone(self, node: str, rate_hz: float, site: dict[str, Any] | None = None) -> PhoneFilter:
        """Start ``node``'s filter; ``site``: FilterConfig overrides from its join (``make_localizer(node,
        **site)``)."""
        phone = PhoneFilter(node, self.make_localizer(node, **(site or {})), rate_hz, max_catchup_ticks=self.max_catchup_ticks,
                            peer_vio_rate_hz=self.peer_vio_rate_hz)
        self.phones[node] = phone
        for static in sorted(self.static_nodes):
            _declare_static(phone, static)
        self.add_local_source(node)
        return phone

    def add_local_source(self, node: str) -> None:
        """Register a connected phone as a watermark source (its filter may live in another process)."""
        source = self.sources.get(node)
        if source is None or not source.local:
            self.sources[node] = Source(node, local=True, last_wall=self.clock())
        else:
            source.last_wall = self.clock()

    def declare_static(self, node: str) -> None:
        """``node`` is a static UWB tag (no VIO) that a phone ranges to: every filter may track it."""
        if node in self.static_nodes:
            return
        self.static_nodes.add(node)
        for phone in self.phones.values():
            _declare_static(phone, node)

    def remove_phone(self, node: str) -> None:
        self.phones.pop(node, None)
        source = self.sources.get(node)
        if source is not None and source.local:
            del self.sources[node]

    # -- events ----------------------------------------------------------------------------------

    def local_clock(self) -> float | None:
        """Newest sample time of the team's active local phones (None when there is none): the clock a
        remote source's samples are checked against, since a remote stamp must not set it."""
        now = self.clock()
        times = [s.latest_t for s in self.sources.values()
                 if s.local and math.isfinite(s.latest_t) and now - s.last_wall <= self.stall_timeout_s]
        return max(times) if times else None

    def team_clock(self, exclude: str | None = None) -> float | None:
        """Newest sample time of the team's other active sources (None when there is none)."""
        now = self.clock()
        times = [s.latest_t for s in self.sources.values()
                 if s.node != exclude and math.isfinite(s.latest_t) and now - s.last_wall <= self.stall_timeout_s]
        return max(times) if times else None

    def push(self, source_node: str, event: Event, *, local: bool, arrival: float | None = None) -> bool:
        """Queue one event from ``source_node``; returns False if it is late (already released time).

        ``arrival``: when the server received it (``clock()`` seconds; default now), for load shedding.
        """
        source = self.sources.get(source_node)
        if source is None:
            if not local and sum(1 for s in self.sources.values() if not s.local) >= self.max_remote_sources:
                # Node ids on a broker are cheap to invent; their bookkeeping here must stay bounded.
                self.stats.remote_refused += 1
                return False
            source = self.sources[source_node] = Source(source_node, local=local)
        source.last_wall = self.clock()
        source.sequence += 1
        source.events += 1
        if isinstance(event, RangeEvent) and event.reported_by != source_node:
            event = replace(event, reported_by=source_node)
        if event.t > source.latest_t:
            source.latest_t = event.t
        late = event.t < self.released_until
        if late:
            source.late += 1
            self.stats.late += 1
        heapq.heappush(self._pending, (event.t, source_node, source.sequence, event,
                                       source.last_wall if arrival is None else arrival))
        return not late

    @property
    def pending(self) -> int:
        return len(self._pending)

    def watermark(self) -> float:
        """Release boundary: events with t < watermark are complete (see the module docstring)."""
        now = self.clock()
        local = [s for s in self.sources.values() if s.local and now - s.last_wall <= self.stall_timeout_s]
        if not self._silent_may_hold(now, any(not math.isfinite(s.latest_t) for s in local)):
            self.stats.silent_hold_capped += 1
            local = [s for s in local if math.isfinite(s.latest_t)]
        if not local:
            # Nobody holds the team back: everything pending may go.
            return math.inf
        w = min(s.latest_t for s in local)
        has_remote = any(not s.local and now - s.last_wall <= self.stall_timeout_s for s in self.sources.values())
        return w - self.remote_hold_s if has_remote else w

    def _silent_may_hold(self, now: float, silent: bool) -> bool:
        """Settle the silent joiners' hold budget up to ``now`` and say whether they may hold the team
        back now. The budget drains while they held it since the last call, refills otherwise."""
        elapsed = max(0.0, now - self._silent_settled)
        self._silent_settled = now
        if self._silent_holding:
            self._silent_budget_s = max(0.0, self._silent_budget_s - elapsed)
            if self._silent_budget_s == 0.0:
                self._silent_spent = True
        else:
            self._silent_budget_s = min(self.stall_timeout_s, self._silent_budget_s + SILENT_HOLD_REFILL * elapsed)
            if self._silent_budget_s == self.stall_timeout_s:
                self._silent_spent = False
        # Once spent, the budget must fill up again before silent joiners hold anything: a hold lasts
        # until the next release, so crumbs of budget would each buy a whole release interval.
        self._silent_holding = silent and not self._silent_spent
        return not silent or self._silent_holding

    def release(self) -> tuple[list[Event], float]:
        """Pop the events below the watermark, sorted; returns (events, until_t) for ``process``.

        Load shedding (``max_lag_s`` > 0): a range that has waited longer than that in the server
        (the filters cannot keep up) is dropped and counted in ``stats.shed``; VIO is always kept (it is
        cheap and keeps every node's motion consistent). Ranges are what costs filter time.
        """
        w = self.watermark()
        out: list[Event] = []
        pending = self._pending
        shed_before = self.clock() - self.max_lag_s if self.max_lag_s > 0 else -math.inf
        forced = max(0, len(pending) - self.max_pending_events)
        # A source far ahead of a stuck one must not grow memory without bound: force the oldest out.
        self.stats.forced += forced
        while pending and (forced > 0 or pending[0][0] < w):
            forced -= 1
            _, source_node, _, event, arrival = heapq.heappop(pending)
            if arrival < shed_before and isinstance(event, RangeEvent):
                self.stats.shed += 1
                source = self.sources.get(source_node)
                if source is not None:
                    source.shed += 1
                continue
            out.append(event)
        if math.isinf(w):
            until = out[-1].t if out else self.released_until
        else:
            until = w
        if out and out[-1].t > until:
            until = out[-1].t
        if until > self.released_until:
            self.released_until = until
        self.stats.released += len(out)
        return out, self.released_until

    def process(self, events: list[Event], until_t: float) -> list[TickOutput]:
        """Feed released events to every local phone filter; return the ticks they completed.

        This is the CPU-heavy part; the server runs it in its filter executor, one call per team at a time.
        """
        start = time.thread_time()
        remote = [event for event in events if isinstance(event, EstimatesEvent)]
        if remote:
            events = [event for event in events if not isinstance(event, EstimatesEvent)]
        out: list[TickOutput] = []
        for phone in list(self.phones.values()):
            out.extend(phone.feed(events, until_t))
        configs = {node: fusion_config(phone.localizer) for node, phone in self.phones.items()}
        if any(c is not None for c in configs.values()):
            out = fuse_team_ticks(out, self.team_views, self.static_nodes, configs, remote)
        self.filter_cpu_s += time.thread_time() - start
        return out
