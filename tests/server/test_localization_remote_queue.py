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
