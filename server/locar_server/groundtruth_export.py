"""Turn a ground-truth database into a recording directory (design.md 6.2) that ``locar eval`` scores.

- ``vio.csv`` / ``ranges.csv``: the telemetry the server logged (sorted by time; exact duplicates, e.g.
  a sample seen both on gRPC and MQTT, written once);
- ``groundtruth.csv``: the accepted check-ins, sparse: the camera pose of each node in the building
  frame at its check-in time (check-ins of cancelled rounds are left out). With ``sync_rounds`` (the
  default) a round's check-ins are all moved to the round's *synchronization instant* (its last
  check-in): each node's check-in pose carried forward by its own VIO. Users wait at their tag until
  everyone has checked in (paper 5.3), so those seconds of VIO add millimetres, and every pair of the
  round gets ground truth at one instant -- which is what ``locar eval`` scores (it matches sparse
  ground truth of two nodes within 1 s, and would take two rows of one node 0.6 s apart for dense
  ground truth). A check-in that cannot be carried (no VIO around it) stays at its own time;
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
from locar.groundtruth.geometry import matrix_to_quat, quat_to_matrix
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.v1 import types_pb2
from locar_server.gt_store import connect, read_check_ins

# Carry a check-in forward with VIO to its round's synchronization instant at most this far, s.
MAX_SYNC_GAP_S = 60.0
# A VIO sample counts as "at" an instant when this close, s.
VIO_MATCH_S = 0.25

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


def _vio_lookup(vio: PoseTable):
    """node -> function t -> (position (3,), rotation (3,3)) of the nearest VIO sample within VIO_MATCH_S, or None."""
    per_node = {}
    for node in set(vio.node.tolist()):
        mask = vio.node == node
        per_node[node] = (vio.t[mask], vio.position[mask], vio.orientation[mask])

    def at(node: str, t: float):
        if node not in per_node:
            return None
        times, pos, quat = per_node[node]
        i = int(np.searchsorted(times, t))
        best = min((j for j in (i - 1, i) if 0 <= j < len(times)), key=lambda j: abs(times[j] - t), default=None)
        if best is None or abs(times[best] - t) > VIO_MATCH_S:
            return None
        return pos[best], quat_to_matrix(quat[best])

    return at


def synchronized_rows(rounds: list, accepted: list, vio: PoseTable) -> dict[int, tuple]:
    """check-in id -> ground-truth row (t, node, position (3,), quaternion (4,)) at its round's last
    check-in instant.

    ``rounds``: CheckInRound messages; ``accepted``: accepted StoredCheckIn rows. A node's first accepted
    check-in of the round is carried to the instant with its VIO: ``p_w(ts) = R (p_v(ts) - p_v(tc)) +
    p_w(tc)``, ``R_w(ts) = R R_v(ts)`` with ``R = R_w(tc) R_v(tc)^T``. Later check-ins of the same node
    in the round map to nothing (they are replaced too, by the first one's row).
    """
    vio_at = _vio_lookup(vio)
    rows: dict[int, tuple] = {}
    for r in rounds:
        if r.state == types_pb2.ROUND_STATE_CANCELLED:
            continue
        first: dict[str, object] = {}
        for c in accepted:
            if c.round_id == r.round_id and c.node not in first:
                first[c.node] = c
        if len(first) < 2:
            continue
        t_sync = max(c.time_s for c in first.values())
        synced = {}
        for node, c in first.items():
            if c.time_s == t_sync:
                synced[c.id] = (t_sync, node, np.asarray(c.position), np.asarray(c.orientation))
                continue
            at_check_in, at_sync = vio_at(node, c.time_s), vio_at(node, t_sync)
            if t_sync - c.time_s > MAX_SYNC_GAP_S or at_check_in is None or at_sync is None:
                continue
            world_from_vio = quat_to_matrix(c.orientation) @ at_check_in[1].T
            position = world_from_vio @ (at_sync[0] - at_check_in[0]) + np.asarray(c.position)
            synced[c.id] = (t_sync, node, position, matrix_to_quat(world_from_vio @ at_sync[1]))
        rows.update(synced)
        # The node's later check-ins in this round are superseded by its synchronized row.
        done = {row[1] for row in synced.values()}
        for c in accepted:
            if c.round_id == r.round_id and c.node in done and c.id not in synced:
                rows[c.id] = None
    return rows


def build_recording(db_path: str | Path, *, team: str | None = None, name: str | None = None,
                    sync_rounds: bool = True) -> tuple[Recording, list]:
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
        rounds = []
        for (blob,) in conn.execute("SELECT message FROM rounds WHERE team = ? ORDER BY opened_time_s", (team,)):
            msg = types_pb2.CheckInRound()
            msg.ParseFromString(bytes(blob))
            rounds.append(msg)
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
    synced = synchronized_rows(rounds, accepted, vio) if sync_rounds else {}
    gt = [synced[c.id] if c.id in synced else (c.time_s, c.node, np.asarray(c.position), np.asarray(c.orientation))
          for c in best.values()]
    kept = {c.id for c in best.values()}
    gt += [row for cid, row in synced.items() if row is not None and cid not in kept]
    gt = [row for row in gt if row is not None]
    groundtruth = _pose_table([g[0] for g in gt], [g[1] for g in gt], [g[2] for g in gt], [g[3] for g in gt])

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


def export_recording(db_path: str | Path, out_dir: str | Path, *, team: str | None = None, name: str | None = None,
                     sync_rounds: bool = True) -> ExportSummary:
    """Write the recording of ``team`` to ``out_dir`` (see the module doc). Returns a summary."""
    from locar.io.recording import write_recording

    rec, (check_ins, estimates) = build_recording(db_path, team=team, name=name, sync_rounds=sync_rounds)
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
