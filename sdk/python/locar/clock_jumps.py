"""The rule for a time stamp far ahead of a session clock, shared by everything that keeps one: the
estimator (``RelativeLocalizer``), the gRPC server (a phone's streams, remote sources) and the dashboard.
Pure, no I/O.

One glitched stamp far ahead (a broken clock, a corrupted message) would become the newest time, and
every real sample after it would look hours old. A real jump (an app paused, a device that restarted its
clock) is followed by more samples on the new clock. So a sample more than a window ahead is taken only
when CLOCK_JUMP_CONFIRMATIONS samples in a row confirm it, each no earlier than the one before and at
most the window after it; until then it is dropped and counted by the caller.
"""

from __future__ import annotations

#: A sample this far ahead of the clock it is checked against, s, is a jump (the server's default
#: ``max_clock_skew_s``; the estimator's and the dashboard's window).
MAX_CLOCK_JUMP_S = 30.0
#: Samples in a row a jump needs before it is taken.
CLOCK_JUMP_CONFIRMATIONS = 3


def held_jump(held: tuple[float, int] | None, t: float, window_s: float) -> tuple[float, int]:
    """The jump being confirmed once a sample at ``t`` (itself a jump ahead) is seen: ``(t, samples in a
    row)``. ``held`` is the one before (None: none); ``t`` continues it when it is no earlier than its
    newest time and at most ``window_s`` after it, and starts a new count otherwise. The jump is taken
    when the count reaches CLOCK_JUMP_CONFIRMATIONS."""
    count = held[1] + 1 if held is not None and held[0] <= t <= held[0] + window_s else 1
    return t, count
