"""``locar serve``: the gRPC localization server for phones (grpc.aio).

A phone opens one bidirectional ``Session`` (metadata ``authorization: Bearer <team token>``), sends
``join``, then streams its VIO and its board's ranges; the server answers ``joined`` and streams its
teammates' estimates (display = the phone) at the session's rate. Inside:

- one ``TeamRuntime`` per team with a bounded inbound queue and one worker task; the worker merges the
  team's sources in time order (``TeamState``, see localization_team.py) and runs the filters in a bounded
  thread pool, so the event loop only does I/O and bookkeeping, and one team's CPU never stalls another
  team's streams;
- one ``RelativeLocalizer`` per connected phone, seeded ``phone_seed(config.seed, team, node)``;
- each session has a bounded outbox of estimate batches: a phone that stops reading loses its *oldest*
  batches (counted), and only its own writer waits on HTTP/2 flow control;
- optional MQTT bridge: local phones' VIO (at ``mqtt_vio_rate_hz``), ranges, estimates and status are
  published on ``locar/v1/{team}/{node}/...`` (estimates: each filter's own, for team fusion); other
  instances' and field devices' VIO and ranges come back in and feed the same team, and their published
  own estimates join the team's fusion (``EstimatesEvent``), so instances behind a load balancer serve
  one team together.

Error handling follows docs/protocol.md: UNAUTHENTICATED (no/unknown token), PERMISSION_DENIED (another
team, or samples about a node the session does not speak for), INVALID_ARGUMENT naming the field (bad
join; bad samples when ``invalid_sample_policy = "reject"``), FAILED_PRECONDITION (no join first),
ALREADY_EXISTS (node already connected), RESOURCE_EXHAUSTED (message over ``max_message_bytes``). With the
default policy ``"drop"``, an invalid sample (NaN, non-unit quaternion, older than the reorder window,
off the team clock) is dropped, counted and reported in a ``DROPPED`` notice naming the field; the stream
goes on. No error in one session touches another.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import logging
import math
import time
import uuid
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import grpc
from google.protobuf.message import DecodeError
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_health.v1.health import aio as health_aio
from grpc_reflection.v1alpha import reflection

from locar.clock_jumps import CLOCK_JUMP_CONFIRMATIONS, held_jump
from locar.convert import estimate_from_proto
from locar.errors import LocarInputError
from locar.transport.validate import (
    check_node_id, check_published_estimate, check_published_range, check_published_vio, check_range, check_vio,
)
from locar.v1 import envelope_pb2, localization_service_pb2 as svc_pb2, localization_service_pb2_grpc as svc_grpc
from locar.v1 import types_pb2
from locar_server import localization_convert as convert
from locar_server.auth import TokenTable, bearer_token
from locar_server.binding import NO_PORT_SHARING
from locar_server.config import ServerConfig
from locar_server.localization_procs import FilterWorkerLost
from locar_server.localization_team import EstimatePacer, EstimatesEvent, RangeEvent, TeamState, TickOutput, VioEvent, phone_seed

log = logging.getLogger(__name__)

SERVICE_NAME = svc_pb2.DESCRIPTOR.services_by_name["LocalizationService"].full_name
JOIN_TIMEOUT_S = 10.0
REMOTE_OVERFLOW_FACTOR = 8  # remote (MQTT) events held beyond a full team queue, in team queues' worth
# A remote teammate's estimate batch holds one estimate per node it tracks; a team's views hold 256 nodes.
MAX_REMOTE_ESTIMATES = 256
#: At most one DROPPED notice per session per this many seconds (the count is cumulative).
NOTICE_INTERVAL_S = 1.0


class SessionAbort(Exception):
    """Ends one session with a status code (raised inside the session's own tasks only)."""

    def __init__(self, code: grpc.StatusCode, details: str) -> None:
        super().__init__(details)
        self.code = code
        self.details = details


@dataclass
class NodeCounters:
    """Per-node counters of a team (kept after the node leaves, for GetSessionStats)."""

    vio_received: int = 0
    ranges_received: int = 0
    dropped_invalid: int = 0
    dropped_late: int = 0
    estimates_sent: int = 0
    estimates_dropped: int = 0
    last_time_s: float = 0.0
    connected: bool = False

    @property
    def dropped(self) -> int:
        return self.dropped_invalid + self.dropped_late + self.estimates_dropped


class PhoneSession:
    """One open Session stream: identity, bounded outbox, counters."""

    def __init__(self, team: str, node: str, rate_hz: float, outbox_batches: int, counters: NodeCounters,
                 site: dict[str, Any] | None = None) -> None:
        self.session_id = uuid.uuid4().hex
        self.team = team
        self.node = node
        self.rate_hz = rate_hz
        self.counters = counters
        self.outbox: collections.deque[svc_pb2.SessionResponse] = collections.deque()
        self.outbox_batches = outbox_batches
        self.wake = asyncio.Event()
        self.abort: SessionAbort | None = None
        self.finished = False
        self.latest_vio_t = -math.inf
        self.latest_range_t = -math.inf
        # per stream ("vio.time_s", "range.time_s"): a jump ahead being confirmed, (its newest time, samples)
        self.clock_jumps: dict[str, tuple[float, int]] = {}
        self.speaks_for: set[str] = {node}
        self.last_notice_wall = 0.0
        self.last_drop_reason = ""
        # FilterConfig overrides from what the join said about the site (localization_convert.site_overrides).
        self.site: dict[str, Any] = dict(site or {})

    def offer_estimates(self, response: svc_pb2.SessionResponse) -> None:
        """Queue an estimate batch; when the outbox is full the oldest batch is dropped (coalesced)."""
        estimates_waiting = sum(1 for r in self.outbox if r.HasField("estimates"))
        if estimates_waiting >= self.outbox_batches:
            for i, r in enumerate(self.outbox):
                if r.HasField("estimates"):
                    del self.outbox[i]
                    self.counters.estimates_dropped += 1
                    break
        self.outbox.append(response)
        self.wake.set()

    def offer_notice(self, notice: types_pb2.SessionNotice) -> None:
        if len(self.outbox) < self.outbox_batches + 8:  # notices are best effort, bounded too
            self.outbox.append(svc_pb2.SessionResponse(notice=notice))
            self.wake.set()

    def fail(self, abort: SessionAbort) -> None:
        if self.abort is None:
            self.abort = abort
        self.wake.set()


class TeamRuntime:
    """A team on this server: its sessions, its TeamState, its inbound queue and worker task."""

    def __init__(self, server: "LocalizationServer", team: str) -> None:
        self.server = server
        self.team = team
        config = server.config
        self.state = TeamState(
            team,
            make_localizer=self._make_localizer,
            stall_timeout_s=config.stall_timeout_s,
            remote_hold_s=config.remote_hold_s,
            max_pending_events=config.max_pending_events,
            max_catchup_ticks=config.max_catchup_ticks,
            peer_vio_rate_hz=config.peer_vio_rate_hz,
            max_lag_s=config.max_lag_s,
            max_remote_sources=config.max_remote_sources,
        )
        self.sessions: dict[str, PhoneSession] = {}
        self.counters: dict[str, NodeCounters] = {}
        self.latest_batch: dict[str, types_pb2.EstimateBatch] = {}
        self.queue: asyncio.Queue[tuple] = asyncio.Queue(maxsize=config.team_queue_items)
        # MQTT cannot be back-pressured like a phone's stream: what finds the queue full waits here (in
        # arrival order) for the loop's next pass, and only beyond this bound is it dropped and counted.
        self.remote_overflow: collections.deque[tuple] = collections.deque()
        self.remote_overflow_max = REMOTE_OVERFLOW_FACTOR * config.team_queue_items
        self.remote_dropped = 0
        self.remote_events = 0
        self.remote_clock_dropped = 0  # remote samples off the team clock (_remote_clock_ok)
        # counted by the MqttBridge for this team (its paho thread hands them over with _count_remote)
        self.remote_invalid = 0  # decoded but invalid messages (validation, malformed estimate batches)
        self.remote_fused_ignored = 0  # already fused estimates in teammates' published batches
        self.remote_undecodable = 0  # payloads on the team's topics its MQTT client could not decode
        # per remote source, with no phone to compare with: its newest accepted time, and a jump ahead of it
        # being confirmed (both bounded like the team's remote sources)
        self.remote_newest: dict[str, float] = {}
        self.remote_clock_jumps: dict[str, tuple[float, int]] = {}
        self._mqtt_last_vio: dict[str, float] = {}
        # Which ticks' own estimates go out on MQTT (in-process filters; a worker process keeps its own).
        self._estimate_pacer: EstimatePacer | None = None
        self._last_back_pressure = -math.inf
        self.last_activity = time.monotonic()
        self.started_wall = time.time()
        self.closed = False  # set by _end_team: the team is gone, its queue only drained
        # The team's filters: in this process (threads) or in one of the server's filter processes.
        self.proc = server.filter_pool.assign(team) if server.filter_pool is not None else None
        self.worker = asyncio.get_running_loop().create_task(self._work(), name=f"locar-team-{team}")

    def _make_localizer(self, node: str, **site: Any) -> Any:
        from locar.localizer import RelativeLocalizer

        return RelativeLocalizer(
            node,
            config=self.server.filter_config.replace(**site) if site else self.server.filter_config,
            seed=phone_seed(self.server.config.seed, self.team, node),
            method=self.server.config.method,
        )

    def node_counters(self, node: str) -> NodeCounters:
        counters = self.counters.get(node)
        if counters is None:
            counters = self.counters[node] = NodeCounters()
        return counters

    # -- worker ----------------------------------------------------------------------------------

    async def _work(self) -> None:
        """The team's task: ``_run`` until the team idles out; when its filters are lost (their worker
        process died or hung) or the task itself fails, the team ends here and ``_wind_down`` follows."""
        try:
            await self._run()
            return
        except FilterWorkerLost as err:
            log.error("team %s: %s; ending its %d sessions", self.team, err, len(self.sessions))
            pool = self.server.filter_pool
            pool.release(self.proc, self.team)  # the worker is gone: only the bookkeeping
            # A fresh worker first, so that the phones' reconnect finds one (with a single worker there
            # would be none); not in the filter executor, whose threads the other teams need meanwhile.
            await asyncio.get_running_loop().run_in_executor(None, pool.revive, self.proc)
            self._end_team(SessionAbort(grpc.StatusCode.UNAVAILABLE,
                                        "the team's filters were lost on the server (worker restarted); reconnect with backoff"))
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - a bug here must end the team visibly, not leave it deaf
            log.exception("team %s: its worker task failed", self.team)
            self._end_team(SessionAbort(grpc.StatusCode.INTERNAL, "the team's worker failed; see server log"))
        await self._wind_down()

    def _end_team(self, abort: SessionAbort) -> None:
        """Fail every session and forget the team: the next join of its id builds a new team."""
        self.closed = True
        if self.server.teams.get(self.team) is self:
            del self.server.teams[self.team]
        for session in list(self.sessions.values()):
            session.fail(abort)

    async def _wind_down(self) -> None:
        """After ``_end_team``: discard what still arrives until the last session has ended, so that no
        join, event or leave waits forever on a full queue nobody reads."""
        while self.sessions or not self.queue.empty():
            try:
                async with asyncio.timeout(0.1):  # not wait_for: see _run
                    await self.queue.get()
            except TimeoutError:
                pass
        self.remote_overflow.clear()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        executor = self.server.executor
        state = self.state
        while True:
            try:
                # asyncio.timeout, not wait_for: Python 3.11's wait_for returns the item when a
                # cancellation (server.stop) arrives as the get completes, and swallows the cancellation;
                # this loop then ran on until the team idled out, and stop() waited team_idle_s (60 s).
                async with asyncio.timeout(0.1):
                    item = await self.queue.get()
            except TimeoutError:
                item = None
                if not self.sessions and self.queue.empty() and not self.remote_overflow and time.monotonic() - self.last_activity > self.server.config.team_idle_s:
                    # Nobody left for a while: forget the team (no await between check and removal).
                    if self.server.teams.get(self.team) is self:
                        del self.server.teams[self.team]
                    log.info("team %s idle for %.0f s: dropped", self.team, self.server.config.team_idle_s)
                    if self.proc is not None:
                        await loop.run_in_executor(executor, self.server.filter_pool.release, self.proc, self.team)
                    return
            else:
                self.last_activity = time.monotonic()
            items = [] if item is None else [item]
            while len(items) < self.server.config.team_queue_items:
                try:
                    items.append(self.queue.get_nowait())
                except asyncio.QueueEmpty:
                    break
            while self.remote_overflow:
                items.append(self.remote_overflow.popleft())
            for kind, *args in items:
                if kind == "event":
                    source, event, local, arrival = args
                    state.push(source, event, local=local, arrival=arrival)
                    if local:
                        self._publish_event(source, event)
                elif kind == "join":
                    (session,) = args
                    if self.proc is None:
                        await loop.run_in_executor(executor, state.add_phone, session.node, session.rate_hz, session.site)
                    else:
                        state.add_local_source(session.node)
                        await loop.run_in_executor(executor, self.proc.call, "add_phone", self.team, session.node,
                                                   session.rate_hz, session.site)
                elif kind == "leave":
                    (session,) = args
                    state.remove_phone(session.node)
                    if self.proc is not None:
                        await loop.run_in_executor(executor, self.proc.call, "remove_phone", self.team, session.node)
                    self._prune_counters()
                elif kind == "static":
                    (node,) = args
                    state.declare_static(node)
                    if self.proc is not None:
                        await loop.run_in_executor(executor, self.proc.call, "declare_static", self.team, node)
            if not state.pending:
                continue
            shed_before = state.stats.shed
            events, until = state.release()
            if state.stats.shed > shed_before:
                self._notify_back_pressure(state.stats.shed)
            if not events and not state.phones and not self.sessions:
                continue
            try:
                ticks = await loop.run_in_executor(executor, self._process, events, until)
            except FilterWorkerLost:
                raise
            except Exception:  # noqa: BLE001 - a filter bug must not take the whole team down silently
                log.exception("filter update failed for team %s", self.team)
                for session in list(self.sessions.values()):
                    session.fail(SessionAbort(grpc.StatusCode.INTERNAL, "filter update failed; see server log"))
                continue
            for batch, published in ticks:
                self._deliver(batch, published)

    def _prune_counters(self) -> None:
        """Keep the stats of at most 4 x max_phones_per_team nodes (disconnected ones go first)."""
        limit = 4 * self.server.config.max_phones_per_team
        for node in [n for n in self.counters if n not in self.sessions][: max(0, len(self.counters) - limit)]:
            del self.counters[node]
            self.latest_batch.pop(node, None)

    def _notify_back_pressure(self, shed_total: int) -> None:
        """Tell the team's phones the server is shedding ranges (at most every NOTICE_INTERVAL_S x 5)."""
        now = time.monotonic()
        if now - self._last_back_pressure < 5 * NOTICE_INTERVAL_S:
            return
        self._last_back_pressure = now
        log.warning("team %s: filters behind by more than %.1f s; %d ranges shed so far", self.team, self.server.config.max_lag_s, shed_total)
        notice = types_pb2.SessionNotice(
            kind=types_pb2.NOTICE_KIND_BACK_PRESSURE,
            message=f"server overloaded: ranges older than {self.server.config.max_lag_s:g} s are shed ({shed_total} so far); lower the range or VIO rate",
            dropped_count=shed_total, time_s=time.time(),
        )
        for session in self.sessions.values():
            session.offer_notice(notice)

    def _process(self, events: list, until: float
                 ) -> list[tuple[types_pb2.EstimateBatch, types_pb2.EstimateBatch | None]]:
        """Executor side: run the filters, convert their ticks to protobuf (CPU work off the loop). Per
        tick: the batch the phone is sent (fused) and the batch to publish on MQTT (None: the tick is not
        due, or nothing publishes; ``convert.tick_batches``)."""
        if self.proc is not None:
            raw, cpu_s = self.proc.call("process", self.team, events, until, self._publish_period_s())
            self.state.filter_cpu_s += cpu_s
            return [(types_pb2.EstimateBatch.FromString(drawn),
                     None if published is None else types_pb2.EstimateBatch.FromString(published))
                    for drawn, published in raw]
        ticks: list[TickOutput] = self.state.process(events, until)
        period = self._publish_period_s()
        if period > 0.0 and self._estimate_pacer is None:
            self._estimate_pacer = EstimatePacer(period)
        pacer = self._estimate_pacer if period > 0.0 else None
        return [convert.tick_batches(tick, pacer) for tick in ticks]

    def _publish_period_s(self) -> float:
        """Data-time period of the estimates published on MQTT (0: none are)."""
        config = self.server.config
        if self.server.mqtt is None or not config.mqtt_publish_estimates:
            return 0.0
        return 1.0 / config.mqtt_estimate_rate_hz

    def _deliver(self, batch: types_pb2.EstimateBatch, published: types_pb2.EstimateBatch | None = None) -> None:
        self.latest_batch[batch.display_id] = batch
        session = self.sessions.get(batch.display_id)
        if session is not None:
            session.offer_estimates(convert.estimates_response(batch))
        bridge = self.server.mqtt
        if bridge is not None and published is not None:
            # The filter's own estimates, as a field device publishes its own and at its pace (the pacer of
            # _process): teammates elsewhere fuse them, and ignore fused ones, which would count this
            # phone's teammates twice.
            bridge.publish(self.team, batch.display_id, "estimate", envelope_pb2.Envelope(estimate_batch=published))

    def _publish_event(self, source: str, event: VioEvent | RangeEvent) -> None:
        bridge = self.server.mqtt
        if bridge is None:
            return
        if isinstance(event, VioEvent):
            last = self._mqtt_last_vio.get(source, -math.inf)
            if event.t - last < 1.0 / self.server.config.mqtt_vio_rate_hz - 1e-9 and not event.relocalized and event.tracking:
                return
            self._mqtt_last_vio[source] = event.t
            bridge.publish(self.team, source, "vio", envelope_pb2.Envelope(vio=convert.vio_sample(event)))
        else:
            bridge.publish(self.team, source, "range", envelope_pb2.Envelope(range=convert.range_sample(event)))

    # -- membership --------------------------------------------------------------------------------

    def notify_peers(self, node: str, kind: int) -> None:
        text = "joined" if kind == types_pb2.NOTICE_KIND_PEER_JOINED else "left"
        notice = types_pb2.SessionNotice(kind=kind, message=f"{node} {text}", node_id=node, time_s=time.time())
        for other in self.sessions.values():
            if other.node != node:
                other.offer_notice(notice)

    def remote_event(self, source: str, event: VioEvent | RangeEvent | EstimatesEvent) -> None:
        """An event from MQTT (loop thread). Into the team queue, or behind it when it is full; dropped and
        counted only beyond ``REMOTE_OVERFLOW_FACTOR`` queues' worth of backlog."""
        if source in self.sessions:
            return  # our own phone, echoed by the broker or another instance's stale copy
        if not self._remote_clock_ok(source, event.t):
            self.remote_clock_dropped += 1
            log.debug("team %s: dropped %s from remote %s at %.6f s: off the team clock", self.team,
                      type(event).__name__, source, event.t)
            return
        item = ("event", source, event, False, time.monotonic())
        if not self.remote_overflow:
            try:
                self.queue.put_nowait(item)
                self.remote_events += 1
                return
            except asyncio.QueueFull:
                pass
        # Behind earlier overflow (or a full queue): wait in order for the loop's next pass.
        if len(self.remote_overflow) < self.remote_overflow_max:
            self.remote_overflow.append(item)
            self.remote_events += 1
        else:
            self.remote_dropped += 1

    def _remote_clock_ok(self, source: str, t: float) -> bool:
        """A remote (MQTT) sample must keep to the team's clock as a phone's must (``_check_clock``): within
        ``max_clock_skew_s`` of the local phones' newest sample, and, with no phone to compare with, no
        further ahead of its own source's newest than that unless CLOCK_JUMP_CONFIRMATIONS samples in a
        row confirm it. One far-future stamp published on the broker would otherwise become the team
        clock, and every phone's real samples after it would be refused as off the clock."""
        skew = self.server.config.max_clock_skew_s
        local = self.state.local_clock()
        if local is not None:
            return abs(t - local) <= skew
        latest = self.remote_newest.get(source, -math.inf)
        if latest > -math.inf and t > latest + skew:
            held = held_jump(self.remote_clock_jumps.get(source), t, skew)
            if held[1] < CLOCK_JUMP_CONFIRMATIONS:
                self.remote_clock_jumps[source] = held
                return False
        self.remote_clock_jumps.pop(source, None)
        if t > latest and (source in self.remote_newest or len(self.remote_newest) < self.state.max_remote_sources):
            self.remote_newest[source] = t
        return True

    def stats(self) -> svc_pb2.GetSessionStatsResponse:
        nodes = []
        for node in sorted(self.counters):
            c = self.counters[node]
            source = self.state.sources.get(node)
            nodes.append(
                svc_pb2.NodeSessionStats(
                    node_id=node,
                    connected=node in self.sessions,
                    vio_received=c.vio_received,
                    ranges_received=c.ranges_received,
                    dropped=c.dropped + (source.shed if source is not None else 0),
                    estimates_sent=c.estimates_sent,
                    last_time_s=c.last_time_s,
                )
            )
        remote_sources = [s for s in self.state.sources.values() if not s.local]
        remote = svc_pb2.RemoteStats(
            events_received=self.remote_events,
            invalid_dropped=self.remote_invalid,
            off_clock_dropped=self.remote_clock_dropped,
            overflow_dropped=self.remote_dropped,
            source_limit_dropped=self.state.stats.remote_refused,
            ranges_shed=sum(s.shed for s in remote_sources),
            fused_estimates_ignored=self.remote_fused_ignored,
            undecodable_dropped=self.remote_undecodable,
        )
        return svc_pb2.GetSessionStatsResponse(
            team_id=self.team,
            nodes=nodes,
            filter_cpu_s=self.state.filter_cpu_s,
            session_duration_s=time.time() - self.started_wall,
            remote=remote,
        )


class LocalizationServicer(svc_grpc.LocalizationServiceServicer):
    """Converts protobuf <-> domain and delegates to the server's team runtimes."""

    def __init__(self, server: "LocalizationServer") -> None:
        self.server = server

    # -- auth helpers ------------------------------------------------------------------------------

    async def _team_of(self, context: grpc.aio.ServicerContext) -> str | None:
        """Team of the caller's token; aborts UNAUTHENTICATED. None = anonymous (dev mode)."""
        token = bearer_token(context.invocation_metadata())
        if token is None:
            if self.server.tokens.allow_anonymous:
                return None
            await context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing 'authorization: Bearer <team token>' metadata")
        team = self.server.tokens.team_for(token)
        if team is None:
            await context.abort(grpc.StatusCode.UNAUTHENTICATED, "unknown team token")
        return team

    async def _check_team(self, context: grpc.aio.ServicerContext, token_team: str | None, team_id: str, field: str) -> str:
        try:
            check_node_id(team_id, field)
        except LocarInputError as err:
            await context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(err))
        if token_team is not None and team_id != token_team:
            await context.abort(grpc.StatusCode.PERMISSION_DENIED, f"{field}: the token does not belong to team {team_id!r}")
        return team_id

    # -- unary -------------------------------------------------------------------------------------

    async def GetEstimates(self, request: svc_pb2.GetEstimatesRequest, context: grpc.aio.ServicerContext) -> svc_pb2.GetEstimatesResponse:
        token_team = await self._team_of(context)
        team = await self._check_team(context, token_team, request.team_id, "team_id")
        runtime = self.server.teams.get(team)
        batch = runtime.latest_batch.get(request.display_id) if runtime is not None else None
        if runtime is None or (request.display_id not in runtime.sessions and batch is None):
            await context.abort(grpc.StatusCode.NOT_FOUND, f"display_id: {request.display_id!r} is not a display of team {team!r}")
        if batch is None:
            batch = types_pb2.EstimateBatch(display_id=request.display_id)
        if request.target_ids:
            wanted = set(request.target_ids)
            batch = types_pb2.EstimateBatch(
                display_id=batch.display_id, time_s=batch.time_s, estimates=[e for e in batch.estimates if e.target_id in wanted]
            )
        return svc_pb2.GetEstimatesResponse(batch=batch)

    async def GetSessionStats(self, request: svc_pb2.GetSessionStatsRequest, context: grpc.aio.ServicerContext) -> svc_pb2.GetSessionStatsResponse:
        token_team = await self._team_of(context)
        team = await self._check_team(context, token_team, request.team_id, "team_id")
        runtime = self.server.teams.get(team)
        if runtime is None:
            return svc_pb2.GetSessionStatsResponse(team_id=team)
        return runtime.stats()

    # -- the session -------------------------------------------------------------------------------

    async def Session(self, request_iterator: AsyncIterator[svc_pb2.SessionRequest], context: grpc.aio.ServicerContext) -> None:
        token_team = await self._team_of(context)
        try:
            async with asyncio.timeout(JOIN_TIMEOUT_S):  # not wait_for: see TeamRuntime._run
                first = await anext(request_iterator)
        except StopAsyncIteration:
            return
        except TimeoutError:
            await context.abort(grpc.StatusCode.DEADLINE_EXCEEDED, f"no join within {JOIN_TIMEOUT_S:g} s")
        except DecodeError as err:
            await context.abort(grpc.StatusCode.INVALID_ARGUMENT, f"message: not a valid SessionRequest ({err})")
        if first.WhichOneof("message") != "join":
            await context.abort(grpc.StatusCode.FAILED_PRECONDITION, "the first message of a Session must be join")
        join = first.join
        team = await self._check_team(context, token_team, join.team_id, "join.team_id")
        try:
            check_node_id(join.node_id, "join.node_id")
            rate = self.server.clamp_rate(join.estimate_rate_hz)
            site = convert.site_overrides(join.site)
        except LocarInputError as err:
            await context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(err))
        if self.server.closing:
            await context.abort(grpc.StatusCode.UNAVAILABLE, "server is shutting down")
        if team not in self.server.teams and len(self.server.teams) >= self.server.config.max_teams:
            await context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, f"join.team_id: this server already hosts {len(self.server.teams)} teams (max_teams)")
        existing = self.server.teams.get(team)
        if existing is not None and len(existing.sessions) >= self.server.config.max_phones_per_team and join.node_id not in existing.sessions:
            await context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, f"join.team_id: team {team!r} already has {len(existing.sessions)} phones connected (max_phones_per_team)")
        runtime = self.server.team(team)
        if join.node_id in runtime.sessions:
            await context.abort(grpc.StatusCode.ALREADY_EXISTS, f"join.node_id: {join.node_id!r} already has an open session in team {team!r}")
        if join.node_id in runtime.state.static_nodes:
            await context.abort(grpc.StatusCode.ALREADY_EXISTS, f"join.node_id: {join.node_id!r} is a static tag of team {team!r} (announced by a phone); a phone needs an id of its own")
        counters = runtime.node_counters(join.node_id)
        session = PhoneSession(team, join.node_id, rate, self.server.config.outbox_batches, counters, site)
        runtime.sessions[session.node] = session
        counters.connected = True
        reader: asyncio.Task | None = None
        joined = False
        # From here on the session is registered: whatever ends the call (the client cancelling while the
        # join waits on a busy team's queue included) must unregister it, or its id could never join again.
        try:
            peers = [types_pb2.NodeAnnouncement(node_id=n, kind=types_pb2.NODE_KIND_MOBILE) for n in sorted(runtime.sessions) if n != session.node]
            await runtime.queue.put(("join", session))
            joined = True
            runtime.notify_peers(session.node, types_pb2.NOTICE_KIND_PEER_JOINED)
            if self.server.mqtt is not None:
                self.server.mqtt.team_joined(team, session.node)
            log.info("session %s: %s joined team %s at %.3g Hz", session.session_id[:8], session.node, team, rate)
            reader = asyncio.get_running_loop().create_task(self._read(session, runtime, request_iterator))
            await context.write(
                svc_pb2.SessionResponse(
                    joined=svc_pb2.SessionJoined(
                        session_id=session.session_id,
                        team_id=team,
                        node_id=session.node,
                        estimate_rate_hz=rate,
                        reorder_window_s=self.server.config.reorder_window_s,
                        max_message_bytes=self.server.config.max_message_bytes,
                        peers=peers,
                        server_time_s=time.time(),
                        site=convert.site_message(self.server.filter_config.replace(**site)),
                    )
                )
            )
            await self._write_loop(session, context)
        finally:
            if reader is not None:
                reader.cancel()
            session.finished = True
            if runtime.sessions.get(session.node) is session:
                del runtime.sessions[session.node]
            counters.connected = False
            if joined:
                try:
                    runtime.queue.put_nowait(("leave", session))
                except asyncio.QueueFull:
                    if not runtime.closed:  # an ended team's queue is only drained while sessions last
                        asyncio.get_running_loop().create_task(runtime.queue.put(("leave", session)))
                runtime.notify_peers(session.node, types_pb2.NOTICE_KIND_PEER_LEFT)
                if self.server.mqtt is not None:
                    self.server.mqtt.team_left(team, session.node)
                log.info("session %s: %s left team %s", session.session_id[:8], session.node, team)
        if session.abort is not None:
            await context.abort(session.abort.code, session.abort.details)

    async def _write_loop(self, session: PhoneSession, context: grpc.aio.ServicerContext) -> None:
        while True:
            if session.abort is not None:
                return
            if not session.outbox:
                if session.finished:
                    return
                session.wake.clear()
                await session.wake.wait()
                continue
            response = session.outbox.popleft()
            await context.write(response)
            if response.HasField("estimates"):
                session.counters.estimates_sent += 1

    async def _read(self, session: PhoneSession, runtime: TeamRuntime, request_iterator: AsyncIterator[svc_pb2.SessionRequest]) -> None:
        try:
            async for request in request_iterator:
                case = request.WhichOneof("message")
                if case == "vio":
                    event = self._accept_vio(session, runtime, request.vio)
                elif case == "range":
                    event = self._accept_range(session, runtime, request.range)
                elif case == "announcement":
                    if self._accept_announcement(session, runtime, request.announcement):
                        await runtime.queue.put(("static", request.announcement.node_id))
                    continue
                elif case == "leave":
                    break
                elif case == "join":
                    raise SessionAbort(grpc.StatusCode.FAILED_PRECONDITION, "join was already sent on this stream")
                else:
                    self._drop(session, LocarInputError("message", "empty SessionRequest"))
                    continue
                if event is not None:
                    await runtime.queue.put(("event", session.node, event, True, time.monotonic()))
        except SessionAbort as abort:
            session.fail(abort)
            return
        except asyncio.CancelledError:
            raise
        except DecodeError as err:  # bytes that are no SessionRequest: the client must hear why it was cut
            session.fail(SessionAbort(grpc.StatusCode.INVALID_ARGUMENT, f"message: not a valid SessionRequest ({err})"))
            return
        except Exception as err:  # noqa: BLE001 - the stream broke (client gone); end quietly
            log.debug("session %s: read ended: %s", session.session_id[:8], err)
        session.finished = True
        session.wake.set()

    def _drop(self, session: PhoneSession, err: LocarInputError, *, late: bool = False) -> None:
        if self.server.invalid_sample_policy == "reject":
            raise SessionAbort(grpc.StatusCode.INVALID_ARGUMENT, str(err))
        if late:
            session.counters.dropped_late += 1
        else:
            session.counters.dropped_invalid += 1
        session.last_drop_reason = str(err)
        now = time.monotonic()
        if now - session.last_notice_wall >= NOTICE_INTERVAL_S:
            session.last_notice_wall = now
            session.offer_notice(
                types_pb2.SessionNotice(
                    kind=types_pb2.NOTICE_KIND_DROPPED,
                    message=str(err),
                    dropped_count=session.counters.dropped_invalid + session.counters.dropped_late,
                    node_id=session.node,
                    time_s=time.time(),
                )
            )

    def _check_clock(self, session: PhoneSession, runtime: TeamRuntime, t: float, latest: float, field: str) -> bool:
        window = self.server.config.reorder_window_s
        if t < latest - window:
            self._drop(session, LocarInputError(field, f"{t:.6f} s is {latest - t:.3f} s older than this stream's newest sample (reorder window {window:g} s)"), late=True)
            return False
        skew = self.server.config.max_clock_skew_s
        # A jump far ahead of the stream's own clock is taken only once the samples after it confirm it: a
        # single glitched stamp would otherwise become the newest sample and make every later one "old".
        # (A phone alone in its team has no team clock to catch it.) A real pause of the app is confirmed
        # by the samples that follow it.
        if latest > -math.inf and t > latest + skew:  # (a stream's first sample has nothing to jump from)
            held = held_jump(session.clock_jumps.get(field), t, skew)
            if held[1] < CLOCK_JUMP_CONFIRMATIONS:
                session.clock_jumps[field] = held
                self._drop(session, LocarInputError(field, f"{t:.6f} s is {t - latest:.1f} s ahead of this stream's newest sample ({latest:.3f} s; max_clock_skew_s {skew:g}): dropped until {CLOCK_JUMP_CONFIRMATIONS} samples in a row confirm the jump"))
                return False
        session.clock_jumps.pop(field, None)
        team_clock = runtime.state.team_clock(exclude=session.node)
        if team_clock is not None and abs(t - team_clock) > skew:
            self._drop(session, LocarInputError(field, f"{t:.6f} s is {abs(t - team_clock):.1f} s from the team clock ({team_clock:.3f} s; max_clock_skew_s {skew:g}); every device of a team must stamp samples with one session clock"))
            return False
        return True

    def _accept_vio(self, session: PhoneSession, runtime: TeamRuntime, msg: types_pb2.VioSample) -> VioEvent | None:
        session.counters.vio_received += 1
        # Only the phone itself has VIO: the static tags it speaks for range but never move.
        if msg.node_id and msg.node_id != session.node:
            raise SessionAbort(grpc.StatusCode.PERMISSION_DENIED, f"vio.node_id: this session sends the VIO of {session.node!r}, not of {msg.node_id!r}")
        if not msg.node_id:
            msg.node_id = session.node
        try:
            check_vio(msg)
        except LocarInputError as err:
            self._drop(session, err)
            return None
        if not self._check_clock(session, runtime, msg.time_s, session.latest_vio_t, "vio.time_s"):
            return None
        session.latest_vio_t = max(session.latest_vio_t, msg.time_s)
        session.counters.last_time_s = max(session.counters.last_time_s, msg.time_s)
        return convert.vio_event(msg)

    def _accept_range(self, session: PhoneSession, runtime: TeamRuntime, msg: types_pb2.RangeSample) -> RangeEvent | None:
        session.counters.ranges_received += 1
        if msg.initiator_id not in session.speaks_for and msg.responder_id not in session.speaks_for:
            raise SessionAbort(
                grpc.StatusCode.PERMISSION_DENIED,
                f"range.initiator_id: a session may only report ranges of its own board ({session.node!r}), not {msg.initiator_id!r}-{msg.responder_id!r}",
            )
        try:
            check_range(msg)
        except LocarInputError as err:
            self._drop(session, err)
            return None
        if not self._check_clock(session, runtime, msg.time_s, session.latest_range_t, "range.time_s"):
            return None
        session.latest_range_t = max(session.latest_range_t, msg.time_s)
        session.counters.last_time_s = max(session.counters.last_time_s, msg.time_s)
        return convert.range_event(msg)

    def _accept_announcement(self, session: PhoneSession, runtime: TeamRuntime, msg: types_pb2.NodeAnnouncement) -> bool:
        """True when ``msg`` declares a new static tag (the team's filters must learn it)."""
        try:
            check_node_id(msg.node_id, "announcement.node_id")
        except LocarInputError as err:
            self._drop(session, err)
            return False
        if msg.kind != types_pb2.NODE_KIND_STATIC or msg.node_id == session.node:
            return False
        if msg.node_id in session.speaks_for:
            return False
        # A tag declared by a phone is one it may report ranges of: declaring a teammate (a phone of the
        # team, or a device whose data reached it) would let the phone forge that teammate's ranges.
        if msg.node_id in runtime.sessions or msg.node_id in runtime.state.sources:
            raise SessionAbort(grpc.StatusCode.PERMISSION_DENIED,
                               f"announcement.node_id: {msg.node_id!r} is a mobile node of team {session.team!r}, not a static tag")
        if len(session.speaks_for) > self.server.config.max_phones_per_team:
            self._drop(session, LocarInputError("announcement.node_id", f"too many static tags in one session (max {self.server.config.max_phones_per_team})"))
            return False
        # A static tag the phone's board ranges to: the phone may report its ranges.
        session.speaks_for.add(msg.node_id)
        return True


class MqttBridge:
    """The server's MQTT side: publishes local phones' data, feeds remote data into the teams."""

    def __init__(self, server: "LocalizationServer", loop: asyncio.AbstractEventLoop) -> None:
        from locar.transport.mqtt import MqttTransport

        config = server.config
        self.server = server
        self.loop = loop
        self.instance_id = server.instance_id
        self.transport = MqttTransport(
            config.broker_url or "",
            client_id=f"locar-serve-{self.instance_id}",
            username=config.broker_username,
            password=config.broker_password,
            ca_file=config.broker_ca_file,
            on_message=self._on_message,
            on_malformed=self._on_malformed,
        )
        self._teams: set[str] = set()
        self._sequence = itertools.count(1)
        self.invalid = 0
        self.fused_ignored = 0  # estimates of remote teammates already fused (not used again)

    def connect(self) -> None:
        self.transport.connect()

    def close(self) -> None:
        self.transport.close()

    def team_joined(self, team: str, node: str) -> None:
        from locar.transport.topics import subscription

        if team not in self._teams:
            self._teams.add(team)
            for kind in ("vio", "range", "estimate"):
                self.transport.subscribe(subscription(team, kind))
        self.publish_status(team, node, online=True)

    def team_left(self, team: str, node: str) -> None:
        self.publish_status(team, node, online=False)

    def publish_status(self, team: str, node: str, *, online: bool) -> None:
        from locar.transport import codec
        from locar.transport.topics import QOS, topic

        envelope = codec.status_envelope(node, online=online, team=team)
        envelope.sender_id = self.instance_id
        self.transport.publish_raw(topic(team, node, "status"), envelope.SerializeToString(), qos=QOS["status"], retain=True)

    def publish(self, team: str, node: str, kind: str, envelope: envelope_pb2.Envelope) -> None:
        envelope.team_id = team
        envelope.sender_id = self.instance_id
        envelope.sequence = next(self._sequence)
        envelope.sent_time_s = time.time()
        self.transport.publish(team, node, kind, envelope)

    def _on_message(self, message: Any) -> None:
        """paho thread: skip our own echoes, validate, hand to the event loop."""
        if message.envelope.sender_id == self.instance_id:
            return
        envelope = message.envelope
        try:
            if message.kind == "vio":
                check_published_vio(envelope.vio, message.node)
                event: VioEvent | RangeEvent = convert.vio_event(envelope.vio)
            elif message.kind == "range":
                check_published_range(envelope.range, message.node)
                event = convert.range_event(envelope.range)
            elif message.kind == "estimate":
                ignored_before = self.fused_ignored
                event = self._estimates_event(envelope, message.node)
                if self.fused_ignored > ignored_before:
                    self.loop.call_soon_threadsafe(self._count_remote, message.team, 0, self.fused_ignored - ignored_before)
                if event is None:
                    return
            else:
                return
        except LocarInputError as err:
            self.invalid += 1
            self.loop.call_soon_threadsafe(self._count_remote, message.team, 1, 0)
            log.debug("dropping invalid MQTT %s from %s/%s: %s", message.kind, message.team, message.node, err)
            return
        self.loop.call_soon_threadsafe(self.server.remote_event, message.team, message.node, event)

    def _on_malformed(self, message: Any) -> None:
        """paho thread: a payload on one of a team's topics that did not decode (the transport counts it
        in its own ``malformed`` too, with those on topics naming no team, and logs it); count it for that team."""
        self.loop.call_soon_threadsafe(self._count_remote, message.team, 0, 0, 1)

    def _count_remote(self, team: str, invalid: int, fused_ignored: int, undecodable: int = 0) -> None:
        """Loop thread: add what ``_on_message`` dropped or skipped, and what ``_on_malformed`` was told of,
        to the team's counters (GetSessionStats). ``invalid`` and ``fused_ignored`` above stay this bridge's
        totals over all teams; the transport's ``malformed`` counts the undecodable ones of all teams."""
        runtime = self.server.teams.get(team)
        if runtime is not None:
            runtime.remote_invalid += invalid
            runtime.remote_fused_ignored += fused_ignored
            runtime.remote_undecodable += undecodable

    def _estimates_event(self, envelope: envelope_pb2.Envelope, node: str) -> EstimatesEvent | None:
        """A teammate's published estimates as one event for its team's fusion, or None when it has none
        of its filter's own (fused ones, ``sources`` > 1, are skipped and counted: fusing them again would
        count that teammate's teammates twice). Raises LocarInputError for a malformed entry or a batch
        larger than a team's views can hold."""
        case = envelope.WhichOneof("payload")
        if case == "estimate":
            received = [envelope.estimate]
        elif case == "estimate_batch":
            received = list(envelope.estimate_batch.estimates)
        else:
            raise LocarInputError("envelope.payload", f"an estimate topic carries estimates, got {case!r}")
        if len(received) > MAX_REMOTE_ESTIMATES:
            raise LocarInputError("estimate_batch.estimates", f"more than {MAX_REMOTE_ESTIMATES} estimates in one batch")
        for msg in received:
            check_published_estimate(msg, node)
        own = [estimate_from_proto(msg) for msg in received if msg.sources <= 1]
        self.fused_ignored += len(received) - len(own)
        if not own:
            return None
        return EstimatesEvent(max(e.t for e in own), node, tuple(own))


class LocalizationServer:
    """The running server: gRPC server + team runtimes + filter executor + optional MQTT bridge.

    Build it with :func:`create_server`; ``await start()``, ``await stop(grace)``,
    ``await wait_for_termination()``.
    """

    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        self.invalid_sample_policy = config.invalid_sample_policy
        self.tokens = TokenTable(config.tokens, allow_anonymous=config.allow_anonymous)
        self.filter_config = config.filter_config()
        self.instance_id = config.instance_id or f"serve-{uuid.uuid4().hex[:8]}"
        self.executor = ThreadPoolExecutor(max_workers=max(config.filter_workers, config.filter_processes),
                                           thread_name_prefix="locar-filter")
        self.filter_pool: Any = None
        self.teams: dict[str, TeamRuntime] = {}
        self.mqtt: MqttBridge | None = None
        self.closing = False
        self.health = health_aio.HealthServicer()
        self.grpc_server = grpc.aio.server(options=self._channel_options())
        svc_grpc.add_LocalizationServiceServicer_to_server(LocalizationServicer(self), self.grpc_server)
        health_pb2_grpc.add_HealthServicer_to_server(self.health, self.grpc_server)
        reflection.enable_server_reflection((SERVICE_NAME, reflection.SERVICE_NAME, "grpc.health.v1.Health"), self.grpc_server)
        self.port = 0

    def _channel_options(self) -> list[tuple[str, int]]:
        c = self.config
        return [
            ("grpc.max_receive_message_length", c.max_message_bytes),
            ("grpc.max_send_message_length", 4 * 1024 * 1024),
            ("grpc.keepalive_time_ms", int(c.keepalive_time_s * 1000)),
            ("grpc.keepalive_timeout_ms", int(c.keepalive_timeout_s * 1000)),
            ("grpc.keepalive_permit_without_calls", 1),
            # Phones may ping every 10 s; faster pings are abuse (GOAWAY too_many_pings).
            ("grpc.http2.min_recv_ping_interval_without_data_ms", 10_000),
            ("grpc.http2.max_ping_strikes", 3),
            ("grpc.max_connection_idle_ms", int(c.max_connection_idle_s * 1000)),
            # A fixed receive window: without it BDP probing grows the window to megabytes and a phone
            # faster than the server buffers many seconds of samples before it notices.
            ("grpc.http2.bdp_probe", 0),
            ("grpc.http2.lookahead_bytes", c.receive_window_bytes),
            NO_PORT_SHARING,
        ]

    def bind(self, address: str) -> int:
        """Listen on ``address``; a ConfigError names a bad address, an unusable TLS file or a failed bind."""
        from locar_server.binding import add_port, check_listen_address, server_credentials

        c = self.config
        check_listen_address(address)
        credentials = None
        if c.tls_cert is not None and c.tls_key is not None:
            credentials = server_credentials(c.tls_cert, c.tls_key, c.tls_client_ca)
        port = add_port(self.grpc_server, address, credentials)
        self.port = port
        return port

    def clamp_rate(self, requested: float) -> float:
        c = self.config
        if not math.isfinite(requested) or requested < 0:
            raise LocarInputError("join.estimate_rate_hz", f"must be >= 0 (0 = server default), got {requested!r}")
        if requested == 0:
            return c.estimate_rate_hz
        return min(max(requested, c.min_estimate_rate_hz), c.max_estimate_rate_hz)

    def team(self, team: str) -> TeamRuntime:
        runtime = self.teams.get(team)
        if runtime is None:
            runtime = self.teams[team] = TeamRuntime(self, team)
        return runtime

    def remote_event(self, team: str, source: str, event: VioEvent | RangeEvent | EstimatesEvent) -> None:
        runtime = self.teams.get(team)
        if runtime is not None and runtime.sessions:
            runtime.remote_event(source, event)

    async def start(self) -> None:
        if self.config.broker_url:
            self.mqtt = MqttBridge(self, asyncio.get_running_loop())
            await asyncio.get_running_loop().run_in_executor(None, self.mqtt.connect)
        loop = asyncio.get_running_loop()
        if self.config.filter_processes > 0:
            from locar_server.localization_procs import FilterPool

            c = self.config
            self.filter_pool = await loop.run_in_executor(None, lambda: FilterPool(
                c.filter_processes, filter_config=self.filter_config, method=c.method, seed=c.seed,
                max_catchup_ticks=c.max_catchup_ticks, peer_vio_rate_hz=c.peer_vio_rate_hz,
                call_timeout_s=c.filter_process_timeout_s))
        else:
            # Compile the filter kernels (numba) before the first phone joins, not while it waits.
            await loop.run_in_executor(self.executor, self._warm_up)
        await self.grpc_server.start()
        await self.health.set("", health_pb2.HealthCheckResponse.SERVING)
        await self.health.set(SERVICE_NAME, health_pb2.HealthCheckResponse.SERVING)
        log.info("locar serve listening on port %d (%s)", self.port, "TLS" if self.config.tls_cert else "plaintext")

    def _warm_up(self) -> None:
        """Run a throw-away filter through a few VIO samples and ranges (JIT compilation, caches)."""
        from locar.localizer import RelativeLocalizer

        start = time.perf_counter()
        loc = RelativeLocalizer("warm-up-display", config=self.filter_config, seed=0, method=self.config.method)
        for k in range(40):
            t = k * 0.05
            loc.add_vio("warm-up-display", t, (0.5 * t, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            loc.add_vio("warm-up-peer", t, (3.0, 0.0, 0.3 * t), (0.0, 0.0, 0.0, 1.0))
            if k % 2:
                loc.add_range("warm-up-peer", t, 3.0)
        loc.flush()
        loc.estimates()
        log.info("filter warm-up took %.2f s", time.perf_counter() - start)

    async def stop(self, grace: float | None = None) -> None:
        """Graceful shutdown: NOT_SERVING, refuse new joins, let streams end within ``grace`` s."""
        self.closing = True
        await self.health.enter_graceful_shutdown()
        # Open streams end with UNAVAILABLE (docs/protocol.md: reconnect with backoff), not a cancellation.
        for runtime in list(self.teams.values()):
            for session in list(runtime.sessions.values()):
                session.fail(SessionAbort(grpc.StatusCode.UNAVAILABLE, "server is shutting down; reconnect with backoff"))
        await self.grpc_server.stop(self.config.grace_s if grace is None else grace)
        # Snapshot: a team whose last session ends while we wait is removed from self.teams meanwhile.
        runtimes = list(self.teams.values())
        for runtime in runtimes:
            runtime.worker.cancel()
        for runtime in runtimes:
            try:
                await runtime.worker
            except (asyncio.CancelledError, Exception):  # noqa: BLE001
                pass
        loop = asyncio.get_running_loop()
        if self.mqtt is not None:
            await loop.run_in_executor(None, self.mqtt.close)
        # The pool first: closing it kills a worker that does not answer, which frees the executor
        # thread waiting on it; then the executor's threads can be joined (off the loop: they may take
        # a moment, and the loop still serves the calls that are ending).
        if self.filter_pool is not None:
            await loop.run_in_executor(None, self.filter_pool.close)
        await loop.run_in_executor(None, lambda: self.executor.shutdown(wait=True, cancel_futures=True))

    async def wait_for_termination(self) -> None:
        await self.grpc_server.wait_for_termination()


def create_server(
    address: str = "127.0.0.1:0",
    *,
    config: ServerConfig | None = None,
    **overrides: Any,
) -> tuple[LocalizationServer, int]:
    """Build (not start) a localization server bound to ``address``; returns (server, bound port).

    Call inside a running event loop. ``overrides`` replace fields of ``config`` (e.g.
    ``tokens={"team-a": ("secret",)}``, ``broker_url="mqtt://127.0.0.1:1883"``). Tests bind port 0.
    """
    config = (config or ServerConfig()).replace(**overrides) if overrides else (config or ServerConfig())
    server = LocalizationServer(config)
    port = server.bind(address)
    return server, port


async def serve(config: ServerConfig, *, ready: Any = None) -> None:
    """Run until SIGINT/SIGTERM, then shut down gracefully (``locar serve``)."""
    import signal

    server, port = create_server(config.address, config=config)
    await server.start()
    if ready is not None:
        ready(port)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # pragma: no cover - non-main thread / Windows
            pass
    await stop.wait()
    log.info("shutting down (grace %.1f s)", config.grace_s)
    await server.stop()

