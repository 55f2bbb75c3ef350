"""Pure incremental decoder for the stock PANS firmware's UART TLV API (binary, hardware-facts.md).

Requests are ``type len value``; ``dwm_loc_get`` is ``0C 00``. Every response starts with the
status TLV ``40 01 <err>``; a ``dwm_loc_get`` response continues with the position TLV ``41 0D``
(x, y, z int32 LE mm + uint8 quality) and a distances TLV: ``49`` on a tag (uint8 count, then count x
{uint16 addr, uint32 distance mm, uint8 quality, 13-byte anchor position}) or ``48`` on an anchor
(uint8 count, then count x {uint64 addr, uint32 distance mm, uint8 quality}).

The TLV stream has no sync marker, so the decoder validates each header against the lengths each
known type allows and, on anything else, skips one byte and counts it (:attr:`skipped_bytes`).
It never raises on input bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Iterator

LOC_GET_REQUEST = bytes([0x0C, 0x00])

TYPE_STATUS = 0x40
TYPE_POSITION = 0x41
TYPE_ANCHOR_DISTANCES = 0x48
TYPE_TAG_DISTANCES = 0x49

ERROR_TEXT = {
    0: "ok",
    1: "unknown command or broken TLV frame",
    2: "internal error",
    3: "invalid parameter",
    4: "busy",
    5: "operation not permitted",
}

_TAG_ENTRY = struct.Struct("<HIB13s")
_ANCHOR_ENTRY = struct.Struct("<QIB")
_POSITION = struct.Struct("<iiiB")


@dataclass(frozen=True)
class PansDistance:
    node_address: int
    distance_m: float
    quality: int


@dataclass(frozen=True)
class LocGetResponse:
    """A decoded ``dwm_loc_get`` answer; ``error`` is 0 on success (then the other fields are set)."""

    error: int
    position_m: tuple[float, float, float] | None = None
    position_quality: int | None = None
    distances: tuple[PansDistance, ...] = ()

    @property
    def error_text(self) -> str:
        return ERROR_TEXT.get(self.error, f"unknown error {self.error}")


def _length_ok(kind: int, length: int, first_value_byte: int | None) -> bool:
    if kind == TYPE_STATUS:
        return length == 1
    if kind == TYPE_POSITION:
        return length == _POSITION.size
    if kind in (TYPE_TAG_DISTANCES, TYPE_ANCHOR_DISTANCES):
        entry = _TAG_ENTRY.size if kind == TYPE_TAG_DISTANCES else _ANCHOR_ENTRY.size
        if length < 1 or (length - 1) % entry:
            return False
        return first_value_byte is None or first_value_byte == (length - 1) // entry
    return False


@dataclass
class PansTlvDecoder:
    """Feed raw UART bytes with :meth:`feed`; iterate the completed :class:`LocGetResponse` s."""

    skipped_bytes: int = 0
    _buffer: bytearray = field(default_factory=bytearray)
    _pending: LocGetResponse | None = None

    def feed(self, chunk: bytes) -> Iterator[LocGetResponse]:
        self._buffer += chunk
        while True:
            if len(self._buffer) < 2:
                return
            kind, length = self._buffer[0], self._buffer[1]
            first = self._buffer[2] if len(self._buffer) > 2 else None
            if not _length_ok(kind, length, first):
                del self._buffer[0]
                self.skipped_bytes += 1
                continue
            if len(self._buffer) < 2 + length:
                return
            value = bytes(self._buffer[2 : 2 + length])
            del self._buffer[: 2 + length]
            done = self._accept(kind, value)
            if done is not None:
                yield done

    def _accept(self, kind: int, value: bytes) -> LocGetResponse | None:
        if kind == TYPE_STATUS:
            stale = self._pending
            self._pending = LocGetResponse(error=value[0])
            if value[0] != 0:
                self._pending = None
                return LocGetResponse(error=value[0])
            if stale is not None and stale.position_m is not None:
                # a previous answer ended without a distances TLV: a tag/anchor with no neighbours
                return stale
            return None
        if self._pending is None:
            # a TLV without its status header: part of an answer we joined mid-way
            self.skipped_bytes += 2 + len(value)
            return None
        if kind == TYPE_POSITION:
            x, y, z, q = _POSITION.unpack(value)
            self._pending = LocGetResponse(0, (x / 1000.0, y / 1000.0, z / 1000.0), q)
            return None
        entries: list[PansDistance] = []
        count = value[0]
        if kind == TYPE_TAG_DISTANCES:
            for i in range(count):
                addr, dist_mm, quality, _anchor_pos = _TAG_ENTRY.unpack_from(value, 1 + i * _TAG_ENTRY.size)
                entries.append(PansDistance(addr, dist_mm / 1000.0, quality))
        else:
            for i in range(count):
                addr, dist_mm, quality = _ANCHOR_ENTRY.unpack_from(value, 1 + i * _ANCHOR_ENTRY.size)
                # anchors report 64-bit addresses; the UWB short address is the low 16 bits
                entries.append(PansDistance(addr & 0xFFFF, dist_mm / 1000.0, quality))
        done = LocGetResponse(0, self._pending.position_m, self._pending.position_quality, tuple(entries))
        self._pending = None
        return done


def encode_loc_get_response(
    distances: list[tuple[int, float, int]],
    *,
    position: tuple[float, float, float, int] = (0.0, 0.0, 0.0, 100),
    anchor: bool = False,
    error: int = 0,
) -> bytes:
    """Bytes a board would answer to ``dwm_loc_get`` (the documented encoding); used by tests and
    by the simulation of a stock board."""
    out = bytearray([TYPE_STATUS, 1, error])
    if error:
        return bytes(out)
    x, y, z, q = position
    out += bytes([TYPE_POSITION, _POSITION.size]) + _POSITION.pack(round(x * 1000), round(y * 1000), round(z * 1000), q)
    if anchor:
        body = bytes([len(distances)]) + b"".join(_ANCHOR_ENTRY.pack(a, round(d * 1000), qq) for a, d, qq in distances)
        out += bytes([TYPE_ANCHOR_DISTANCES, len(body)]) + body
    else:
        body = bytes([len(distances)]) + b"".join(
            _TAG_ENTRY.pack(a, round(d * 1000), qq, bytes(13)) for a, d, qq in distances
        )
        out += bytes([TYPE_TAG_DISTANCES, len(body)]) + body
    return bytes(out)
