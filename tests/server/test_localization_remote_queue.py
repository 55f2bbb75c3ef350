"""Remote (MQTT) events that find a team's queue full wait behind it instead of being dropped.

MQTT cannot be back-pressured the way a phone's gRPC stream is; before this, a busy team loop dropped a
teammate's samples arriving from another instance (measured: 95 of 400 in a two-instance test run on a
slow machine), and that teammate's estimates stopped converging."""

from __future__ import annotations

import asyncio

from locar_server.localization import REMOTE_OVERFLOW_FACTOR, create_server
from locar_server.localization_team import VioEvent

QUEUE = 4


def test_a_burst_beyond_the_team_queue_waits_in_order_and_only_an_absurd_backlog_is_dropped():
    async def main():
        server, _port = create_server("127.0.0.1:0", tokens={"team-a": ("token-a",)}, team_queue_items=QUEUE)
        await server.start()
        try:
            runtime = server.team("team-a")
            bound = QUEUE + REMOTE_OVERFLOW_FACTOR * QUEUE
            # One loop tick, no await: the team's worker cannot drain anything meanwhile.
            for i in range(bound + 3):
                runtime.remote_event("carol", VioEvent(0.1 * i, "carol", (0.01 * i, 1.3, 0.0), (0.0, 0.0, 0.0, 1.0)))
            held = runtime.queue.qsize(), len(runtime.remote_overflow)
            counted = runtime.remote_events, runtime.remote_dropped
            order = [item[2].t for item in runtime.remote_overflow]
            for _ in range(50):  # the worker drains the queue and the overflow on its next passes
                await asyncio.sleep(0.02)
                if runtime.queue.empty() and not runtime.remote_overflow:
                    break
            drained = runtime.queue.qsize(), len(runtime.remote_overflow)
        finally:
            await server.stop(0.2)
        return bound, held, counted, order, drained

    bound, held, counted, order, drained = asyncio.run(asyncio.wait_for(main(), 30))
    assert held == (QUEUE, bound - QUEUE)
    assert counted == (bound, 3)  # accepted up to the bound, the rest dropped and counted
    assert order == sorted(order)  # the overflow keeps arrival order
    assert drained == (0, 0)


def test_a_far_future_remote_stamp_is_dropped_and_cannot_set_the_team_clock():
    """Found by a QA pass: one VIO stamped 1e9 s published on the broker became the team clock, and
    both connected phones' real samples were then refused as off it. A remote sample must keep within
    max_clock_skew_s of the local phones' clock; with no phone to compare with, a jump ahead of its own
    source needs CLOCK_JUMP_CONFIRMATIONS samples in a row."""
    from locar_server.localization import CLOCK_JUMP_CONFIRMATIONS

    def vio(node, t):
        return VioEvent(t, node, (0.0, 1.3, 0.0), (0.0, 0.0, 0.0, 1.0))

    async def drain(runtime):
        for _ in range(50):
            await asyncio.sleep(0.02)
            if runtime.queue.empty() and not runtime.remote_overflow:
                return

    async def main():
        server, _port = create_server("127.0.0.1:0", tokens={"team-a": ("token-a",), "team-b": ("token-b",)})
        await server.start()
        try:
            # a phone of team-a is streaming at t = 100 s
            runtime = server.team("team-a")
            runtime.state.add_local_source("alice")
            runtime.state.push("alice", vio("alice", 100.0), local=True)
            runtime.remote_event("mallory", vio("mallory", 1e9))
            runtime.remote_event("carol", vio("carol", 100.2))
            with_phone = runtime.remote_clock_dropped, runtime.queue.qsize()
            # team-b has no phone here: carol's own clock is the reference
            lone = server.team("team-b")
            lone.remote_event("carol", vio("carol", 100.0))
            await drain(lone)
            for k in range(CLOCK_JUMP_CONFIRMATIONS):
                lone.remote_event("carol", vio("carol", 1e9 + k))
            confirmed = lone.remote_clock_dropped, lone.queue.qsize()
            lone.remote_event("dave", vio("dave", 5.0))
            lone.remote_event("carol", vio("carol", 5e9))  # a lone glitch after the confirmed jump
            lone.remote_event("carol", vio("carol", 1e9 + 5))
        finally:
            await server.stop(0.2)
        return with_phone, confirmed, lone.remote_clock_dropped

    with_phone, confirmed, lone_dropped = asyncio.run(asyncio.wait_for(main(), 30))
    assert with_phone == (1, 1)  # mallory's stamp dropped, carol's queued
    assert confirmed == (CLOCK_JUMP_CONFIRMATIONS - 1, 1)  # the jump taken on its third sample
    assert lone_dropped == CLOCK_JUMP_CONFIRMATIONS  # and one more: the 5e9 glitch
