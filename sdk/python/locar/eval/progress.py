"""A one-line progress bar for long evaluations, drawn on stderr only when stderr is a terminal
(so logs, pipes and CI output stay clean)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Callable ``bar(label, fraction)``; redraws at most every 0.2 s; :meth:`close` ends the line."""

    def __init__(self, stream: TextIO | None = None, width: int = 30, enabled: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(isatty and isatty()) if enabled is None else enabled
        self._last = 0.0
        self._drawn = False
        self._started = time.monotonic()

    def __call__(self, label: str, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if fraction < 1.0 and now - self._last < 0.2:
            return
        self._last = now
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(round(fraction * self.width))
        elapsed = now - self._started
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{label:<12} [{bar}] {100 * fraction:5.1f}%  {elapsed:6.0f} s")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
