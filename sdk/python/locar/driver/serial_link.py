"""Serial backend for the LocAR firmware: AT commands with checked replies, reports in every format.

One reader thread owns the port (:class:`~locar.driver.port.PortLink`): it feeds every byte to the
pure :class:`~locar.driver.framing.FrameDecoder`, turns range reports into :class:`RangeReading` s on
the host clock (:class:`~locar.driver.clock.BoardClock`), hands reply lines to the command waiting for
them, and reconnects by itself when the port goes away (unplug, pty closed).

A board reboot is noticed two ways: the boot banner, or board timestamps jumping back (a banner
lost while the cable was out). Either way the board clock re-synchronises, a ``board_reboot``
:class:`NeighbourEvent` is emitted, and (``resume_after_reboot``) the radios this link started are
started again, so the stream continues; settings live in the board's flash and survive by themselves.
With ``STREAMMODE 0`` the board repeats every neighbour's latest range on each report tick: repeats
(same peer, role and measurement time) are dropped and counted in ``repeated_reports``, and an old
measurement is not taken for a reboot (a rebooted board is younger than the time since it was last
heard; an old measurement is not).

Each board reports both ends of its exchanges (``initiator`` True when it polled); node ids are the
boards' 16-bit ids as :func:`~locar.driver.base.board_node_id` strings (``"0x0002"``).
"""

from __future__ import annotations

import logging
import math
import queue
import re
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from locar.driver.base import NeighbourEvent, RangeReading, board_node_id
from locar.driver.clock import BoardClock
from locar.driver.framing import BootReport, DropReport, ErrorReport, FrameDecoder, RangeReport, ReplyLine
from locar.driver.port import DEFAULT_BAUDRATE, PortLink
from locar.errors import CommandError, DeviceError, LocarInputError

log = logging.getLogger(__name__)

FORMATS = {"text": 0, "json": 1, "binary": 2, "protobuf": 3}
TWR_MODES = {"ss": 0, "ds": 1}
BOOT_MODES = {"off": 0, "ble": 1, "ble+uwb": 2}
RSSI_UNKNOWN = -128  # the firmware's "no advertisement heard yet"
REBOOT_JUMP_S = 1.0  # board time going back by more than this may be a reboot


@dataclass(frozen=True)
class NeighbourInfo:
    """One row of ``AT+NEIGHBORS``: ``range_m`` None before the first range, ``age_ms`` since the
    neighbour's last advertisement."""

    node: str
    address: int
    rssi_dbm: int
    range_m: float | None
    age_ms: int
    wants_ranging: bool
    ranges_ok: int
    ranges_failed: int


_DECIMAL = re.compile(r"-?[0-9]{1,20}")  # as the firmware prints integers (int() would take " 7", "+7", "7_0")


def parse_key_values(payload: str) -> dict[str, int | str]:
    """The ``key=value,...`` payload of a ``+STATUS:`` or ``+COUNTERS:`` line as a dict; pure, never raises.

    Values written as the firmware writes integers (``-?[0-9]{1,20}``) become ints, anything else stays
    text (``state``, ``settings``). Items without ``=`` or with an empty key are skipped. Keys are
    whatever the board sent: firmware only adds keys (``uart_dropped``, bytes its port could not
    write to the host, came later), so use ``.get()`` for any key an older board may not send.
    """
    fields: dict[str, int | str] = {}
    for item in payload.split(","):
        key, sep, value = item.partition("=")
        if sep and key:
            fields[key] = int(value) if _DECIMAL.fullmatch(value) else value
    return fields


parse_status = parse_key_values  # its name before AT+COUNTERS used it too; kept for existing callers


def _reply_int(command: str, text: str, value: str, low: int, high: int) -> int:
    """An integer field of the reply line ``text`` to ``command``, or CommandError naming both."""
    if not _DECIMAL.fullmatch(value):
        raise CommandError(command, f"malformed reply {text!r}: {value[:40]!r} is not an integer")
    number = int(value)
    if not low <= number <= high:
        raise CommandError(command, f"malformed reply {text!r}: {number} is outside {low}..{high}")
    return number


def _reply_float(command: str, text: str, value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        number = float("nan")
    if not math.isfinite(number):
        raise CommandError(command, f"malformed reply {text!r}: {value[:40]!r} is not a finite number")
    return number


def _line_name(text: str) -> str | None:
    """The command name a reply line belongs to: ``+NAME:...`` and ``ERROR NAME: ...`` say it."""
    if text.startswith("+") and ":" in text:
        return text[1 : text.index(":")]
    if text.startswith("ERROR ") and ":" in text:
        head = text[6 : text.index(":")]
        return head if head.isalnum() and head.isupper() else None
    return None


def _reply_names(line: str) -> set[str] | None:
    """Names the reply to ``line`` may carry (None: a line that is not an AT+NAME command)."""
    head = line.strip().split(" ", 1)[0].split("=", 1)[0].rstrip("?").upper()
    if not head.startswith("AT+") or len(head) == 3:
        return None
    name = head[3:]
    return {name, "NEIGHBOR"} if name == "NEIGHBORS" else {name}


# A read-only query with a named reply, answered by every LocAR firmware build: the marker _resync waits for.
_RESYNC_COMMAND = "AT+VERSION"
_RESYNC_NAME = "VERSION"


def _check_int(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise LocarInputError(name, f"expected an integer in {low}..{high}, got {value!r}")
    return value


def _choice(name: str, value, table: dict[str, int]) -> int:
    if isinstance(value, str) and value.lower() in table:
        return table[value.lower()]
    if isinstance(value, int) and not isinstance(value, bool) and value in table.values():
        return value
    raise LocarInputError(name, f"expected one of {', '.join(table)} (or {sorted(table.values())}), got {value!r}")


class SerialLink(PortLink):
    """Ranges from one board running the LocAR firmware, over its USB serial port.

    ``port``: a device path (``/dev/ttyACM0``, a pty, a stable ``/dev/serial/by-id/...`` link).
    ``probe``: on :meth:`open`, ask ``AT+ID`` so the link knows the board's id before any range
    (raises :class:`CommandError`/:class:`DeviceError` when nothing answers like a LocAR board).
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        serial_factory: Callable[[str, int], Any] | None = None,
        clock: Callable[[], float] = time.time,
        command_timeout_s: float = 2.0,
        reconnect_interval_s: float = 0.25,
        resume_after_reboot: bool = True,
        probe: bool = True,
        queue_size: int = 10_000,
    ) -> None:
        super().__init__(port, baudrate=baudrate, serial_factory=serial_factory, clock=clock,
                         reconnect_interval_s=reconnect_interval_s, queue_size=queue_size)
        self.command_timeout_s = command_timeout_s
        self.resume_after_reboot = resume_after_reboot
        self._probe = probe
        self.decoder = FrameDecoder()
        self.board_clock = BoardClock()
        self.board_id: int | None = None
        self.board_errors: list[ErrorReport] = []
        self.reboots = 0
        self.last_boot: BootReport | None = None
        self._replies: "queue.Queue[ReplyLine]" = queue.Queue()
        self._command_lock = threading.Lock()
        self._radios: dict[str, bool] = {}  # what this link started: re-applied after a reboot
        self._latest_board_s: float | None = None  # newest board time seen, and when (host clock)
        self._latest_host_s = 0.0
        self._last_report_ms: dict[tuple[int, bool], int] = {}
        self.repeated_reports = 0
        self.late_replies = 0  # replies that came after their command had timed out (dropped)
        self._out_of_step = False  # a command timed out: its reply may still come (see _resync)

    # -- lifecycle ---------------------------------------------------------------------------------
    def open(self, timeout_s: float = 5.0) -> None:
        first = self._thread is None
        super().open(timeout_s)
        if first and self._probe:
            try:
                self.get_id()
            except CommandError as err:
                self.close()
                raise CommandError(err.command, f"{err.reply}; is the board running the LocAR firmware? (boards as shipped run "
                                   "PANS: use PansSerialLink, or locar device ranges --backend pans)") from err
            except BaseException:
                # whatever failed (even a bug, or Ctrl-C): never leave the reader thread holding the port
                self.close()
                raise

    # -- the reader thread -------------------------------------------------------------------------
    def _on_connect(self) -> None:
        # bytes of a line cut by the unplug must not glue onto the first line after it
        self.decoder.reset()

    def _on_bytes(self, data: bytes) -> None:
        items = list(self.decoder.feed(data))
        self._presync_clock(items)
        for item in items:
            self._guard(self._dispatch, item)  # one bad item must not take the rest of the chunk along

    def _dispatch(self, item) -> None:
        if isinstance(item, RangeReport):
            self._on_range(item)
        elif isinstance(item, ReplyLine):
            self._replies.put(item)
        elif isinstance(item, BootReport):
            self._on_boot(item)
        elif isinstance(item, DropReport):
            self._emit(NeighbourEvent(self._clock(), "dropped", board_node_id(item.peer), item.reason))
        elif isinstance(item, ErrorReport):
            log.warning("board %s reports error %d: %s", self.node_id, item.code, item.text)
            self.board_errors = (self.board_errors + [item])[-100:]

    def _set_board(self, board: int) -> None:
        if board != self.board_id and 0 < board < 0xFFFF:
            self.board_id = board
            self.node_id = board_node_id(board)

    def _on_range(self, report: RangeReport) -> None:
        now = self._clock()
        self._set_board(report.board)
        key = (report.peer, report.initiator)
        if self._last_report_ms.get(key) == report.t_ms:
            # STREAMMODE 0 repeats every neighbour's latest range on each report tick
            self.repeated_reports += 1
            return
        board_s = report.t_ms / 1000.0
        if self._latest_board_s is not None and board_s < self._latest_board_s - REBOOT_JUMP_S:
            # Either the board restarted (banner lost) or this is an old measurement repeated by
            # STREAMMODE 0. A restarted board is younger than the time since we last heard it.
            if board_s <= now - self._latest_host_s + REBOOT_JUMP_S:
                self._restart_clock()
                self.board_clock.reboots += 1
                self._rebooted(f"board time went back to {board_s:.3f} s")
        self._last_report_ms[key] = report.t_ms
        if self._latest_board_s is None or board_s >= self._latest_board_s:
            # only the newest board times estimate the offset: old measurements would bias it
            self.board_clock.observe(board_s, now)
            self._latest_board_s, self._latest_host_s = board_s, now
        me, peer = self.node_id, board_node_id(report.peer)
        initiator, responder = (me, peer) if report.initiator else (peer, me)
        self._emit(
            RangeReading(
                host_time_s=self.board_clock.to_host(board_s),
                initiator=initiator,
                responder=responder,
                distance_m=report.range_m,
                board_time_s=board_s,
                rssi_dbm=None if report.rssi_dbm == RSSI_UNKNOWN else float(report.rssi_dbm),
            )
        )

    def _presync_clock(self, items: list) -> None:
        """Give the clock the newest board time of this chunk before mapping any of it.

        A chunk holding many ranges is usually a backlog the board wrote while nobody read the port;
        every one of them arrived now, so the newest gives the tightest offset bound (latency >= 0)
        and the older ones map to their true measurement times instead of all to "now"."""
        newest = None
        for item in items:
            if isinstance(item, BootReport):
                break  # a reboot inside the chunk: the normal path handles the clock restart
            if isinstance(item, RangeReport):
                newest = item.t_ms / 1000.0 if newest is None else max(newest, item.t_ms / 1000.0)
        if newest is not None and (self._latest_board_s is None or newest >= self._latest_board_s):
            now = self._clock()
            self.board_clock.observe(newest, now)
            self._latest_board_s, self._latest_host_s = newest, now

    def _restart_clock(self) -> None:
        self.board_clock.reset()
        self._latest_board_s = None
        self._latest_host_s = 0.0
        self._last_report_ms.clear()

    def _on_boot(self, boot: BootReport) -> None:
        self.last_boot = boot
        self._set_board(boot.board)
        if self._latest_board_s is not None:
            self.board_clock.reboots += 1
            self._restart_clock()
            self._rebooted(f"boot banner ({boot.reset_reason}, settings {boot.settings})")
        else:
            self._restart_clock()
        now = self._clock()
        self.board_clock.observe(boot.t_ms / 1000.0, now)
        self._latest_board_s, self._latest_host_s = boot.t_ms / 1000.0, now

    def _rebooted(self, why: str) -> None:
        self.reboots += 1
        log.info("board %s rebooted: %s", self.node_id, why)
        self._emit(NeighbourEvent(self._clock(), "board_reboot", self.node_id, why))
        if self.resume_after_reboot and any(self._radios.values()):
            # commands wait for replies that this very thread reads: send them from another one
            threading.Thread(target=self._resume, name=f"resume-{self.port}", daemon=True).start()

    def _resume(self) -> None:
        try:
            if self._radios.get("uwb"):
                self.command("AT+STARTUWB")
            elif self._radios.get("ble"):
                self.command("AT+STARTBLE")
        except DeviceError as err:
            log.warning("could not restart the radios of %s after its reboot: %s", self.node_id, err)

    # -- commands ------------------------------------------------------------------------------------
    def command(self, line: str, *, timeout_s: float | None = None) -> list[str]:
        """Send one AT command line; return its reply lines without the final ``OK``.

        Raises :class:`CommandError` with the board's error text on an ``ERROR`` reply or when no
        complete reply arrives within ``timeout_s`` (default ``command_timeout_s``), and
        :class:`DeviceError` when the port stays disconnected that long. After a command timed out,
        the next one first brings the link back in step with the board (:meth:`_resync`: one more
        exchange, with a ``timeout_s`` of its own).
        """
        if "\r" in line or "\n" in line or not line.isprintable():
            raise LocarInputError("line", f"one printable command line without line breaks, got {line!r}")
        timeout = self.command_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        with self._command_lock:
            if not self.wait_connected(timeout):
                raise DeviceError(f"serial port {self.port!r} is not connected; cannot send {line!r}")
            while True:  # replies that arrived after an earlier command timed out
                try:
                    stale = self._replies.get_nowait()
                except queue.Empty:
                    break
                self.late_replies += stale.is_final
            if self._out_of_step:
                self._resync(line, time.monotonic() + timeout, timeout)
                deadline = time.monotonic() + timeout
            self.write(f"{line}\r\n".encode("ascii"))
            try:
                return self._collect_reply(line, deadline, timeout)
            except CommandError as err:
                if err.timed_out:
                    self._out_of_step = True
                raise

    def _next_reply(self, line: str, deadline: float, timeout: float, lines: list[str]) -> ReplyLine:
        left = deadline - time.monotonic()
        try:
            return self._replies.get(timeout=left) if left > 0 else self._replies.get_nowait()
        except queue.Empty:
            got = f" (got {' | '.join(lines)})" if lines else ""
            raise CommandError(line, f"no complete reply within {timeout:g} s{got}", timed_out=True) from None

    def _collect_reply(self, line: str, deadline: float, timeout: float) -> list[str]:
        names = _reply_names(line)
        lines: list[str] = []
        foreign = False  # collecting the late reply of an earlier, timed-out command
        while True:
            reply = self._next_reply(line, deadline, timeout, lines)
            name = _line_name(reply.text)
            if name is not None and names is not None and name not in names:
                foreign = True  # AT has no sequence numbers: the command name tells replies apart
            if reply.is_final and foreign:
                self.late_replies += 1
                log.debug("dropping a late reply (%s) while waiting for %r", " | ".join(lines + [reply.text]), line)
                lines, foreign = [], False
                continue
            if reply.text == "OK":
                return lines
            if reply.is_error:
                raise CommandError(line, reply.text)
            lines.append(reply.text)

    def _resync(self, line: str, deadline: float, timeout: float) -> None:
        """Drain the late replies of timed-out commands before ``line`` is sent.

        A late reply that names its command is told apart by the name, but a bare ``OK`` (the whole
        reply of a setting or an action) is not: taken for the next command's, it would acknowledge a
        command the board has not executed yet, and every later reply would be one behind. The board
        answers in order, so everything before the reply to a named query (``AT+VERSION``) belongs to
        earlier commands and is dropped. If that query goes unanswered too, ``line`` is not sent and
        the link stays out of step.
        """
        self.write(f"{_RESYNC_COMMAND}\r\n".encode("ascii"))
        lines: list[str] = []
        seen_answer = False
        while True:
            try:
                reply = self._next_reply(line, deadline, timeout, lines)
            except CommandError:
                raise CommandError(line, f"not sent: the board is out of step after an earlier timeout and did not "
                                         f"answer {_RESYNC_COMMAND} within {timeout:g} s", timed_out=True) from None
            seen_answer = seen_answer or _line_name(reply.text) == _RESYNC_NAME
            if not seen_answer:
                if reply.is_final:
                    self.late_replies += 1
                    log.debug("resync: dropping a late reply (%s)", " | ".join(lines + [reply.text]))
                    lines = []
                else:
                    lines.append(reply.text)
            elif reply.is_final:
                self._out_of_step = False
                return

    def _reply_line(self, line: str, name: str) -> str:
        prefix = f"+{name}:"
        for text in self.command(line):
            if text.startswith(prefix):
                return text
        raise CommandError(line, f"reply lacks a {prefix} line")

    def _value(self, line: str, name: str) -> str:
        return self._reply_line(line, name)[len(name) + 2 :]

    def _int_value(self, line: str, name: str, low: int, high: int) -> int:
        text = self._reply_line(line, name)
        return _reply_int(line, text, text[len(name) + 2 :], low, high)

    # -- typed settings (validated before they are sent; persisted in the board's flash) --------------
    def get_id(self) -> int:
        """The board's 16-bit id; CommandError when the reply is not one."""
        board = self._int_value("AT+ID", "ID", 0, 0xFFFF)
        self._set_board(board)
        return board

    def set_id(self, node: int) -> None:
        self.command(f"AT+ID {_check_int('id', node, 1, 0xFFFE)}")
        self._set_board(node)

    def set_rate(self, rate_ms: int | str) -> None:
        """``rate_ms``: ranging period T_UWB in ms (10..10000), 0 = listen only, or ``"auto"``."""
        if isinstance(rate_ms, str) and rate_ms.lower() == "auto":
            self.command("AT+RATE AUTO")
            return
        value = _check_int("rate_ms", rate_ms, 0, 10000)
        if 0 < value < 10:
            raise LocarInputError("rate_ms", f"0 (listen only) or 10..10000 ms, got {value}")
        self.command(f"AT+RATE {value}")

    def set_format(self, fmt: str | int) -> None:
        """``"text"``, ``"json"``, ``"binary"`` or ``"protobuf"`` (binary frames with contract range
        records); this link decodes all four."""
        self.command(f"AT+FORMAT {_choice('format', fmt, FORMATS)}")

    def set_timeout(self, timeout_ms: int) -> None:
        """Neighbour eviction timeout."""
        self.command(f"AT+TIMEOUT {_check_int('timeout_ms', timeout_ms, 1000, 60000)}")

    def set_channel(self, channel: int) -> None:
        if channel not in (1, 2, 3, 4, 5, 7):
            raise LocarInputError("channel", f"a DW1000 channel 1, 2, 3, 4, 5 or 7, got {channel!r}")
        self.command(f"AT+CHANNEL {channel}")

    def set_twr_mode(self, mode: str | int) -> None:
        self.command(f"AT+TWRMODE {_choice('twr_mode', mode, TWR_MODES)}")

    def set_stream_mode(self, updated_only: bool) -> None:
        self.command(f"AT+STREAMMODE {1 if updated_only else 0}")

    def set_boot_mode(self, mode: str | int) -> None:
        self.command(f"AT+BOOTMODE {_choice('boot_mode', mode, BOOT_MODES)}")

    def set_panid(self, panid: int) -> None:
        self.command(f"AT+PANID {_check_int('panid', panid, 0, 0xFFFE)}")

    def set_tx_power(self, boosted: bool) -> None:
        self.command(f"AT+TXPOWER {1 if boosted else 0}")

    def calibrate(self, antenna_delay: int) -> None:
        """Antenna delay in DW1000 time units (about 15.65 ps), applied to TX and RX each."""
        self.command(f"AT+CALIBRATE {_check_int('antenna_delay', antenna_delay, 0, 65535)}")

    def configure(self, **settings) -> None:
        """Apply several settings by name: ``id``, ``rate_ms``, ``format``, ``timeout_ms``,
        ``channel``, ``twr_mode``, ``stream_updated_only``, ``boot_mode``, ``panid``,
        ``antenna_delay``. Unknown names are refused before anything is sent."""
        setters = {
            "id": self.set_id, "rate_ms": self.set_rate, "format": self.set_format,
            "timeout_ms": self.set_timeout, "channel": self.set_channel, "twr_mode": self.set_twr_mode,
            "stream_updated_only": self.set_stream_mode, "boot_mode": self.set_boot_mode,
            "panid": self.set_panid, "antenna_delay": self.calibrate, "tx_boosted": self.set_tx_power,
        }
        unknown = sorted(set(settings) - set(setters))
        if unknown:
            raise LocarInputError(unknown[0], f"unknown board setting (known: {', '.join(sorted(setters))})")
        for name, value in settings.items():
            setters[name](value)

    # -- radios ------------------------------------------------------------------------------------
    def start_uwb(self) -> None:
        """Start BLE discovery and UWB ranging (the board polls its neighbours every T_UWB)."""
        self.command("AT+STARTUWB")
        self._radios.update(uwb=True, ble=True)

    def stop_uwb(self) -> None:
        self.command("AT+STOPUWB")
        self._radios["uwb"] = False

    def start_ble(self) -> None:
        self.command("AT+STARTBLE")
        self._radios["ble"] = True

    def stop_ble(self) -> None:
        self.command("AT+STOPBLE")
        self._radios.update(uwb=False, ble=False)

    def reboot(self) -> None:
        self.command("AT+REBOOT")

    def factory_reset(self) -> None:
        """Restore default settings (then the board reboots)."""
        self.command("AT+RESET")

    # -- queries -----------------------------------------------------------------------------------
    def status(self) -> dict[str, int | str]:
        """``AT+STATUS`` as a dict (``state``, ``neighbors``, ``period_ms``, counters such as
        ``uart_dropped``...; see :func:`parse_key_values`: a key an older board does not send is absent)."""
        return parse_key_values(self._value("AT+STATUS", "STATUS"))

    def counters(self) -> dict[str, int | str]:
        """``AT+COUNTERS`` as a dict: the board's error and diagnostic counters since boot, all ints
        (``uart_dropped``, ``uart_rx_dropped``, ``bad_lines``, ``bad_frames``, ``tx_errors``,
        ``foreign_frames``, ``adverts_heard``; docs/firmware.md says what each counts). Firmware sends
        every key it knows, always; a later one may add keys at the end. Firmware from before the
        command answers ``ERROR unknown command``: :class:`CommandError`."""
        return parse_key_values(self._value("AT+COUNTERS", "COUNTERS"))

    def version(self) -> dict[str, str]:
        """``AT+VERSION``: ``firmware``, ``report``, ``settings``, ``platform``."""
        parts = self._value("AT+VERSION", "VERSION").split(",")
        out = {"firmware": parts[0]}
        for item in parts[1:]:
            if "=" in item:
                key, value = item.split("=", 1)
                out[key] = value
        return out

    def board_time_ms(self) -> int:
        """Milliseconds since the board booted (a uint32); CommandError when the reply is not one."""
        return self._int_value("AT+TIME", "TIME", 0, 0xFFFFFFFF)

    def neighbors(self) -> list[NeighbourInfo]:
        """``AT+NEIGHBORS``; CommandError naming the line when a row is malformed."""
        command = "AT+NEIGHBORS"
        out = []
        for text in self.command(command):
            if not text.startswith("+NEIGHBOR:"):
                continue
            f = text[len("+NEIGHBOR:") :].split(",")
            if len(f) != 7 or f[4] not in ("0", "1"):
                raise CommandError(command, f"malformed neighbour line {text!r} (expected id,rssi,range_m|-,age_ms,0|1,ok,failed)")
            address = _reply_int(command, text, f[0], 0, 0xFFFF)
            u32 = [_reply_int(command, text, v, 0, 0xFFFFFFFF) for v in (f[3], f[5], f[6])]
            out.append(
                NeighbourInfo(board_node_id(address), address, _reply_int(command, text, f[1], -128, 127),
                              None if f[2] == "-" else _reply_float(command, text, f[2]),
                              u32[0], f[4] == "1", u32[1], u32[2])
            )
        return out
