"""Serial backend for Qorvo's stock PANS firmware (boards as shipped, nothing flashed).

Two ways to get distances (hardware-facts.md):

- ``mode="tlv"`` (default): the binary UART TLV API. The link sends ``dwm_loc_get`` (``0C 00``) every
  ``poll_interval_s`` (at least 0.1 s: PANS updates at most at 10 Hz) and decodes the answers with the
  pure :class:`~locar.driver.pans_tlv.PansTlvDecoder`.
- ``mode="lec"``: the shell. The link sends ``\\r\\r`` (enter shell mode, prompt ``dwm>``) and ``lec``,
  then parses the stream ``DIST,count,AN0,id,x,y,z,dist,...,POS,x,y,z,qf`` with :class:`LecParser`.

PANS reports carry no board timestamp: a reading's host time is when its bytes arrived (USB latency
of a few ms included). PANS ids are 16-bit UWB addresses, named like the LocAR boards'
(:func:`~locar.driver.base.board_node_id`). ``own_id`` names the board on the port (PANS does not say
it in these answers); it defaults to the port path.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from locar.driver.base import RangeReading, board_node_id
from locar.driver.pans_tlv import LOC_GET_REQUEST, PansTlvDecoder
from locar.driver.port import DEFAULT_BAUDRATE, PortLink
from locar.errors import DeviceError, LocarInputError

log = logging.getLogger(__name__)

PANS_MAX_RATE_HZ = 10.0
SHELL_ENTER = b"\r\r"
LEC_COMMAND = b"lec\r"
# the TLV API's field ranges, kept for the shell too: 16-bit addresses, uint32 millimetres
_LEC_HEX = re.compile(r"[0-9A-Fa-f]+")  # int(text, 16) would also take "0x1A", " 1A" and "1_A"
LEC_MAX_DISTANCE_M = 0xFFFFFFFF / 1000.0


@dataclass(frozen=True)
class LecDistance:
    node_address: int
    distance_m: float
    anchor_position_m: tuple[float, float, float]


@dataclass
class LecParser:
    """Pure incremental parser of the PANS shell ``lec`` stream; other shell lines (prompt, echo,
    banners, malformed ``DIST`` lines) are skipped and counted in ``skipped_lines``. An anchor entry
    of a well-formed line whose values are out of range (an address beyond 16 bits, a NaN, infinite
    or negative distance, a non-finite position) is left out and counted in ``bad_distances``; the
    line's other entries are kept. Never raises on input bytes."""

    skipped_lines: int = 0
    bad_distances: int = 0
    _line: bytearray = field(default_factory=bytearray)

    def feed(self, chunk: bytes) -> Iterator[tuple[LecDistance, ...]]:
        for byte in chunk:
            if byte in (0x0D, 0x0A):
                if self._line:
                    parsed = self._parse(self._line.decode("ascii", errors="replace"))
                    self._line.clear()
                    if parsed is None:
                        self.skipped_lines += 1
                    else:
                        yield parsed
                continue
            if len(self._line) < 2048:
                self._line.append(byte)

    def _parse(self, line: str) -> tuple[LecDistance, ...] | None:
        start = line.find("DIST,")
        if start < 0:
            return None
        fields = line[start:].strip().split(",")
        try:
            count = int(fields[1])
            if not 0 <= count <= (len(fields) - 2) // 6:
                return None
            entries = []
            for k in range(count):
                base = 2 + 6 * k
                if not fields[base].startswith("AN"):
                    return None
                if not _LEC_HEX.fullmatch(fields[base + 1]):
                    return None
                x, y, z, dist = (float(v) for v in fields[base + 2 : base + 6])
                entries.append((int(fields[base + 1], 16), dist, (x, y, z)))
            tail = fields[2 + 6 * count :]
            if tail and tail[0] != "POS":
                return None
        except (IndexError, ValueError):
            return None
        out = []
        for address, dist, position in entries:
            if not 0 <= address <= 0xFFFF or not 0 <= dist <= LEC_MAX_DISTANCE_M or not all(map(math.isfinite, position)):
                self.bad_distances += 1  # NaN fails every comparison: refused by the range check
                log.debug("dropping a lec entry: anchor 0x%X, distance %r, position %r", address, dist, position)
                continue
            out.append(LecDistance(address, dist, position))
        return tuple(out)


class PansSerialLink(PortLink):
    def __init__(
        self,
        port: str,
        *,
        mode: str = "tlv",
        own_id: str | None = None,
        poll_interval_s: float = 0.1,
        baudrate: int = DEFAULT_BAUDRATE,
        serial_factory: Callable[[str, int], Any] | None = None,
        clock: Callable[[], float] = time.time,
        reconnect_interval_s: float = 0.25,
        queue_size: int = 10_000,
    ) -> None:
        if mode not in ("tlv", "lec"):
            raise LocarInputError("mode", f"'tlv' (binary API) or 'lec' (shell stream), got {mode!r}")
        if not poll_interval_s >= 1.0 / PANS_MAX_RATE_HZ:
            raise LocarInputError("poll_interval_s", f"PANS updates at most at {PANS_MAX_RATE_HZ:g} Hz: use >= 0.1 s, got {poll_interval_s!r}")
        super().__init__(port, baudrate=baudrate, serial_factory=serial_factory, clock=clock,
                         reconnect_interval_s=reconnect_interval_s, tick_s=min(poll_interval_s, 0.05), queue_size=queue_size)
        self.mode = mode
        self.node_id = own_id or port
        self.poll_interval_s = poll_interval_s
        self.tlv = PansTlvDecoder()
        self.lec = LecParser()
        self.error_responses = 0
        self.polls = 0
        self._next_poll = 0.0

    def _on_connect(self) -> None:
        self.tlv = PansTlvDecoder()  # a half answer from before the unplug is gone
        if self.mode == "lec":
            self._send(SHELL_ENTER)
            time.sleep(0.1)  # the shell prints its prompt before it reads the next line
            self._send(LEC_COMMAND)

    def _send(self, data: bytes) -> None:
        try:
            self.write(data)
        except DeviceError as err:  # the next read notices the unplug and reconnects
            log.debug("PANS write failed: %s", err)

    def _on_tick(self) -> None:
        if self.mode != "tlv":
            return
        now = time.monotonic()
        if now >= self._next_poll:
            self._next_poll = now + self.poll_interval_s
            self.polls += 1
            self._send(LOC_GET_REQUEST)

    def _on_bytes(self, data: bytes) -> None:
        # decode the whole chunk first, then hand out each reading on its own: a failure on one
        # (a bug) must neither stop the decoder mid-chunk nor take the chunk's other readings along
        now = self._clock()
        if self.mode == "tlv":
            for response in list(self.tlv.feed(data)):
                if response.error:
                    self.error_responses += 1
                    log.debug("dwm_loc_get answered error %d (%s)", response.error, response.error_text)
                    continue
                for d in response.distances:
                    self._guard(self._emit_distance, now, d.node_address, d.distance_m, float(d.quality))
        else:
            for distances in list(self.lec.feed(data)):
                for d in distances:
                    self._guard(self._emit_distance, now, d.node_address, d.distance_m, None)

    def _emit_distance(self, now: float, address: int, distance_m: float, quality: float | None) -> None:
        self._emit(RangeReading(now, self.node_id, board_node_id(address), distance_m, quality=quality))
