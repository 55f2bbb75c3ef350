"""BLE backend (bleak): the GATT location-data characteristic of stock PANS and LocAR-era firmware.

The board streams distance notifications; this backend scans by name or address, connects, selects
"distances" location-data mode, subscribes, and reconnects with backoff when the link drops. bleak is
injected (``client_factory`` / ``scanner``) so tests drive the backend with a fake client at the
adapter boundary — no BLE adapter exists on CI machines.
"""

from __future__ import annotations

import asyncio
import logging
import re
import threading
import time
from typing import Any, Callable

from locar.driver.base import NeighbourEvent, RangeReading, RangingLink, board_node_id
from locar.driver.gatt import (
    LOCATION_DATA_MODE_UUID,
    LOCATION_DATA_UUID,
    MODE_DISTANCES,
    GattDecodeError,
    decode_location_data,
)
from locar.errors import DeviceNotFoundError

log = logging.getLogger(__name__)


async def scan_boards(timeout_s: float = 5.0, *, name_prefixes: tuple[str, ...] = ("DW", "LocAR"), scanner=None) -> list[tuple[str, str, int | None]]:
    """BLE devices that look like boards: (address, name, rssi). Matches by name prefix or by the
    PANS location service in the advertisement."""
    from locar.driver.gatt import LOCATION_SERVICE_UUID

    if scanner is None:
        from bleak import BleakScanner as scanner  # noqa: N813 - lazy import of the real adapter
    found = await scanner.discover(timeout=timeout_s, return_adv=True)
    boards = []
    for address, (device, adv) in found.items():
        name = device.name or adv.local_name or ""
        uuids = [u.lower() for u in (adv.service_uuids or [])]
        if name.startswith(name_prefixes) or LOCATION_SERVICE_UUID in uuids:
            boards.append((address, name, adv.rssi))
    return sorted(boards, key=lambda b: -(b[2] or -999))


_MAC = re.compile(r"^[0-9A-Fa-f]{2}(:[0-9A-Fa-f]{2}){5}$")
_UUID = re.compile(r"^[0-9A-Fa-f]{8}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{12}$")


def looks_like_address(text: str) -> bool:
    """A BLE address: a MAC (Linux, Windows) or a CoreBluetooth UUID (macOS)."""
    return bool(_MAC.match(text) or _UUID.match(text))


def resolve_board(name_or_address: str, *, timeout_s: float = 5.0, scanner=None) -> str:
    """The address of the board called ``name_or_address`` (an address is returned unchanged).

    Scans like :func:`scan_boards` and matches the advertised name exactly, then as a prefix;
    raises :class:`DeviceNotFoundError` naming what was seen when nothing (or several) match.
    """
    if looks_like_address(name_or_address):
        return name_or_address
    found = asyncio.run(scan_boards(timeout_s, scanner=scanner, name_prefixes=(name_or_address,)))
    exact = [b for b in found if b[1] == name_or_address]
    matches = exact or [b for b in found if b[1].startswith(name_or_address)]
    if len(matches) == 1:
        return matches[0][0]
    seen = ", ".join(f"{name or '?'} ({address})" for address, name, _ in found) or "no board"
    what = "several boards match" if matches else "no board advertises that name"
    raise DeviceNotFoundError(name_or_address, f"BLE board {name_or_address!r}: {what}; seen: {seen}")


class BleLink(RangingLink):
    """Ranges from one board over BLE.

    ``own_id`` names the board this link talks to (the initiator of every reported distance);
    peer ids come from the 16-bit UWB addresses in the notifications.
    """

    def __init__(
        self,
        address: str,
        *,
        own_id: str | None = None,
        client_factory: Callable[..., Any] | None = None,
        clock: Callable[[], float] = time.time,
        reconnect_delays_s: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0),
        queue_size: int = 10_000,
    ) -> None:
        super().__init__(queue_size=queue_size)
        self.address = address
        self.own_id = own_id or address
        self._client_factory = client_factory
        self._clock = clock
        self._reconnect_delays = reconnect_delays_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop: asyncio.Event | None = None
        self._connected = threading.Event()
        self.decode_errors = 0
        self.reconnects = 0
        self._first_error: BaseException | None = None

    # The link runs its own event loop in a thread, so synchronous callers (the CLI, the server's
    # worker threads) and asyncio callers use it the same way.
    def open(self, timeout_s: float = 20.0) -> None:
        if self._thread is not None:
            return
        ready = threading.Event()

        def runner() -> None:
            self._loop = asyncio.new_event_loop()
            self._stop = asyncio.Event()
            ready.set()
            self._loop.run_until_complete(self._run())

        self._thread = threading.Thread(target=runner, name=f"ble-{self.address}", daemon=True)
        self._thread.start()
        ready.wait()
        if not self._connected.wait(timeout_s):
            self.close()
            raise DeviceNotFoundError(self.address, f"could not connect to BLE board {self.address!r} within {timeout_s:g} s: {self._first_error or 'no answer'}")

    def close(self) -> None:
        if self._thread is None:
            return
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5.0)
        self._thread = None

    def _make_client(self):
        if self._client_factory is not None:
            return self._client_factory(self.address, disconnected_callback=self._on_disconnect)
        from bleak import BleakClient

        return BleakClient(self.address, disconnected_callback=self._on_disconnect)

    def _on_disconnect(self, _client) -> None:
        self._connected.clear()
        self._emit(NeighbourEvent(self._clock(), "disconnected", self.own_id))

    def _on_notify(self, _characteristic, data: bytearray) -> None:
        now = self._clock()
        try:
            location = decode_location_data(bytes(data))
        except GattDecodeError as err:
            self.decode_errors += 1
            log.debug("dropping malformed location data from %s: %s", self.address, err)
            return
        for entry in location.distances:
            self._emit(
                RangeReading(
                    host_time_s=now,
                    initiator=self.own_id,
                    responder=board_node_id(entry.node_address),
                    distance_m=entry.distance_m,
                    quality=float(entry.quality),
                )
            )

    async def _session(self) -> None:
        client = self._make_client()
        await client.connect()
        try:
            await client.write_gatt_char(LOCATION_DATA_MODE_UUID, bytes([MODE_DISTANCES]), response=True)
            await client.start_notify(LOCATION_DATA_UUID, self._on_notify)
            self._connected.set()
            self._emit(NeighbourEvent(self._clock(), "connected", self.own_id))
            assert self._stop is not None
            while not self._stop.is_set() and client.is_connected:
                try:
                    await asyncio.wait_for(self._stop.wait(), timeout=0.2)
                except asyncio.TimeoutError:
                    pass
        finally:
            if client.is_connected:
                await client.disconnect()

    async def _run(self) -> None:
        attempt = 0
        assert self._stop is not None
        while not self._stop.is_set():
            try:
                await self._session()
                attempt = 0
            except Exception as err:  # a dropped link or a failed connect: back off and retry
                self._first_error = self._first_error or err
                log.info("BLE link to %s failed: %s", self.address, err)
            if self._stop.is_set():
                break
            self.reconnects += 1
            delay = self._reconnect_delays[min(attempt, len(self._reconnect_delays) - 1)]
            attempt += 1
            try:
                await asyncio.wait_for(self._stop.wait(), timeout=delay)
            except asyncio.TimeoutError:
                pass
