"""Durable storage of the ground-truth server: SQLite, WAL journal, one writer.

What is stored: every check-in (accepted or rejected, with the solved pose and why), every round (its
latest ``CheckInRound`` state), and the telemetry seen on gRPC/MQTT (VIO samples, ranges, estimates,
node announcements), so a field session becomes a recording (``locar groundtruth export``).

Durability: ``journal_mode=WAL`` with ``synchronous=FULL`` by default. In WAL mode ``NORMAL`` already
survives a crash of *this process* (a committed transaction sits in the WAL file in the OS page cache),
but a power cut or kernel crash can lose the last transactions; ``FULL`` fsyncs the WAL at every
commit, so a check-in is on disk when ``insert_check_in`` returns -- which is what the server waits for
before it acknowledges the RPC (or the MQTT QoS 1 message is processed). Telemetry is batched
(``log_telemetry``: one transaction per batch) because per-row fsyncs at 60 Hz x N phones would
dominate; it is logged, not acknowledged.

A ``GroundTruthStore`` is used from one thread at a time (the server runs it on a single-thread
executor); readers such as the exporter open their own connection (WAL lets them read while the
server writes).
"""

from __future__ import annotations

import json
import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

from locar.errors import LocarError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
SYNCHRONOUS_MODES = ("FULL", "NORMAL", "EXTRA")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS check_ins (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    team TEXT NOT NULL,
    node TEXT NOT NULL,
    time_s REAL NOT NULL,
    received_s REAL NOT NULL,
    round_id TEXT NOT NULL DEFAULT '',
    tag_id INTEGER,
    accepted INTEGER NOT NULL,
    reason TEXT NOT NULL,
    detail TEXT NOT NULL DEFAULT '',
    px REAL, py REAL, pz REAL, qx REAL, qy REAL, qz REAL, qw REAL,
    reprojection_error_px REAL,
    ambiguity_ratio REAL,
    ambiguous INTEGER NOT NULL DEFAULT 0,
    resolved_by TEXT NOT NULL DEFAULT '',
    tag_side_px REAL,
    distance_m REAL,
    request BLOB
);
CREATE INDEX IF NOT EXISTS check_ins_team_time ON check_ins (team, time_s);
CREATE INDEX IF NOT EXISTS check_ins_team_node_time ON check_ins (team, node, time_s);
CREATE TABLE IF NOT EXISTS rounds (
    round_id TEXT PRIMARY KEY,
    team TEXT NOT NULL,
    state INTEGER NOT NULL,
    opened_time_s REAL NOT NULL,
    closes_time_s REAL NOT NULL,
    message BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS vio (
    team TEXT NOT NULL, node TEXT NOT NULL, time_s REAL NOT NULL,
    px REAL NOT NULL, py REAL NOT NULL, pz REAL NOT NULL,
    qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL,
    tracking INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS vio_team_node_time ON vio (team, node, time_s);
CREATE TABLE IF NOT EXISTS ranges (
    team TEXT NOT NULL, initiator TEXT NOT NULL, responder TEXT NOT NULL, time_s REAL NOT NULL,
    range_m REAL NOT NULL, rssi_dbm REAL, quality REAL, nlos INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS ranges_team_time ON ranges (team, time_s);
CREATE TABLE IF NOT EXISTS estimates (
    team TEXT NOT NULL, display TEXT NOT NULL, target TEXT NOT NULL, time_s REAL NOT NULL,
    px REAL NOT NULL, py REAL NOT NULL, pz REAL NOT NULL, yaw_offset_rad REAL NOT NULL,
    converged INTEGER NOT NULL, message BLOB NOT NULL
);
CREATE INDEX IF NOT EXISTS estimates_team_time ON estimates (team, time_s);
CREATE TABLE IF NOT EXISTS nodes (
    team TEXT NOT NULL, node TEXT NOT NULL, kind TEXT NOT NULL DEFAULT 'mobile',
    position TEXT, scored INTEGER NOT NULL DEFAULT 1,
    first_seen_s REAL NOT NULL, last_seen_s REAL NOT NULL,
    PRIMARY KEY (team, node)
);
"""


class StoreError(LocarError):
    """The ground-truth database cannot be opened or written."""


@dataclass(frozen=True)
class StoredCheckIn:
    """One row of ``check_ins`` (pose fields None when no pose was computed)."""

    id: int
    team: str
    node: str
    time_s: float
    round_id: str
    tag_id: int | None
    accepted: bool
    reason: str
    detail: str
    position: tuple[float, float, float] | None
    orientation: tuple[float, float, float, float] | None
    reprojection_error_px: float | None
    ambiguous: bool
    resolved_by: str


def connect(path: str | Path, *, synchronous: str = "FULL", read_only: bool = False) -> sqlite3.Connection:
    """Open (creating if needed) a ground-truth database in WAL mode."""
    mode = synchronous.upper()
    if mode not in SYNCHRONOUS_MODES:
        raise StoreError(f"synchronous must be one of {SYNCHRONOUS_MODES}, got {synchronous!r}")
    p = Path(path)
    try:
        if read_only:
            if not p.exists():
                raise StoreError(f"{p}: no such ground-truth database")
            conn = sqlite3.connect(f"file:{p}?mode=ro", uri=True, check_same_thread=False)
            try:  # SQLite reads the file only now: a text file, or a database of another program, fails here
                conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            except sqlite3.DatabaseError as err:
                conn.close()
                raise StoreError(f"{p}: not a ground-truth database (one written by 'locar groundtruth serve'): {err}") from err
        else:
            p.parent.mkdir(parents=True, exist_ok=True)
            conn = sqlite3.connect(str(p), check_same_thread=False, isolation_level=None)
            journal = conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if str(journal).lower() != "wal":
                raise StoreError(f"{p}: SQLite refused WAL mode (got {journal}); is it on a network filesystem?")
            conn.execute(f"PRAGMA synchronous={mode}")
            conn.execute("PRAGMA busy_timeout=5000")
            conn.executescript(_SCHEMA)
            conn.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
    except sqlite3.DatabaseError as err:
        raise StoreError(f"{p}: cannot open ground-truth database: {err}") from err
    return conn


class GroundTruthStore:
    """Write side of the database. Every public write method commits before it returns."""

    def __init__(self, path: str | Path, *, synchronous: str = "FULL") -> None:
        self.path = Path(path)
        self.synchronous = synchronous.upper()
        self._conn = connect(self.path, synchronous=synchronous)

    def close(self) -> None:
        try:
            self._conn.close()
        except sqlite3.Error:  # pragma: no cover - closing a broken connection
            log.exception("closing %s", self.path)

    # -- check-ins and rounds -----------------------------------------------------------------------

    def insert_check_in(
        self,
        *,
        team: str,
        node: str,
        time_s: float,
        round_id: str,
        tag_id: int | None,
        accepted: bool,
        reason: str,
        detail: str = "",
        position=None,
        orientation=None,
        reprojection_error_px: float | None = None,
        ambiguity_ratio: float | None = None,
        ambiguous: bool = False,
        resolved_by: str = "",
        tag_side_px: float | None = None,
        distance_m: float | None = None,
        request: bytes = b"",
        round_message: tuple[str, str, int, float, float, bytes] | None = None,
    ) -> tuple[int, bool]:
        """Insert one check-in (and, in the same transaction, the round it updated).

        ``round_message``: (round_id, team, state, opened_time_s, closes_time_s, CheckInRound bytes).
        Returns ``(id, inserted)`` only after COMMIT, i.e. once the check-in is durable. The same
        check-in again (same team, node, time and request bytes: a client retrying after a lost reply,
        an MQTT redelivery) is not stored twice: ``inserted`` is False and the round is left alone.
        """
        pos = [float(v) for v in position] if position is not None else [None] * 3
        quat = [float(v) for v in orientation] if orientation is not None else [None] * 4
        values = (
            team, node, float(time_s), time.time(), round_id, tag_id, int(bool(accepted)), reason, detail,
            *pos, *quat, _finite_or_none(reprojection_error_px), _finite_or_none(ambiguity_ratio),
            int(bool(ambiguous)), resolved_by, _finite_or_none(tag_side_px), _finite_or_none(distance_m), request,
        )
        with self._transaction() as conn:
            existing = conn.execute(
                "SELECT id FROM check_ins WHERE team = ? AND node = ? AND time_s = ? AND request = ? LIMIT 1",
                (team, node, float(time_s), request),
            ).fetchone()
            if existing is not None:
                return int(existing[0]), False
            cursor = conn.execute(
                "INSERT INTO check_ins (team, node, time_s, received_s, round_id, tag_id, accepted, reason, detail,"
                " px, py, pz, qx, qy, qz, qw, reprojection_error_px, ambiguity_ratio, ambiguous, resolved_by,"
                " tag_side_px, distance_m, request) VALUES (" + ",".join("?" * 23) + ")",
                values,
            )
            if round_message is not None:
                self._upsert_round(conn, *round_message)
            return int(cursor.lastrowid), True

    def save_round(self, round_id: str, team: str, state: int, opened_time_s: float, closes_time_s: float, message: bytes) -> None:
        with self._transaction() as conn:
            self._upsert_round(conn, round_id, team, state, opened_time_s, closes_time_s, message)

    @staticmethod
    def _upsert_round(conn, round_id, team, state, opened_time_s, closes_time_s, message) -> None:
        conn.execute(
            "INSERT INTO rounds (round_id, team, state, opened_time_s, closes_time_s, message) VALUES (?,?,?,?,?,?)"
            " ON CONFLICT(round_id) DO UPDATE SET state=excluded.state, closes_time_s=excluded.closes_time_s,"
            " message=excluded.message",
            (round_id, team, int(state), float(opened_time_s), float(closes_time_s), bytes(message)),
        )

    def load_rounds(self) -> list[tuple[str, str, bytes]]:
        """(round_id, team, CheckInRound bytes) of every stored round, oldest first."""
        rows = self._conn.execute("SELECT round_id, team, message FROM rounds ORDER BY opened_time_s, round_id").fetchall()
        return [(r[0], r[1], bytes(r[2])) for r in rows]

    def check_ins(self, team: str | None = None) -> list[StoredCheckIn]:
        return read_check_ins(self._conn, team)

    # -- telemetry ----------------------------------------------------------------------------------

    def log_telemetry(
        self,
        *,
        vio: list[tuple] = (),
        ranges: list[tuple] = (),
        estimates: list[tuple] = (),
        nodes: list[tuple] = (),
    ) -> None:
        """Append one batch in one transaction.

        ``vio`` rows: (team, node, time_s, px, py, pz, qx, qy, qz, qw, tracking);
        ``ranges``: (team, initiator, responder, time_s, range_m, rssi_dbm|None, quality|None, nlos);
        ``estimates``: (team, display, target, time_s, px, py, pz, yaw_offset_rad, converged, bytes);
        ``nodes``: (team, node, kind, position_json|None, scored, seen_s) -- upserted, keeping the
        first-seen time and the most specific kind.
        """
        if not (vio or ranges or estimates or nodes):
            return
        with self._transaction() as conn:
            if vio:
                conn.executemany("INSERT INTO vio VALUES (?,?,?,?,?,?,?,?,?,?,?)", vio)
            if ranges:
                conn.executemany("INSERT INTO ranges VALUES (?,?,?,?,?,?,?,?)", ranges)
            if estimates:
                conn.executemany("INSERT INTO estimates VALUES (?,?,?,?,?,?,?,?,?,?)", estimates)
            for team, node, kind, position, scored, seen in nodes:
                conn.execute(
                    "INSERT INTO nodes (team, node, kind, position, scored, first_seen_s, last_seen_s)"
                    " VALUES (?,?,?,?,?,?,?) ON CONFLICT(team, node) DO UPDATE SET"
                    " last_seen_s=max(last_seen_s, excluded.last_seen_s),"
                    " kind=CASE WHEN excluded.kind != '' THEN excluded.kind ELSE kind END,"
                    " position=coalesce(excluded.position, position),"
                    " scored=CASE WHEN excluded.kind != '' THEN excluded.scored ELSE scored END",
                    (team, node, kind, position, int(scored), seen, seen),
                )

    # -- internals ----------------------------------------------------------------------------------

    def _transaction(self):
        return _Transaction(self._conn, self.path)


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT (ROLLBACK on error), raising StoreError for database failures."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn = conn
        self.path = path

    def __enter__(self) -> sqlite3.Connection:
        try:
            self.conn.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as err:
            raise StoreError(f"{self.path}: cannot start a transaction: {err}") from err
        return self.conn

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            try:
                self.conn.execute("COMMIT")
                return False
            except sqlite3.Error as err:
                self.conn.execute("ROLLBACK")
                raise StoreError(f"{self.path}: commit failed: {err}") from err
        try:
            self.conn.execute("ROLLBACK")
        except sqlite3.Error:
            pass
        if isinstance(exc, sqlite3.Error):
            raise StoreError(f"{self.path}: write failed: {exc}") from exc
        return False


def _finite_or_none(value: float | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if v == v and abs(v) != float("inf") else None


def read_check_ins(conn: sqlite3.Connection, team: str | None = None) -> list[StoredCheckIn]:
    """Every check-in (optionally of one team), ordered by (time, id)."""
    query = (
        "SELECT id, team, node, time_s, round_id, tag_id, accepted, reason, detail, px, py, pz, qx, qy, qz, qw,"
        " reprojection_error_px, ambiguous, resolved_by FROM check_ins"
    )
    args: tuple = ()
    if team is not None:
        query += " WHERE team = ?"
        args = (team,)
    rows = conn.execute(query + " ORDER BY time_s, id", args).fetchall()
    out = []
    for r in rows:
        has_pose = r[9] is not None and r[12] is not None
        out.append(
            StoredCheckIn(
                id=r[0], team=r[1], node=r[2], time_s=r[3], round_id=r[4], tag_id=r[5], accepted=bool(r[6]),
                reason=r[7], detail=r[8], position=tuple(r[9:12]) if has_pose else None,
                orientation=tuple(r[12:16]) if has_pose else None, reprojection_error_px=r[16],
                ambiguous=bool(r[17]), resolved_by=r[18],
            )
        )
    return out


def node_position_json(position) -> str | None:
    return None if position is None else json.dumps([float(v) for v in position])
