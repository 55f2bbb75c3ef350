"""Per-pair statistics of a live range stream, for ``locar device ranges``' table."""

from __future__ import annotations

from collections import defaultdict, deque
from dataclasses import dataclass, field

import numpy as np

from locar.driver.base import RangeReading


@dataclass
class _Pair:
    count: int = 0
    last_m: float = float("nan")
    last_t: float = float("nan")
    rssi: float | None = None
    recent: deque = field(default_factory=lambda: deque(maxlen=50))
    times: deque = field(default_factory=lambda: deque(maxlen=50))


class RangeMonitor:
    """Feed readings with :meth:`add`; :meth:`rows` gives one row per (initiator, responder) pair:
    count, last range, median and standard deviation of the last 50, rate over them (Hz, on the
    board's clock when readings carry it), RSSI."""

    def __init__(self) -> None:
        self._pairs: dict[tuple[str, str], _Pair] = defaultdict(_Pair)
        self.total = 0

    def add(self, reading: RangeReading) -> None:
        p = self._pairs[(reading.initiator, reading.responder)]
        p.count += 1
        p.last_m, p.last_t = reading.distance_m, reading.host_time_s
        p.recent.append(reading.distance_m)
        # the rate comes from the board's own clock when it has one: readings read from a backlog
        # right after connecting all arrive at once and carry host times close together
        stamp = reading.board_time_s if reading.board_time_s is not None else reading.host_time_s
        if p.times and stamp < p.times[-1]:
            p.times.clear()  # the board rebooted: its clock restarted
        p.times.append(stamp)
        if reading.rssi_dbm is not None:
            p.rssi = reading.rssi_dbm
        self.total += 1

    def rows(self) -> list[dict]:
        out = []
        for (a, b), p in sorted(self._pairs.items()):
            span = p.times[-1] - p.times[0] if len(p.times) > 1 else 0.0
            out.append({
                "initiator": a, "responder": b, "count": p.count, "last_m": p.last_m,
                "median_m": float(np.median(p.recent)), "std_m": float(np.std(p.recent)),
                "rate_hz": (len(p.times) - 1) / span if span > 0 else 0.0, "rssi_dbm": p.rssi,
            })
        return out

    def format_table(self) -> str:
        lines = [f"{'initiator':>10} {'responder':>10} {'count':>7} {'last m':>8} {'median m':>9} {'std m':>7} {'rate Hz':>8} {'rssi':>6}"]
        for r in self.rows():
            rssi = "-" if r["rssi_dbm"] is None else f"{r['rssi_dbm']:.0f}"
            lines.append(f"{r['initiator']:>10} {r['responder']:>10} {r['count']:>7d} {r['last_m']:>8.3f} {r['median_m']:>9.3f} "
                         f"{r['std_m']:>7.3f} {r['rate_hz']:>8.1f} {rssi:>6}")
        if len(lines) == 1:
            lines.append("(no ranges yet)")
        return "\n".join(lines)
