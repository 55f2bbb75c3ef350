"""``locar serve --processes``: a filter worker process that dies or hangs costs its own teams their
filters (their sessions end with UNAVAILABLE and they can join again at once), never the other teams,
and never a hung server or shutdown. Real worker processes, killed and stopped with real signals."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

import grpc
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from phones import PhoneClient, team_streams  # noqa: E402

from locar_server.localization import create_server  # noqa: E402

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs POSIX signals")

TOKENS = {"team-a": ("token-a",), "team-b": ("token-b",)}


def _sample_time(request) -> float:
    """A VIO sample's or a range's time (a resumed stream may start on either: the unset ``vio`` of a
    range request reads 0.0, and the pump then slept for a quarter of the data's clock)."""
    return request.vio.time_s if request.HasField("vio") else request.range.time_s


class Team:
    """Two phones of one team streaming a synthetic walk at 4x real time, reading everything.

    ``pause`` stops the writing between two messages; the failure is then provoked with a few samples
    and the test waits, not writing, for the sessions' end. (A Python client whose write races the
    server's end of the call reports INTERNAL "Internal error from Core" for its own failed write instead
    of the status the server sent: see docs/protocol.md.)"""

    def __init__(self, port: int, team: str, nodes: tuple[str, str], seed: int) -> None:
        self.port, self.team, self.nodes = port, team, nodes
        self.stream = team_streams(list(nodes), 200.0, seed=seed)  # 50 s of wall time at 4x
        self.position = 0  # next request of the stream to send
        self.clients: list[PhoneClient] = []
        self.task: asyncio.Task | None = None
        self.hold = False

    async def connect(self) -> None:
        """Join (again) and stream on from where the last connection stopped."""
        token = TOKENS[self.team][0]
        self.clients = [PhoneClient(f"127.0.0.1:{self.port}", self.team, n, token) for n in self.nodes]
        for client in self.clients:
            await client.join()
        self.hold = False
        self.task = asyncio.get_running_loop().create_task(self._pump())

    async def _pump(self) -> None:
        loop = asyncio.get_running_loop()
        start, t0 = loop.time(), _sample_time(self.stream[self.position][1])
        by_node = {c.node: c for c in self.clients}
        while not self.hold and self.position < len(self.stream):
            node, request = self.stream[self.position]
            wait = start + (_sample_time(request) - t0) / 4.0 - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            await by_node[node].send(request)
            self.position += 1

    async def pause(self) -> None:
        self.hold = True
        await self.task

    async def send_next(self, count: int) -> None:
        """Send the next ``count`` requests at once (the pump paused)."""
        by_node = {c.node: c for c in self.clients}
        for node, request in self.stream[self.position:self.position + count]:
            await by_node[node].send(request)
        self.position += count

    async def receives(self, batches: int = 3, timeout: float = 30.0) -> None:
        """Both phones get ``batches`` more estimate batches with their teammate in them."""
        loop = asyncio.get_running_loop()
        before = [len(c.batches) for c in self.clients]
        deadline = loop.time() + timeout
        while any(len(c.batches) < b + batches for c, b in zip(self.clients, before)):
            assert loop.time() < deadline, f"{self.team} stopped receiving estimates"
            for c in self.clients:
                assert not c.call.done(), f"{self.team}/{c.node}'s session ended: {await c.call.code()}"
            await asyncio.sleep(0.02)
        assert all(c.batches[-1].estimates for c in self.clients)

    async def ended(self, timeout: float) -> list[tuple[grpc.StatusCode, str]]:
        """Wait for both sessions to end; their (code, details)."""
        out = []
        for client in self.clients:
            code = await asyncio.wait_for(client.status(), timeout)
            out.append((code, await client.call.details()))
        return out

    async def close(self) -> None:
        if self.task is not None and not self.task.done():
            await self.pause()
        for client in self.clients:
            await client.close()


def run(coro, timeout: float = 240.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def stop_quickly(server) -> None:
    """``server.stop`` within seconds. Python 3.11's asyncio.wait_for swallows a cancellation that
    arrives as the awaited queue get completes; the team task polled its queue with it, so about one
    stop in three after phones had left waited for the team to idle out (team_idle_s, 60 s)."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    await server.stop(0.5)
    assert loop.time() - start < 15, f"stop took {loop.time() - start:.1f} s"


def test_a_killed_worker_ends_only_its_teams_sessions_and_they_can_join_again():
    async def main():
        server, port = create_server("127.0.0.1:0", tokens=TOKENS, filter_processes=2)
        await server.start()
        a = Team(port, "team-a", ("alice", "bob"), seed=5)
        b = Team(port, "team-b", ("carol", "dave"), seed=6)
        try:
            await a.connect()
            await b.connect()
            await a.receives()
            await b.receives()
            proc_a, proc_b = server.teams["team-a"].proc, server.teams["team-b"].proc
            assert proc_a is not proc_b  # one team per worker: the fewest-teams rule
            await a.pause()
            os.kill(proc_a.process.pid, signal.SIGKILL)
            await a.send_next(40)  # the team's next update finds its worker gone
            ends = await a.ended(timeout=20)
            assert all(code == grpc.StatusCode.UNAVAILABLE and "filters were lost" in details for code, details in ends), ends
            # The other worker's team never noticed.
            await b.receives(batches=5)
            # Team a joins again (the phones' reconnect) and is served by a fresh worker in the lost one's slot.
            await a.close()
            await a.connect()
            await a.receives()
            assert server.filter_pool.lost_workers == 1
            fresh = server.teams["team-a"].proc
            assert fresh is not proc_a and fresh.lost is None and fresh.process.is_alive()
            await b.receives()
        finally:
            await a.close()
            await b.close()
            await stop_quickly(server)

    run(main())


def test_a_hung_worker_is_killed_after_the_timeout_and_a_stop_never_waits_on_one():
    async def main():
        server, port = create_server("127.0.0.1:0", tokens=TOKENS, filter_processes=1, filter_process_timeout_s=2.0)
        await server.start()
        loop = asyncio.get_running_loop()
        a = Team(port, "team-a", ("alice", "bob"), seed=5)
        try:
            await a.connect()
            await a.receives()
            proc = server.teams["team-a"].proc
            await a.pause()
            os.kill(proc.process.pid, signal.SIGSTOP)
            start = loop.time()
            await a.send_next(40)
            ends = await a.ended(timeout=20)
            assert all(code == grpc.StatusCode.UNAVAILABLE for code, _ in ends), ends
            # The call waited its 2 s, not forever; the stopped worker was killed (SIGKILL works on it).
            assert loop.time() - start < 12
            assert proc.lost is not None and "did not answer" in proc.lost
            await loop.run_in_executor(None, proc.process.join, 10)
            assert not proc.process.is_alive()
            # The revived worker serves the team when it joins again.
            await a.close()
            await a.connect()
            await a.receives()
            assert server.filter_pool.lost_workers == 1
        finally:
            await a.close()
            await stop_quickly(server)

    run(main())


def test_stop_does_not_hang_on_a_worker_stopped_in_the_middle_of_an_update():
    async def main():
        # The default 30 s call timeout: the stop itself must not wait for it.
        server, port = create_server("127.0.0.1:0", tokens=TOKENS, filter_processes=1)
        await server.start()
        loop = asyncio.get_running_loop()
        a = Team(port, "team-a", ("alice", "bob"), seed=5)
        await a.connect()
        await a.receives()
        worker = server.filter_pool.processes[0]
        await a.pause()
        os.kill(worker.process.pid, signal.SIGSTOP)
        await a.send_next(40)
        await asyncio.sleep(0.5)  # the team's next update is now waiting on the stopped worker
        start = loop.time()
        await server.stop(0.5)
        assert loop.time() - start < 10
        ends = await a.ended(timeout=5)
        assert all(code == grpc.StatusCode.UNAVAILABLE and "shutting down" in details for code, details in ends), ends
        assert not worker.process.is_alive()
        await a.close()

    run(main())
