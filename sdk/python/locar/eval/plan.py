"""Which (time, display, target) samples are scored, and their ground truth (design.md 4).

Samples are taken at ground-truth instants: for a node with *dense* ground truth (motion capture, the
simulator) every ``interval_s`` (5 s by default, the paper's check-in cadence) on a grid anchored at the
session start, interpolated; for *sparse* ground truth (check-ins) at its own rows, used as is. Pairs are
every ordered (display, target) where the display is a scored mobile node with ground truth and the target
any other scored mobile or static node with ground truth at that instant. Beacons and ``scored = False``
nodes are never scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.eval.geometry import Trajectory, to_camera_frame, trajectories
from locar.io.model import Recording

DEFAULT_INTERVAL_S = 5.0
# Bounds of the interval: 10 ms is denser than any ground truth here (the simulator's is 10 Hz, motion
# capture 100-360 Hz is subsampled anyway) and already a million rows for 20 pairs over 15 min; 1e-6 s
# asked for gigabytes. A day is the longest session.
MIN_INTERVAL_S = 0.01
MAX_INTERVAL_S = 86_400.0
# A node whose ground truth has a median spacing at most this is "dense" and gets interpolated.
DENSE_SPACING_S = 1.0
# Sparse ground truth of a target counts at a display's check-in instant when this close in time.
SPARSE_MATCH_S = 1.0


@dataclass(frozen=True)
class EvalPlan:
    """The scored samples, one row each (N,): ``t`` absolute s, ``display``/``target`` ids,
    ``true_cam`` (N, 3) true target position in the display's camera frame (m), ``display_position`` (N, 3)
    and ``display_orientation`` (N, 4) (true world pose of the display), ``target_position`` (N, 3) (true
    world). ``start_time`` is the session start (s); rows are sorted by (display, t, target)."""

    start_time: float
    t: np.ndarray
    display: np.ndarray
    target: np.ndarray
    true_cam: np.ndarray
    display_position: np.ndarray
    display_orientation: np.ndarray
    target_position: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def t_rel(self) -> np.ndarray:
        return self.t - self.start_time

    def select(self, mask: np.ndarray) -> "EvalPlan":
        """The rows where ``mask`` (N,) bool is true, in the same order."""
        mask = np.asarray(mask, dtype=bool)
        return EvalPlan(self.start_time, self.t[mask], self.display[mask], self.target[mask], self.true_cam[mask],
                        self.display_position[mask], self.display_orientation[mask], self.target_position[mask])

    @property
    def distance(self) -> np.ndarray:
        return np.linalg.norm(self.true_cam, axis=1)

    @property
    def displays(self) -> list[str]:
        return sorted(set(self.display.tolist()))

    @property
    def targets(self) -> list[str]:
        return sorted(set(self.target.tolist()))

    def rows_of(self, display: str) -> np.ndarray:
        """Row indices (M,) of one display, in time order."""
        return np.flatnonzero(self.display == display)


def is_dense(traj: Trajectory, spacing_s: float = DENSE_SPACING_S) -> bool:
    return len(traj) >= 2 and float(np.median(np.diff(traj.t))) <= spacing_s


def _instants(traj: Trajectory, start: float, interval_s: float, end: float) -> np.ndarray:
    if is_dense(traj):
        k0 = max(1, int(np.ceil((traj.start - start) / interval_s - 1e-9)))
        k1 = int(np.floor((min(traj.end, end) - start) / interval_s + 1e-9))
        return start + interval_s * np.arange(k0, k1 + 1, dtype=float)
    return traj.t[(traj.t > start) & (traj.t <= end)]


def _target_positions(traj: Trajectory, kind: str, times: np.ndarray) -> np.ndarray:
    if kind == "static":
        # A static tag does not move: every ground-truth row of it is valid at every instant.
        return np.broadcast_to(traj.position.mean(axis=0), (times.size, 3)).copy()
    if is_dense(traj):
        return traj.at(times)[0]
    out = np.full((times.size, 3), np.nan)
    if len(traj) == 0:
        return out
    idx = np.clip(np.searchsorted(traj.t, times), 0, len(traj) - 1)
    for shift in (0, -1):
        j = np.clip(idx + shift, 0, len(traj) - 1)
        close = np.abs(traj.t[j] - times) <= SPARSE_MATCH_S
        take = close & np.isnan(out[:, 0])
        out[take] = traj.position[j[take]]
    return out


def build_plan(recording: Recording, interval_s: float = DEFAULT_INTERVAL_S) -> EvalPlan:
    """The scored samples of ``recording`` (see the module docstring)."""
    if not MIN_INTERVAL_S <= interval_s <= MAX_INTERVAL_S:  # NaN fails it too
        from locar.errors import ConfigError

        raise ConfigError("interval_s", f"ground-truth interval must be within {MIN_INTERVAL_S:g}-{MAX_INTERVAL_S:g} s "
                          f"(a scored instant per pair every interval), got {interval_s}")
    gt = trajectories(recording.groundtruth)
    start = recording.start_time
    end = start + recording.duration_s
    kinds = {n.id: n.kind for n in recording.nodes}
    scored = {n.id for n in recording.nodes if n.scored and n.kind != "beacon" and n.id in gt}
    displays = sorted(n for n in scored if kinds[n] == "mobile")
    cols: dict[str, list] = {k: [] for k in ("t", "d", "g", "dp", "dq", "gp")}
    for d in displays:
        times = _instants(gt[d], start, interval_s, end)
        if times.size == 0:
            continue
        dpos, dquat = gt[d].at(times)
        for g in sorted(scored - {d}):
            gpos = _target_positions(gt[g], kinds[g], times)
            ok = np.all(np.isfinite(gpos), axis=1) & np.all(np.isfinite(dpos), axis=1)
            n = int(ok.sum())
            if n == 0:
                continue
            cols["t"].append(times[ok])
            cols["d"].append(np.full(n, d, dtype=object))
            cols["g"].append(np.full(n, g, dtype=object))
            cols["dp"].append(dpos[ok])
            cols["dq"].append(dquat[ok])
            cols["gp"].append(gpos[ok])
    if not cols["t"]:
        empty3 = np.zeros((0, 3))
        return EvalPlan(start, np.zeros(0), np.zeros(0, dtype=object), np.zeros(0, dtype=object),
                        empty3, empty3, np.zeros((0, 4)), empty3)
    t = np.concatenate(cols["t"])
    display = np.concatenate(cols["d"])
    target = np.concatenate(cols["g"])
    dp, dq, gp = (np.concatenate(cols[k]) for k in ("dp", "dq", "gp"))
    order = np.lexsort((target.astype(str), t, display.astype(str)))
    t, display, target, dp, dq, gp = t[order], display[order], target[order], dp[order], dq[order], gp[order]
    return EvalPlan(start, t, display, target, to_camera_frame(dp, dq, gp), dp, dq, gp)
