"""Decoder for the GATT "location data" characteristic (stock PANS and LocAR-era firmware).

Encoding (hardware-facts.md): byte 0 = type (0 position, 1 distances, 2 position + distances);
position block = 3 x int32 LE millimetres + uint8 quality; distances block = uint8 count, then per
entry uint16 LE node id, int32 LE distance in mm, uint8 quality. One notification = one value.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from locar.errors import DeviceError

# GATT UUIDs of the PANS location service (hardware-facts.md).
LOCATION_SERVICE_UUID = "680c21d9-c946-4c1f-9c11-baa1c21329e7"
LOCATION_DATA_UUID = "003bbdf2-c634-4b3d-ab56-7ec889b89a37"
LOCATION_DATA_MODE_UUID = "a02b947e-df97-4516-996a-1882521e0ead"
UPDATE_RATE_UUID = "7bd47f30-5602-4389-b069-8305731308b6"

MODE_POSITION, MODE_DISTANCES, MODE_BOTH = 0, 1, 2

_POSITION = struct.Struct("<iiiB")
_DISTANCE = struct.Struct("<HiB")


class GattDecodeError(DeviceError):
    """A location-data value does not follow the documented encoding."""


@dataclass(frozen=True)
class GattDistance:
    node_address: int
    distance_m: float
    quality: int


@dataclass(frozen=True)
class LocationData:
    """``position_m`` is the board's own (PANS) position estimate when present, in its z-up frame."""

    position_m: tuple[float, float, float] | None
    position_quality: int | None
    distances: tuple[GattDistance, ...]


def decode_location_data(value: bytes) -> LocationData:
    """Decode one notification/read of the location-data characteristic.

    Raises :class:`GattDecodeError` (with the reason) for an unknown type, a truncated block or
    trailing bytes; never returns a partial result.
    """
    data = bytes(value)
    if not data:
        raise GattDecodeError("empty location-data value")
    kind = data[0]
    if kind not in (MODE_POSITION, MODE_DISTANCES, MODE_BOTH):
        raise GattDecodeError(f"unknown location-data type {kind}")
    offset = 1
    position = None
    position_quality = None
    if kind in (MODE_POSITION, MODE_BOTH):
        if len(data) < offset + _POSITION.size:
            raise GattDecodeError(f"position block truncated ({len(data) - offset} of {_POSITION.size} bytes)")
        x, y, z, q = _POSITION.unpack_from(data, offset)
        position = (x / 1000.0, y / 1000.0, z / 1000.0)
        position_quality = q
        offset += _POSITION.size
    distances: list[GattDistance] = []
    if kind in (MODE_DISTANCES, MODE_BOTH):
        if len(data) < offset + 1:
            raise GattDecodeError("distance count missing")
        count = data[offset]
        offset += 1
        need = count * _DISTANCE.size
        if len(data) < offset + need:
            raise GattDecodeError(f"distances block truncated: {count} entries need {need} bytes, got {len(data) - offset}")
        for _ in range(count):
            node, dist_mm, quality = _DISTANCE.unpack_from(data, offset)
            distances.append(GattDistance(node, dist_mm / 1000.0, quality))
            offset += _DISTANCE.size
    if offset != len(data):
        raise GattDecodeError(f"{len(data) - offset} trailing bytes after a type-{kind} value")
    return LocationData(position, position_quality, tuple(distances))


def encode_location_data(distances: list[tuple[int, float, int]], position: tuple[float, float, float, int] | None = None) -> bytes:
    """Encode a value (used by tests and by the simulation backend); inverse of the decoder."""
    kind = MODE_DISTANCES if position is None else MODE_BOTH
    out = bytearray([kind])
    if position is not None:
        x, y, z, q = position
        out += _POSITION.pack(round(x * 1000), round(y * 1000), round(z * 1000), q)
    out.append(len(distances))
    for node, dist_m, quality in distances:
        out += _DISTANCE.pack(node, round(dist_m * 1000), quality)
    return bytes(out)
