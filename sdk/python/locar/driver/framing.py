"""Pure incremental decoder for the LocAR firmware's UART output (no I/O; fed arbitrary byte chunks).

The firmware writes one of three report formats (``AT+FORMAT 0|1|2``, see
``firmware/core/include/locar/report.h`` and ``firmware/core/src/report.c``), and the format can change
mid-stream (the ``OK`` of ``AT+FORMAT 2`` already arrives as a binary frame), so one decoder reads all
three at once:

- **text lines** ending in ``\\r\\n``: ``+RANGE:v,t_ms,self,peer,range_m,rssi,role``,
  ``+BOOT:v,t_ms,id,fw,reset,settings``, ``+DROP:v,t_ms,peer,reason``, ``+ERROR:v,t_ms,code,text``;
- **JSON lines**: ``{"v":1,"type":"range"|"boot"|"drop"|"error",...}`` with the same fields;
- **binary frames**: ``'@'`` (0x40), version (1), type, uint16 LE payload length, payload,
  CRC-16/CCITT-FALSE (LE) over version..payload. Types: 1 command reply (the reply text),
  2 ranges, 3 neighbour drop, 4 boot banner, 5 asynchronous error, 6 ranges as varint-length-delimited
  protobuf ``locar.v1.Envelope`` records (``AT+FORMAT 3``; ids in decimal, times since boot).

Command replies (``+NAME:...`` lines, then ``OK`` or ``ERROR ...``) are plain text in the text and
JSON formats and type-1 frames in the binary format (a long reply spans several frames of whole
lines; only the last ends in ``OK``/``ERROR``); all come out as :class:`ReplyLine` items, one per line.

Resynchronisation: a text line never contains the bytes ``'@' 0x01`` (0x01 is not printable), so a
frame header is recognised anywhere; a frame whose CRC fails gives back all its bytes but the ``'@'``
to the scanner, so a false header hidden in garbage can never swallow a real frame. Non-printable
bytes between lines are skipped; a non-printable byte inside a line discards the line so far (the
line was corrupted); lines that parse as nothing known are discarded. Every discarded byte is
counted in :attr:`FrameDecoder.skipped_bytes` (line terminators excepted) and logged at debug level;
nothing here ever raises on input bytes.

Validation: every report, whatever format it came in, must fit the binary format's field ranges
(16-bit ids, 32-bit millisecond times, int8 RSSI, uint8 error codes, a finite range that fits int32
millimetres): text, JSON and protobuf can carry any number, and a NaN, an infinity or a 17-bit id
must not reach the link. A FORMAT 3 frame is a list of records: a record that fails on its own
(does not parse, carries no range, values out of range) is left out and counted in
:attr:`FrameDecoder.bad_records`, and the frame's other records are kept.
"""

from __future__ import annotations

import json
import logging
import math
import re
import struct
from dataclasses import dataclass, field
from typing import Iterator, Union

log = logging.getLogger(__name__)

REPORT_VERSION = 1
FRAME_MAGIC = 0x40
FRAME_OVERHEAD = 7
FRAME_MAX_PAYLOAD = 512
MAX_LINE = 1024  # longest reply line is +STATUS (at most 479 bytes with its CRLF: docs/firmware.md)

FRAME_REPLY, FRAME_RANGE, FRAME_DROP, FRAME_BOOT, FRAME_ERROR, FRAME_RANGE_PB = 1, 2, 3, 4, 5, 6
RANGE_FLAG_INITIATOR, RANGE_FLAG_DSTWR = 0x01, 0x02
RESET_REASONS = {0: "power-on", 1: "software", 2: "watchdog", 3: "pin", 4: "lockup", 5: "other"}
DROP_REASONS = {0: "timeout", 1: "evicted"}
SETTINGS_STATUS = {0: "loaded", 1: "defaults-empty", 2: "defaults-corrupt", 3: "defaults-version", 4: "defaults-invalid"}

_HEADER = struct.Struct("<BBBH")
_RANGE_HEAD = struct.Struct("<HIB")
_RANGE_ENTRY = struct.Struct("<HiBBI")  # rssi is int8: unpacked as B and sign-fixed (struct has no i8 pad)
_BOOT = struct.Struct("<HBBBBBBI")
_DROP = struct.Struct("<IHB")
_ERROR_HEAD = struct.Struct("<IB")
# a range must fit the binary format's int32 millimetres (the firmware itself reports -5 m .. 100 m)
RANGE_MIN_M, RANGE_MAX_M = -(2**31) / 1000.0, (2**31 - 1) / 1000.0
_INT_TEXT = re.compile(r"-?[0-9]{1,20}")  # as the firmware prints them: no sign '+', spaces or '_'


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), as ``firmware/core/src/crc.c``."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# ----------------------------------------------------------------------------------------------- items


@dataclass(frozen=True)
class RangeReport:
    """One range the board measured with ``peer`` (16-bit UWB ids). ``t_ms``: measurement time, ms
    since the board booted; ``initiator``: the board started the exchange; ``ds_twr``: double-sided."""

    board: int
    peer: int
    range_m: float
    rssi_dbm: int
    t_ms: int
    initiator: bool
    ds_twr: bool | None = None  # text/JSON lines do not carry the TWR mode


@dataclass(frozen=True)
class BootReport:
    """The boot banner: the board (re)started ``t_ms`` ms ago with node id ``board``."""

    board: int
    firmware: str
    reset_reason: str
    settings: str
    t_ms: int


@dataclass(frozen=True)
class DropReport:
    peer: int
    reason: str
    t_ms: int


@dataclass(frozen=True)
class ErrorReport:
    code: int
    text: str
    t_ms: int


@dataclass(frozen=True)
class ReplyLine:
    """One line of a command reply (``+NAME:...``, ``OK`` or ``ERROR ...``), without its ``\\r\\n``."""

    text: str

    @property
    def is_final(self) -> bool:
        return self.text == "OK" or self.text.startswith("ERROR")

    @property
    def is_error(self) -> bool:
        return self.text.startswith("ERROR")


Report = Union[RangeReport, BootReport, DropReport, ErrorReport, ReplyLine]

_ASYNC_PREFIXES = ("+RANGE:", "+BOOT:", "+DROP:", "+ERROR:")


# ----------------------------------------------------------------------------------------------- parsing


class _BadLine(ValueError):
    pass


def _int(text: str) -> int:
    if not _INT_TEXT.fullmatch(text):
        raise _BadLine(f"{text!r} is not an integer")
    return int(text)


def _checked(report: Report) -> Report:
    """Text, JSON and protobuf carry numbers of any size: keep the binary format's field ranges."""
    if isinstance(report, ReplyLine):
        return report
    for name in ("board", "peer"):
        value = getattr(report, name, 0)
        if not 0 <= value <= 0xFFFF:
            raise _BadLine(f"{name} id {value} is not a 16-bit value")
    if not 0 <= report.t_ms <= 0xFFFFFFFF:
        raise _BadLine(f"t_ms {report.t_ms} is not a 32-bit millisecond count")
    if isinstance(report, ErrorReport) and not 0 <= report.code <= 0xFF:
        raise _BadLine(f"error code {report.code} is not a uint8")
    if isinstance(report, RangeReport):
        if not -128 <= report.rssi_dbm <= 127:
            raise _BadLine(f"rssi {report.rssi_dbm} dBm is not an int8")
        if not math.isfinite(report.range_m):
            raise _BadLine(f"range {report.range_m} is not finite")
        if not RANGE_MIN_M <= report.range_m <= RANGE_MAX_M:
            raise _BadLine(f"range {report.range_m} m does not fit int32 millimetres")
    return report


def _version(v) -> None:
    if isinstance(v, bool) or v != REPORT_VERSION:
        raise _BadLine(f"report format version {v!r} (this driver reads version {REPORT_VERSION})")


def _json_int(obj: dict, key: str) -> int:
    """An integer field of a JSON report. ``1e400`` and ``Infinity`` parse as float infinities and
    ``int()`` of those raises OverflowError, not ValueError: refuse every non-integer up front."""
    value = obj[key]
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, float) and value.is_integer():  # False for inf and NaN
        return int(value)
    raise _BadLine(f"{key} {value!r} is not an integer")


def _json_float(obj: dict, key: str) -> float:
    value = obj[key]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)  # a JSON integer too big for a float raises OverflowError here
    raise _BadLine(f"{key} {value!r} is not a number")


def _json_str(obj: dict, key: str) -> str:
    value = obj[key]
    if not isinstance(value, str):
        raise _BadLine(f"{key} {value!r} is not a string")
    return value


def parse_text_line(line: str) -> Report:
    """One text-format line (without ``\\r\\n``) as an item; raises ValueError when it is none."""
    if line.startswith("{"):
        return _parse_json_line(line)
    if line.startswith("+RANGE:"):
        f = line[7:].split(",")
        if len(f) != 7 or f[6] not in ("I", "R"):
            raise _BadLine("+RANGE needs 7 fields v,t_ms,self,peer,range_m,rssi,role")
        _version(_int(f[0]))
        try:
            range_m = float(f[4])
        except ValueError as err:
            raise _BadLine(f"range {f[4]!r} is not a number") from err
        return _checked(RangeReport(_int(f[2]), _int(f[3]), range_m, _int(f[5]), _int(f[1]), f[6] == "I"))
    if line.startswith("+BOOT:"):
        f = line[6:].split(",")
        if len(f) != 6:
            raise _BadLine("+BOOT needs 6 fields v,t_ms,id,fw,reset,settings")
        _version(_int(f[0]))
        return _checked(BootReport(_int(f[2]), f[3], f[4], f[5], _int(f[1])))
    if line.startswith("+DROP:"):
        f = line[6:].split(",")
        if len(f) != 4:
            raise _BadLine("+DROP needs 4 fields v,t_ms,peer,reason")
        _version(_int(f[0]))
        return _checked(DropReport(_int(f[2]), f[3], _int(f[1])))
    if line.startswith("+ERROR:"):
        f = line[7:].split(",", 3)
        if len(f) != 4:
            raise _BadLine("+ERROR needs 4 fields v,t_ms,code,text")
        _version(_int(f[0]))
        return _checked(ErrorReport(_int(f[2]), f[3], _int(f[1])))
    if line == "OK" or line.startswith("ERROR"):
        return ReplyLine(line)
    if line.startswith("+") and ":" in line:
        name = line[1 : line.index(":")]
        if name and name.isalnum() and name.isupper():
            return ReplyLine(line)
    raise _BadLine("not a LocAR report or reply line")


def _parse_json_line(line: str) -> Report:
    try:
        obj = json.loads(line)
    except (ValueError, RecursionError) as err:  # RecursionError: "[[[[..." nested deeper than the stack
        raise _BadLine(f"bad JSON: {err}") from err
    if not isinstance(obj, dict):
        raise _BadLine("a JSON report must be an object")
    try:
        _version(obj.get("v"))
        kind = obj["type"]
        if kind == "range":
            if obj["role"] not in ("I", "R"):
                raise _BadLine(f"role {obj['role']!r}")
            return _checked(RangeReport(_json_int(obj, "self"), _json_int(obj, "peer"), _json_float(obj, "range_m"),
                                        _json_int(obj, "rssi"), _json_int(obj, "t_ms"), obj["role"] == "I"))
        if kind == "boot":
            return _checked(BootReport(_json_int(obj, "id"), _json_str(obj, "fw"), _json_str(obj, "reset"),
                                       _json_str(obj, "settings"), _json_int(obj, "t_ms")))
        if kind == "drop":
            return _checked(DropReport(_json_int(obj, "peer"), _json_str(obj, "reason"), _json_int(obj, "t_ms")))
        if kind == "error":
            return _checked(ErrorReport(_json_int(obj, "code"), _json_str(obj, "text"), _json_int(obj, "t_ms")))
    except KeyError as err:
        raise _BadLine(f"JSON report lacks the field {err}") from err
    except (TypeError, ValueError, OverflowError) as err:
        raise _BadLine(f"JSON report mistypes a field: {err}") from err
    raise _BadLine(f"unknown JSON report type {kind!r}")


def parse_frame(kind: int, payload: bytes) -> list[Report]:
    """The items of one CRC-checked binary frame; raises ValueError when the payload is malformed.
    A FORMAT 3 record that is malformed on its own is left out (:class:`FrameDecoder` counts those)."""
    return _parse_frame(kind, payload)[0]


def _parse_frame(kind: int, payload: bytes) -> tuple[list[Report], list[str]]:
    """The items of one frame, and why each FORMAT 3 record left out of them was left out."""
    if kind == FRAME_RANGE_PB:
        return _parse_envelopes(payload)
    return [_checked(item) for item in _parse_fixed_frame(kind, payload)], []


def _parse_fixed_frame(kind: int, payload: bytes) -> list[Report]:
    if kind == FRAME_REPLY:
        text = payload.decode("ascii", errors="replace")
        return [ReplyLine(line) for line in text.split("\r\n") if line]
    if kind == FRAME_RANGE:
        if len(payload) < _RANGE_HEAD.size:
            raise _BadLine("range frame shorter than its header")
        board, _report_ms, count = _RANGE_HEAD.unpack_from(payload)
        if len(payload) != _RANGE_HEAD.size + count * _RANGE_ENTRY.size:
            raise _BadLine(f"range frame of {len(payload)} bytes cannot hold {count} entries")
        out: list[Report] = []
        for i in range(count):
            peer, mm, rssi, flags, t_ms = _RANGE_ENTRY.unpack_from(payload, _RANGE_HEAD.size + i * _RANGE_ENTRY.size)
            rssi = rssi - 256 if rssi > 127 else rssi
            out.append(RangeReport(board, peer, mm / 1000.0, rssi, t_ms, bool(flags & RANGE_FLAG_INITIATOR), bool(flags & RANGE_FLAG_DSTWR)))
        return out
    if kind == FRAME_BOOT:
        if len(payload) != _BOOT.size:
            raise _BadLine("boot frame must be 12 bytes")
        board, major, minor, patch, reset, settings, version, t_ms = _BOOT.unpack(payload)
        _version(version)
        return [BootReport(board, f"{major}.{minor}.{patch}", RESET_REASONS.get(reset, "other"), SETTINGS_STATUS.get(settings, "unknown"), t_ms)]
    if kind == FRAME_DROP:
        if len(payload) != _DROP.size:
            raise _BadLine("drop frame must be 7 bytes")
        t_ms, peer, reason = _DROP.unpack(payload)
        return [DropReport(peer, DROP_REASONS.get(reason, f"reason-{reason}"), t_ms)]
    if kind == FRAME_ERROR:
        if len(payload) < _ERROR_HEAD.size:
            raise _BadLine("error frame shorter than its header")
        t_ms, code = _ERROR_HEAD.unpack_from(payload)
        return [ErrorReport(code, payload[_ERROR_HEAD.size :].decode("ascii", errors="replace"), t_ms)]
    raise _BadLine(f"unknown frame type {kind}")


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if pos >= len(data) or shift > 63:
            raise _BadLine("truncated or overlong varint")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def _parse_envelopes(payload: bytes) -> tuple[list[Report], list[str]]:
    """FORMAT 3 range frames: ``locar.v1.Envelope`` records, each behind its varint length.

    A broken length prefix loses the frame (the next record cannot be found: raises); a record that
    is bad on its own is left out, with the reason, and the others are kept."""
    out: list[Report] = []
    rejected: list[str] = []
    pos = 0
    while pos < len(payload):
        length, pos = _varint(payload, pos)
        if pos + length > len(payload):
            raise _BadLine(f"envelope record of {length} bytes overruns the frame")
        record = payload[pos : pos + length]
        pos += length
        try:
            out.append(_envelope_range(record))
        except _BadLine as err:
            rejected.append(str(err))
    return out, rejected


def _decimal_id(name: str, text: str) -> int:
    # int() would also take " 7", "+7", "7_0" and non-ASCII digits; the firmware writes plain decimals
    if not (text.isascii() and text.isdigit() and len(text) <= 5):
        raise _BadLine(f"{name} {text[:20]!r} is not a decimal 16-bit board id")
    return int(text)


def _envelope_range(record: bytes) -> RangeReport:
    from google.protobuf.message import DecodeError

    from locar.v1 import envelope_pb2  # lazy: protobuf only for boards set to FORMAT 3

    env = envelope_pb2.Envelope()
    try:
        env.ParseFromString(record)
    except DecodeError as err:
        raise _BadLine(f"envelope record does not parse: {err}") from err
    if env.WhichOneof("payload") != "range":
        raise _BadLine(f"a FORMAT 3 record carries {env.WhichOneof('payload')!r}, not a range")
    r = env.range
    board = _decimal_id("sender_id", env.sender_id)
    a, b = _decimal_id("initiator_id", r.initiator_id), _decimal_id("responder_id", r.responder_id)
    if board not in (a, b):
        raise _BadLine(f"board {board} is neither end of the range {a} -> {b}")
    # round() of an infinity raises OverflowError and of a NaN ValueError: check before converting
    if not math.isfinite(r.time_s) or not 0 <= r.time_s <= 0xFFFFFFFF / 1000.0:
        raise _BadLine(f"time_s {r.time_s} is not a 32-bit millisecond count")
    rssi = -128
    if r.HasField("rssi_dbm"):
        if not -128 <= r.rssi_dbm <= 127:  # False for NaN
            raise _BadLine(f"rssi {r.rssi_dbm} dBm is not an int8")
        rssi = round(r.rssi_dbm)
    return _checked(RangeReport(board, b if board == a else a, r.distance_m, rssi, round(r.time_s * 1000), board == a))


# ----------------------------------------------------------------------------------------------- decoder


def _printable(byte: int) -> bool:
    return 0x20 <= byte <= 0x7E or byte == 0x09


@dataclass
class FrameDecoder:
    """Feed raw UART bytes with :meth:`feed`; iterate the decoded items, in stream order.

    Counters: ``skipped_bytes`` (bytes that belonged to nothing decodable), ``crc_errors``,
    ``bad_lines`` (complete lines that parsed as nothing), ``bad_frames`` (CRC-valid frames with a
    malformed payload), ``bad_records`` (FORMAT 3 records left out of a frame whose other records
    were kept), ``items`` (decoded). Deterministic: the items do not depend on how the stream was
    split into chunks.

    :meth:`feed` never raises on input bytes: the parsers raise ValueError for what they refuse, and
    any other exception a parser might still raise on some input drops that line or frame too
    (counted the same way, logged as a warning with its traceback: it is a parser bug to fix), so
    one bad report can never stop the bytes after it from being decoded.
    """

    skipped_bytes: int = 0
    crc_errors: int = 0
    bad_lines: int = 0
    bad_frames: int = 0
    bad_records: int = 0
    items: int = 0
    _buf: bytearray = field(default_factory=bytearray)
    _line: bytearray = field(default_factory=bytearray)
    _line_dirty: bool = False  # the current line overflowed: discard it at its end

    def feed(self, chunk: bytes) -> Iterator[Report]:
        self._buf += chunk
        buf = self._buf
        i = 0
        try:
            while i < len(buf):
                byte = buf[i]
                if byte == FRAME_MAGIC:
                    status, used, found = self._try_frame(buf, i)
                    if status == "wait":
                        break
                    if status == "frame":
                        if self._line:
                            self._discard_line("cut by a binary frame")
                        i += used
                        for item in found:
                            self.items += 1
                            yield item
                        continue
                    # not a frame: '@' at a line start is garbage, inside a line it is text
                    if not self._line:
                        self._skip(1, "stray '@'")
                        i += 1
                        continue
                if byte in (0x0D, 0x0A):
                    i += 1
                    item = self._end_line()
                    if item is not None:
                        self.items += 1
                        yield item
                    continue
                if not _printable(byte):
                    if self._line:
                        self._discard_line("non-printable byte inside a line")
                    self._skip(1, f"non-printable byte 0x{byte:02X}")
                    i += 1
                    continue
                if len(self._line) >= MAX_LINE:
                    self._line_dirty = True
                    self.skipped_bytes += 1
                else:
                    self._line.append(byte)
                i += 1
        finally:
            del buf[:i]

    def reset(self) -> None:
        """Forget a partial line or frame (after a reconnect: its rest is gone); counters stay."""
        if self._buf or self._line:
            self._skip(len(self._buf) + len(self._line), "partial input before a reconnect")
        self._buf.clear()
        self._line.clear()
        self._line_dirty = False

    def _try_frame(self, buf: bytearray, i: int) -> tuple[str, int, list[Report]]:
        """('wait', 0, []) when more bytes are needed, ('no', 0, []) when buf[i] starts no frame,
        ('frame', length, items) for a CRC-valid frame (items may be empty if its payload is bad)."""
        avail = len(buf) - i
        if avail < 2:
            return "wait", 0, []
        if buf[i + 1] != REPORT_VERSION:
            return "no", 0, []
        if avail < _HEADER.size:
            return "wait", 0, []
        _magic, _version_byte, kind, length = _HEADER.unpack_from(buf, i)
        if length > FRAME_MAX_PAYLOAD:
            return "no", 0, []
        total = length + FRAME_OVERHEAD
        if avail < total:
            return "wait", 0, []
        body = bytes(buf[i + 1 : i + 5 + length])
        (crc,) = struct.unpack_from("<H", buf, i + 5 + length)
        if crc != crc16_ccitt(body):
            self.crc_errors += 1
            return "no", 0, []
        payload = body[4:]
        try:
            items, rejected = _parse_frame(kind, payload)
        except ValueError as err:
            self.bad_frames += 1
            self.skipped_bytes += total
            log.debug("dropping a type-%d frame: %s", kind, err)
            return "frame", total, []
        except Exception:  # a parser bug: the frame is lost, the stream must not be
            self.bad_frames += 1
            self.skipped_bytes += total
            log.warning("dropping a type-%d frame the parser failed on: %s", kind, payload.hex(), exc_info=True)
            return "frame", total, []
        for why in rejected:
            self.bad_records += 1
            log.debug("dropping a record of a type-%d frame: %s", kind, why)
        return "frame", total, items

    def _skip(self, count: int, why: str) -> None:
        self.skipped_bytes += count
        log.debug("skipping %d byte(s): %s", count, why)

    def _discard_line(self, why: str) -> None:
        self.skipped_bytes += len(self._line)
        log.debug("discarding %d bytes of a line (%s): %r", len(self._line), why, bytes(self._line[:80]))
        self._line.clear()
        self._line_dirty = False

    def _end_line(self) -> Report | None:
        if not self._line:
            self._line_dirty = False
            return None  # the \n of \r\n, or a blank line
        if self._line_dirty:
            self.bad_lines += 1
            self._discard_line(f"longer than {MAX_LINE} characters")
            return None
        text = self._line.decode("ascii")
        try:
            item = parse_text_line(text)
        except ValueError as err:
            self.bad_lines += 1
            self._discard_line(str(err))
            return None
        except Exception:  # a parser bug: the line is lost, the stream must not be
            self.bad_lines += 1
            log.warning("the line parser failed on %r", text[:80], exc_info=True)
            self._discard_line("the parser failed")
            return None
        self._line.clear()
        return item


# ----------------------------------------------------------------------------------------------- encoders
# The firmware's encodings, written down a second time in Python: used by tests, by fake boards and by
# anyone simulating a LocAR board. Keep in step with firmware/core/src/report.c.


def encode_frame(kind: int, payload: bytes) -> bytes:
    if len(payload) > FRAME_MAX_PAYLOAD:
        raise ValueError(f"frame payload of {len(payload)} bytes exceeds {FRAME_MAX_PAYLOAD}")
    body = bytes([REPORT_VERSION, kind]) + struct.pack("<H", len(payload)) + payload
    return bytes([FRAME_MAGIC]) + body + struct.pack("<H", crc16_ccitt(body))


def encode_range_frame(board: int, report_ms: int, entries: list[RangeReport]) -> bytes:
    payload = _RANGE_HEAD.pack(board, report_ms, len(entries))
    for e in entries:
        flags = (RANGE_FLAG_INITIATOR if e.initiator else 0) | (RANGE_FLAG_DSTWR if e.ds_twr else 0)
        payload += _RANGE_ENTRY.pack(e.peer, round(e.range_m * 1000), e.rssi_dbm & 0xFF, flags, e.t_ms)
    return encode_frame(FRAME_RANGE, payload)


def encode_boot_frame(boot: BootReport) -> bytes:
    major, minor, patch = (int(x) for x in boot.firmware.split("."))
    reset = {v: k for k, v in RESET_REASONS.items()}.get(boot.reset_reason, 5)
    settings = {v: k for k, v in SETTINGS_STATUS.items()}.get(boot.settings, 0)
    return encode_frame(FRAME_BOOT, _BOOT.pack(boot.board, major, minor, patch, reset, settings, REPORT_VERSION, boot.t_ms))


def encode_drop_frame(drop: DropReport) -> bytes:
    reason = {v: k for k, v in DROP_REASONS.items()}.get(drop.reason, 0)
    return encode_frame(FRAME_DROP, _DROP.pack(drop.t_ms, drop.peer, reason))


def encode_error_frame(error: ErrorReport) -> bytes:
    return encode_frame(FRAME_ERROR, _ERROR_HEAD.pack(error.t_ms, error.code) + error.text.encode("ascii"))


def encode_reply_frame(lines: list[str]) -> bytes:
    return encode_frame(FRAME_REPLY, "".join(f"{line}\r\n" for line in lines).encode("ascii"))


def _metres(range_m: float) -> str:
    mm = round(range_m * 1000)
    sign = "-" if mm < 0 else ""
    return f"{sign}{abs(mm) // 1000}.{abs(mm) % 1000:03d}"


def encode_text(item: Report, *, json_lines: bool = False) -> bytes:
    """The text (or JSON-lines) form of one item, with its ``\\r\\n``, as the firmware prints it."""
    if isinstance(item, ReplyLine):
        return f"{item.text}\r\n".encode("ascii")
    v = REPORT_VERSION
    if isinstance(item, RangeReport):
        role = "I" if item.initiator else "R"
        if json_lines:
            text = f'{{"v":{v},"type":"range","t_ms":{item.t_ms},"self":{item.board},"peer":{item.peer},"range_m":{_metres(item.range_m)},"rssi":{item.rssi_dbm},"role":"{role}"}}'
        else:
            text = f"+RANGE:{v},{item.t_ms},{item.board},{item.peer},{_metres(item.range_m)},{item.rssi_dbm},{role}"
    elif isinstance(item, BootReport):
        if json_lines:
            text = f'{{"v":{v},"type":"boot","t_ms":{item.t_ms},"id":{item.board},"fw":"{item.firmware}","reset":"{item.reset_reason}","settings":"{item.settings}"}}'
        else:
            text = f"+BOOT:{v},{item.t_ms},{item.board},{item.firmware},{item.reset_reason},{item.settings}"
    elif isinstance(item, DropReport):
        if json_lines:
            text = f'{{"v":{v},"type":"drop","t_ms":{item.t_ms},"peer":{item.peer},"reason":"{item.reason}"}}'
        else:
            text = f"+DROP:{v},{item.t_ms},{item.peer},{item.reason}"
    elif isinstance(item, ErrorReport):
        if json_lines:
            text = f'{{"v":{v},"type":"error","t_ms":{item.t_ms},"code":{item.code},"text":"{item.text}"}}'
        else:
            text = f"+ERROR:{v},{item.t_ms},{item.code},{item.text}"
    else:  # pragma: no cover - exhaustive over Report
        raise TypeError(item)
    return f"{text}\r\n".encode("ascii")
