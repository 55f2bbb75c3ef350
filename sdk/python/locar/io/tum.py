"""TUM trajectories (``t tx ty tz qx qy qz qw``, space-separated) and per-pair relative trajectories.

The evaluation exports, per (display, target) pair, the *estimated* and the *true* pose of the target
in the display's camera frame, so results can be checked with evo without alignment (alignment
would hide exactly the relative error LocAR is about)::

    evo_ape tum true_alice_bob.tum est_alice_bob.tum        # no -a / --align

The display's camera frame is its device frame as VIO reports it (ARKit: x right, y up, the camera
looks along -z). Poses are y-up metres; quaternions (qx, qy, qz, qw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locar.core.quaternions import quat_about_axis, quat_conjugate, quat_multiply, quat_rotate, quat_slerp
from locar.errors import BadValueError, LocarInputError, NonUnitQuaternionError, RecordingError, TimeOrderError
from locar.io.model import PoseTable

QUATERNION_NORM_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """``t`` (N,) s strictly increasing, ``position`` (N,3) m, ``orientation`` (N,4) (qx,qy,qz,qw)."""

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


# ----------------------------------------------------------------------------- TUM files


def write_tum(path: str | Path, trajectory: Trajectory) -> Path:
    """Writes ``t tx ty tz qx qy qz qw`` rows (floats as repr: exact round trip) with a comment header."""
    path = Path(path)
    lines = ["# t tx ty tz qx qy qz qw"]
    rows = np.column_stack([trajectory.t, trajectory.position, trajectory.orientation]).tolist()
    lines += [" ".join(repr(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_tum(path: str | Path) -> Trajectory:
    """Reads a TUM trajectory; ``#`` lines and blank lines are skipped.

    Raises BadValueError (not 8 numbers per row, NaN/inf), NonUnitQuaternionError, TimeOrderError
    (time not strictly increasing) with the 1-based line number.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(path, "file not found") from None
    rows, lines = [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise BadValueError(path, f"TUM rows have 8 entries (t tx ty tz qx qy qz qw), this one has {len(fields)}",
                                line=number)
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise BadValueError(path, f"non-numeric entry in {line!r}; TUM rows are 8 numbers", line=number) from None
        if not all(math.isfinite(v) for v in values):
            raise BadValueError(path, "NaN or inf in a TUM row; remove the row", line=number)
        norm = math.sqrt(sum(v * v for v in values[4:]))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise NonUnitQuaternionError(path, f"quaternion norm {norm:.6f}, not 1 (order qx qy qz qw)", line=number)
        if rows and values[0] <= rows[-1][0]:
            raise TimeOrderError(path, f"time {values[0]!r} does not increase (previous {rows[-1][0]!r}); sort by t "
                                 "and drop duplicates", line=number)
        rows.append(values)
        lines.append(number)
    data = np.array(rows, dtype=float).reshape(-1, 8)
    return Trajectory(data[:, 0].copy(), data[:, 1:4].copy(), data[:, 4:8].copy())


# ----------------------------------------------------------------------------- relative trajectories


def _single_node(table: PoseTable, what: str) -> None:
    nodes = set(table.node.tolist())
    if len(nodes) > 1:
        raise LocarInputError(what, f"expected the poses of one node, got {sorted(nodes)}; use PoseTable.for_node")
    if len(table.t) > 1 and np.any(np.diff(table.t) <= 0):
        raise LocarInputError(what, "times must strictly increase")


def interpolate_poses(table: PoseTable, times: np.ndarray, *, max_gap_s: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses of a one-node table at ``times`` (M,): linear in position, slerp in orientation.

    Returns ``(valid (M,) bool, position (M,3), orientation (M,4))``; a time is valid when it lies
    within the table's span and its bracketing samples are at most ``max_gap_s`` apart (an exact
    sample time is always valid). Invalid rows hold NaN.
    """
    times = np.asarray(times, float)
    m = times.shape[0]
    position = np.full((m, 3), np.nan)
    orientation = np.full((m, 4), np.nan)
    t = table.t
    if len(t) == 0 or m == 0:
        return np.zeros(m, bool), position, orientation
    hi = np.searchsorted(t, times, side="left")
    exact = (hi < len(t)) & (t[np.minimum(hi, len(t) - 1)] == times)
    inside = (hi > 0) & (hi < len(t))
    lo = np.clip(hi - 1, 0, len(t) - 1)
    hi_c = np.clip(hi, 0, len(t) - 1)
    gap = t[hi_c] - t[lo]
    bracketed = inside & (gap <= max_gap_s)
    valid = exact | bracketed
    idx = np.flatnonzero(bracketed & ~exact)
    if idx.size:
        a, b = lo[idx], hi_c[idx]
        u = (times[idx] - t[a]) / (t[b] - t[a])
        position[idx] = table.position[a] + u[:, None] * (table.position[b] - table.position[a])
        orientation[idx] = quat_slerp(table.orientation[a], table.orientation[b], u)
    ex = np.flatnonzero(exact)
    if ex.size:
        position[ex] = table.position[hi[ex]]
        orientation[ex] = table.orientation[hi[ex]]
    return valid, position, orientation


def relative_trajectory(
    display: PoseTable,
    target: PoseTable,
    *,
    times: np.ndarray | None = None,
    max_gap_s: float = 0.5,
) -> Trajectory:
    """Pose of ``target`` in ``display``'s camera frame over time.

    ``display`` and ``target`` are the poses of one node each, expressed in one common frame (both
    world-frame ground truth, or both in the display's VIO frame for estimates). At each time the
    result is ``T_display^-1 T_target``: position ``R_d^T (p_t - p_d)``, orientation ``q_d^-1 ⊗ q_t``.
    ``times`` defaults to the display's sample times; times where either pose is not available
    (outside the span or across a gap longer than ``max_gap_s``) are dropped.
    """
    _single_node(display, "display")
    _single_node(target, "target")
    times = display.t if times is None else np.asarray(times, float)
    ok_d, p_d, q_d = interpolate_poses(display, times, max_gap_s=max_gap_s)
    ok_t, p_t, q_t = interpolate_poses(target, times, max_gap_s=max_gap_s)
    ok = ok_d & ok_t
    q_d_inv = quat_conjugate(q_d[ok])
    position = quat_rotate(q_d_inv, p_t[ok] - p_d[ok])
    orientation = quat_multiply(q_d_inv, q_t[ok])
    orientation /= np.linalg.norm(orientation, axis=1, keepdims=True)
    return Trajectory(np.asarray(times[ok], float).copy(), position, orientation)


def target_poses_from_estimates(
    t: np.ndarray,
    position_display_vio: np.ndarray,
    yaw_offset_rad: np.ndarray,
    target_vio: PoseTable,
    *,
    target: str = "",
    max_gap_s: float = 0.5,
) -> PoseTable:
    """Estimated target poses in the display's VIO frame, ready for :func:`relative_trajectory`.

    ``t`` (N,) s, ``position_display_vio`` (N,3) m and ``yaw_offset_rad`` (N,) come from the
    display's PeerEstimates; the orientation is the target's own VIO orientation (interpolated at
    ``t``) turned by the estimated yaw offset: ``q = q_y(yaw) ⊗ q_target_vio``. Rows where the
    target's VIO is not available are dropped.
    """
    t = np.asarray(t, float)
    ok, _, q_vio = interpolate_poses(target_vio, t, max_gap_s=max_gap_s)
    q = quat_multiply(quat_about_axis(np.asarray(yaw_offset_rad, float)[ok], 1), q_vio[ok])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return PoseTable(t[ok], np.full(int(ok.sum()), target, dtype=object), np.asarray(position_display_vio, float)[ok], q)
