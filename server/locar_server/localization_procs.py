"""Filter worker processes of ``locar serve`` (``filter_processes`` > 0): one instance, several cores.

The numba kernels of the estimator hold the GIL, so filter threads of one Python process never run in
parallel. With ``filter_processes = N`` the server starts N worker processes (``spawn``: no fork of a
process that runs gRPC threads); each team's phone filters live in one worker, chosen when the team
appears (the worker with the fewest teams). The event loop keeps the merge (watermark, ordering,
shedding) and sends each released batch to the team's worker, which runs exactly the calls the in-process
path runs (``PhoneFilter.feed``) and answers with serialized ``EstimateBatch``es: estimates stay
bit-identical to the in-process path and to an offline ``RelativeLocalizer``.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from typing import Any

log = logging.getLogger(__name__)

START_TIMEOUT_S = 120.0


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
                 peer_vio_rate_hz: float) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main, name=f"locar-filter-{index}", daemon=True,
            args=(child, filter_config, method, seed, max_catchup_ticks, peer_vio_rate_hz),
        )
        self.process.start()
        child.close()
        self.lock = threading.Lock()
        self.teams = 0

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        if not self.conn.poll(timeout_s):
            raise RuntimeError(f"filter process {self.process.name} did not start within {timeout_s:g} s")
        status, value = self.conn.recv()
        if status != "ok":
            raise RuntimeError(f"filter process {self.process.name} failed to start: {value}")

    def call(self, op: str, *args: Any) -> Any:
        with self.lock:
            self.conn.send((op, args))
            status, value = self.conn.recv()
        if status != "ok":
            raise RuntimeError(f"filter process {self.process.name}: {value}")
        return value

    def close(self, timeout_s: float = 5.0) -> None:
        try:
            self.call("stop")
        except (EOFError, OSError, RuntimeError, BrokenPipeError):
            pass
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout_s)


class FilterPool:
    """N filter processes; ``assign(team)`` picks the one with the fewest teams."""

    def __init__(self, count: int, *, filter_config: Any, method: str, seed: int, max_catchup_ticks: int,
                 peer_vio_rate_hz: float) -> None:
        start = time.monotonic()
        self.processes = [FilterProcess(i, filter_config, method, seed, max_catchup_ticks, peer_vio_rate_hz) for i in range(count)]
        try:
            for proc in self.processes:
                proc.wait_ready()
        except Exception:
            self.close()
            raise
        log.info("%d filter processes ready in %.1f s", count, time.monotonic() - start)

    def assign(self, team: str) -> FilterProcess:
        proc = min(self.processes, key=lambda p: p.teams)
        proc.teams += 1
        return proc

    def release(self, proc: FilterProcess, team: str) -> None:
        proc.teams = max(0, proc.teams - 1)
        try:
            proc.call("drop_team", team)
        except (EOFError, OSError, RuntimeError):
            pass

    def close(self) -> None:
        for proc in self.processes:
            proc.close()
