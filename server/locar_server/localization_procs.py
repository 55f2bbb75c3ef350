"""Filter worker processes of ``locar serve`` (``filter_processes`` > 0): one instance, several cores.

The numba kernels of the estimator hold the GIL, so filter threads of one Python process never run in
parallel. With ``filter_processes = N`` the server starts N worker processes (``spawn``: no fork of a
process that runs gRPC threads); each team's phone filters live in one worker, chosen when the team
appears (the worker with the fewest teams). The event loop keeps the merge (watermark, ordering,
shedding) and sends each released batch to the team's worker, which runs exactly the calls the in-process
path runs (``PhoneFilter.feed``) and answers with serialized ``EstimateBatch``es: estimates stay
bit-identical to the in-process path and to an offline ``RelativeLocalizer``.

A worker can die (killed, out of memory) or hang (stopped, a runaway kernel). Every call waits at most
``call_timeout_s`` for its answer and checks that the worker is alive while it waits; a worker that is
gone or silent is killed, and the call raises :class:`FilterWorkerLost`. The pool then starts a fresh
worker in its slot for the teams that come next; the teams that were on the lost one have lost their
filters' state, so the server ends their sessions with UNAVAILABLE (the phones reconnect and start
again, docs/protocol.md).
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from typing import Any

from locar.errors import LocarError

log = logging.getLogger(__name__)

START_TIMEOUT_S = 120.0
#: How often a waiting call checks that its worker is still alive.
LIVENESS_POLL_S = 0.2


class FilterWorkerLost(LocarError):
    """A filter worker process died or stopped answering; the teams it held have lost their filters."""


def _worker_main(conn: Any, filter_config: Any, method: str, seed: int, max_catchup_ticks: int,
                 peer_vio_rate_hz: float) -> None:
    """Worker loop: (op, args) requests on ``conn``, ("ok", value) or ("error", text) answers."""
    from locar.localizer import RelativeLocalizer
    from locar_server import localization_convert as convert
    from locar_server.localization_team import EstimatePacer, TeamState, phone_seed

    teams: dict[str, TeamState] = {}
    pacers: dict[str, EstimatePacer] = {}

    def team_state(team: str) -> TeamState:
        state = teams.get(team)
        if state is None:
            def make(node: str, _team: str = team, **site: Any) -> Any:
                config = filter_config.replace(**site) if site else filter_config
                return RelativeLocalizer(node, config=config, seed=phone_seed(seed, _team, node), method=method)

            state = teams[team] = TeamState(team, make_localizer=make, max_catchup_ticks=max_catchup_ticks,
                                            peer_vio_rate_hz=peer_vio_rate_hz)
        return state

    # Warm the JIT before answering "ready" (the same throw-away run as the in-process warm-up).
    warm = RelativeLocalizer("warm-up-display", config=filter_config, seed=0, method=method)
    for k in range(40):
        t = k * 0.05
        warm.add_vio("warm-up-display", t, (0.5 * t, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        warm.add_vio("warm-up-peer", t, (3.0, 0.0, 0.3 * t), (0.0, 0.0, 0.0, 1.0))
        if k % 2:
            warm.add_range("warm-up-peer", t, 3.0)
    warm.flush()
    warm.estimates()
    conn.send(("ok", "ready"))
    while True:
        try:
            op, args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            if op == "stop":
                conn.send(("ok", None))
                return
            if op == "add_phone":
                team, node, rate_hz, site = args
                team_state(team).add_phone(node, rate_hz, site)
                value: Any = None
            elif op == "remove_phone":
                team, node = args
                team_state(team).remove_phone(node)
                value = None
            elif op == "declare_static":
                team, node = args
                team_state(team).declare_static(node)
                value = None
            elif op == "drop_team":
                (team,) = args
                teams.pop(team, None)
                pacers.pop(team, None)
                value = None
            elif op == "process":
                team, events, until, publish_period_s = args
                state = team_state(team)
                pacer = None
                if publish_period_s > 0.0:
                    pacer = pacers.get(team)
                    if pacer is None:
                        pacer = pacers[team] = EstimatePacer(publish_period_s)
                cpu = state.filter_cpu_s
                ticks = state.process(events, until)
                batches = [convert.tick_batches(t, pacer) for t in ticks]
                value = ([(drawn.SerializeToString(), None if published is None else published.SerializeToString())
                          for drawn, published in batches], state.filter_cpu_s - cpu)
            else:
                raise ValueError(f"unknown op {op!r}")
            conn.send(("ok", value))
        except Exception as err:  # noqa: BLE001 - reported to the server, which fails the team's sessions
            conn.send(("error", f"{type(err).__name__}: {err}"))


class FilterProcess:
    """One worker process and its pipe. ``call`` blocks (run it in an executor thread)."""

    def __init__(self, index: int, filter_config: Any, method: str, seed: int, max_catchup_ticks: int,
                 peer_vio_rate_hz: float, call_timeout_s: float = 30.0) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.index = index
        self.call_timeout_s = call_timeout_s
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main, name=f"locar-filter-{index}", daemon=True,
            args=(child, filter_config, method, seed, max_catchup_ticks, peer_vio_rate_hz),
        )
        self.process.start()
        child.close()
        self.lock = threading.Lock()
        self.teams = 0
        # Set once the worker is found dead or hung; never cleared (the pool replaces the object).
        self.lost: str | None = None

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        try:
            ready = self.conn.poll(timeout_s)
            answer = self.conn.recv() if ready else None
        except (EOFError, OSError) as err:
            raise RuntimeError(f"filter process {self.process.name} died while starting: {err}") from err
        if answer is None:
            raise RuntimeError(f"filter process {self.process.name} did not start within {timeout_s:g} s")
        status, value = answer
        if status != "ok":
            raise RuntimeError(f"filter process {self.process.name} failed to start: {value}")

    def call(self, op: str, *args: Any) -> Any:
        """Run ``op`` in the worker and return its value. A filter error in the worker raises
        RuntimeError (the worker lives on); a dead or silent worker raises FilterWorkerLost."""
        with self.lock:
            if self.lost is not None:
                raise FilterWorkerLost(self.lost)
            try:
                self.conn.send((op, args))
                answer = self._wait_answer(op)
            except (EOFError, OSError) as err:  # BrokenPipeError included: the worker's end is gone
                answer = None
                self._mark_lost(f"filter process {self.process.name} died during {op!r} ({type(err).__name__})")
            if answer is None:
                assert self.lost is not None
                raise FilterWorkerLost(self.lost)
        status, value = answer
        if status != "ok":
            raise RuntimeError(f"filter process {self.process.name}: {value}")
        return value

    def _wait_answer(self, op: str) -> tuple[str, Any] | None:
        """The worker's answer, or None (and the worker marked lost) when it dies or times out."""
        deadline = time.monotonic() + self.call_timeout_s
        while not self.conn.poll(LIVENESS_POLL_S):
            if not self.process.is_alive():
                self._mark_lost(f"filter process {self.process.name} died during {op!r} (exit code {self.process.exitcode})")
                return None
            if time.monotonic() > deadline:
                self._mark_lost(f"filter process {self.process.name} did not answer {op!r} within {self.call_timeout_s:g} s")
                return None
        return self.conn.recv()

    def _mark_lost(self, reason: str) -> None:
        self.lost = reason
        log.error("%s; killing it", reason)
        self.kill()

    def kill(self) -> None:
        """SIGKILL (works on a stopped process too, which SIGTERM does not) and reap."""
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5.0)

    def close(self, timeout_s: float = 5.0) -> None:
        """Ask the worker to stop; kill it when it does not, or when a call holds the pipe."""
        if self.lost is None and self.lock.acquire(timeout=1.0):
            try:
                self.conn.send(("stop", ()))
                if self.conn.poll(timeout_s):
                    self.conn.recv()
            except (EOFError, OSError):
                pass
            finally:
                self.lock.release()
            self.process.join(timeout_s)
        # A worker busy in a call (its thread holds the lock) or deaf to "stop": killing it ends the call's
        # wait with EOF, so the thread waiting in call() returns (FilterWorkerLost) instead of hanging.
        if self.process.is_alive():
            self.lost = self.lost or f"filter process {self.process.name} closed"
            self.kill()
        # Close our end only when no call is still reading it (closing a descriptor another thread polls
        # could hand the number to a new file).
        if self.lock.acquire(timeout=2.0):
            try:
                self.conn.close()
            finally:
                self.lock.release()


class FilterPool:
    """N filter processes; ``assign(team)`` picks the live one with the fewest teams, ``revive`` replaces
    a lost one."""

    def __init__(self, count: int, *, filter_config: Any, method: str, seed: int, max_catchup_ticks: int,
                 peer_vio_rate_hz: float, call_timeout_s: float = 30.0) -> None:
        start = time.monotonic()
        self._spawn_args = (filter_config, method, seed, max_catchup_ticks, peer_vio_rate_hz, call_timeout_s)
        self._lock = threading.Lock()
        self.closed = False
        self.lost_workers = 0
        self.processes = [self._spawn(i) for i in range(count)]
        try:
            for proc in self.processes:
                proc.wait_ready()
        except Exception:
            self.close()
            raise
        log.info("%d filter processes ready in %.1f s", count, time.monotonic() - start)

    def _spawn(self, index: int) -> FilterProcess:
        return FilterProcess(index, *self._spawn_args)

    def assign(self, team: str) -> FilterProcess:
        """The worker for a new team: the live one with the fewest teams (a lost one only when every
        worker is lost and none could be restarted; the team's first call then fails and ends its
        sessions)."""
        live = [p for p in self.processes if p.lost is None and p.process.is_alive()] or self.processes
        proc = min(live, key=lambda p: p.teams)
        proc.teams += 1
        return proc

    def release(self, proc: FilterProcess, team: str) -> None:
        proc.teams = max(0, proc.teams - 1)
        if proc.lost is not None:
            return  # nothing left in it to drop (and no call: this may run on the event loop)
        try:
            proc.call("drop_team", team)
        except (EOFError, OSError, RuntimeError, FilterWorkerLost):
            pass

    def revive(self, proc: FilterProcess) -> None:
        """Replace a lost worker with a fresh one in its slot (blocking: spawn + JIT warm-up, seconds).
        Every team of the lost worker asks; the first starts the replacement, the others wait for it."""
        with self._lock:
            if self.closed or proc.lost is None or self.processes[proc.index] is not proc:
                return
            self.lost_workers += 1
            fresh = self._spawn(proc.index)
            try:
                fresh.wait_ready()
            except RuntimeError:
                log.exception("could not restart filter process %d", proc.index)
                fresh.close()
                return
            if self.closed:  # the server stopped while the replacement started
                fresh.close()
                return
            self.processes[proc.index] = fresh
            log.warning("filter process %d restarted (%d lost so far)", proc.index, self.lost_workers)

    def close(self) -> None:
        # Not under the lock: a restart in progress holds it for seconds, and sees ``closed`` after.
        self.closed = True
        for proc in list(self.processes):
            proc.close()
