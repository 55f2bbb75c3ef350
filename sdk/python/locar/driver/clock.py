"""Mapping a board's clock (seconds since its boot) onto the host clock.

A report reaches the host ``latency >= 0`` after the board stamped it, so every sample gives an upper
bound ``host - board`` on the clock offset; the smallest bound in a sliding window is the estimate
(robust to USB/BLE scheduling jitter, which only ever adds delay). Crystal drift (tens of ppm) moves
the true offset slowly; a window of ``window_s`` seconds follows it with an error of at most
``drift * window_s`` (50 ppm x 30 s = 1.5 ms). A board time that goes backwards by more than
``reboot_threshold_s`` means the board rebooted: the window restarts and the caller is told.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass
class BoardClock:
    window_s: float = 30.0
    reboot_threshold_s: float = 1.0
    reboots: int = 0
    _samples: deque = field(default_factory=deque)  # (host_time, offset bound), increasing host time
    _minima: deque = field(default_factory=deque)  # monotone deque of candidate minima
    _last_board: float | None = None

    def observe(self, board_time_s: float, host_time_s: float) -> bool:
        """Add one (board, host) pair; returns True when this sample revealed a reboot."""
        rebooted = False
        if self._last_board is not None and board_time_s < self._last_board - self.reboot_threshold_s:
            self.reset()
            self.reboots += 1
            rebooted = True
        self._last_board = board_time_s
        bound = host_time_s - board_time_s
        self._samples.append((host_time_s, bound))
        while self._minima and self._minima[-1][1] >= bound:
            self._minima.pop()
        self._minima.append((host_time_s, bound))
        horizon = host_time_s - self.window_s
        while self._samples and self._samples[0][0] < horizon:
            self._samples.popleft()
        while self._minima and self._minima[0][0] < horizon:
            self._minima.popleft()
        return rebooted

    def reset(self) -> None:
        self._samples.clear()
        self._minima.clear()
        self._last_board = None

    @property
    def offset_s(self) -> float | None:
        """Current estimate of ``host - board`` (None before the first sample)."""
        return self._minima[0][1] if self._minima else None

    def to_host(self, board_time_s: float) -> float | None:
        offset = self.offset_s
        return None if offset is None else board_time_s + offset
