"""The MDEK1001 driver: one interface (:class:`~locar.driver.base.RangingLink`), several backends.

Backends (import them from their modules; each pulls only what it needs):

- ``serial_link.SerialLink``: the LocAR firmware over USB serial (AT commands, text/JSON/binary reports);
- ``pans_serial.PansSerialLink``: Qorvo's stock PANS firmware over USB serial (TLV API or shell ``lec``);
- ``ble.BleLink``: PANS / LocAR-era GATT location data over BLE (bleak);
- ``replay.ReplayLink`` and ``simulation.SimulatedLink``: a recording or the SDK simulator, no hardware.

Framing lives in pure incremental decoders (``framing``, ``gatt``, ``pans_tlv``, ``pans_serial.LecParser``)
that never touch I/O and are tested on their own; ``discovery.list_devices`` finds boards;
``clock.BoardClock`` maps board time to host time. Guide: docs/driver.md.
"""

from locar.driver.base import NeighbourEvent, RangeReading, RangingLink, board_node_id

__all__ = ["NeighbourEvent", "RangeReading", "RangingLink", "board_node_id"]
