"""One string names a board link, for config files and command lines (pyserial's URL-handler idea).

======================================  ===========================================================
spec                                    link
======================================  ===========================================================
``/dev/ttyACM0``, ``locar:/dev/ttyACM0``  :class:`~locar.driver.serial_link.SerialLink` (LocAR firmware)
``pans:/dev/ttyACM0``                   :class:`~locar.driver.pans_serial.PansSerialLink`, TLV API
``pans-lec:/dev/ttyACM0``               :class:`~locar.driver.pans_serial.PansSerialLink`, shell ``lec``
``ble:DW1A2B``, ``ble:C4:3A:...``       :class:`~locar.driver.ble.BleLink` (name resolved by a scan)
``replay:REC_DIR#NODE``                 :class:`~locar.driver.replay.ReplayLink` of a recording
======================================  ===========================================================

Keyword options go to the backend's constructor (``own_id=``, ``command_timeout_s=``, ``speed=``...).
Simulation is not named here: the import contracts keep the driver apart from the simulator, so
build a :class:`~locar.driver.simulation.SimulatedLink` with ``simulate=locar.sim.simulate``.
"""

from __future__ import annotations

from locar.driver.base import RangingLink
from locar.errors import LocarInputError

SCHEMES = ("locar", "pans", "pans-lec", "ble", "replay")


def link_from_spec(spec: str, **options) -> RangingLink:
    """The (not yet opened) link that ``spec`` names; raises LocarInputError for an unknown scheme."""
    if not isinstance(spec, str) or not spec:
        raise LocarInputError("spec", f"a link spec such as /dev/ttyACM0 or pans:/dev/ttyACM0, got {spec!r}")
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in SCHEMES:
        if spec.startswith(("/", ".")) or spec.upper().startswith("COM"):
            scheme, rest = "locar", spec  # a bare serial port path
        else:
            raise LocarInputError("spec", f"unknown link scheme in {spec!r}: use a port path or one of {', '.join(s + ':' for s in SCHEMES)}")
    if not rest:
        raise LocarInputError("spec", f"{spec!r} names no port, address or recording after {scheme + ':'!r}")
    if scheme == "locar":
        from locar.driver.serial_link import SerialLink

        return SerialLink(rest, **options)
    if scheme in ("pans", "pans-lec"):
        from locar.driver.pans_serial import PansSerialLink

        return PansSerialLink(rest, mode="lec" if scheme == "pans-lec" else "tlv", **options)
    if scheme == "ble":
        from locar.driver.ble import BleLink, resolve_board

        scanner = options.pop("scanner", None)
        return BleLink(resolve_board(rest, scanner=scanner), **{"own_id": rest, **options})
    path, _, node = rest.rpartition("#")
    if not path or not node:
        raise LocarInputError("spec", f"replay needs replay:RECORDING_DIR#NODE, got {spec!r}")
    from locar.driver.replay import ReplayLink
    from locar.io.recording import read_recording

    return ReplayLink(read_recording(path), node, **options)
