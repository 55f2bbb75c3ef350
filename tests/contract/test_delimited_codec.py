"""The log form: varint-length-delimited Envelope streams, decoded incrementally."""

from __future__ import annotations

import io

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locar.errors import FramingError, LocarError
from locar.io.delimited import (
    DelimitedDecoder,
    DelimitedWriter,
    encode_delimited,
    encode_varint,
    iter_delimited,
    read_delimited_file,
    write_delimited_file,
)
from locar.v1 import envelope_pb2, types_pb2

Envelope = envelope_pb2.Envelope


def _vio(i: int) -> Envelope:
    return Envelope(
        team_id="red",
        sender_id=f"phone-{i % 3}",
        sequence=i + 1,
        vio=types_pb2.VioSample(
            node_id=f"phone-{i % 3}",
            time_s=0.1 * i,
            position_m=types_pb2.Vec3(x=i, y=-i, z=0.5),
            orientation=types_pb2.Quaternion(w=1.0),
            tracking_state=types_pb2.TRACKING_STATE_NORMAL,
        ),
    )


def _range(i: int, text: str = "") -> Envelope:
    return Envelope(
        sender_id=text,
        range=types_pb2.RangeSample(initiator_id="a", responder_id="b" + text, time_s=i * 0.01, distance_m=3.25),
    )


def test_varint_matches_protobuf_encoding():
    # A message whose only field is a uint64 serializes as tag 0x18 + varint: compare against protobuf.
    assert encode_varint(0) == b"\x00"
    for value in [1, 127, 128, 300, 2**14, 2**21 - 1, 2**63, 2**64 - 1]:
        assert b"\x18" + encode_varint(value) == Envelope(sequence=value).SerializeToString()


def test_writer_and_reader_round_trip(tmp_path):
    messages = [_vio(i) for i in range(50)] + [_range(i) for i in range(50)]
    path = tmp_path / "log.pblog"
    assert write_delimited_file(path, messages) == 100
    assert read_delimited_file(path, Envelope) == messages
    # Empty messages are valid frames of length 0.
    buf = io.BytesIO()
    DelimitedWriter(buf).write(Envelope())
    assert buf.getvalue() == b"\x00"
    assert list(iter_delimited(io.BytesIO(buf.getvalue()), Envelope)) == [Envelope()]


@settings(max_examples=60, deadline=None)
@given(
    texts=st.lists(st.text(max_size=300), min_size=0, max_size=12),
    cuts=st.lists(st.integers(min_value=0, max_value=10_000), max_size=20),
)
def test_arbitrary_chunking_yields_identical_messages(texts, cuts):
    messages = [_range(i, t) if i % 2 else _vio(i) for i, t in enumerate(texts)]
    stream = b"".join(encode_delimited(m) for m in messages)
    points = sorted({c % (len(stream) + 1) for c in cuts})
    decoder = DelimitedDecoder(Envelope)
    out = []
    previous = 0
    for point in [*points, len(stream)]:
        out.extend(decoder.feed(stream[previous:point]))
        previous = point
    decoder.close()
    assert out == messages
    assert decoder.offset == len(stream) and decoder.pending_bytes == 0


def test_byte_by_byte_feeding():
    messages = [_vio(i) for i in range(5)]
    stream = b"".join(encode_delimited(m) for m in messages)
    decoder = DelimitedDecoder(Envelope)
    out = [m for b in stream for m in decoder.feed(bytes([b]))]
    assert out == messages


def test_oversized_frame_is_rejected_with_its_offset():
    good = encode_delimited(_vio(1))
    big = encode_delimited(_range(0, "x" * 500))
    decoder = DelimitedDecoder(Envelope, max_message_bytes=200)
    with pytest.raises(FramingError) as info:
        decoder.feed(good + big)
    assert info.value.offset == len(good)
    assert "max_message_bytes" in str(info.value)
    assert isinstance(info.value, LocarError)
    # A failed strict decoder refuses further input instead of decoding from a wrong position.
    with pytest.raises(FramingError):
        decoder.feed(good)


def test_overlong_varint_is_rejected():
    good = encode_delimited(_vio(1))
    decoder = DelimitedDecoder(Envelope)
    with pytest.raises(FramingError) as info:
        decoder.feed(good + good + b"\xff" * 11)
    assert info.value.offset == 2 * len(good)
    assert "varint" in info.value.reason


def test_unparseable_payload_is_rejected_with_its_offset():
    good = encode_delimited(_vio(1))
    # Field 1 (team_id, length-delimited) claims 5 bytes but the frame holds 2.
    bad = encode_varint(4) + b"\x0a\x05ab"
    decoder = DelimitedDecoder(Envelope)
    with pytest.raises(FramingError) as info:
        decoder.feed(good + bad)
    assert info.value.offset == len(good)
    assert "locar.v1.Envelope" in str(info.value)


def test_truncated_stream_fails_on_close():
    frame = encode_delimited(_vio(3))
    decoder = DelimitedDecoder(Envelope)
    assert decoder.feed(frame + frame[:-2]) == [_vio(3)]
    with pytest.raises(FramingError) as info:
        decoder.close()
    assert info.value.offset == len(frame)
    assert "truncated" in str(info.value)


def test_truncated_file_raises_through_the_reader(tmp_path):
    path = tmp_path / "cut.pblog"
    data = b"".join(encode_delimited(_vio(i)) for i in range(3))
    path.write_bytes(data[:-1])
    with pytest.raises(FramingError):
        read_delimited_file(path, Envelope)


def test_lenient_mode_counts_and_resyncs():
    a, b = _vio(1), _vio(2)
    garbage = b"\xff" * 11
    stream = encode_delimited(a) + garbage + encode_delimited(b)
    # Resync relies on the size limit: garbage whose "length" fits the limit looks like a pending frame.
    decoder = DelimitedDecoder(Envelope, max_message_bytes=256, lenient=True)
    assert decoder.feed(stream) == [a, b]
    decoder.close()
    assert decoder.errors == len(garbage)
    assert decoder.skipped_bytes == len(garbage)
    assert decoder.messages == 2


def test_lenient_mode_drops_a_truncated_tail():
    frame = encode_delimited(_vio(3))
    decoder = DelimitedDecoder(Envelope, lenient=True)
    assert decoder.feed(frame + frame[:4]) == [_vio(3)]
    decoder.close()
    assert decoder.errors == 1 and decoder.skipped_bytes == 4


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_crash_the_decoder(data):
    # Strict: either messages or a FramingError, nothing else. Lenient: never raises.
    try:
        DelimitedDecoder(Envelope, max_message_bytes=256).feed(data)
    except FramingError:
        pass
    lenient = DelimitedDecoder(Envelope, max_message_bytes=256, lenient=True)
    lenient.feed(data)
    lenient.close()
    assert lenient.offset == len(data)
