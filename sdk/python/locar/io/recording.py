"""Reader and writer of the recording directory format (design.md 6.2).

A recording is a directory::

    meta.toml        name, up_axis = "y" | "z", [[nodes]] id / kind / position (beacons) / scored
    vio.csv          t,node,px,py,pz,qx,qy,qz,qw      each node's pose in its own VIO frame
    ranges.csv       t,initiator,responder,range_m[,extra numeric columns such as rssi_dbm]
    groundtruth.csv  t,node,px,py,pz,qx,qy,qz,qw      world frame (optional file)

Comma-separated, one header row; columns may come in any order. Line numbers in errors count the
header as line 1. The reader validates everything and raises a :class:`~locar.errors.RecordingError`
subclass naming the file, the line and the fix:

* missing column -> MissingColumnError; non-numeric / NaN / inf / empty cell, wrong field count,
  node id empty, ``initiator == responder`` -> BadValueError;
* quaternion norm off 1 by more than :data:`QUATERNION_NORM_TOLERANCE` -> NonUnitQuaternionError;
* node not declared in meta.toml -> UnknownNodeError;
* time going backwards within one node's stream (per ordered (initiator, responder) pair for
  ranges) -> TimeOrderError; the same (t, node) / (t, initiator, responder) twice -> DuplicateRowError.

Extra range columns are numeric; an empty cell (or ``nan``) there means "not reported" and reads as
NaN. Unknown columns of vio.csv / groundtruth.csv are ignored with a warning.

``up_axis = "z"`` data is rotated into the SDK's y-up convention once, here, with the proper
rotation C: (x, y, z) -> (x, z, -y): positions p' = C p (beacons too), orientations R' = C R C^T
(for a quaternion: vector part rotated by C, scalar part unchanged; exact in floating point).
The in-memory Recording then has ``up_axis == "y"`` and ``source_up_axis == "z"``.

Floats are written with ``repr`` (shortest string that reads back to the same double), so
write -> read is exact.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import logging
import math
import re
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from locar.errors import (
    BadValueError,
    DuplicateRowError,
    MissingColumnError,
    NonUnitQuaternionError,
    RecordingError,
    TimeOrderError,
    UnknownNodeError,
)
from locar.io.model import NODE_KINDS, NodeInfo, PoseTable, RangeTable, Recording

logger = logging.getLogger(__name__)

META_FILE = "meta.toml"
VIO_FILE = "vio.csv"
RANGES_FILE = "ranges.csv"
GROUNDTRUTH_FILE = "groundtruth.csv"

POSE_COLUMNS = ("t", "node", "px", "py", "pz", "qx", "qy", "qz", "qw")
RANGE_COLUMNS = ("t", "initiator", "responder", "range_m")
#: Allowed deviation of a quaternion's norm from 1.
QUATERNION_NORM_TOLERANCE = 1e-3
_NODE_KEYS = {"id", "kind", "position", "scored"}
_RESERVED_META_KEYS = {"name", "up_axis", "nodes"}

# z-up -> y-up: (x, y, z) -> (x, z, -y). det = +1.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


# ----------------------------------------------------------------------------- frames


def z_up_to_y_up_positions(p: np.ndarray) -> np.ndarray:
    """(N,3) positions in a z-up frame -> y-up: (x, y, z) -> (x, z, -y). Exact (a signed permutation)."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def y_up_to_z_up_positions(p: np.ndarray) -> np.ndarray:
    """Inverse of :func:`z_up_to_y_up_positions`: (x, y, z) -> (x, -z, y)."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def z_up_to_y_up_quaternions(q: np.ndarray) -> np.ndarray:
    """(N,4) quaternions (qx,qy,qz,qw) of rotations R in a z-up frame -> C R C^T in y-up."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([z_up_to_y_up_positions(q[..., :3]), q[..., 3:4]], axis=-1)


def y_up_to_z_up_quaternions(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([y_up_to_z_up_positions(q[..., :3]), q[..., 3:4]], axis=-1)


# ----------------------------------------------------------------------------- CSV reading


class _CsvFile:
    """A CSV file with a header. Row i (0-based) is on line i + 2.

    Fast path (no quotes, every line with the header's field count): numpy's C parser
    (``np.loadtxt``) reads only the columns asked for, no Python object per cell; 300k VIO rows
    read in well under a second. Any parse failure re-reads the file with the csv module, which
    finds the exact line and says what is wrong.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            with open(path, encoding="utf-8-sig") as stream:
                self.text = stream.read()
        except FileNotFoundError:
            raise RecordingError(path, "file not found; every recording needs it (see docs/design.md section 6.2)") from None
        except UnicodeDecodeError as err:
            raise RecordingError(path, f"not a UTF-8 text file: {err}") from err
        except OSError as err:
            raise RecordingError(path, f"cannot read: {err.strerror or err}; it must be a CSV file") from err
        first_line = self.text.split("\n", 1)[0]
        if not first_line.strip():
            raise MissingColumnError(path, "empty first line: the first line must be the header", line=1)
        self.header = [h.strip() for h in self._csv_rows([first_line])[0]]
        seen = set()
        for name in self.header:
            if name in seen:
                raise BadValueError(path, f"column {name!r} appears twice in the header; remove one", line=1)
            seen.add(name)
        self._index = {name: k for k, name in enumerate(self.header)}
        self._columns: dict[str, tuple[str, ...]] | None = None
        self.n = self._fast_row_count()
        if self.n is None:
            self._parse_slow()

    def _fast_row_count(self) -> int | None:
        """Number of data rows if the fast path applies (no quotes, consistent field counts), else None."""
        text = self.text.rstrip("\n")
        if '"' in text:
            return None
        raw = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
        newlines = np.flatnonzero(raw == 10)
        starts = np.concatenate([[0], newlines + 1])
        # Commas per line; each segment [start_k, start_k+1) holds line k and its newline, never empty.
        per_line = np.add.reduceat((raw == 44).view(np.uint8), starts, dtype=np.int64)
        if np.any(per_line != len(self.header) - 1):
            return None  # the slow path names the offending line
        return int(newlines.size)

    def _csv_rows(self, lines) -> list[list[str]]:
        """``csv.reader`` rows; its errors (a cell over the field size limit...) as BadValueError."""
        reader = csv.reader(lines)
        try:
            return list(reader)
        except csv.Error as err:
            raise BadValueError(
                self.path, f"not valid CSV: {err}; cells are numbers or node ids, check the quotes on this line",
                line=reader.line_num,
            ) from err

    def _parse_slow(self) -> None:
        rows = self._csv_rows(io.StringIO(self.text))
        while rows and not rows[-1]:
            rows.pop()
        body = rows[1:]
        width = len(self.header)
        for i, row in enumerate(body):
            if len(row) != width:
                what = "an empty line" if not row else f"{len(row)} fields"
                raise BadValueError(
                    self.path,
                    f"{what}, but the header has {width} columns; give every row {width} fields",
                    line=i + 2,
                )
        self.n = len(body)
        columns = list(zip(*body)) if body else [() for _ in self.header]
        self._columns = dict(zip(self.header, columns))

    def _slow_columns(self) -> dict[str, tuple[str, ...]]:
        if self._columns is None:
            self._parse_slow()
        assert self._columns is not None
        return self._columns

    def _loadtxt(self, names: Sequence[str], dtype) -> np.ndarray:
        """(n, len(names)) array of the named columns via numpy's parser; raises ValueError on bad cells."""
        if self.n == 0:
            return np.zeros((0, len(names)), dtype=dtype)
        return np.loadtxt(
            io.StringIO(self.text), delimiter=",", skiprows=1, comments=None, usecols=[self._index[n] for n in names],
            dtype=dtype, ndmin=2, encoding=None,
        )

    def require(self, names: Sequence[str]) -> None:
        missing = [n for n in names if n not in self._index]
        if missing:
            raise MissingColumnError(
                self.path,
                f"missing column(s) {', '.join(missing)}; the header must contain {','.join(names)}"
                f" (found {','.join(self.header)})",
                line=1,
            )

    def line(self, row: int) -> int:
        return row + 2

    def float_columns(self, names: Sequence[str], *, allow_missing: bool = False) -> dict[str, np.ndarray]:
        """Columns ``names`` as float64 arrays; BadValueError at the first non-numeric or non-finite cell.

        With ``allow_missing``, empty cells and "nan" read as NaN (optional measurements).
        """
        if not names:
            return {}
        block = None
        if self._columns is None:
            try:
                if allow_missing:
                    cells = np.char.strip(self._loadtxt(names, str))
                    block = np.where(cells == "", "nan", cells).astype(np.float64)
                else:
                    block = self._loadtxt(names, np.float64)
            except ValueError:
                block = None  # diagnose below, line by line
        if block is None:
            columns = self._slow_columns()
            block = np.stack([self._slow_floats(name, columns[name], allow_missing) for name in names], axis=1) \
                if self.n else np.zeros((0, len(names)))
        out = {}
        for k, name in enumerate(names):
            values = np.ascontiguousarray(block[:, k])
            bad = np.isinf(values) if allow_missing else ~np.isfinite(values)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise BadValueError(
                    self.path,
                    f"column {name!r}: {values[i]!r} is not a finite number; remove the row or give a real value",
                    line=self.line(i),
                )
            out[name] = values
        return out

    def _slow_floats(self, name: str, cells: Sequence[str], allow_missing: bool) -> np.ndarray:
        values = np.empty(len(cells))
        for i, cell in enumerate(cells):
            text = cell.strip()
            if allow_missing and text == "":
                values[i] = math.nan
                continue
            try:
                values[i] = float(text)
            except ValueError:
                raise BadValueError(
                    self.path,
                    f"column {name!r}: {cell!r} is not a number; write a decimal number such as 1.25",
                    line=self.line(i),
                ) from None
        return values

    def ids(self, name: str, known: set[str]) -> np.ndarray:
        """Column ``name`` of node ids as an object array; empty or undeclared ids raise."""
        if self._columns is None:
            values = np.char.strip(self._loadtxt([name], str)[:, 0]).astype(object)
        else:
            values = np.array([c.strip() for c in self._columns[name]], dtype=object)
        if self.n == 0:
            return np.zeros(0, dtype=object)
        unique = set(values.tolist())
        if "" in unique:
            i = int(np.flatnonzero(values == "")[0])
            raise BadValueError(self.path, f"column {name!r} is empty; give the node id", line=self.line(i))
        unknown = unique - known
        if unknown:
            first = min(int(np.flatnonzero(values == u)[0]) for u in unknown)
            raise UnknownNodeError(
                self.path,
                f"column {name!r}: node {values[first]!r} is not declared in {META_FILE}; add a [[nodes]] "
                f"table with id = {values[first]!r} (declared: {', '.join(sorted(known)) or 'none'})",
                line=self.line(first),
            )
        return values


def check_unit_quaternions(q: np.ndarray, path: Path | str, locate: Callable[[int], int | None]) -> None:
    """NonUnitQuaternionError at the first (N,4) row whose norm differs from 1 by more than the tolerance."""
    if not len(q):
        return
    norms = np.sqrt(np.einsum("ij,ij->i", q, q))
    bad = np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise NonUnitQuaternionError(
            path,
            f"quaternion (qx,qy,qz,qw) = {tuple(q[i].tolist())} has norm {norms[i]:.6f}, not 1 (tolerance "
            f"{QUATERNION_NORM_TOLERANCE}); normalise it (order is qx,qy,qz,qw)",
            line=locate(i),
        )


def check_stream_order(
    t: np.ndarray,
    keys: np.ndarray,
    path: Path | str,
    locate: Callable[[int], int | None],
    what: str,
    describe: Callable[[int], str],
) -> None:
    """Within each stream (rows with equal ``keys``), time must strictly increase.

    ``keys`` (N,) integer stream codes. Raises TimeOrderError (backwards) or DuplicateRowError
    (same time twice) at the earliest offending row in file order.
    """
    if len(t) < 2:
        return
    order = np.argsort(keys, kind="stable")
    same = keys[order][1:] == keys[order][:-1]
    dt = np.diff(t[order])
    backwards = same & (dt < 0)
    duplicate = same & (dt == 0)
    first_back = int(order[1:][backwards].min()) if backwards.any() else None
    first_dup = int(order[1:][duplicate].min()) if duplicate.any() else None
    if first_back is not None and (first_dup is None or first_back < first_dup):
        raise TimeOrderError(
            path,
            f"time {t[first_back]!r} goes backwards within the stream of {describe(first_back)}; rows of one "
            f"{what} must have increasing t (sort the file by t)",
            line=locate(first_back),
        )
    if first_dup is not None:
        raise DuplicateRowError(
            path,
            f"duplicate row: {describe(first_dup)} already has a sample at t = {t[first_dup]!r}; remove one",
            line=locate(first_dup),
        )


def _codes(*columns: np.ndarray) -> np.ndarray:
    """Integer code per row for the tuple of string columns (stream identity)."""
    if len(columns) == 1:
        _, inverse = np.unique(columns[0].astype(str), return_inverse=True)
        return inverse.reshape(-1)
    joined = np.char.add(np.char.add(columns[0].astype(str), "\x00"), columns[1].astype(str))
    _, inverse = np.unique(joined, return_inverse=True)
    return inverse.reshape(-1)


def _read_poses(path: Path, known: set[str], *, z_up: bool) -> PoseTable:
    f = _CsvFile(path)
    f.require(POSE_COLUMNS)
    ignored = [h for h in f.header if h not in POSE_COLUMNS]
    if ignored:
        logger.warning("%s: ignoring unknown column(s) %s", path, ", ".join(ignored))
    node = f.ids("node", known)
    cols = f.float_columns(["t", "px", "py", "pz", "qx", "qy", "qz", "qw"])
    t = cols["t"]
    position = np.stack([cols[c] for c in ("px", "py", "pz")], axis=1)
    orientation = np.stack([cols[c] for c in ("qx", "qy", "qz", "qw")], axis=1)
    check_unit_quaternions(orientation, path, f.line)
    check_stream_order(t, _codes(node) if f.n else np.zeros(0, int), path, f.line, "node", lambda i: f"node {node[i]!r}")
    if z_up:
        position = z_up_to_y_up_positions(position)
        orientation = z_up_to_y_up_quaternions(orientation)
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], node[order], position[order], orientation[order])


def _read_ranges(path: Path, known: set[str]) -> RangeTable:
    f = _CsvFile(path)
    f.require(RANGE_COLUMNS)
    initiator = f.ids("initiator", known)
    responder = f.ids("responder", known)
    cols = f.float_columns(["t", "range_m"])
    t, range_m = cols["t"], cols["range_m"]
    self_pairs = initiator == responder
    if self_pairs.any():
        i = int(np.flatnonzero(self_pairs)[0])
        raise BadValueError(path, f"node {initiator[i]!r} ranges to itself; initiator and responder must differ", line=f.line(i))
    extras = f.float_columns([n for n in f.header if n not in RANGE_COLUMNS], allow_missing=True)
    codes = _codes(initiator, responder) if f.n else np.zeros(0, int)
    check_stream_order(
        t, codes, path, f.line, "(initiator, responder) pair", lambda i: f"pair {initiator[i]!r} -> {responder[i]!r}"
    )
    order = np.argsort(t, kind="stable")
    return RangeTable(
        t[order], initiator[order], responder[order], range_m[order], {k: v[order] for k, v in extras.items()}
    )


# ----------------------------------------------------------------------------- meta.toml


def _meta_line(text: str, pattern: str, index: int = 0) -> int | None:
    """1-based line of the ``index``-th match of ``pattern`` in meta.toml, for error messages."""
    matches = [m.start() for m in re.finditer(pattern, text, flags=re.MULTILINE)]
    if index < len(matches):
        return text.count("\n", 0, matches[index]) + 1
    return None


def _is_finite_number(value) -> bool:
    """An int or float (not a bool) that is a finite double; TOML integers beyond the double range are not."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def check_node(entry: dict, seen: set[str], path: Path | str, line: int | None, where: str) -> NodeInfo:
    """Validates one node declaration -> NodeInfo: a meta.toml [[nodes]] table, or a log's NodeAnnouncement.

    ``entry`` holds the [[nodes]] keys (id, kind, position, scored; absent ones take their defaults);
    ``seen`` the ids declared so far, to which this id is added. ``where`` (e.g. "[[nodes]] #2") starts
    every message. Raises BadValueError at ``path``:``line``.
    """
    node_id = entry.get("id")
    if (
        not isinstance(node_id, str)
        or not node_id.strip()
        or node_id != node_id.strip()
        or any(ord(c) < 32 for c in node_id)
    ):
        raise BadValueError(path, f"{where}: id must be a non-empty string without surrounding "
                            f"spaces or control characters, got {node_id!r}", line=line)
    if node_id in seen:
        raise BadValueError(path, f"{where}: node {node_id!r} is declared twice; declare each node once", line=line)
    seen.add(node_id)
    kind = entry.get("kind", "mobile")
    if kind not in NODE_KINDS:
        raise BadValueError(path, f"{where}: node {node_id!r}: kind = {kind!r}; use one of {', '.join(NODE_KINDS)}",
                            line=line)
    position = entry.get("position")
    if position is not None:
        if not isinstance(position, (list, tuple)) or len(position) != 3 or not all(map(_is_finite_number, position)):
            raise BadValueError(path, f"{where}: node {node_id!r}: position must be [x, y, z] (finite metres), "
                                f"got {position!r}", line=line)
        position = tuple(float(v) for v in position)
    elif kind == "beacon":
        raise BadValueError(path, f"{where}: beacon {node_id!r} needs position = [x, y, z] (world frame, metres)",
                            line=line)
    scored = entry.get("scored", True)
    if not isinstance(scored, bool):
        raise BadValueError(path, f"{where}: node {node_id!r}: scored must be true or false, got {scored!r}", line=line)
    return NodeInfo(id=node_id, kind=kind, position=position, scored=scored)


def read_meta(path: Path) -> tuple[str, str, tuple[NodeInfo, ...], dict]:
    """Parses meta.toml -> (name, up_axis, nodes (positions as in the file), extra keys)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(
            path, f"{META_FILE} not found; a recording directory needs it (name, up_axis, [[nodes]])"
        ) from None
    except UnicodeDecodeError as err:
        raise RecordingError(path, f"not a UTF-8 text file ({err}); save it as UTF-8") from err
    except OSError as err:
        raise RecordingError(path, f"cannot read {META_FILE}: {err.strerror or err}; it must be a TOML file") from err
    try:
        data = tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer of more digits than int() converts
        m = re.search(r"line (\d+)", str(err))
        raise RecordingError(path, f"not valid TOML: {err}", line=int(m.group(1)) if m else None) from err
    except RecursionError:  # tomllib recurses per nesting level; its traceback would be 1000 frames
        raise RecordingError(path, "not valid TOML: arrays or tables nested too deeply") from None
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise BadValueError(path, "key 'name' (a non-empty string) is required, e.g. name = \"office-run-1\"",
                            line=_meta_line(text, r"^[ \t]*name[ \t]*="))
    up_axis = data.get("up_axis", "y")
    if up_axis not in ("y", "z"):
        raise BadValueError(path, f"up_axis = {up_axis!r}: must be \"y\" or \"z\"", line=_meta_line(text, r"^[ \t]*up_axis[ \t]*="))
    raw_nodes = data.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise BadValueError(path, "no [[nodes]] tables; declare every node with id and kind")
    nodes: list[NodeInfo] = []
    seen: set[str] = set()
    for k, entry in enumerate(raw_nodes):
        line = _meta_line(text, r"^[ \t]*\[\[[ \t]*nodes[ \t]*\]\]", k)
        if not isinstance(entry, dict):
            raise BadValueError(path, "nodes must be an array of tables ([[nodes]])", line=line)
        unknown = set(entry) - _NODE_KEYS
        if unknown:
            raise BadValueError(
                path, f"[[nodes]] #{k + 1}: unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                f"{', '.join(sorted(_NODE_KEYS))}", line=line)
        nodes.append(check_node(entry, seen, path, line, f"[[nodes]] #{k + 1}"))
    extra = {k: v for k, v in data.items() if k not in _RESERVED_META_KEYS}
    return name, up_axis, tuple(nodes), extra


# ----------------------------------------------------------------------------- public API


def read_recording(path: str | Path) -> Recording:
    """Reads and validates a recording directory; returns it in the y-up convention.

    Raises a RecordingError subclass naming file and line for any defect (see the module docstring).
    """
    root = Path(path)
    if not root.is_dir():
        raise RecordingError(root, "not a directory; a recording is a directory with meta.toml, vio.csv, ranges.csv")
    name, up_axis, nodes, extra = read_meta(root / META_FILE)
    z_up = up_axis == "z"
    if z_up:
        nodes = tuple(
            NodeInfo(n.id, n.kind, None if n.position is None else tuple(z_up_to_y_up_positions(np.array(n.position)).tolist()), n.scored)
            for n in nodes
        )
    known = {n.id for n in nodes}
    vio = _read_poses(root / VIO_FILE, known, z_up=z_up)
    ranges = _read_ranges(root / RANGES_FILE, known)
    gt_path = root / GROUNDTRUTH_FILE
    groundtruth = _read_poses(gt_path, known, z_up=z_up) if gt_path.exists() else PoseTable.empty()
    return Recording(
        name=name, nodes=nodes, vio=vio, ranges=ranges, groundtruth=groundtruth,
        up_axis="y", source_up_axis=up_axis, meta=extra,
    )


def write_recording(rec: Recording, path: str | Path, *, up_axis: str = "y") -> Path:
    """Writes ``rec`` (in memory y-up) as a recording directory, rotated to ``up_axis`` ("y" or "z").

    Creates the directory if needed and overwrites the four files. Returns the directory.
    """
    if up_axis not in ("y", "z"):
        raise RecordingError(path, f"up_axis must be 'y' or 'z', got {up_axis!r}")
    root = Path(path)
    if root.exists() and not root.is_dir():
        raise RecordingError(root, "exists and is not a directory; choose another output path")
    try:
        meta_text = _meta_toml(rec, up_axis, root / META_FILE)
    except RecursionError:  # _toml_value recurses per level of nesting of a meta value
        raise RecordingError(root / META_FILE, "meta values are nested too deeply to write as TOML; flatten them") from None
    root.mkdir(parents=True, exist_ok=True)
    z_up = up_axis == "z"
    (root / META_FILE).write_text(meta_text, encoding="utf-8")
    _write_poses(root / VIO_FILE, rec.vio, z_up)
    _write_ranges(root / RANGES_FILE, rec.ranges)
    _write_poses(root / GROUNDTRUTH_FILE, rec.groundtruth, z_up)
    return root


def _repr_column(values: np.ndarray) -> list[str]:
    return [repr(v) for v in np.asarray(values, dtype=np.float64).tolist()]


_NEEDS_QUOTING = re.compile(r'[",\r\n]')


def _write_csv(path: Path, header: Sequence[str], columns: Sequence[Sequence[str]], text_columns: Sequence[int]) -> None:
    """``columns`` of strings; only ``text_columns`` (node ids) can need quoting, numbers never do."""
    cells = [*header, *(c for k in text_columns for c in set(columns[k]))]
    if not any(_NEEDS_QUOTING.search(cell) for cell in cells):
        # Nothing to quote: plain joins are several times faster than csv.writer for 300k rows.
        text = "\n".join([",".join(header), *map(",".join, zip(*columns))]) + "\n"
    else:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(zip(*columns))
        text = buffer.getvalue()
    path.write_text(text, encoding="utf-8")


def _write_poses(path: Path, table: PoseTable, z_up: bool) -> None:
    position, orientation = table.position, table.orientation
    if z_up and len(table):
        position = y_up_to_z_up_positions(position)
        orientation = y_up_to_z_up_quaternions(orientation)
    columns = [_repr_column(table.t), [str(n) for n in table.node.tolist()]]
    columns += [_repr_column(position[:, k]) for k in range(3)] if len(table) else [[]] * 3
    columns += [_repr_column(orientation[:, k]) for k in range(4)] if len(table) else [[]] * 4
    _write_csv(path, POSE_COLUMNS, columns, (1,))


def _write_ranges(path: Path, table: RangeTable) -> None:
    columns = [
        _repr_column(table.t),
        [str(n) for n in table.initiator.tolist()],
        [str(n) for n in table.responder.tolist()],
        _repr_column(table.range_m),
    ]
    for values in table.extras.values():
        # NaN = "not reported": written as an empty cell.
        columns.append(["" if math.isnan(v) else repr(v) for v in np.asarray(values, dtype=np.float64).tolist()])
    _write_csv(path, [*RANGE_COLUMNS, *table.extras], columns, (1, 2))


# ----------------------------------------------------------------------------- TOML writing

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(text: str) -> str:
    """A TOML basic string. JSON's escapes are TOML's, but JSON leaves DEL (U+007F) raw, which TOML
    forbids in a basic string."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_value(value, where: Path, key: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where, key) for v in value) + "]"
    if isinstance(value, dict):
        inner = ", ".join(f"{_toml_key(k)} = {_toml_value(v, where, key)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    raise RecordingError(where, f"meta key {key!r}: cannot write a {type(value).__name__} to TOML; use numbers, "
                         "strings, booleans, lists or tables")


def _meta_toml(rec: Recording, up_axis: str, where: Path) -> str:
    lines = [f"name = {_toml_value(rec.name, where, 'name')}", f"up_axis = {json.dumps(up_axis)}"]
    tables = []
    for key, value in rec.meta.items():
        if key in _RESERVED_META_KEYS:
            raise RecordingError(where, f"meta key {key!r} is reserved (set by the writer); rename it")
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value, where, key)}")
    for key, table in tables:
        lines.append("")
        lines.append(f"[{_toml_key(key)}]")
        for k, v in table.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v, where, key + '.' + k)}")
    for node in rec.nodes:
        lines += ["", "[[nodes]]", f"id = {_toml_string(node.id)}", f"kind = {json.dumps(node.kind)}"]
        if node.position is not None:
            p = np.array(node.position, dtype=float)
            if up_axis == "z":
                p = y_up_to_z_up_positions(p)
            lines.append(f"position = [{', '.join(repr(v) for v in p.tolist())}]")
        if not node.scored:
            lines.append("scored = false")
    return "\n".join(lines) + "\n"


def recording_differences(a: Recording, b: Recording) -> list[str]:
    """What differs between two recordings (exact float comparison, NaN equal to NaN); empty if identical."""
    out = []
    for attr in ("name", "nodes", "up_axis", "source_up_axis", "meta"):
        if getattr(a, attr) != getattr(b, attr):
            out.append(f"{attr}: {getattr(a, attr)!r} != {getattr(b, attr)!r}")
    for label in ("vio", "groundtruth"):
        ta, tb = getattr(a, label), getattr(b, label)
        for col in ("t", "node", "position", "orientation"):
            if not _same(getattr(ta, col), getattr(tb, col)):
                out.append(f"{label}.{col} differs")
    for col in ("t", "initiator", "responder", "range_m"):
        if not _same(getattr(a.ranges, col), getattr(b.ranges, col)):
            out.append(f"ranges.{col} differs")
    if list(a.ranges.extras) != list(b.ranges.extras):
        out.append(f"ranges.extras columns {list(a.ranges.extras)} != {list(b.ranges.extras)}")
    else:
        for name in a.ranges.extras:
            if not _same(a.ranges.extras[name], b.ranges.extras[name]):
                out.append(f"ranges.extras[{name!r}] differs")
    return out


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape:
        return False
    if x.dtype.kind == "f" or y.dtype.kind == "f":
        # Bitwise equality up to NaN: also tells -0.0 from 0.0.
        xf, yf = x.astype(np.float64), y.astype(np.float64)
        both_nan = np.isnan(xf) & np.isnan(yf)
        return bool(np.all(both_nan | (xf.view(np.int64) == yf.view(np.int64))))
    return x.tolist() == y.tolist()
