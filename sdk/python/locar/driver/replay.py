"""Replay backend: the ranges of a recording, as the board of one node would have reported them.

Lets the whole stack (server, CLI, transports) run without hardware. ``speed`` = 1.0 replays in real
time, 0 as fast as the consumer reads; ``host_time_s`` keeps the recording's clock (shifted by
``time_offset_s``) so replayed sessions stay comparable with the recording's ground truth.
"""

from __future__ import annotations

import queue
import threading
import time

from locar.driver.base import RangeReading, RangingLink
from locar.io.model import Recording


class ReplayLink(RangingLink):
    def __init__(self, recording: Recording, node: str, *, speed: float = 1.0, time_offset_s: float = 0.0, queue_size: int = 100_000) -> None:
        super().__init__(queue_size=queue_size)
        if node not in recording.node_ids:
            from locar.errors import DeviceNotFoundError

            raise DeviceNotFoundError(node, f"node {node!r} is not in recording {recording.name!r} (nodes: {', '.join(recording.node_ids)})")
        self.recording = recording
        self.node = node
        self.speed = speed
        self.time_offset_s = time_offset_s
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.finished = threading.Event()

    def readings(self) -> list[RangeReading]:
        """Every range the node took part in, in time order, from the node's point of view."""
        r = self.recording.ranges
        rssi = r.extras.get("rssi_dbm")
        out = []
        for i in range(len(r)):
            a, b = str(r.initiator[i]), str(r.responder[i])
            if self.node not in (a, b):
                continue
            out.append(
                RangeReading(
                    host_time_s=float(r.t[i]) + self.time_offset_s,
                    initiator=a,
                    responder=b,
                    distance_m=float(r.range_m[i]),
                    rssi_dbm=None if rssi is None else float(rssi[i]),
                )
            )
        out.sort(key=lambda x: x.host_time_s)
        return out

    def open(self) -> None:
        if self._thread is not None:
            return
        readings = self.readings()
        self._stop.clear()

        def pump() -> None:
            start_wall = time.monotonic()
            start_t = readings[0].host_time_s if readings else 0.0
            for reading in readings:
                if self._stop.is_set():
                    return
                if self.speed > 0:
                    due = start_wall + (reading.host_time_s - start_t) / self.speed
                    delay = due - time.monotonic()
                    if delay > 0 and self._stop.wait(delay):
                        return
                    self._emit(reading)
                else:
                    # as fast as the consumer drains: block instead of dropping
                    while not self._stop.is_set():
                        try:
                            self._events.put(reading, timeout=0.1)
                            break
                        except queue.Full:
                            continue
            self.finished.set()

        self._thread = threading.Thread(target=pump, name=f"replay-{self.node}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
