"""Payload codec of the MQTT topics: one serialized ``locar.v1.Envelope`` per message.

The Envelope's payload case must match the topic kind (``vio`` -> ``vio``, ``range`` -> ``range``,
``estimate`` -> ``estimate`` or ``estimate_batch``, ``checkin`` -> ``check_in``, ``status`` ->
``notice``). A ``status`` payload is a ``SessionNotice`` of kind PEER_JOINED ("online") or PEER_LEFT
("offline") naming the node. The bytes are exactly one record of a ``.pblog`` file without its length
prefix, so a logger can append MQTT payloads to a log as they are.
"""

from __future__ import annotations

import time

from google.protobuf.message import DecodeError

from locar.errors import LocarInputError
from locar.v1 import envelope_pb2, types_pb2

#: topic kind -> Envelope payload cases allowed on that topic.
PAYLOAD_CASES: dict[str, tuple[str, ...]] = {
    "vio": ("vio",),
    "range": ("range",),
    "estimate": ("estimate_batch", "estimate"),
    "checkin": ("check_in",),
    "status": ("notice",),
    "round": ("check_in_round",),
    # an accepted check-in's pose, or a notice "rejected: <reason>"
    "groundtruth": ("ground_truth", "notice"),
}


#: Largest payload decoded per kind, bytes. A check-in may carry a camera image (the ground-truth
#: server's gRPC limit is 16 MiB); anything else is small (an estimate batch of 256 nodes is ~40 kB),
#: so a bigger one is garbage, and parsing it would hold up the network thread.
MAX_PAYLOAD_BYTES = 1 << 20
MAX_CHECK_IN_PAYLOAD_BYTES = 17 << 20


def payload_case(envelope: envelope_pb2.Envelope) -> str | None:
    return envelope.WhichOneof("payload")


def encode(kind: str, envelope: envelope_pb2.Envelope) -> bytes:
    """Serialize ``envelope`` for a ``kind`` topic; LocarInputError if its payload does not fit."""
    allowed = PAYLOAD_CASES.get(kind)
    if allowed is None:
        raise LocarInputError("kind", f"unknown topic kind {kind!r}; expected one of {', '.join(PAYLOAD_CASES)}")
    case = payload_case(envelope)
    if case not in allowed:
        raise LocarInputError("envelope.payload", f"{case!r} cannot travel on a {kind!r} topic (expected {' or '.join(allowed)})")
    return envelope.SerializeToString()


def decode(kind: str, payload: bytes) -> envelope_pb2.Envelope:
    """Parse one MQTT payload; LocarInputError("payload") when it is not an Envelope for ``kind``."""
    limit = MAX_CHECK_IN_PAYLOAD_BYTES if kind == "checkin" else MAX_PAYLOAD_BYTES
    if len(payload) > limit:
        raise LocarInputError("payload", f"{len(payload)} bytes on a {kind!r} topic; at most {limit} are read")
    envelope = envelope_pb2.Envelope()
    try:
        envelope.ParseFromString(payload)
    except (DecodeError, ValueError) as err:
        raise LocarInputError("payload", f"not a locar.v1.Envelope ({len(payload)} bytes): {err}") from err
    case = payload_case(envelope)
    allowed = PAYLOAD_CASES.get(kind, ())
    if case not in allowed:
        raise LocarInputError("payload", f"Envelope carries {case!r}, a {kind!r} topic expects {' or '.join(allowed)}")
    return envelope


def status_envelope(node: str, *, online: bool, team: str = "") -> envelope_pb2.Envelope:
    kind = types_pb2.NOTICE_KIND_PEER_JOINED if online else types_pb2.NOTICE_KIND_PEER_LEFT
    return envelope_pb2.Envelope(
        team_id=team,
        sender_id=node,
        sent_time_s=time.time(),
        notice=types_pb2.SessionNotice(kind=kind, message="online" if online else "offline", node_id=node, time_s=time.time()),
    )


def encode_status(node: str, *, online: bool, team: str = "") -> bytes:
    return status_envelope(node, online=online, team=team).SerializeToString()


def is_online(envelope: envelope_pb2.Envelope) -> bool:
    """True for an ``online`` status Envelope, False for ``offline``."""
    return envelope.notice.kind == types_pb2.NOTICE_KIND_PEER_JOINED
