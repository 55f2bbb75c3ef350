"""The log/file form of the contract: a stream of varint-length-prefixed protobuf messages.

Each frame is ``varint(len(payload)) + payload``, protobuf's standard "delimited" form (what Java's
``writeDelimitedTo`` writes). Log files carry ``locar.v1.Envelope`` messages; MQTT payloads are one
Envelope each without the prefix.

Framing is separated from I/O: :class:`DelimitedDecoder` is a pure incremental decoder — feed it byte
chunks split anywhere, it returns the complete messages. Two modes:

* strict (default): the first malformed frame raises :class:`~locar.errors.FramingError` with the
  byte offset of that frame from the start of the stream. The decoder is unusable afterwards.
* lenient (``lenient=True``, for salvaging damaged logs): a malformed frame is counted in
  ``errors`` and the decoder resynchronises by skipping one byte past the frame's start and trying
  again. The delimited form has no sync marker, so resync is heuristic: a few garbage bytes may
  happen to parse as a message, and garbage whose length prefix fits ``max_message_bytes`` is
  taken for a pending frame (so use a tight limit when salvaging). Skipped bytes are counted in
  ``skipped_bytes``.

A frame is malformed when its length varint is longer than 10 bytes, its length exceeds
``max_message_bytes``, or its payload does not parse as the message type.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO, Generic, TypeVar

from google.protobuf.message import DecodeError, Message

from locar.errors import FramingError

logger = logging.getLogger(__name__)

#: Default largest accepted message, bytes. Envelopes are tens of bytes; a check-in with corners
#: and intrinsics a few hundred. 1 MiB leaves room while bounding memory on garbage input.
DEFAULT_MAX_MESSAGE_BYTES = 1 << 20
_MAX_VARINT_BYTES = 10

M = TypeVar("M", bound=Message)


def encode_varint(value: int) -> bytes:
    """Base-128 varint of a non-negative integer (protobuf wire form)."""
    if value < 0:
        raise ValueError(f"varint of a negative value {value}")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def encode_delimited(message: Message) -> bytes:
    """One frame: ``varint(size) + message bytes``."""
    payload = message.SerializeToString()
    return encode_varint(len(payload)) + payload


class DelimitedWriter:
    """Writes messages as delimited frames to a binary file object (not closed by the writer)."""

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream
        self.count = 0

    def write(self, message: Message) -> None:
        self._stream.write(encode_delimited(message))
        self.count += 1

    def write_all(self, messages: Iterable[Message]) -> None:
        # One join per batch: a 300k-message recording writes in one call instead of 300k.
        frames = [encode_delimited(m) for m in messages]
        self._stream.write(b"".join(frames))
        self.count += len(frames)


class DelimitedDecoder(Generic[M]):
    """Pure incremental decoder of delimited frames into messages of ``message_type``.

    ``feed(chunk)`` returns the messages completed by that chunk, in stream order. ``close()`` checks
    that the stream did not end inside a frame. ``offset`` is the number of bytes fully consumed.
    """

    def __init__(
        self,
        message_type: type[M],
        *,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        lenient: bool = False,
    ) -> None:
        if max_message_bytes <= 0:
            raise ValueError("max_message_bytes must be positive")
        self._type = message_type
        self._max = max_message_bytes
        self._lenient = lenient
        self._buffer = bytearray()
        self._base = 0  # stream offset of self._buffer[0]
        self._failed: FramingError | None = None
        self.messages = 0
        self.errors = 0
        self.skipped_bytes = 0

    @property
    def offset(self) -> int:
        """Stream offset of the first byte not yet consumed."""
        return self._base

    @property
    def pending_bytes(self) -> int:
        """Bytes buffered that do not form a complete frame yet."""
        return len(self._buffer)

    def feed(self, data: bytes | bytearray | memoryview) -> list[M]:
        if self._failed is not None:
            raise FramingError(self._failed.offset, "decoder already failed: " + self._failed.reason)
        self._buffer += data
        out: list[M] = []
        buf = self._buffer
        pos = 0
        end = len(buf)
        while pos < end:
            # Length varint.
            length = 0
            shift = 0
            i = pos
            complete = False
            while i < end and i - pos < _MAX_VARINT_BYTES:
                byte = buf[i]
                length |= (byte & 0x7F) << shift
                i += 1
                if not byte & 0x80:
                    complete = True
                    break
                shift += 7
            if not complete:
                if i - pos >= _MAX_VARINT_BYTES:
                    pos = self._bad_frame(pos, "length prefix is not a valid varint (more than 10 bytes)")
                    continue
                break  # need more bytes for the prefix
            if length > self._max:
                pos = self._bad_frame(
                    pos, f"frame of {length} bytes exceeds the limit of {self._max} bytes (max_message_bytes)"
                )
                continue
            if end - i < length:
                break  # need more bytes for the payload
            message = self._type()
            try:
                message.ParseFromString(bytes(buf[i : i + length]))
            except DecodeError as err:
                pos = self._bad_frame(pos, f"payload does not parse as {self._type.DESCRIPTOR.full_name}: {err}")
                continue
            out.append(message)
            self.messages += 1
            pos = i + length
        if pos:
            del buf[:pos]
            self._base += pos
        return out

    def _bad_frame(self, pos: int, reason: str) -> int:
        """Handle a malformed frame starting at buffer index ``pos``; returns where to continue."""
        offset = self._base + pos
        if not self._lenient:
            self._failed = FramingError(offset, reason)
            raise self._failed
        self.errors += 1
        self.skipped_bytes += 1
        logger.debug("delimited stream: skipping byte %d (%s)", offset, reason)
        return pos + 1

    def close(self) -> None:
        """Ends the stream: raises FramingError (strict) if it stopped inside a frame."""
        if self._buffer:
            reason = f"stream ends inside a frame ({len(self._buffer)} trailing bytes): truncated file?"
            if not self._lenient:
                raise FramingError(self._base, reason)
            self.errors += 1
            self.skipped_bytes += len(self._buffer)
            self._base += len(self._buffer)
            self._buffer.clear()


def iter_delimited(
    stream: BinaryIO,
    message_type: type[M],
    *,
    chunk_size: int = 1 << 16,
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    lenient: bool = False,
) -> Iterator[M]:
    """Messages of a delimited binary stream, read in chunks (FramingError on malformed data)."""
    decoder = DelimitedDecoder(message_type, max_message_bytes=max_message_bytes, lenient=lenient)
    while True:
        chunk = stream.read(chunk_size)
        if not chunk:
            break
        yield from decoder.feed(chunk)
    decoder.close()


def read_delimited_file(path: str | Path, message_type: type[M], **kwargs) -> list[M]:
    """All messages of a delimited file (FramingError on malformed data)."""
    with open(path, "rb") as stream:
        return list(iter_delimited(stream, message_type, **kwargs))


def write_delimited_file(path: str | Path, messages: Iterable[Message]) -> int:
    """Writes messages as a delimited file; returns the number written."""
    with open(path, "wb") as stream:
        writer = DelimitedWriter(stream)
        writer.write_all(messages)
        return writer.count
