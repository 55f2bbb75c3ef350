"""Board clock mapping, the BLE backend against a fake bleak client, and the replay backend.

The BLE tests inject a fake client at the adapter boundary: no BLE adapter exists on CI machines.
"""

import asyncio
import time

import numpy as np
import pytest

from locar.driver.base import NeighbourEvent, RangeReading
from locar.driver.ble import BleLink, scan_boards
from locar.driver.clock import BoardClock
from locar.driver.gatt import LOCATION_DATA_MODE_UUID, LOCATION_DATA_UUID, encode_location_data
from locar.errors import DeviceNotFoundError


def test_board_clock_tracks_offset_under_jitter_and_drift():
    rng = np.random.default_rng(3)
    clock = BoardClock(window_s=20.0)
    offset, drift = 1000.0, 40e-6
    errors = []
    for k in range(6000):
        board = 5.0 + k * 0.01
        host = board * (1 + drift) + offset + rng.exponential(0.004)  # latency only adds
        clock.observe(board, host)
        if k > 500:
            errors.append(abs(clock.to_host(board) - (board * (1 + drift) + offset)))
    assert max(errors) < 0.002


def test_board_clock_detects_a_reboot():
    clock = BoardClock()
    for k in range(100):
        assert not clock.observe(100.0 + k, 500.0 + k)
    assert clock.observe(0.5, 601.0)  # timestamps restarted
    assert clock.reboots == 1
    assert clock.offset_s == pytest.approx(600.5)


class FakeBleakClient:
    """Stands in for bleak.BleakClient (adapter boundary)."""

    instances: list["FakeBleakClient"] = []
    fail_first_connects = 0

    def __init__(self, address, disconnected_callback=None):
        self.address = address
        self._disconnected = disconnected_callback
        self.is_connected = False
        self.writes = []
        self.notify = None
        FakeBleakClient.instances.append(self)

    async def connect(self):
        if FakeBleakClient.fail_first_connects > 0:
            FakeBleakClient.fail_first_connects -= 1
            raise OSError("device not reachable")
        self.is_connected = True

    async def disconnect(self):
        self.is_connected = False

    async def write_gatt_char(self, uuid, data, response=True):
        self.writes.append((uuid, bytes(data)))

    async def start_notify(self, uuid, callback):
        assert uuid == LOCATION_DATA_UUID
        self.notify = callback

    def drop_link(self):
        self.is_connected = False
        self._disconnected(self)


def _wait_for(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_ble_link_selects_distance_mode_decodes_and_reconnects():
    FakeBleakClient.instances = []
    FakeBleakClient.fail_first_connects = 1
    link = BleLink("AA:BB", own_id="me", client_factory=FakeBleakClient, reconnect_delays_s=(0.05,))
    link.open(timeout_s=5)
    try:
        client = FakeBleakClient.instances[-1]
        assert client.writes == [(LOCATION_DATA_MODE_UUID, bytes([1]))]
        client.notify(None, bytearray(encode_location_data([(0x0102, 4.2, 90)])))
        client.notify(None, bytearray(b"\x07garbage"))  # malformed: counted, not raised
        events = [link.poll(1.0), link.poll(1.0)]
        ranges = [e for e in events if isinstance(e, RangeReading)]
        assert ranges[0].responder == "0x0102" and ranges[0].distance_m == 4.2 and ranges[0].initiator == "me"
        assert link.decode_errors == 1
        client.drop_link()
        assert _wait_for(lambda: len(FakeBleakClient.instances) >= 3 and FakeBleakClient.instances[-1].notify is not None)
        FakeBleakClient.instances[-1].notify(None, bytearray(encode_location_data([(3, 1.5, 50)])))
        seen = list(link.events(timeout=1.0))
        assert any(isinstance(e, NeighbourEvent) and e.kind == "disconnected" for e in seen)
        assert any(isinstance(e, RangeReading) and e.distance_m == 1.5 for e in seen)
        assert link.reconnects >= 2
    finally:
        link.close()


def test_ble_link_reports_unreachable_board():
    class NeverConnects(FakeBleakClient):
        async def connect(self):
            raise OSError("no such device")

    link = BleLink("CC:DD", client_factory=NeverConnects, reconnect_delays_s=(0.05,))
    with pytest.raises(DeviceNotFoundError) as info:
        link.open(timeout_s=0.5)
    assert info.value.identifier == "CC:DD"


def test_scan_keeps_only_board_like_devices():
    class Dev:
        def __init__(self, name):
            self.name = name

    class Adv:
        def __init__(self, rssi, uuids=(), local_name=None):
            self.rssi, self.service_uuids, self.local_name = rssi, list(uuids), local_name

    class FakeScanner:
        @staticmethod
        async def discover(timeout, return_adv):
            return {
                "1": (Dev("DW1A2B"), Adv(-60)),
                "2": (Dev("headphones"), Adv(-40)),
                "3": (Dev(None), Adv(-70, ["680c21d9-c946-4c1f-9c11-baa1c21329e7"])),
            }

    boards = asyncio.run(scan_boards(0.1, scanner=FakeScanner))
    assert [b[0] for b in boards] == ["1", "3"]


def test_replay_link_yields_the_node_ranges_in_time_order():
    from locar.driver.replay import ReplayLink
    from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording

    ranges = RangeTable(
        t=np.array([0.2, 0.1, 0.3]),
        initiator=np.array(["a", "b", "c"], dtype=object),
        responder=np.array(["b", "a", "b"], dtype=object),
        range_m=np.array([1.0, 2.0, 3.0]),
    )
    rec = Recording("r", (NodeInfo("a"), NodeInfo("b"), NodeInfo("c")), PoseTable.empty(), ranges, PoseTable.empty())
    link = ReplayLink(rec, "a", speed=0)
    link.open()
    got = list(link.events(timeout=1.0))
    link.close()
    assert [(g.host_time_s, g.distance_m) for g in got] == [(0.1, 2.0), (0.2, 1.0)]
    with pytest.raises(DeviceNotFoundError):
        ReplayLink(rec, "zz")


def test_resolve_board_by_name_or_address():
    from locar.driver.ble import resolve_board

    class Dev:
        def __init__(self, name):
            self.name = name

    class Adv:
        def __init__(self, rssi):
            self.rssi, self.service_uuids, self.local_name = rssi, [], None

    class FakeScanner:
        @staticmethod
        async def discover(timeout, return_adv):
            return {"AA:00:00:00:00:01": (Dev("DW1A2B"), Adv(-60)), "AA:00:00:00:00:02": (Dev("DW1A2B-2"), Adv(-50)),
                    "AA:00:00:00:00:03": (Dev("DWC0DE"), Adv(-70))}

    assert resolve_board("DW1A2B", scanner=FakeScanner) == "AA:00:00:00:00:01"  # exact name wins
    assert resolve_board("DWC0", scanner=FakeScanner) == "AA:00:00:00:00:03"  # unique prefix
    assert resolve_board("12:34:56:78:9A:BC") == "12:34:56:78:9A:BC"  # an address needs no scan
    with pytest.raises(DeviceNotFoundError, match="no board advertises"):
        resolve_board("LocAR-7", scanner=FakeScanner)
    with pytest.raises(DeviceNotFoundError, match="several boards match"):
        resolve_board("DW", scanner=FakeScanner)
