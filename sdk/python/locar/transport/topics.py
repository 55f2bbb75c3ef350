"""MQTT topic names and QoS of the LocAR transport (stable: docs/servers.md lists them).

Every topic is ``locar/v1/{team}/{node}/{kind}``; the payload is one serialized ``locar.v1.Envelope``
whose payload case matches ``kind`` (the same bytes as one record of a ``.pblog`` file, without the
length prefix). Team and node ids are MQTT topic levels, so they may not contain ``/``, ``+``, ``#``
or NUL, and may not be empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from locar.errors import LocarInputError

TOPIC_ROOT: Final = "locar/v1"

#: kind -> MQTT QoS. Streams (vio, range, estimate) are fire-and-forget: a lost sample is replaced
#: 100 ms later, and QoS 1 retransmissions would only add latency. Check-ins and status must arrive.
QOS: Final[dict[str, int]] = {
    "vio": 0, "range": 0, "estimate": 0, "checkin": 1, "status": 1,
    # published by the ground-truth server: round states (retained, on its own node id) and the
    # outcome of each check-in (on the checked-in node's id)
    "round": 1, "groundtruth": 1,
}
KINDS: Final = tuple(QOS)

_FORBIDDEN = frozenset("/+#\x00")


def check_topic_level(value: str, field: str) -> str:
    """Return ``value`` if it can be one MQTT topic level, else raise LocarInputError(field)."""
    if not isinstance(value, str) or not value:
        raise LocarInputError(field, "must be a non-empty string")
    bad = _FORBIDDEN.intersection(value)
    if bad:
        raise LocarInputError(field, f"{value!r} contains {''.join(sorted(bad))!r}; ids may not contain / + # or NUL")
    if value.startswith("$"):
        raise LocarInputError(field, f"{value!r} starts with '$' (reserved for broker topics)")
    return value


def check_kind(kind: str) -> str:
    if kind not in QOS:
        raise LocarInputError("kind", f"unknown topic kind {kind!r}; expected one of {', '.join(KINDS)}")
    return kind


def topic(team: str, node: str, kind: str) -> str:
    """``locar/v1/{team}/{node}/{kind}`` after validating each level."""
    check_topic_level(team, "team")
    check_topic_level(node, "node")
    check_kind(kind)
    return f"{TOPIC_ROOT}/{team}/{node}/{kind}"


def subscription(team: str, kind: str, *, node: str = "+", share_group: str | None = None) -> str:
    """Topic filter for ``kind`` messages of every node of ``team`` (or one ``node``).

    With ``share_group`` the filter becomes an MQTT shared subscription ``$share/{group}/...``: the
    broker hands each message to one member of the group (load balancing between server instances).
    """
    check_topic_level(team, "team")
    if node != "+":
        check_topic_level(node, "node")
    check_kind(kind)
    base = f"{TOPIC_ROOT}/{team}/{node}/{kind}"
    if share_group is None:
        return base
    check_topic_level(share_group, "share_group")
    return f"$share/{share_group}/{base}"


@dataclass(frozen=True)
class TopicParts:
    team: str
    node: str
    kind: str


def parse_topic(name: str) -> TopicParts:
    """Split a LocAR topic; raise LocarInputError("topic") for anything else."""
    parts = name.split("/")
    if len(parts) != 5 or f"{parts[0]}/{parts[1]}" != TOPIC_ROOT:
        raise LocarInputError("topic", f"{name!r} is not locar/v1/<team>/<node>/<kind>")
    _, _, team, node, kind = parts
    if not team or not node or kind not in QOS:
        raise LocarInputError("topic", f"{name!r} is not locar/v1/<team>/<node>/<kind>")
    return TopicParts(team, node, kind)
