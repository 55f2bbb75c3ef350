"""Pure decoders for the documented stock encodings: GATT location data and the PANS TLV API."""

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locar.driver.gatt import GattDecodeError, decode_location_data, encode_location_data
from locar.driver.pans_tlv import PansTlvDecoder, encode_loc_get_response


def test_gatt_distances_value_from_documented_layout():
    # type 1 (distances), 2 entries: node 0x1A2B at 3.456 m q=100, node 0x0005 at 12.000 m q=80
    value = bytes([1, 2]) + struct.pack("<HiB", 0x1A2B, 3456, 100) + struct.pack("<HiB", 5, 12000, 80)
    data = decode_location_data(value)
    assert data.position_m is None
    assert [(d.node_address, d.distance_m, d.quality) for d in data.distances] == [(0x1A2B, 3.456, 100), (5, 12.0, 80)]


def test_gatt_position_and_distances():
    value = bytes([2]) + struct.pack("<iiiB", 1000, -2000, 1500, 77) + bytes([1]) + struct.pack("<HiB", 7, 250, 99)
    data = decode_location_data(value)
    assert data.position_m == (1.0, -2.0, 1.5) and data.position_quality == 77
    assert data.distances[0].distance_m == 0.25


@pytest.mark.parametrize(
    "value, reason",
    [
        (b"", "empty"),
        (bytes([9]), "unknown location-data type"),
        (bytes([1]), "count missing"),
        (bytes([1, 2]) + bytes(7), "truncated"),
        (bytes([0]) + bytes(5), "position block truncated"),
        (bytes([1, 0, 0xFF]), "trailing"),
    ],
)
def test_gatt_malformed_values_are_refused_with_a_reason(value, reason):
    with pytest.raises(GattDecodeError, match=reason):
        decode_location_data(value)


@given(st.lists(st.tuples(st.integers(0, 0xFFFF), st.integers(-5000, 100000), st.integers(0, 255)), max_size=15))
def test_gatt_encode_decode_round_trip(entries):
    value = encode_location_data([(a, mm / 1000.0, q) for a, mm, q in entries])
    decoded = decode_location_data(value)
    assert [(d.node_address, round(d.distance_m * 1000), d.quality) for d in decoded.distances] == entries


def _tag_response_bytes():
    # status ok, position (1.0, 2.0, 0.5) q=50, 2 distances
    out = bytes([0x40, 0x01, 0x00]) + bytes([0x41, 0x0D]) + struct.pack("<iiiB", 1000, 2000, 500, 50)
    entries = struct.pack("<HIB", 0x0C1D, 4321, 90) + bytes(13) + struct.pack("<HIB", 0x00A1, 987, 70) + bytes(13)
    out += bytes([0x49, 1 + len(entries), 2]) + entries
    return out


def test_pans_loc_get_tag_response_decodes_to_distances():
    decoder = PansTlvDecoder()
    responses = list(decoder.feed(_tag_response_bytes()))
    assert len(responses) == 1
    r = responses[0]
    assert r.error == 0 and r.position_m == (1.0, 2.0, 0.5)
    assert [(d.node_address, d.distance_m, d.quality) for d in r.distances] == [(0x0C1D, 4.321, 90), (0x00A1, 0.987, 70)]
    assert decoder.skipped_bytes == 0


def test_pans_anchor_response_uses_low_16_bits_of_the_address():
    data = encode_loc_get_response([(0xDECA00000000ABCD, 2.5, 100)], anchor=True)
    (r,) = list(PansTlvDecoder().feed(data))
    assert r.distances[0].node_address == 0xABCD and r.distances[0].distance_m == 2.5


def test_pans_error_status_is_reported():
    (r,) = list(PansTlvDecoder().feed(bytes([0x40, 0x01, 0x03])))
    assert r.error == 3 and r.error_text == "invalid parameter"


def test_pans_every_split_point_decodes_identically():
    stream = _tag_response_bytes() * 3
    reference = list(PansTlvDecoder().feed(stream))
    for cut in range(1, len(stream)):
        d = PansTlvDecoder()
        got = list(d.feed(stream[:cut])) + list(d.feed(stream[cut:]))
        assert got == reference, cut


@settings(max_examples=60, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=6), max_size=6), st.data())
def test_pans_garbage_between_responses_is_skipped_and_counted(garbage, data):
    good = encode_loc_get_response([(1, 1.0, 9), (2, 2.0, 9)])
    # garbage made of bytes that cannot start a valid TLV keeps the test exact
    clean = [bytes(b if b not in (0x40, 0x41, 0x48, 0x49) else 0x00 for b in g) for g in garbage]
    stream = b"".join(c + good for c in clean)
    decoder = PansTlvDecoder()
    pos, got = 0, []
    while pos < len(stream):
        step = data.draw(st.integers(1, 9))
        got += list(decoder.feed(stream[pos : pos + step]))
        pos += step
    assert len(got) == len(clean)
    assert all(g.distances[1].distance_m == 2.0 for g in got)
    assert decoder.skipped_bytes == sum(len(c) for c in clean)


def test_pans_anchor_response_written_out_by_hand():
    # dwm_loc_get on an anchor: status ok, position TLV, then 48 len count + count x {u64 addr, u32 mm, u8 q}
    out = bytes([0x40, 0x01, 0x00, 0x41, 0x0D]) + struct.pack("<iiiB", -1500, 250, 3000, 100)
    entries = struct.pack("<QIB", 0xDECA0000_00001A2B, 15250, 88) + struct.pack("<QIB", 0x0000000000000007, 1, 10)
    out += bytes([0x48, 1 + len(entries), 2]) + entries
    (r,) = list(PansTlvDecoder().feed(out))
    assert r.position_m == (-1.5, 0.25, 3.0) and r.position_quality == 100
    assert [(d.node_address, d.distance_m, d.quality) for d in r.distances] == [(0x1A2B, 15.25, 88), (7, 0.001, 10)]


def test_pans_tag_without_neighbours_and_a_busy_answer():
    empty = bytes([0x40, 0x01, 0x00, 0x41, 0x0D]) + struct.pack("<iiiB", 0, 0, 0, 0) + bytes([0x49, 0x01, 0x00])
    busy = bytes([0x40, 0x01, 0x04])
    got = list(PansTlvDecoder().feed(empty + busy))
    assert [(g.error, g.distances) for g in got] == [(0, ()), (4, ())]
    assert got[1].error_text == "busy"


def test_gatt_both_mode_value_written_out_by_hand():
    # type 2: position (x, y, z mm, quality) then count + {u16 id, i32 mm, u8 q}; a negative distance is legal
    value = bytes([2]) + struct.pack("<iiiB", 12, -34, 56, 7) + bytes([2])
    value += struct.pack("<HiB", 0xFFFE, -120, 3) + struct.pack("<HiB", 0x0001, 99999, 255)
    data = decode_location_data(value)
    assert data.position_m == (0.012, -0.034, 0.056) and data.position_quality == 7
    assert [(d.node_address, d.distance_m, d.quality) for d in data.distances] == [(0xFFFE, -0.12, 3), (1, 99.999, 255)]


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.binary(max_size=600))
def test_pans_arbitrary_bytes_never_raise_and_the_decoder_recovers(blob):
    decoder = PansTlvDecoder()
    for i in range(0, len(blob), 17):
        list(decoder.feed(blob[i : i + 17]))
    # flush whatever a false header is waiting for, then a real answer decodes
    list(decoder.feed(bytes(300)))
    got = list(decoder.feed(encode_loc_get_response([(9, 9.0, 9)]) + bytes([0x40, 0x01, 0x00])))
    assert any(g.distances and g.distances[0].distance_m == 9.0 for g in got)
