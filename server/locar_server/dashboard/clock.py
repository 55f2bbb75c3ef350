"""The dashboard's "now": the team's newest sample time, which one far-future stamp may not set. Pure.

The dashboard has no clock of its own that the team's stamps share (every device stamps with the
team's session clock), so its "now" (rates over the last few seconds, ages) is the newest sample time it
has seen. Taken as is, one stamp far ahead (a glitch, a device's broken clock, a stamp just below the
transport's time bound) would set it for good: every rate would read 0 and every age be huge.

The rule is the gRPC server's for a source's clock (``locar_server.localization``: ``_check_clock``,
``_remote_clock_ok``), with the dashboard's "now" as the clock a sample jumps from: a sample more than
``max_jump_s`` ahead of "now" is taken only when ``confirmations`` samples in a row of its source, each
no earlier than the one before and no more than ``max_jump_s`` after it, confirm the jump (a device that
really restarted its clock); until then it is refused (the caller drops and counts it). A sample behind
"now", however far, never moves it back. The very first sample has nothing to jump from and is taken.
"""

from __future__ import annotations

import math

# The window and the confirmations are the server's and the estimator's: one rule (locar.clock_jumps).
from locar.clock_jumps import CLOCK_JUMP_CONFIRMATIONS, MAX_CLOCK_JUMP_S, held_jump

#: Sources with a jump being confirmed that are remembered (node ids on a broker are cheap to invent);
#: beyond it the longest-held is forgotten.
MAX_HELD_SOURCES = 256


class TeamClock:
    """Newest accepted sample time of a team, guarded against unconfirmed jumps ahead. Not thread-safe."""

    def __init__(self, *, max_jump_s: float = MAX_CLOCK_JUMP_S, confirmations: int = CLOCK_JUMP_CONFIRMATIONS,
                 max_held_sources: int = MAX_HELD_SOURCES) -> None:
        if not (math.isfinite(max_jump_s) and max_jump_s > 0):
            raise ValueError(f"max_jump_s must be finite and > 0, got {max_jump_s!r}")
        if confirmations < 1 or max_held_sources < 1:
            raise ValueError("confirmations and max_held_sources must be >= 1")
        self.max_jump_s = float(max_jump_s)
        self.confirmations = int(confirmations)
        self.max_held_sources = int(max_held_sources)
        self.now: float | None = None  # None until the first sample
        # source -> (its newest held time, samples in a row) for a jump ahead being confirmed
        self._held: dict[str, tuple[float, int]] = {}

    def is_jump(self, t: float) -> bool:
        """True when a sample at ``t`` would be a jump ahead of "now"."""
        return self.now is not None and t > self.now + self.max_jump_s

    def offer(self, source: str, t: float) -> bool:
        """A sample (or one message's newest sample) of ``source`` stamped ``t`` (finite): True if it is
        taken ("now" moves to ``t`` when it is newer), False if it is an unconfirmed jump ahead."""
        if self.is_jump(t):
            held = held_jump(self._held.pop(source, None), t, self.max_jump_s)
            if held[1] < self.confirmations:
                if len(self._held) >= self.max_held_sources:
                    del self._held[next(iter(self._held))]
                self._held[source] = held
                return False
        self._held.pop(source, None)
        if self.now is None or t > self.now:
            self.now = t
        return True

    @property
    def held_sources(self) -> int:
        """Sources with a jump ahead being confirmed."""
        return len(self._held)
