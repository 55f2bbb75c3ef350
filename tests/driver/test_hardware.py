"""Tests on a real MDEK1001 board, skipped unless pytest runs with ``--hardware``.

Environment: ``LOCAR_BOARD_PORT`` (LocAR firmware on USB, e.g. /dev/ttyACM0), ``LOCAR_PANS_PORT``
(stock PANS firmware on USB), ``LOCAR_BLE_ADDRESS`` (a board's BLE address). A test whose variable is
unset skips with that reason. Ranging tests need a second powered board in range.
"""

import os
import time

import pytest

from locar.driver.base import RangeReading

pytestmark = pytest.mark.hardware


def _env(name):
    value = os.environ.get(name)
    if not value:
        pytest.skip(f"set {name} to run this hardware test")
    return value


def _first_ranges(link, count=5, timeout_s=15.0):
    got, deadline = [], time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        event = link.poll(0.2)
        if isinstance(event, RangeReading):
            got.append(event)
    return got


def test_locar_board_answers_and_ranges():
    from locar.driver.serial_link import SerialLink

    with SerialLink(_env("LOCAR_BOARD_PORT")) as link:
        assert link.version()["report"] == "1"
        link.set_format("binary")
        link.set_rate(100)
        link.start_uwb()
        ranges = _first_ranges(link)
        link.stop_uwb()
    assert len(ranges) == 5 and all(-5.0 <= r.distance_m <= 100.0 for r in ranges)


def test_stock_pans_board_gives_distances():
    from locar.driver.pans_serial import PansSerialLink

    with PansSerialLink(_env("LOCAR_PANS_PORT")) as link:
        ranges = _first_ranges(link)
    assert ranges and all(r.distance_m > -5.0 for r in ranges)


def test_ble_board_notifies_distances():
    from locar.driver.ble import BleLink

    link = BleLink(_env("LOCAR_BLE_ADDRESS"))
    link.open(timeout_s=30)
    try:
        ranges = _first_ranges(link)
    finally:
        link.close()
    assert ranges
