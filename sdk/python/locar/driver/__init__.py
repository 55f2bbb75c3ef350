"""The MDEK1001 driver: one interface (:class:`~locar.driver.base.RangingLink`), several backends.

Backends: BLE (bleak; stock PANS and LocAR-era GATT location data), replay (from a recording),
and serial (LocAR firmware's AT interface, stock PANS TLV API). Framing lives in pure incremental
decoders (``gatt``, ``pans_tlv``) that never touch I/O and are tested on their own.
"""

from locar.driver.base import NeighbourEvent, RangeReading, RangingLink

__all__ = ["NeighbourEvent", "RangeReading", "RangingLink"]
