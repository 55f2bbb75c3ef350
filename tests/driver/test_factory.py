"""Link specs: one string per backend."""

import numpy as np
import pytest

from locar.driver.ble import BleLink
from locar.driver.factory import link_from_spec
from locar.driver.pans_serial import PansSerialLink
from locar.driver.replay import ReplayLink
from locar.driver.serial_link import SerialLink
from locar.errors import LocarInputError


def test_specs_name_their_backends(tmp_path):
    assert isinstance(link_from_spec("/dev/ttyACM0"), SerialLink)
    link = link_from_spec("locar:/dev/ttyACM1", command_timeout_s=0.5)
    assert isinstance(link, SerialLink) and link.port == "/dev/ttyACM1" and link.command_timeout_s == 0.5
    pans = link_from_spec("pans:/dev/ttyACM2", own_id="0xBEEF")
    assert isinstance(pans, PansSerialLink) and pans.mode == "tlv" and pans.node_id == "0xBEEF"
    assert link_from_spec("pans-lec:/dev/ttyACM2").mode == "lec"
    ble = link_from_spec("ble:12:34:56:78:9A:BC")
    assert isinstance(ble, BleLink) and ble.address == "12:34:56:78:9A:BC"

    from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
    from locar.io.recording import write_recording

    ranges = RangeTable(np.array([0.5]), np.array(["a"], dtype=object), np.array(["b"], dtype=object), np.array([2.0]))
    write_recording(Recording("r", (NodeInfo("a", "static"), NodeInfo("b", "static")), PoseTable.empty(), ranges, PoseTable.empty()), tmp_path / "rec")
    replay = link_from_spec(f"replay:{tmp_path / 'rec'}#b", speed=0)
    assert isinstance(replay, ReplayLink) and [r.distance_m for r in replay.readings()] == [2.0]


@pytest.mark.parametrize("spec", ["", "tcp:1.2.3.4", "ttyACM0", "pans:", f"replay:/tmp/x", "replay:#a"])
def test_bad_specs_say_what_is_expected(spec):
    with pytest.raises(LocarInputError) as info:
        link_from_spec(spec)
    assert info.value.field == "spec"
