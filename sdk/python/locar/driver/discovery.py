"""Finding boards: USB serial ports that look like a DWM1001-DEV, and BLE devices that look like boards.

The DWM1001-DEV's USB port is a SEGGER J-Link CDC interface (USB vendor id 0x1366), so a port with
that vendor id, or with "J-Link"/"SEGGER"/"DWM1001" in its description, is listed as a board. BLE
devices come from :func:`locar.driver.ble.scan_boards` (name prefix or the PANS location service).
Which firmware a board runs is not visible here; ``locar device ranges`` asks (``AT+VERSION``).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass

log = logging.getLogger(__name__)

SEGGER_VID = 0x1366
_NAME_HINTS = ("j-link", "jlink", "segger", "dwm1001", "decawave", "locar")


@dataclass(frozen=True)
class DeviceInfo:
    """``kind`` "serial" (``address`` = port path) or "ble" (``address`` = BLE address)."""

    kind: str
    address: str
    description: str
    vid: int | None = None
    pid: int | None = None
    serial_number: str | None = None
    rssi_dbm: int | None = None


def looks_like_board(port) -> bool:
    """``port``: a pyserial ``ListPortInfo`` (or anything with vid/description/manufacturer/product)."""
    if getattr(port, "vid", None) == SEGGER_VID:
        return True
    text = " ".join(str(getattr(port, name, "") or "") for name in ("description", "manufacturer", "product")).lower()
    return any(hint in text for hint in _NAME_HINTS)


def list_serial_boards(*, all_ports: bool = False, ports=None) -> list[DeviceInfo]:
    """Serial ports that look like boards (every port with ``all_ports``). ``ports`` injects the
    port list (tests); default: ``serial.tools.list_ports.comports()``."""
    if ports is None:
        from serial.tools import list_ports

        ports = list_ports.comports()
    out = []
    for p in ports:
        if all_ports or looks_like_board(p):
            out.append(DeviceInfo("serial", p.device, p.description or "", p.vid, p.pid, getattr(p, "serial_number", None)))
    return sorted(out, key=lambda d: d.address)


def list_ble_boards(timeout_s: float = 5.0, *, scanner=None) -> list[DeviceInfo]:
    """BLE devices that look like boards; raises whatever bleak raises when there is no adapter."""
    from locar.driver.ble import scan_boards

    found = asyncio.run(scan_boards(timeout_s, scanner=scanner))
    return [DeviceInfo("ble", address, name, rssi_dbm=rssi) for address, name, rssi in found]


def list_devices(*, ble: bool = True, ble_timeout_s: float = 5.0, all_ports: bool = False, ports=None,
                 scanner=None) -> tuple[list[DeviceInfo], str | None]:
    """Serial boards, then BLE boards. Returns (devices, why BLE was not scanned or None): a machine
    without a Bluetooth adapter still lists its serial boards."""
    devices = list_serial_boards(all_ports=all_ports, ports=ports)
    ble_problem = None
    if ble:
        try:
            devices += list_ble_boards(ble_timeout_s, scanner=scanner)
        except Exception as err:  # bleak raises adapter/DBus errors of several types
            ble_problem = f"BLE scan unavailable: {err}"
            log.info(ble_problem)
    else:
        ble_problem = "BLE scan skipped"
    return devices, ble_problem
