"""Board discovery (port list injected: no USB board here) and the simulation backend."""

from pathlib import Path

import numpy as np
import pytest

from locar.driver.discovery import SEGGER_VID, list_devices, list_serial_boards, looks_like_board


class Port:
    def __init__(self, device, vid=None, pid=None, description="n/a", manufacturer=None, product=None):
        self.device, self.vid, self.pid = device, vid, pid
        self.description, self.manufacturer, self.product = description, manufacturer, product
        self.serial_number = "000760000001" if vid else None


PORTS = [
    Port("/dev/ttyACM1", SEGGER_VID, 0x0105, "J-Link - CDC"),
    Port("/dev/ttyUSB0", 0x0403, 0x6001, "FT232R USB UART"),
    Port("/dev/ttyACM0", None, None, "DWM1001 board", manufacturer="SEGGER"),
    Port("/dev/ttyS0"),
]


def test_serial_boards_are_picked_by_segger_vid_or_name():
    assert [d.address for d in list_serial_boards(ports=PORTS)] == ["/dev/ttyACM0", "/dev/ttyACM1"]
    assert len(list_serial_boards(all_ports=True, ports=PORTS)) == 4
    assert not looks_like_board(PORTS[1])


def test_list_devices_without_a_ble_adapter_still_lists_serial_boards():
    class BrokenScanner:
        @staticmethod
        async def discover(timeout, return_adv):
            raise OSError("No Bluetooth adapters found.")

    devices, problem = list_devices(ports=PORTS, scanner=BrokenScanner, ble_timeout_s=0.1)
    assert [d.kind for d in devices] == ["serial", "serial"]
    assert "No Bluetooth adapters" in problem


@pytest.mark.slow
def test_simulated_link_delivers_exactly_the_nodes_simulated_ranges():
    from locar.driver.simulation import SimulatedLink
    from locar.sim import load_scenario, simulate

    scenario = load_scenario(Path(__file__).parents[2] / "scenarios" / "paper-3floor-5users.toml")
    link = SimulatedLink(scenario, "u1", simulate=simulate, seed=3, duration_s=10.0, speed=0)
    link.open()
    readings = list(link.events(timeout=0.5))
    link.close()
    rec = link.recording
    mine = (rec.ranges.initiator == "u1") | (rec.ranges.responder == "u1")
    assert len(readings) == int(mine.sum()) > 20
    assert all("u1" in (r.initiator, r.responder) for r in readings)
    assert [r.host_time_s for r in readings] == sorted(r.host_time_s for r in readings)
    # exactly the simulated exchanges of u1 (the error models are the simulator's, tested there)
    rows = sorted((float(rec.ranges.t[i]), str(rec.ranges.initiator[i]), str(rec.ranges.responder[i]), float(rec.ranges.range_m[i]))
                  for i in np.flatnonzero(mine))
    assert [(r.host_time_s, r.initiator, r.responder, r.distance_m) for r in readings] == rows
    assert all(r.rssi_dbm is not None for r in readings)
