"""The LocAR firmware's report decoder: byte strings built from the documented encodings
(firmware/core/include/locar/report.h, firmware/core/src/report.c), every split point, garbage."""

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
