"""Waiting for messages a transport's callback put in a queue (tests/transport's MQTT tests share it)."""

from __future__ import annotations

import queue
import time


def take(inbox: queue.Queue, n: int = 1, timeout: float = 15.0) -> list:
    """The next ``n`` items of ``inbox``, waiting at most ``timeout`` s in all (queue.Empty after)."""
    got = []
    deadline = time.monotonic() + timeout
    while len(got) < n:
        got.append(inbox.get(timeout=max(0.01, deadline - time.monotonic())))
    return got
