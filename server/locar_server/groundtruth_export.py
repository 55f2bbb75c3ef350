"""Turn a ground-truth database into a recording directory (design.md 6.2) that ``locar eval`` scores.

- ``vio.csv`` / ``ranges.csv``: the telemetry the server logged (sorted by time; exact duplicates, e.g.
  a sample seen both on gRPC and MQTT, written once);
- ``groundtruth.csv``: the accepted check-ins, sparse: the camera pose of each node in the building
  frame at its check-in time (check-ins of cancelled rounds are left out);
- ``meta.toml``: every node seen, with the kind it announced (else "mobile" when it sent VIO,
  "static" otherwise); beacons keep their announced position;
- beside them ``checkins.csv`` (every check-in with its outcome and reason) and ``estimates.csv``
  (the estimates that were logged), for diagnosis; the recording reader ignores them.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locar.errors import RecordingError
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar_server.gt_store import connect, read_check_ins

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExportSummary:
    path: Path
    team: str
    nodes: int
    vio_rows: int
    range_rows: int
    groundtruth_rows: int
    check_ins: int


def teams_in(db_path: str | Path) -> list[str]:
    conn = connect(db_path, read_only=True)
    try:
        rows = conn.execute(
            "SELECT team FROM check_ins UNION SELECT team FROM vio UNION SELECT team FROM ranges UNION SELECT team FROM nodes"
        ).fetchall()
    finally:
        conn.close()
    return sorted(r[0] for r in rows)


def _dedupe_sorted(t: np.ndarray, keys: list[tuple]) -> np.ndarray:
    """Indices sorted by (key, t) then by t (stable), keeping the first row of each (key, t)."""
    seen: set[tuple] = set()
    keep = []
    for i in np.argsort(t, kind="stable"):
        k = (keys[i], float(t[i]))
        if k in seen:
            continue
        seen.add(k)
        keep.append(int(i))
    return np.asarray(keep, dtype=int)


def build_recording(db_path: str | Path, *, team: str | None = None, name: str | None = None) -> tuple[Recording, list]:
    """(Recording, check-in rows) of one team of the database (the only team if ``team`` is None)."""
    teams = teams_in(db_path)
    if team is None:
        if len(teams) != 1:
            raise RecordingError(db_path, f"the database holds teams {teams or '(none)'}; choose one with --team")
        team = teams[0]
    elif team not in teams:
        raise RecordingError(db_path, f"no data of team {team!r} (teams: {', '.join(teams) or 'none'})")
    conn = connect(db_path, read_only=True)
    try:
        vio_rows = conn.execute(
            "SELECT time_s, node, px, py, pz, qx, qy, qz, qw FROM vio WHERE team = ? AND tracking != 3", (team,)
        ).fetchall()
        range_rows = conn.execute(
            "SELECT time_s, initiator, responder, range_m, rssi_dbm FROM ranges WHERE team = ?", (team,)
        ).fetchall()
        node_rows = conn.execute("SELECT node, kind, position, scored FROM nodes WHERE team = ?", (team,)).fetchall()
        cancelled = {r[0] for r in conn.execute("SELECT round_id FROM rounds WHERE team = ? AND state = 3", (team,))}
        check_ins = read_check_ins(conn, team)
        estimates = conn.execute(
            "SELECT time_s, display, target, px, py, pz, yaw_offset_rad, converged FROM estimates WHERE team = ?"
            " ORDER BY time_s", (team,)
        ).fetchall()
    finally:
        conn.close()

    vio = _pose_table([r[0] for r in vio_rows], [r[1] for r in vio_rows], [r[2:5] for r in vio_rows], [r[5:9] for r in vio_rows])
    # Ground truth: accepted check-ins; two at the same instant of one node keep the better fit.
    accepted = [c for c in check_ins if c.accepted and c.position is not None and c.round_id not in cancelled]
    accepted.sort(key=lambda c: (c.node, c.time_s, c.reprojection_error_px if c.reprojection_error_px is not None else 0.0))
    best: dict[tuple[str, float], object] = {}
    for c in accepted:
        best.setdefault((c.node, c.time_s), c)
    gt = list(best.values())
    groundtruth = _pose_table([c.time_s for c in gt], [c.node for c in gt], [c.position for c in gt], [c.orientation for c in gt])

    if range_rows:
        t = np.array([r[0] for r in range_rows], float)
        keep = _dedupe_sorted(t, [(r[1], r[2]) for r in range_rows])
        rows = [range_rows[i] for i in keep]
        extras = {}
        if any(r[4] is not None for r in rows):
            extras["rssi_dbm"] = np.array([np.nan if r[4] is None else r[4] for r in rows], float)
        ranges = RangeTable(
            np.array([r[0] for r in rows], float), np.array([r[1] for r in rows], dtype=object),
            np.array([r[2] for r in rows], dtype=object), np.array([r[3] for r in rows], float), extras,
        )
    else:
        ranges = RangeTable.empty()

    with_vio = set(vio.node.tolist())
    gt_nodes = set(groundtruth.node.tolist())
    declared = {r[0]: r for r in node_rows}
    ids = set(declared) | with_vio | set(groundtruth.node.tolist()) | set(ranges.initiator.tolist()) | set(ranges.responder.tolist())
    nodes = []
    for node in sorted(ids):
        row = declared.get(node)
        kind = row[1] if row is not None and row[1] else ("mobile" if node in with_vio or node in gt_nodes else "static")
        position = tuple(json.loads(row[2])) if row is not None and row[2] and kind == "beacon" else None
        if kind == "beacon" and position is None:
            kind = "static"  # a beacon without a surveyed position cannot be used as one
        nodes.append(NodeInfo(id=node, kind=kind, position=position, scored=bool(row[3]) if row is not None else True))
    rec = Recording(
        name=name or f"groundtruth-{team}",
        nodes=tuple(nodes),
        vio=vio,
        ranges=ranges,
        groundtruth=groundtruth,
        meta={"team": team, "source": "locar groundtruth export"},
    )
    return rec, [check_ins, estimates]


def _pose_table(t, node, position, orientation) -> PoseTable:
    if not len(t):
        return PoseTable.empty()
    t_arr = np.asarray(t, float)
    nodes = np.asarray(node, dtype=object)
    keep = _dedupe_sorted(t_arr, list(nodes))
    q = np.asarray(orientation, float)[keep]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return PoseTable(t_arr[keep], nodes[keep], np.asarray(position, float)[keep], q)


def export_recording(db_path: str | Path, out_dir: str | Path, *, team: str | None = None, name: str | None = None) -> ExportSummary:
    """Write the recording of ``team`` to ``out_dir`` (see the module doc). Returns a summary."""
    from locar.io.recording import write_recording

    rec, (check_ins, estimates) = build_recording(db_path, team=team, name=name)
    out = write_recording(rec, out_dir)
    with open(out / "checkins.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["t", "node", "round_id", "tag_id", "accepted", "reason", "reprojection_error_px", "ambiguous",
                    "resolved_by", "px", "py", "pz", "qx", "qy", "qz", "qw", "detail"])
        for c in check_ins:
            pose = list(c.position or ("",) * 3) + list(c.orientation or ("",) * 4)
            w.writerow([repr(c.time_s), c.node, c.round_id, "" if c.tag_id is None else c.tag_id, int(c.accepted), c.reason,
                        "" if c.reprojection_error_px is None else repr(c.reprojection_error_px), int(c.ambiguous),
                        c.resolved_by, *pose, c.detail])
    with open(out / "estimates.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["t", "display", "target", "px", "py", "pz", "yaw_offset_rad", "converged"])
        w.writerows(estimates)
    return ExportSummary(out, rec.meta["team"], len(rec.nodes), len(rec.vio), len(rec.ranges), len(rec.groundtruth), len(check_ins))
