"""Bearer-token authentication of gRPC calls: ``authorization: Bearer <token>`` -> team id.

Tokens are compared in constant time. A team may have several tokens (rotation). The token says which
team a caller belongs to; every request that names a team is then checked against it, so a phone can
neither read nor inject another team's data (PERMISSION_DENIED).
"""

from __future__ import annotations

import hmac
from collections.abc import Iterable, Mapping

AUTH_METADATA_KEY = "authorization"


class TokenTable:
    """Team id -> tokens. ``team_for(token)`` is None for an unknown token."""

    def __init__(self, tokens: Mapping[str, Iterable[str]], *, allow_anonymous: bool = False) -> None:
        self._entries = [(team, token.encode()) for team, values in tokens.items() for token in values]
        self.allow_anonymous = allow_anonymous

    @property
    def teams(self) -> list[str]:
        return sorted({team for team, _ in self._entries})

    def team_for(self, token: str) -> str | None:
        candidate = token.encode()
        found = None
        for team, expected in self._entries:  # no early exit: timing does not reveal which entry matched
            if hmac.compare_digest(candidate, expected):
                found = team
        return found


def bearer_token(metadata: Iterable[tuple[str, str | bytes]] | None) -> str | None:
    """The token of an ``authorization: Bearer <token>`` metadata entry, or None."""
    for key, value in metadata or ():
        if key.lower() != AUTH_METADATA_KEY:
            continue
        text = value.decode(errors="replace") if isinstance(value, bytes) else value
        scheme, _, token = text.strip().partition(" ")
        if scheme.lower() == "bearer" and token.strip():
            return token.strip()
    return None
