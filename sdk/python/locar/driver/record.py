"""Ranges read from boards as a recording (design.md 6.2): ``ranges.csv`` plus the ``meta.toml`` naming
the nodes, with empty ``vio.csv`` / ``groundtruth.csv`` (boards measure neither).

Times are host seconds since ``t0_unix`` (kept in the meta), so a recording made next to a phone's
VIO log on the same host clock lines up with it by that offset.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Iterable, Mapping

import numpy as np

from locar.driver.base import RangeReading
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording


def readings_to_recording(readings: Iterable[RangeReading], *, name: str, t0_unix: float | None = None,
                          meta: dict | None = None) -> Recording:
    """A recording of ``readings`` (any order; exact repeats of (t, initiator, responder) dropped).

    ``t0_unix`` defaults to the earliest reading's host time, floored to a whole second. Nodes are
    declared ``static`` (a board's position is unknown to the driver; edit meta.toml for beacons).
    ``rssi_dbm`` becomes an extra column when any reading carries it (NaN where one does not).
    """
    unique: dict[tuple, RangeReading] = {}
    for r in readings:
        unique.setdefault((r.host_time_s, r.initiator, r.responder), r)  # the first of exact repeats
    rows = sorted(unique.values(), key=lambda r: (r.host_time_s, r.initiator, r.responder))
    if t0_unix is None:
        t0_unix = float(np.floor(rows[0].host_time_s)) if rows else 0.0
    t = np.array([r.host_time_s - t0_unix for r in rows], dtype=float)
    initiator = np.array([r.initiator for r in rows], dtype=object)
    responder = np.array([r.responder for r in rows], dtype=object)
    extras = {}
    if any(r.rssi_dbm is not None for r in rows):
        extras["rssi_dbm"] = np.array([np.nan if r.rssi_dbm is None else r.rssi_dbm for r in rows], dtype=float)
    ranges = RangeTable(t, initiator, responder, np.array([r.distance_m for r in rows], dtype=float), extras)
    ids = sorted(set(initiator.tolist()) | set(responder.tolist()))
    info = {"t0_unix": t0_unix, **(meta or {})}
    return Recording(name, tuple(NodeInfo(i, "static") for i in ids), PoseTable.empty(), ranges, PoseTable.empty(), meta=info)


def rename(reading: RangeReading, names: Mapping[str, str]) -> RangeReading:
    """``reading`` with board ids replaced by session node ids (``{"0x0002": "alice"}``); ids not in
    ``names`` stay as they are. Boards know 16-bit ids; a session knows its users."""
    if not names:
        return reading
    return replace(reading, initiator=names.get(reading.initiator, reading.initiator),
                   responder=names.get(reading.responder, reading.responder))


def parse_renames(pairs: Iterable[str]) -> dict[str, str]:
    """``["0x0002=alice", ...]`` -> ``{"0x0002": "alice"}``; a decimal board id (``2=alice``) is
    accepted too. Raises LocarInputError naming a malformed pair."""
    from locar.driver.base import board_node_id
    from locar.errors import LocarInputError

    out: dict[str, str] = {}
    for pair in pairs:
        board, sep, node = pair.partition("=")
        if not sep or not board or not node:
            raise LocarInputError("rename", f"expected BOARD=NODE (e.g. 0x0002=alice), got {pair!r}")
        if board.isdigit():
            board = board_node_id(int(board))
        out[board] = node
    return out
