"""Ranges paired with true distances: from CSV tables or from a recording with ground truth.

Accepted CSV forms (recognised by their header):

- generic: ``t,initiator,responder,range_m,true_range_m`` (comma; what :func:`write_range_pairs` writes;
  ``t`` may be empty);
- TIERS cooperative ``processed/*.csv``: ``timestamp,node1,node2,uwb_range,mocap_range,...`` (node numbers are
  the TurtleBots', named ``turtlebotK``);
- TIERS relative-localization ``case_1/final_data.csv``: ``real;plane;angle;serial;error;opti`` (one static
  tag-anchor pair; true distance = the OptiTrack distance ``opti`` where given, else the tape distance
  ``real``; ``plane``/``angle`` = antenna rotation, kept as extras ``plane`` and ``angle_deg``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from locar.errors import DatasetError
from locar.io.model import Recording

GENERIC_HEADER = ["t", "initiator", "responder", "range_m", "true_range_m"]
PLANE_CODES = {"yaw": 0.0, "pitch": 1.0, "roll": 2.0}


@dataclass(frozen=True)
class RangePairs:
    """Measured ranges with their true distances.

    ``t`` (N,) s (NaN when the table has no time), ``initiator``/``responder`` (N,) str,
    ``range_m`` (N,) measured, ``true_m`` (N,) true distance, ``extras`` optional (N,) float columns.
    """

    t: np.ndarray
    initiator: np.ndarray
    responder: np.ndarray
    range_m: np.ndarray
    true_m: np.ndarray
    source: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.range_m.shape[0])

    @property
    def error_m(self) -> np.ndarray:
        """Range error (N,) m: measured - true."""
        return self.range_m - self.true_m

    def pair_keys(self) -> np.ndarray:
        """Unordered pair label ``"a|b"`` (a <= b) per row, (N,) str."""
        a = np.where(self.initiator <= self.responder, self.initiator, self.responder)
        b = np.where(self.initiator <= self.responder, self.responder, self.initiator)
        return np.array([f"{x}|{y}" for x, y in zip(a, b)], dtype=object)

    def subset(self, mask: np.ndarray) -> "RangePairs":
        return RangePairs(
            self.t[mask], self.initiator[mask], self.responder[mask], self.range_m[mask], self.true_m[mask],
            self.source, {k: v[mask] for k, v in self.extras.items()},
        )

    @staticmethod
    def concat(parts: list["RangePairs"]) -> "RangePairs":
        keys = set.intersection(*(set(p.extras) for p in parts)) if parts else set()
        return RangePairs(
            np.concatenate([p.t for p in parts]),
            np.concatenate([p.initiator for p in parts]).astype(object),
            np.concatenate([p.responder for p in parts]).astype(object),
            np.concatenate([p.range_m for p in parts]),
            np.concatenate([p.true_m for p in parts]),
            "+".join(p.source for p in parts),
            {k: np.concatenate([p.extras[k] for p in parts]) for k in sorted(keys)},
        )


def _float(cell: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise DatasetError(f"{path}:{line}: column {column!r}: {cell!r} is not a number") from None
    if not np.isfinite(value):
        raise DatasetError(f"{path}:{line}: column {column!r}: {cell!r} is not finite")
    return value


def read_range_table(path: str | Path) -> RangePairs:
    """Read any of the accepted CSV forms (module docstring). Raises DatasetError on unknown headers,
    short rows or bad numbers, naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such range table")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            first = fh.readline()
            delimiter = ";" if first.count(";") > first.count(",") else ","
            header = [h.strip() for h in first.strip().split(delimiter)]
            rows = list(csv.reader(fh, delimiter=delimiter))
    except UnicodeDecodeError as err:
        raise DatasetError(
            f"{path}: not a UTF-8 text file ({err}); a range table must be a CSV file saved as UTF-8 "
            "(re-save it as UTF-8, e.g. `iconv -f latin1 -t utf-8`)"
        ) from err
    except OSError as err:
        raise DatasetError(f"{path}: cannot read the range table: {err.strerror or err}") from err
    if header[:6] == ["real", "plane", "angle", "serial", "error", "opti"]:
        return _read_case1(path, rows)
    if header[:5] == ["timestamp", "node1", "node2", "uwb_range", "mocap_range"]:
        return _read_processed(path, header, rows)
    if header[:5] == GENERIC_HEADER:
        return _read_generic(path, rows)
    raise DatasetError(
        f"{path}: unknown range table header {header!r}; expected {','.join(GENERIC_HEADER)} "
        "(or a TIERS processed/*.csv or case_1/final_data.csv table)"
    )


def _read_case1(path: Path, rows: list[list[str]]) -> RangePairs:
    true, meas, angle, plane = [], [], [], []
    for k, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(row) < 5:
            raise DatasetError(f"{path}:{k}: expected at least 5 ';'-separated cells, got {len(row)}")
        real = _float(row[0], path, k, "real")
        opti = row[5].strip() if len(row) > 5 else ""
        # The published table gives the OptiTrack distance for its first 19,200 rows only.
        true.append(_float(opti, path, k, "opti") if opti else real)
        meas.append(_float(row[3], path, k, "serial"))
        angle.append(_float(row[2], path, k, "angle"))
        if row[1] not in PLANE_CODES:
            raise DatasetError(f"{path}:{k}: plane {row[1]!r} is not one of {', '.join(PLANE_CODES)}")
        plane.append(PLANE_CODES[row[1]])
    n = len(true)
    return RangePairs(
        np.full(n, np.nan), np.full(n, "tag", dtype=object), np.full(n, "anchor", dtype=object),
        np.array(meas), np.array(true), str(path),
        {"angle_deg": np.array(angle), "plane": np.array(plane)},
    )


def _read_processed(path: Path, header: list[str], rows: list[list[str]]) -> RangePairs:
    t, a, b, z, d = [], [], [], [], []
    for k, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(row) < 5:
            raise DatasetError(f"{path}:{k}: expected at least 5 cells, got {len(row)}")
        t.append(_float(row[0], path, k, "timestamp"))
        a.append(f"turtlebot{int(_float(row[1], path, k, 'node1'))}")
        b.append(f"turtlebot{int(_float(row[2], path, k, 'node2'))}")
        z.append(_float(row[3], path, k, "uwb_range"))
        d.append(_float(row[4], path, k, "mocap_range"))
    tt = np.array(t)
    return RangePairs(
        tt - tt.min() if len(tt) else tt, np.array(a, dtype=object), np.array(b, dtype=object),
        np.array(z), np.array(d), str(path),
    )


def _read_generic(path: Path, rows: list[list[str]]) -> RangePairs:
    t, a, b, z, d = [], [], [], [], []
    for k, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(row) < 5:
            raise DatasetError(f"{path}:{k}: expected 5 cells ({','.join(GENERIC_HEADER)}), got {len(row)}")
        t.append(_float(row[0], path, k, "t") if row[0].strip() else np.nan)
        if not row[1].strip() or not row[2].strip():
            raise DatasetError(f"{path}:{k}: empty node id")
        a.append(row[1].strip())
        b.append(row[2].strip())
        z.append(_float(row[3], path, k, "range_m"))
        d.append(_float(row[4], path, k, "true_range_m"))
    return RangePairs(
        np.array(t, dtype=float), np.array(a, dtype=object), np.array(b, dtype=object),
        np.array(z, dtype=float), np.array(d, dtype=float), str(path),
    )


def write_range_pairs(pairs: RangePairs, path: str | Path) -> None:
    """Write the generic CSV form (extras as further columns)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra_names = sorted(pairs.extras)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(GENERIC_HEADER + extra_names)
        for k in range(len(pairs)):
            t = "" if np.isnan(pairs.t[k]) else f"{pairs.t[k]:.6f}"
            w.writerow(
                [t, pairs.initiator[k], pairs.responder[k], f"{pairs.range_m[k]:.6f}", f"{pairs.true_m[k]:.6f}"]
                + [f"{pairs.extras[e][k]:.6g}" for e in extra_names]
            )


def pairs_from_recording(rec: Recording) -> RangePairs:
    """Pair every range of ``rec`` whose two nodes have ground truth with the true distance at its time.

    Ground truth is interpolated linearly; ranges outside a node's ground-truth time span are left out
    (no extrapolation). Raises DatasetError when the recording has no usable pair.
    """
    gt = rec.groundtruth
    tracks = {}
    for node in gt.nodes():
        g = gt.for_node(node)
        order = np.argsort(g.t, kind="stable")
        tracks[node] = (g.t[order], g.position[order])
    r = rec.ranges
    keep = np.array([a in tracks and b in tracks for a, b in zip(r.initiator, r.responder)], dtype=bool)
    true = np.full(len(r), np.nan)
    for a, b in set(zip(r.initiator[keep].tolist(), r.responder[keep].tolist())):
        m = keep & (r.initiator == a) & (r.responder == b)
        ta, pa = tracks[a]
        tb, pb = tracks[b]
        t = r.t[m]
        inside = (t >= max(ta[0], tb[0])) & (t <= min(ta[-1], tb[-1]))
        pa_t = np.stack([np.interp(t, ta, pa[:, k]) for k in range(3)], axis=1)
        pb_t = np.stack([np.interp(t, tb, pb[:, k]) for k in range(3)], axis=1)
        d = np.linalg.norm(pa_t - pb_t, axis=1)
        idx = np.nonzero(m)[0]
        true[idx[inside]] = d[inside]
    ok = np.isfinite(true)
    if not ok.any():
        raise DatasetError(
            f"recording {rec.name!r}: no range has ground truth at both ends; fit-range-model and "
            "calibrate --with-groundtruth need ranges between nodes with ground truth"
        )
    return RangePairs(
        r.t[ok], r.initiator[ok].astype(object), r.responder[ok].astype(object), r.range_m[ok], true[ok],
        rec.name,
    )
