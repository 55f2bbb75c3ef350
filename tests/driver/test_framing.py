"""The LocAR firmware's report decoder: byte strings built from the documented encodings
(firmware/core/include/locar/report.h, firmware/core/src/report.c), every split point, garbage."""

import logging
import math
import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from locar.driver import framing
from locar.driver.framing import (
    BootReport,
    DropReport,
    ErrorReport,
    FrameDecoder,
    RangeReport,
    ReplyLine,
    crc16_ccitt,
)


def _decode(data: bytes, decoder=None):
    decoder = decoder or FrameDecoder()
    return list(decoder.feed(data)), decoder


def test_crc_is_ccitt_false():
    assert crc16_ccitt(b"123456789") == 0x29B1  # the CRC catalogue's check value


def test_binary_range_frame_written_out_by_hand_from_report_h():
    # '@', version 1, type 2, length 31; payload: self=1, report t=3481 ms, 2 entries of
    # (peer u16, range_mm i32, rssi i8, flags u8, t_ms u32); CRC-16/CCITT-FALSE over bytes 1..n
    payload = struct.pack("<HIB", 1, 3481, 2)
    payload += struct.pack("<HibBI", 2, 5000, -73, 0x03, 3409) + struct.pack("<HibBI", 2, 4998, -73, 0x02, 3432)
    body = bytes([1, 2]) + struct.pack("<H", len(payload)) + payload
    frame = b"@" + body + struct.pack("<H", crc16_ccitt(body))
    items, decoder = _decode(frame)
    assert items == [
        RangeReport(1, 2, 5.0, -73, 3409, True, True),
        RangeReport(1, 2, 4.998, -73, 3432, False, True),
    ]
    assert decoder.skipped_bytes == 0 and decoder.crc_errors == 0


def _hex(text: str) -> bytes:
    return bytes.fromhex(text.replace("|", " "))


def test_byte_examples_of_docs_firmware_md_decode():
    # the byte-level examples of docs/firmware.md (asserted on the C side by firmware test_report)
    stream = _hex("40 01 02 1F 00 | 01 00  40 06 00 00  02 | 02 00 C4 0B 00 00 BB 03 DC 05 00 00 | 03 00 A7 0F 00 00 B9 02 FE 05 00 00 | 89 79")
    stream += _hex("40 01 04 0C 00 | 01 00 00 01 00 01 02 01 00 00 00 00 | 74 3E")
    stream += _hex("40 01 03 07 00 | E0 2E 00 00 03 00 00 | 3A F8")
    stream += _hex("40 01 01 0B 00 | 2B 49 44 3A 31 0D 0A 4F 4B 0D 0A | 14 05")
    items, decoder = _decode(stream)
    assert items == [
        RangeReport(1, 2, 3.012, -69, 1500, True, True),
        RangeReport(1, 3, 4.007, -71, 1534, False, True),
        BootReport(1, "0.1.0", "software", "defaults-corrupt", 0),
        DropReport(3, "timeout", 12000),
        ReplyLine("+ID:1"),
        ReplyLine("OK"),
    ]
    assert decoder.skipped_bytes == 0 and decoder.crc_errors == 0


def test_format3_envelope_records_decode_to_ranges():
    # docs/firmware.md's FORMAT 3 record: self 1, seq 5, report 1.6 s, 1 -> 2 at 1.5 s, 3.012 m, -69 dBm
    record = _hex("31 12 01 31 18 05 21 9A 99 99 99 99 99 F9 3F 5A 21 0A 01 31 12 01 32 19 00 00 00 00 00 00 F8 3F"
                  "21 7F 6A BC 74 93 18 08 40 29 00 00 00 00 00 40 51 C0")
    # and one built with the contract's generated code: board 2 answered 1's poll, no RSSI known
    from locar.v1 import envelope_pb2, types_pb2

    env = envelope_pb2.Envelope(sender_id="2", sequence=6, sent_time_s=1.7,
                                range=types_pb2.RangeSample(initiator_id="1", responder_id="2", time_s=1.625, distance_m=3.5))
    body = env.SerializeToString()
    frame = framing.encode_frame(framing.FRAME_RANGE_PB, record + bytes([len(body)]) + body)
    items, decoder = _decode(frame)
    assert items == [RangeReport(1, 2, 3.012, -69, 1500, True), RangeReport(2, 1, 3.5, -128, 1625, False)]
    bad = framing.encode_frame(framing.FRAME_RANGE_PB, record[:-3])  # a record cut short
    items, decoder = _decode(bad)
    assert items == [] and decoder.bad_frames == 1


def test_captured_firmware_output_decodes():
    # bytes read from the firmware host build (locar_node, AT+FORMAT 2 issued mid-stream)
    captured = (
        b"+BOOT:1,0,2,0.1.0,power-on,defaults-empty\r\n+VERSION:0.1.0,report=1,settings=1,platform=host\r\nOK\r\n"
        b"+RANGE:1,214,2,1,4.999,-73,R\r\n"
        b"@\x01\x01\x04\x00OK\r\n\x15H"
        b"@\x01\x02\x1f\x00\x01\x00\x99\r\x00\x00\x02\x02\x00\x88\x13\x00\x00\xb7\x03Q\r\x00\x00\x02\x00\x88\x13\x00\x00\xb7\x02h\r\x00\x00e\xa2"
        b'{"v":1,"type":"range","t_ms":4133,"self":2,"peer":1,"range_m":5.000,"rssi":-73,"role":"R"}\r\n'
    )
    items, decoder = _decode(captured)
    assert items == [
        BootReport(2, "0.1.0", "power-on", "defaults-empty", 0),
        ReplyLine("+VERSION:0.1.0,report=1,settings=1,platform=host"),
        ReplyLine("OK"),
        RangeReport(2, 1, 4.999, -73, 214, False),
        ReplyLine("OK"),
        RangeReport(1, 2, 5.0, -73, 3409, True, True),
        RangeReport(1, 2, 5.0, -73, 3432, False, True),
        RangeReport(2, 1, 5.0, -73, 4133, False),
    ]
    assert decoder.skipped_bytes == 0


def test_text_and_json_lines_of_every_kind():
    text = (
        b"+RANGE:1,1031,1,2,-0.250,-128,I\r\n+DROP:1,9100,2,timeout\r\n+ERROR:1,77,3,uwb radio did not start, retrying\r\n"
        b'{"v":1,"type":"drop","t_ms":5,"peer":4,"reason":"evicted"}\r\n'
        b'{"v":1,"type":"error","t_ms":6,"code":1,"text":"uart overflow"}\r\n'
        b'{"v":1,"type":"boot","t_ms":0,"id":3,"fw":"0.1.0","reset":"software","settings":"loaded"}\r\n'
        b"+NEIGHBORS:0\r\nERROR RATE: expected 0 (listen only), 10..10000 ms, or AUTO\r\n"
    )
    items, decoder = _decode(text)
    assert items == [
        RangeReport(1, 2, -0.25, -128, 1031, True),
        DropReport(2, "timeout", 9100),
        ErrorReport(3, "uwb radio did not start, retrying", 77),
        DropReport(4, "evicted", 5),
        ErrorReport(1, "uart overflow", 6),
        BootReport(3, "0.1.0", "software", "loaded", 0),
        ReplyLine("+NEIGHBORS:0"),
        ReplyLine("ERROR RATE: expected 0 (listen only), 10..10000 ms, or AUTO"),
    ]
    assert items[-1].is_final and items[-1].is_error and not items[-2].is_final
    assert decoder.bad_lines == 0


@pytest.mark.parametrize(
    "line",
    [
        b"+RANGE:2,1,1,2,1.000,-70,I",  # a future report version: refused, not misread
        b"+RANGE:1,1,1,2,abc,-70,I",
        b"+RANGE:1,1,1,2,1.0,-70",
        b"+RANGE:1,1,1,2,1.0,-70,X",
        b'{"v":1,"type":"range","t_ms":1}',
        b'{"v":1,"type":"teleport"}',
        b"[1,2]",
        b"{not json",
        b"hello world",
        b"+lower:case",
        b"+RANGE:1,5,1,70000,1.000,-70,I",  # ids are 16-bit
        b"+RANGE:1,-5,1,2,1.000,-70,I",
        b"+RANGE:1,5,1,2,nan,-70,I",
        b"+RANGE:1,5,1,2,1.000,-700,I",
        b'{"v":1,"type":"range","t_ms":1,"self":1,"peer":2,"range_m":NaN,"rssi":-70,"role":"I"}',
        b"+DROP:1,1,65536,timeout",
    ],
)
def test_malformed_lines_are_counted_and_do_not_stop_the_stream(line):
    good = b"+DROP:1,1,2,timeout\r\n"
    items, decoder = _decode(line + b"\r\n" + good)
    assert items == [DropReport(2, "timeout", 1)]
    assert decoder.bad_lines == 1 and decoder.skipped_bytes == len(line)


def test_bad_crc_and_malformed_payloads_are_dropped_and_counted():
    good = framing.encode_drop_frame(DropReport(9, "evicted", 42))
    broken = bytearray(good)
    broken[-1] ^= 0xFF
    short_boot = framing.encode_frame(framing.FRAME_BOOT, b"\x01\x02")
    unknown = framing.encode_frame(0x7E, b"hi")
    items, decoder = _decode(bytes(broken) + short_boot + unknown + good)
    assert items == [DropReport(9, "evicted", 42)]
    assert decoder.crc_errors == 1 and decoder.bad_frames == 2
    assert decoder.skipped_bytes == len(broken) + len(short_boot) + len(unknown)


def test_a_false_header_never_swallows_the_frame_after_it():
    # '@' 0x01 type, length 20: the next real frame is inside the claimed length, the CRC fails,
    # and the decoder rescans from the byte after the '@'
    good = framing.encode_range_frame(4, 10, [RangeReport(4, 5, 1.5, -60, 9, True, False)])
    items, decoder = _decode(b"@\x01\x02\x14\x00" + good + b"\x00" * 20)
    assert items == [RangeReport(4, 5, 1.5, -60, 9, True, False)]
    assert decoder.crc_errors == 1 and decoder.skipped_bytes == 5 + 20


def test_overlong_line_is_discarded_whole():
    items, decoder = _decode(b"+X:" + b"a" * 5000 + b"\r\nOK\r\n")
    assert items == [ReplyLine("OK")] and decoder.bad_lines == 1 and decoder.skipped_bytes == 5003


def _sample_stream() -> tuple[bytes, list]:
    boot = BootReport(2, "0.1.0", "power-on", "loaded", 0)
    ranges = [RangeReport(2, 1, 4.999, -73, 215, True, True), RangeReport(2, 9, 12.5, -81, 230, False, True)]
    items = [boot, ReplyLine("+ID:2"), ReplyLine("OK"), *ranges, DropReport(9, "timeout", 9300), ErrorReport(4, "twr rejected", 9400)]
    stream = b""
    for item in items[:3]:
        stream += framing.encode_text(item)
    for item in ranges:
        stream += framing.encode_text(item, json_lines=True)
    stream += framing.encode_range_frame(2, 240, ranges)
    stream += framing.encode_reply_frame(["+STATUS:state=active", "OK"])
    stream += framing.encode_drop_frame(items[5]) + framing.encode_error_frame(items[6]) + framing.encode_boot_frame(boot)
    expected = items[:3] + [RangeReport(r.board, r.peer, r.range_m, r.rssi_dbm, r.t_ms, r.initiator) for r in ranges]
    expected += ranges + [ReplyLine("+STATUS:state=active"), ReplyLine("OK"), items[5], items[6], boot]
    return stream, expected


def test_sample_stream_decodes_to_its_items():
    stream, expected = _sample_stream()
    items, decoder = _decode(stream)
    assert items == expected and decoder.skipped_bytes == 0


def test_every_split_point_decodes_identically():
    stream, expected = _sample_stream()
    for cut in range(1, len(stream)):
        decoder = FrameDecoder()
        got = list(decoder.feed(stream[:cut])) + list(decoder.feed(stream[cut:]))
        assert got == expected, cut
        assert decoder.skipped_bytes == 0, cut


def test_byte_at_a_time_decodes_identically():
    stream, expected = _sample_stream()
    decoder = FrameDecoder()
    got = [item for i in range(len(stream)) for item in decoder.feed(stream[i : i + 1])]
    assert got == expected


# Garbage made of bytes that cannot extend a text line (control and high bytes) plus '@' and 0x01,
# which build false frame headers: every such byte must be skipped and counted exactly.
_GARBAGE_BYTES = [b for b in range(256) if not 0x20 <= b <= 0x7E and b not in (0x0D, 0x0A)] + [0x40]


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(
    st.lists(st.lists(st.sampled_from(_GARBAGE_BYTES), min_size=1, max_size=24).map(bytes), min_size=1, max_size=8),
    st.data(),
)
def test_garbage_between_reports_is_skipped_and_counted(garbage, data):
    stream, expected = _sample_stream()
    pieces = _pieces(stream)
    mixed, count = b"", 0
    for k, piece in enumerate(pieces):
        junk = garbage[k % len(garbage)] if data.draw(st.booleans()) else b""
        mixed += junk + piece
        count += len(junk)
    # idle bytes at the end release a false header waiting for its claimed length
    mixed += b"\x00" * (framing.FRAME_MAX_PAYLOAD + framing.FRAME_OVERHEAD)
    count += framing.FRAME_MAX_PAYLOAD + framing.FRAME_OVERHEAD
    decoder = FrameDecoder()
    cuts = sorted(set(data.draw(st.lists(st.integers(1, len(mixed) - 1), max_size=40))))
    got = []
    for start, end in zip([0, *cuts], [*cuts, len(mixed)]):
        got += list(decoder.feed(mixed[start:end]))
    assert got == expected
    assert decoder.skipped_bytes == count


@settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2000))
def test_arbitrary_bytes_never_raise(blob):
    decoder = FrameDecoder()
    for i in range(0, len(blob), 37):
        for item in decoder.feed(blob[i : i + 37]):
            assert isinstance(item, (RangeReport, BootReport, DropReport, ErrorReport, ReplyLine))
    # and the decoder still reads a good report after whatever came before
    tail = list(decoder.feed(b"\r\n" + framing.encode_drop_frame(DropReport(1, "timeout", 2)) + b"\x00" * 600))
    assert tail[-1] == DropReport(1, "timeout", 2)


def _pieces(stream: bytes) -> list[bytes]:
    """Split a clean stream at its item boundaries (lines and frames)."""
    out, i = [], 0
    while i < len(stream):
        if stream[i] == 0x40:
            (length,) = struct.unpack_from("<H", stream, i + 3)
            end = i + length + framing.FRAME_OVERHEAD
        else:
            end = stream.index(b"\r\n", i) + 2
        out.append(stream[i:end])
        i = end
    return out


# --------------------------------------------------------------------------- poison reports (QA round 2)
# Numbers that Python parses but cannot turn into the report's integers (1e400 and Infinity are float
# infinities: int() raises OverflowError, not ValueError) used to escape feed() and stay at the front of
# its buffer, so every later line end raised again: one bad line and the link read nothing more.

_JSON_RANGE = '{"v":1,"type":"range","t_ms":%s,"self":%s,"peer":%s,"range_m":%s,"rssi":%s,"role":"I"}'


@pytest.mark.parametrize(
    "line",
    [
        _JSON_RANGE % ("1e400", 2, 3, 1.0, -80),
        _JSON_RANGE % ("-1e400", 2, 3, 1.0, -80),
        _JSON_RANGE % ("Infinity", 2, 3, 1.0, -80),
        _JSON_RANGE % ("NaN", 2, 3, 1.0, -80),
        _JSON_RANGE % (1, "1e999", 3, 1.0, -80),
        _JSON_RANGE % (1, 2, "-Infinity", 1.0, -80),
        _JSON_RANGE % (1, 2, 3, 1.0, "1e400"),
        _JSON_RANGE % (1, 2, 3, "1e400", -80),  # range infinite
        _JSON_RANGE % (1, 2, 3, "1" + "0" * 400, -80),  # an integer too big for a float
        _JSON_RANGE % (1, 2, 3, 1.0, 1.5),
        _JSON_RANGE % (1, "true", 3, 1.0, -80),
        _JSON_RANGE % (1, '"2"', 3, 1.0, -80),
        _JSON_RANGE % (1, 2, 3, 1e7, -80),  # 10 000 km: beyond int32 millimetres
        '{"v":1,"type":"drop","t_ms":1e999,"peer":3,"reason":"timeout"}',
        '{"v":1,"type":"error","t_ms":1,"code":1e400,"text":"x"}',
        '{"v":1,"type":"error","t_ms":1,"code":300,"text":"x"}',  # codes are uint8
        '{"v":1,"type":"boot","t_ms":Infinity,"id":2,"fw":"1.0.0","reset":"x","settings":"y"}',
        '{"v":true,"type":"drop","t_ms":1,"peer":3,"reason":"timeout"}',
        '{"a":' + "[" * 1015,  # nested deeper than the interpreter's stack: RecursionError
        "+RANGE:1,1_000,2,3,1.000,-80,I",  # int() takes underscores and a '+': the firmware writes neither
        "+RANGE:1,+5,2,3,1.000,-80,I",
    ],
)
def test_a_poison_line_is_dropped_and_counted_and_the_stream_goes_on(line):
    decoder = FrameDecoder()
    good = framing.encode_text(RangeReport(2, 3, 4.2, -80, 100, True))
    first = list(decoder.feed(line.encode() + b"\r\n" + good))
    later = list(decoder.feed(b"+ID:2\r\n"))  # a later chunk: the bad line must not stay buffered
    assert first == [RangeReport(2, 3, 4.2, -80, 100, True)] and later == [ReplyLine("+ID:2")]
    assert decoder.bad_lines == 1 and decoder.skipped_bytes == len(line)


def _envelope(sender="2", initiator="2", responder="3", t=1.0, d=1.5, rssi=None) -> bytes:
    from locar.v1 import envelope_pb2

    env = envelope_pb2.Envelope(sender_id=sender)
    env.range.initiator_id, env.range.responder_id = initiator, responder
    env.range.time_s, env.range.distance_m = t, d
    if rssi is not None:
        env.range.rssi_dbm = rssi
    body = env.SerializeToString()
    return bytes([len(body)]) + body


@pytest.mark.parametrize(
    "bad",
    [
        dict(t=math.inf), dict(t=-math.inf), dict(t=math.nan), dict(t=-5.0), dict(t=1e12),
        dict(rssi=math.inf), dict(rssi=math.nan), dict(rssi=-500.0),
        dict(d=math.nan), dict(d=math.inf), dict(d=-1e9),
        dict(sender="70000", initiator="70000"), dict(responder="65536"),
        dict(sender="0x2", initiator="0x2"), dict(responder=" 3"), dict(responder="3_0"), dict(responder="٣"),
    ],
    ids=repr,
)
def test_a_bad_format3_record_is_dropped_and_counted_and_its_frame_kept(bad):
    good = _envelope(t=2.0, d=3.25, rssi=-70.0)
    frame = framing.encode_frame(framing.FRAME_RANGE_PB, _envelope(**bad) + good)
    after = framing.encode_drop_frame(DropReport(3, "timeout", 2100))
    decoder = FrameDecoder()
    items = list(decoder.feed(frame)) + list(decoder.feed(after))
    assert items == [RangeReport(2, 3, 3.25, -70, 2000, True), DropReport(3, "timeout", 2100)]
    assert decoder.bad_records == 1 and decoder.bad_frames == 0 and decoder.skipped_bytes == 0


def test_format3_values_at_the_edges_of_the_binary_ranges_are_kept():
    frame = framing.encode_frame(framing.FRAME_RANGE_PB, _envelope(responder="65535", t=0.0, d=-5.0, rssi=-128.0)
                                 + _envelope(t=4294967.295, d=100.0, rssi=127.0))
    items, decoder = _decode(frame)
    assert items == [RangeReport(2, 65535, -5.0, -128, 0, True), RangeReport(2, 3, 100.0, 127, 0xFFFFFFFF, True)]
    assert decoder.bad_records == 0


# --------------------------------------------------------------------------- seeded mutation fuzzing


def _valid(item) -> bool:
    """Every report that leaves the decoder fits the binary format's field ranges."""
    if isinstance(item, ReplyLine):
        return True
    ids_ok = all(0 <= getattr(item, name, 0) <= 0xFFFF for name in ("board", "peer"))
    time_ok = 0 <= item.t_ms <= 0xFFFFFFFF
    if isinstance(item, RangeReport):
        return ids_ok and time_ok and math.isfinite(item.range_m) and -128 <= item.rssi_dbm <= 127
    if isinstance(item, ErrorReport):
        return time_ok and 0 <= item.code <= 0xFF
    return ids_ok and time_ok


def _fuzz_seeds() -> list[bytes]:
    rng = RangeReport(2, 3, 1.5, -80, 100, True)
    return [
        framing.encode_text(rng), framing.encode_text(rng, json_lines=True),
        framing.encode_text(BootReport(2, "1.0.0", "power-on", "loaded", 5), json_lines=True),
        framing.encode_text(ErrorReport(3, "x", 7), json_lines=True),
        framing.encode_range_frame(2, 100, [RangeReport(2, 3, 1.5, -80, 100, True, True)]),
        framing.encode_boot_frame(BootReport(2, "1.0.0", "power-on", "loaded", 5)),
        framing.encode_reply_frame(["+ID:2", "OK"]),
        framing.encode_frame(framing.FRAME_RANGE_PB, _envelope() + _envelope(t=2.0)),
        b"+BOOT:1,5,2,1.0.0,power-on,loaded\r\n",
    ]


# the QA cases that killed the link, fed as they are: each must be dropped and counted
_POISON = [
    (_JSON_RANGE % ("1e400", 2, 3, 1.0, -80)).encode() + b"\r\n",
    b'{"v":1,"type":"error","t_ms":1,"code":Infinity,"text":"x"}\r\n',
    framing.encode_frame(framing.FRAME_RANGE_PB, _envelope(t=math.inf)),
    framing.encode_frame(framing.FRAME_RANGE_PB, _envelope(rssi=math.inf)),
    framing.encode_frame(framing.FRAME_RANGE_PB, _envelope(d=math.nan)),
    b'{"a":' + b"[" * 1015 + b"\r\n",
]


def _mutate(rnd: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rnd.randint(1, 4)):
        op = rnd.random()
        if op < 0.4 and b:
            b[rnd.randrange(len(b))] = rnd.randrange(256)
        elif op < 0.6:
            b.insert(rnd.randrange(len(b) + 1), rnd.randrange(256))
        elif op < 0.8 and b:
            del b[rnd.randrange(len(b))]
        else:
            b += rnd.choice([b"1e400", b"Infinity", b"NaN", b"-", b"99999999999", b"@\x01", b"[" * 1020])
    return bytes(b)


def _drops(decoder: FrameDecoder) -> int:
    return decoder.skipped_bytes + decoder.crc_errors + decoder.bad_lines + decoder.bad_frames + decoder.bad_records


def test_mutated_streams_never_raise_never_leak_bad_values_and_never_stop_the_decoder(caplog):
    rnd = random.Random(20240611)
    seeds = _fuzz_seeds()
    good_line, good_frame = b"+ID:2\r\n", framing.encode_drop_frame(DropReport(1, "timeout", 2))
    caplog.set_level(logging.WARNING, logger="locar.driver.framing")
    decoder = FrameDecoder()
    for n in range(1500):
        pieces = [_mutate(rnd, rnd.choice(seeds)) for _ in range(3)]
        if n % 50 == 0:
            pieces.append(rnd.choice(_POISON))
        data = b"".join(pieces)
        before = _drops(decoder)
        cut = rnd.randrange(len(data) + 1)
        items = list(decoder.feed(data[:cut])) + list(decoder.feed(data[cut:]))
        assert all(_valid(item) for item in items), items
        # a good line and a good frame after the garbage still decode (idle bytes flush a false header)
        tail = list(decoder.feed(b"\r\n" + good_line + good_frame + b"\x00" * 600))
        assert tail[-2:] == [ReplyLine("+ID:2"), DropReport(1, "timeout", 2)], (n, data)
        if data not in seeds and not items:
            assert _drops(decoder) > before, (n, data)  # what was lost was counted
    # no parser failed in a way it does not expect (the decoder's safety net logs those as warnings)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_every_poison_case_is_counted_once_without_a_warning(caplog):
    caplog.set_level(logging.WARNING, logger="locar.driver.framing")
    for poison in _POISON:
        decoder = FrameDecoder()
        assert list(decoder.feed(poison)) == []
        assert decoder.bad_lines + decoder.bad_frames + decoder.bad_records == 1, poison
    assert not caplog.records


def test_the_pans_decoders_never_raise_on_mutated_streams():
    from locar.driver.pans_serial import LecParser
    from locar.driver.pans_tlv import PansTlvDecoder, encode_loc_get_response

    rnd = random.Random(7)
    seeds = [encode_loc_get_response([(0x0C1D, 4.321, 90)]), encode_loc_get_response([(5, 1.0, 9)], anchor=True),
             b"DIST,2,AN0,0C1D,1.00,2.00,0.50,3.14,AN1,00A1,0.00,0.00,0.00,12.05,POS,0.50,0.60,0.70,55\r\n",
             b"DIST,1,AN0,12345,0,0,0,nan\r\n"]
    tlv, lec = PansTlvDecoder(), LecParser()
    for _ in range(1500):
        data = b"".join(_mutate(rnd, rnd.choice(seeds)) for _ in range(3))
        for response in tlv.feed(data):
            assert all(0 <= d.node_address <= 0xFFFF and math.isfinite(d.distance_m) for d in response.distances)
        for distances in lec.feed(data):
            assert all(0 <= d.node_address <= 0xFFFF and 0 <= d.distance_m < math.inf for d in distances)
    assert list(lec.feed(b"\r\nDIST,1,AN0,0001,0,0,0,0.99\r\n"))[-1][0].distance_m == 0.99
    assert lec.skipped_lines + lec.bad_distances > 0
