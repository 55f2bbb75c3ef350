"""Backend-neutral data models and the abstract :class:`RangingLink` every backend implements."""

from __future__ import annotations

import abc
import queue
import threading
from dataclasses import dataclass
from typing import Iterator, Literal, Union

from locar.errors import DeviceError


def board_node_id(address: int) -> str:
    """A board's 16-bit UWB address as a LocAR node id (``"0x1A2B"`` style, stable and readable)."""
    if not 0 <= address <= 0xFFFF:
        raise DeviceError(f"UWB address {address} is not a 16-bit value")
    return f"0x{address:04X}"


@dataclass(frozen=True)
class RangeReading:
    """One distance measured by a board.

    ``host_time_s`` is on the host clock (the one clock of a LocAR session); ``board_time_s`` is the
    board's own timestamp when it reported one (seconds since its boot), else None.
    """

    host_time_s: float
    initiator: str
    responder: str
    distance_m: float
    board_time_s: float | None = None
    rssi_dbm: float | None = None
    quality: float | None = None

    def to_proto(self):
        """The contract's ``locar.v1.RangeSample``."""
        from locar.v1 import types_pb2  # lazy: protobuf only when asked for

        msg = types_pb2.RangeSample(
            initiator_id=self.initiator,
            responder_id=self.responder,
            time_s=self.host_time_s,
            distance_m=self.distance_m,
        )
        if self.rssi_dbm is not None:
            msg.rssi_dbm = self.rssi_dbm
        if self.quality is not None:
            msg.quality = self.quality
        return msg


@dataclass(frozen=True)
class NeighbourEvent:
    """A neighbour appeared, disappeared, or the board itself rebooted / (dis)connected."""

    host_time_s: float
    kind: Literal["added", "dropped", "board_reboot", "connected", "disconnected"]
    node: str
    detail: str = ""


LinkEvent = Union[RangeReading, NeighbourEvent]


class RangingLink(abc.ABC):
    """A connection to one UWB board.

    Backends deliver events from their own reader (thread or asyncio task) into a bounded queue;
    consumers call :meth:`events` (blocking iterator) or :meth:`poll`. A full queue drops the oldest
    event and counts it in :attr:`dropped_events`, so a slow consumer never stalls the reader.
    """

    def __init__(self, *, queue_size: int = 10_000) -> None:
        self._events: "queue.Queue[LinkEvent]" = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self.dropped_events = 0

    # -- lifecycle -------------------------------------------------------------------------------
    @abc.abstractmethod
    def open(self) -> None:
        """Connect to the board (idempotent)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Disconnect and stop the reader (idempotent)."""

    def __enter__(self) -> "RangingLink":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- configuration -----------------------------------------------------------------------------
    def configure(self, **settings) -> None:
        """Apply board settings (e.g. ``rate_ms=100``). Backends that cannot configure raise."""
        raise DeviceError(f"{type(self).__name__} cannot configure a board ({', '.join(settings)})")

    # -- events ----------------------------------------------------------------------------------
    def _emit(self, event: LinkEvent) -> None:
        with self._lock:
            while True:
                try:
                    self._events.put_nowait(event)
                    return
                except queue.Full:
                    try:
                        self._events.get_nowait()
                        self.dropped_events += 1
                    except queue.Empty:  # pragma: no cover - raced with a consumer
                        pass

    def poll(self, timeout: float | None = 0.0) -> LinkEvent | None:
        """The next event, waiting up to ``timeout`` seconds (None = forever); None if there is none."""
        try:
            if timeout == 0.0:
                return self._events.get_nowait()
            return self._events.get(timeout=timeout)
        except queue.Empty:
            return None

    def events(self, timeout: float | None = None) -> Iterator[LinkEvent]:
        """Iterate events; stops after ``timeout`` seconds without one (None = never stops)."""
        while True:
            event = self.poll(timeout)
            if event is None:
                return
            yield event
