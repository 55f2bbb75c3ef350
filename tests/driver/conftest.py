"""Fake boards on real pseudo-terminals (os.openpty) for the serial backends' tests.

``FakeLocarBoard`` speaks the LocAR firmware's AT subset and writes reports in the documented text,
JSON or binary encodings (locar.driver.framing encoders, pinned to firmware/core/src/report.c by the
decoder tests); ``FakePansBoard`` answers ``dwm_loc_get`` like stock PANS and streams ``lec`` lines in
shell mode. ``unplug()``/``replug()`` close the pty and open a new one behind the same symlink, as a
USB device vanishing and coming back. The firmware's own host build is exercised in
test_firmware_integration.py; these fakes let the driver's edge cases run fast and deterministic.
"""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import pytest

from locar.driver import framing
from locar.driver.pans_tlv import encode_loc_get_response


class PtyDevice:
    """A pty whose slave side is reachable through a stable symlink (like /dev/serial/by-id/...)."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master = -1
        self._keep_slave = -1
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.received = bytearray()
        self.plug()

    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        # the device keeps a slave descriptor itself, so its master never reads EIO between clients
        self.master, self._keep_slave = master, slave
        tmp = self.link.with_suffix(".tmp")
        if tmp.is_symlink():
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.link)
        self._stop.clear()
        self._thread = threading.Thread(target=self._read_loop, daemon=True)
        self._thread.start()

    def unplug(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.link.is_symlink():
            self.link.unlink()
        with self._lock:
            os.close(self.master)
            os.close(self._keep_slave)
            self.master = -1

    def write(self, data: bytes) -> None:
        with self._lock:
            if self.master < 0:
                return  # unplugged: the bytes are lost, as on a real cable
            view = memoryview(data)
            while view:
                try:
                    n = os.write(self.master, view)
                    view = view[n:]
                except BlockingIOError:
                    time.sleep(0.001)

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                time.sleep(0.005)
                continue
            except OSError:
                return
            if data:
                self.received += data
                self.on_input(data)

    def on_input(self, data: bytes) -> None:  # pragma: no cover - overridden
        pass

    def close(self) -> None:
        if self.master >= 0:
            self.unplug()


class FakeLocarBoard(PtyDevice):
    """The LocAR firmware as far as the host sees it: AT replies and periodic range reports."""

    def __init__(self, link: Path, *, board_id: int = 7, peers: dict[int, float] | None = None, fmt: int = 0) -> None:
        self.board_id = board_id
        self.peers = peers if peers is not None else {3: 2.5, 9: 7.125}
        self.fmt = fmt
        self.rate_ms = 100
        self.timeout_ms = 9000
        self.antenna_delay = 16436
        self.ranging = False
        self.commands: list[str] = []
        self.boot_wall = time.monotonic()
        self.mute = False  # stop answering commands (a hung board)
        self.reply_delay_s = 0.0
        self.stale_peers: set[int] = set()  # STREAMMODE 0: these peers' last range is repeated as is
        self.reply_frames = 0  # REPLY frames written (binary format)
        self.uart_dropped: int | None = None  # AT+STATUS key of newer firmware; None: an older board
        # the AT+COUNTERS reply, in the firmware's key order; None: a board from before the command
        self.counters: dict[str, int] | None = {
            "uart_dropped": 0, "uart_rx_dropped": 0, "bad_lines": 0, "bad_frames": 0, "tx_errors": 0,
            "foreign_frames": 0, "adverts_heard": 0}
        self._stale_t: dict[int, int] = {}
        self._line = bytearray()
        self._emit_lock = threading.Lock()
        super().__init__(link)
        self._ticker_stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick_loop, daemon=True)
        self._ticker.start()

    def now_ms(self) -> int:
        return int((time.monotonic() - self.boot_wall) * 1000)

    def emit(self, item) -> None:
        if self.fmt == 2:
            if isinstance(item, framing.ReplyLine):
                raise AssertionError("replies go through reply()")
            data = {
                framing.BootReport: framing.encode_boot_frame,
                framing.DropReport: framing.encode_drop_frame,
                framing.ErrorReport: framing.encode_error_frame,
            }[type(item)](item)
        else:
            data = framing.encode_text(item, json_lines=self.fmt == 1)
        self.write(data)

    def reply(self, lines: list[str]) -> None:
        if self.fmt == 2:
            # as the firmware: a reply longer than one frame goes out as several frames of whole lines
            frame: list[str] = []
            for line in lines:
                if frame and sum(len(t) + 2 for t in frame + [line]) > framing.FRAME_MAX_PAYLOAD:
                    self.reply_frames += 1  # counted before it is written: the host may return before we count
                    self.write(framing.encode_reply_frame(frame))
                    frame = []
                frame.append(line)
            self.reply_frames += 1
            self.write(framing.encode_reply_frame(frame))
        else:
            self.write(b"".join(framing.encode_text(framing.ReplyLine(text)) for text in lines))

    def reboot(self, *, banner: bool = True) -> None:
        self.boot_wall = time.monotonic()
        self.ranging = False
        if banner:
            self.emit(framing.BootReport(self.board_id, "0.1.0", "software", "loaded", 0))

    def on_input(self, data: bytes) -> None:
        for byte in data:
            if byte in (0x0D, 0x0A):
                if self._line:
                    line = self._line.decode("ascii", errors="replace")
                    self._line.clear()
                    self.commands.append(line)
                    time.sleep(self.reply_delay_s)  # a slow board: replies late, in order
                    if not self.mute:
                        self.execute(line)
            else:
                self._line.append(byte)

    def execute(self, line: str) -> None:
        name, _, arg = line.partition(" ")
        name = name.upper()
        ok = ["OK"]
        if name == "AT":
            self.reply(ok)
        elif name == "AT+ID":
            if arg:
                if not arg.isdigit() or not 1 <= int(arg) <= 0xFFFE:
                    return self.reply(["ERROR ID: expected a node id 1..65534 (0 and 65535 are reserved)"])
                self.board_id = int(arg)
                return self.reply(ok)
            self.reply([f"+ID:{self.board_id}", "OK"])
        elif name == "AT+RATE":
            self.rate_ms = int(arg)
            self.reply(ok)
        elif name == "AT+TIMEOUT":
            self.timeout_ms = int(arg)
            self.reply(ok)
        elif name == "AT+CALIBRATE":
            self.antenna_delay = int(arg)
            self.reply(ok)
        elif name == "AT+FORMAT":
            self.fmt = int(arg)  # the firmware switches first: the OK already comes in the new format
            self.reply(ok)
        elif name == "AT+STARTUWB":
            self.ranging = True
            self.reply(ok)
        elif name == "AT+STOPUWB":
            self.ranging = False
            self.reply(ok)
        elif name == "AT+VERSION":
            self.reply(["+VERSION:0.1.0,report=1,settings=1,platform=fake", "OK"])
        elif name == "AT+TIME":
            self.reply([f"+TIME:{self.now_ms()}", "OK"])
        elif name == "AT+STATUS":
            dropped = "" if self.uart_dropped is None else f",uart_dropped={self.uart_dropped}"
            self.reply([f"+STATUS:state={'active' if self.ranging else 'off'},ble=1,uwb={int(self.ranging)},neighbors={len(self.peers)},period_ms={self.rate_ms},settings=loaded{dropped}", "OK"])
        elif name == "AT+COUNTERS" and self.counters is not None:
            if arg:
                return self.reply(["ERROR COUNTERS: takes no argument"])
            self.reply(["+COUNTERS:" + ",".join(f"{key}={value}" for key, value in self.counters.items()), "OK"])
        elif name == "AT+NEIGHBORS":
            rows = [f"+NEIGHBOR:{p},-70,{framing._metres(d)},120,1,10,2" for p, d in self.peers.items()]
            self.reply([f"+NEIGHBORS:{len(rows)}", *rows, "+NEIGHBOR:44,-90,-,3000,0,0,0", "OK"])
        elif name == "AT+REBOOT":
            self.reply(ok)
            self.reboot()
        else:
            self.reply([f"ERROR unknown command {name} (try AT+HELP)"])

    def _tick_loop(self) -> None:
        while not self._ticker_stop.wait(0.05):
            if not self.ranging or self.master < 0:
                continue
            t = self.now_ms()
            entries = [framing.RangeReport(self.board_id, p, d, -70, self._stale_t.setdefault(p, t) if p in self.stale_peers else t,
                                           p % 2 == 1, True if self.fmt == 2 else None) for p, d in self.peers.items()]
            if self.fmt == 2:
                self.write(framing.encode_range_frame(self.board_id, t, entries))
            else:
                for e in entries:
                    self.emit(e)

    def close(self) -> None:
        self._ticker_stop.set()
        self._ticker.join()
        super().close()


class FakePansBoard(PtyDevice):
    """Stock PANS: TLV answers to dwm_loc_get, and the shell's lec stream after \\r\\r + lec."""

    def __init__(self, link: Path, *, distances: list[tuple[int, float, int]]) -> None:
        self.distances = distances
        self.requests = 0
        self.shell = False
        self.lec = False
        self._cr = 0
        self._text = bytearray()
        super().__init__(link)
        self._stop_lec = threading.Event()
        self._lec_thread = threading.Thread(target=self._lec_loop, daemon=True)
        self._lec_thread.start()

    def on_input(self, data: bytes) -> None:
        for byte in data:
            if self.shell:
                if byte == 0x0D:
                    if self._text.strip() == b"lec":
                        self.lec = True
                    self._text.clear()
                    self.write(b"\r\ndwm> ")
                else:
                    self._text.append(byte)
                continue
            if byte == 0x0D:
                self._cr += 1
                if self._cr == 2:
                    self.shell = True
                    self.write(b"\r\n\r\nDWM1001 TWR Real Time Location System\r\n\r\ndwm> ")
                continue
            self._cr = 0
            self._text.append(byte)
            if bytes(self._text[-2:]) == b"\x0c\x00":
                self._text.clear()
                self.requests += 1
                self.write(encode_loc_get_response(self.distances))

    def _lec_loop(self) -> None:
        while not self._stop_lec.wait(0.1):
            if self.lec:
                parts = [f"DIST,{len(self.distances)}"]
                for k, (addr, dist, _q) in enumerate(self.distances):
                    parts.append(f"AN{k},{addr:04X},1.00,2.00,0.50,{dist:.2f}")
                parts.append("POS,0.50,0.60,0.70,55")
                self.write((",".join(parts) + "\r\n").encode())

    def close(self) -> None:
        self._stop_lec.set()
        self._lec_thread.join()
        super().close()


@pytest.fixture
def fake_board(tmp_path):
    boards = []

    def make(**kwargs) -> FakeLocarBoard:
        board = FakeLocarBoard(tmp_path / f"board{len(boards)}", **kwargs)
        boards.append(board)
        return board

    yield make
    for board in boards:
        board.close()


@pytest.fixture
def fake_pans_board(tmp_path):
    boards = []

    def make(**kwargs) -> FakePansBoard:
        board = FakePansBoard(tmp_path / f"pans{len(boards)}", **kwargs)
        boards.append(board)
        return board

    yield make
    for board in boards:
        board.close()
