"""``locar device``: find boards, configure them, watch or record their ranges.

    locar device list [--all-ports] [--no-ble] [--json]
    locar device config PORT [--id N] [--rate MS|auto] [--format text|json|binary] [--timeout MS] ...
    locar device ranges PORT [--backend locar|pans|ble] [--duration S] [--record DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    p = sub.add_parser("list", help="serial ports and BLE devices that look like boards")
    p.add_argument("--all-ports", action="store_true", help="list every serial port, not only board-like ones")
    p.add_argument("--no-ble", action="store_true", help="skip the BLE scan")
    p.add_argument("--ble-timeout", type=float, default=5.0, metavar="S", help="BLE scan time (default 5 s)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")

    p = sub.add_parser("config", help="configure a board running the LocAR firmware (AT commands, saved in its flash)")
    p.add_argument("port", help="serial port of the board, e.g. /dev/ttyACM0")
    p.add_argument("--id", type=int, help="node id 1..65534")
    p.add_argument("--rate", help="ranging period T_UWB in ms (10..10000), 0 = listen only, or 'auto'")
    p.add_argument("--format", choices=("text", "json", "binary", "protobuf"), help="report format")
    p.add_argument("--timeout", type=int, metavar="MS", help="neighbour eviction timeout (1000..60000 ms)")
    p.add_argument("--channel", type=int, choices=(1, 2, 3, 4, 5, 7), help="UWB channel")
    p.add_argument("--twr-mode", choices=("ss", "ds"), help="single- or double-sided two-way ranging")
    p.add_argument("--antenna-delay", type=int, metavar="TICKS", help="antenna delay calibration (DW1000 time units)")
    p.add_argument("--boot-mode", choices=("off", "ble", "ble+uwb"), help="radios started at power-on")
    p.add_argument("--panid", type=lambda s: int(s, 0), help="PAN id (decimal or 0x hex)")
    radio = p.add_mutually_exclusive_group()
    radio.add_argument("--start", action="store_true", help="start BLE discovery and UWB ranging")
    radio.add_argument("--stop", action="store_true", help="stop UWB ranging")
    p.add_argument("--reboot", action="store_true", help="reboot the board after configuring it")

    p = sub.add_parser("ranges", help="live table of a board's ranges; --record DIR writes a recording")
    p.add_argument("port", help="serial port (locar, pans), BLE address or advertised name (ble), or a link spec "
                   "(locar:PORT, pans:PORT, pans-lec:PORT, ble:NAME, replay:DIR#NODE; see docs/driver.md)")
    p.add_argument("--backend", choices=("locar", "pans", "ble"), default="locar",
                   help="locar: LocAR firmware over USB (default); pans: stock PANS over USB; ble: GATT location data")
    p.add_argument("--pans-mode", choices=("tlv", "lec"), default="tlv", help="PANS interface: binary TLV API or shell lec stream (default %(default)s)")
    p.add_argument("--own-id", help="node id of this board (pans/ble backends; the LocAR firmware says it itself)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--interval", type=float, default=1.0, metavar="S", help="table refresh period (default 1 s)")
    p.add_argument("--no-start", action="store_true", help="do not send AT+STARTUWB (the board already ranges)")
    p.add_argument("--record", metavar="DIR", help="write the ranges as a recording directory (ranges.csv + meta.toml)")
    p.add_argument("--rename", action="append", default=[], metavar="BOARD=NODE",
                   help="name board id BOARD as session node NODE in records and MQTT (e.g. 0x0002=alice); repeatable")
    p.add_argument("--mqtt", metavar="URL", help="also publish every range as a locar.v1 Envelope on "
                   "locar/v1/TEAM/NODE/range (URL like mqtt://host:1883 or mqtts://user:token@host:8883)")
    p.add_argument("--team", help="team id of the --mqtt topics")


def _list(args) -> int:
    from locar.driver.discovery import list_devices

    devices, ble_problem = list_devices(ble=not args.no_ble, ble_timeout_s=args.ble_timeout, all_ports=args.all_ports)
    if args.json:
        print(json.dumps({"devices": [d.__dict__ for d in devices], "ble": ble_problem or "ok"}, indent=2))
        return 0
    if not devices:
        print("no boards found (plug a DWM1001-DEV in over USB; --all-ports lists every serial port)")
    for d in devices:
        ids = f" {d.vid:04x}:{d.pid:04x}" if d.vid is not None and d.pid is not None else ""
        rssi = f" rssi {d.rssi_dbm} dBm" if d.rssi_dbm is not None else ""
        print(f"{d.kind:6} {d.address:28} {d.description}{ids}{rssi}")
    if ble_problem and not args.no_ble:
        print(f"({ble_problem})", file=sys.stderr)
    return 0


def _config(args) -> int:
    from locar.driver.serial_link import SerialLink

    settings = {
        "id": args.id, "rate_ms": None if args.rate is None else (args.rate if args.rate.lower() == "auto" else _int(args.rate, "--rate")),
        "format": args.format, "timeout_ms": args.timeout, "channel": args.channel, "twr_mode": args.twr_mode,
        "antenna_delay": args.antenna_delay, "boot_mode": args.boot_mode, "panid": args.panid,
    }
    with SerialLink(args.port) as link:
        link.configure(**{k: v for k, v in settings.items() if v is not None})
        if args.start:
            link.start_uwb()
        if args.stop:
            link.stop_uwb()
        version = link.version()
        status = link.status()
        print(f"board {link.node_id} on {args.port}: firmware {version.get('firmware')} ({version.get('platform', '?')}), "
              f"state {status.get('state')}, period {status.get('period_ms')} ms, {status.get('neighbors')} neighbours, "
              f"settings {status.get('settings')}")
        if args.reboot:
            link.reboot()
            print("rebooting")
    return 0


def _int(text: str, flag: str) -> int:
    try:
        return int(text)
    except ValueError:
        from locar.errors import LocarInputError

        raise LocarInputError(flag, f"expected an integer or 'auto', got {text!r}") from None


def _open_link(args):
    from locar.driver.factory import SCHEMES, link_from_spec

    scheme = args.port.partition(":")[0]
    if scheme in SCHEMES:  # a link spec names its backend itself
        options = {"own_id": args.own_id} if args.own_id and not args.port.startswith(("locar:", "replay:")) else {}
        if args.port.startswith("replay:"):
            options["speed"] = 1.0
        if scheme == "ble":
            with _ble_scan_errors(args.port):
                return link_from_spec(args.port, **options)
        return link_from_spec(args.port, **options)
    if args.backend == "locar":
        from locar.driver.serial_link import SerialLink

        return SerialLink(args.port)
    if args.backend == "pans":
        from locar.driver.pans_serial import PansSerialLink

        return PansSerialLink(args.port, mode=args.pans_mode, own_id=args.own_id)
    from locar.driver.ble import BleLink, resolve_board

    with _ble_scan_errors(args.port):
        address = resolve_board(args.port)
    return BleLink(address, own_id=args.own_id or args.port)


@contextlib.contextmanager
def _ble_scan_errors(board: str):
    """The scan that resolves a BLE board name: no adapter, no DBus... end as a DeviceError, as in
    ``locar device list`` (bleak raises errors of several types there)."""
    from locar.errors import DeviceError, LocarError

    try:
        yield
    except LocarError:
        raise
    except Exception as err:  # noqa: BLE001 - bleak's adapter/DBus errors have no common base class
        raise DeviceError(f"BLE board {board!r}: BLE scan unavailable: {err or type(err).__name__}") from err


def _link_node(link) -> str:
    """The node a link's board is (the MQTT topic it publishes on)."""
    for name in ("node_id", "own_id", "node"):
        value = getattr(link, name, None)
        if isinstance(value, str) and value:
            return value
    return "board"


class _Publisher:
    """Ranges onto the team's MQTT topics (the CLI wires driver and transport; the library keeps them apart)."""

    def __init__(self, url: str, team: str) -> None:
        from locar.transport.mqtt import MqttTransport
        from locar.v1 import envelope_pb2

        self._envelope = envelope_pb2.Envelope
        self.team = team
        self.transport = MqttTransport(url).connect()
        self.sequence = 0
        self.published = 0
        self.negative_skipped = 0

    def publish(self, node: str, reading) -> None:
        if reading.distance_m < 0.0:
            self.negative_skipped += 1  # the contract's ranges are >= 0; a board may report -5..0 m
            return
        self.sequence += 1
        if self.transport.publish(self.team, node, "range", self._envelope(sequence=self.sequence, range=reading.to_proto())):
            self.published += 1

    def close(self) -> None:
        self.transport.close()


def _ranges(args) -> int:
    from locar.driver.base import NeighbourEvent, RangeReading
    from locar.driver.monitor import RangeMonitor
    from locar.driver.record import parse_renames, rename

    names = parse_renames(args.rename)
    if args.mqtt and not args.team:
        from locar.errors import LocarInputError

        raise LocarInputError("--team", "--mqtt needs the team id of the topics (--team TEAM)")
    if args.record:
        from locar.cli._files import check_output_dir

        check_output_dir(args.record, "--record")  # before recording, not after it
    publisher = _Publisher(args.mqtt, args.team) if args.mqtt else None
    link = _open_link(args)
    try:
        link.open()
    except BaseException:
        if publisher is not None:
            publisher.close()
        raise
    monitor, readings = RangeMonitor(), []
    from locar.driver.serial_link import SerialLink

    started = isinstance(link, SerialLink) and not args.no_start
    tty = sys.stdout.isatty()
    try:
        if started:
            link.start_uwb()
        end = None if args.duration is None else time.monotonic() + args.duration
        next_print = time.monotonic() + args.interval
        while end is None or time.monotonic() < end:
            event = link.poll(0.05)
            if isinstance(event, RangeReading):
                event = rename(event, names)
                monitor.add(event)
                if args.record:
                    readings.append(event)
                if publisher is not None:
                    node = _link_node(link)
                    publisher.publish(names.get(node, node), event)
            elif isinstance(event, NeighbourEvent):
                print(f"[{event.kind}] {event.node} {event.detail}".rstrip(), file=sys.stderr)
            if time.monotonic() >= next_print:
                next_print += args.interval
                print(("\x1b[H\x1b[J" if tty else "") + monitor.format_table(), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if started:
            try:
                link.stop_uwb()
            except Exception:  # the board may be gone; the recording below still gets written
                pass
        link.close()
        if publisher is not None:
            publisher.close()
    print(monitor.format_table())
    if publisher is not None:
        skipped = f", {publisher.negative_skipped} negative ranges not published" if publisher.negative_skipped else ""
        print(f"published {publisher.published} ranges on locar/v1/{args.team}/+/range{skipped}")
    if args.record:
        from locar.cli._files import writing
        from locar.driver.record import readings_to_recording
        from locar.io.recording import write_recording

        rec = readings_to_recording(readings, name=f"device-{args.backend}", meta={"source": args.port})
        with writing(args.record, "--record"):
            path = write_recording(rec, args.record)
        print(f"wrote {len(rec.ranges)} ranges of {len(rec.nodes)} nodes to {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"list": _list, "config": _config, "ranges": _ranges}[args.action](args)
