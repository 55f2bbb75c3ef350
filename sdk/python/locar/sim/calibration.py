"""Calibration checks of the simulator against the paper and the published UWB figures.

Run ``python -m locar.sim.calibration scenarios/paper-3floor-5users.toml`` to print both:

- :func:`vio_only_errors`: the ``vio-only`` idea (dead reckoning from the true start pose, no UWB) scored
  the way design.md 4 scores every method: for every ordered (mobile display, mobile-or-static target)
  pair every 5 s, the error of the target's position in the display's *camera* frame. The paper reports
  a 2.5 m median for it. (The evaluation's official baseline lives in ``locar.eval``; this is the
  simulator's own check, computed from a recording only.)
- :func:`uwb_error_statistics`: range error (reported - true) by path class, from a recording whose
  range rows carry the simulator's ``walls``/``concrete_walls``/``slabs`` diagnostics.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass

import numpy as np

from locar.io.model import PoseTable, Recording
from locar.sim.rotation import quat_conjugate, quat_multiply, quat_rotate


def _pose_at(table: PoseTable, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Last pose at or before each time (nearest earlier sample): (position (M,3), quat (M,4), valid (M,))."""
    i = np.searchsorted(table.t, t, side="right") - 1
    valid = i >= 0
    i = np.clip(i, 0, max(len(table) - 1, 0))
    return table.position[i], table.orientation[i], valid


def vio_only_errors(rec: Recording, interval_s: float = 5.0) -> np.ndarray:
    """3D relative errors (m) of dead reckoning from the true start pose, all pairs and instants.

    Each mobile node's VIO trajectory is mapped to the world by the rigid transform that makes its first
    VIO pose equal its ground-truth pose at that time; static tags stay at their true start position.
    At every ``interval_s`` instant, for every ordered (mobile display D, target T != D, T mobile or
    static), the error is ``|| R_D_est^T (p_T_est - p_D_est) - R_D^T (p_T - p_D) ||``.
    """
    mobile = rec.ids_of_kind("mobile")
    static = rec.ids_of_kind("static")
    t0 = rec.start_time
    instants = np.arange(t0 + interval_s, t0 + rec.duration_s + 1e-9, interval_s)
    est_p, est_q, true_p, true_q, valid = {}, {}, {}, {}, {}
    for node in mobile + static:
        gt = rec.groundtruth.for_node(node)
        tp, tq, tv = _pose_at(gt, instants)
        true_p[node], true_q[node] = tp, tq
        if node in static:
            est_p[node], est_q[node], valid[node] = np.broadcast_to(gt.position[0], tp.shape), tq, tv
            continue
        vio = rec.vio.for_node(node)
        first_t = vio.t[0]
        g0p, g0q, _ = _pose_at(gt, np.array([first_t]))
        # world = R_align (vio - vio0) + gt0, with R_align = q_gt0 * q_vio0^-1 (a yaw, both gravity aligned)
        align = quat_multiply(g0q[0], quat_conjugate(vio.orientation[0]))
        vp, vq, vv = _pose_at(vio, instants)
        est_p[node] = g0p[0] + quat_rotate(np.broadcast_to(align, vq.shape), vp - vio.position[0])
        est_q[node] = quat_multiply(np.broadcast_to(align, vq.shape), vq)
        valid[node] = vv & tv
    errors = []
    for d in mobile:
        inv_est = quat_conjugate(est_q[d])
        inv_true = quat_conjugate(true_q[d])
        for target in mobile + static:
            if target == d:
                continue
            ok = valid[d] & valid[target]
            rel_est = quat_rotate(inv_est, est_p[target] - est_p[d])
            rel_true = quat_rotate(inv_true, true_p[target] - true_p[d])
            errors.append(np.linalg.norm(rel_est - rel_true, axis=1)[ok])
    return np.concatenate(errors) if errors else np.zeros(0)


@dataclass(frozen=True)
class ErrorStats:
    """Range error summary (reported minus true, metres) of one path class."""

    count: int
    mean: float
    std: float
    median: float
    median_abs: float
    p90_abs: float


def _stats(err: np.ndarray) -> ErrorStats:
    if err.size == 0:
        return ErrorStats(0, float("nan"), float("nan"), float("nan"), float("nan"), float("nan"))
    a = np.abs(err)
    return ErrorStats(int(err.size), float(err.mean()), float(err.std()), float(np.median(err)), float(np.median(a)),
                      float(np.quantile(a, 0.9)))


def range_truth(rec: Recording) -> np.ndarray:
    """True distance (m) of every range row, from ground truth interpolated linearly at the row's time."""
    ids = rec.node_ids
    out = np.empty(len(rec.ranges))
    pos = {}
    for node in ids:
        gt = rec.groundtruth.for_node(node)
        pos[node] = gt
    def at(node_col: np.ndarray) -> np.ndarray:
        p = np.empty((node_col.size, 3))
        for node in ids:
            sel = node_col == node
            if not sel.any():
                continue
            gt = pos[node]
            p[sel] = np.stack([np.interp(rec.ranges.t[sel], gt.t, gt.position[:, k]) for k in range(3)], axis=1)
        return p
    out[:] = np.linalg.norm(at(rec.ranges.initiator) - at(rec.ranges.responder), axis=1)
    return out


def uwb_error_statistics(rec: Recording, *, drop_outliers_above_m: float = 9.0) -> dict[str, ErrorStats]:
    """Range error by class: ``los`` (nothing crossed), ``nlos_drywall`` (drywall only, same floor),
    ``nlos_walls`` (any wall, same floor: the IDLab "through walls" case), ``no_direct_path``
    (a concrete wall or a slab), ``nlos`` (anything crossed), ``all``. Gross outliers (error > ``drop_outliers_above_m``) are left out
    of the classes (they are counted under ``outliers``), as the published figures are of valid ranges."""
    x = rec.ranges.extras
    walls, concrete, slabs = x["walls"], x["concrete_walls"], x["slabs"]
    err = rec.ranges.range_m - range_truth(rec)
    gross = err > drop_outliers_above_m
    e = err[~gross]
    walls, concrete, slabs = walls[~gross], concrete[~gross], slabs[~gross]
    classes = {
        "los": (walls == 0) & (slabs == 0),
        "nlos_drywall": (walls > 0) & (concrete == 0) & (slabs == 0),
        "nlos_walls": (walls > 0) & (slabs == 0),
        "no_direct_path": (concrete > 0) | (slabs > 0),
        "nlos": (walls > 0) | (slabs > 0),
        "all": np.ones(e.size, dtype=bool),
    }
    out = {name: _stats(e[mask]) for name, mask in classes.items()}
    out["outliers"] = ErrorStats(int(gross.sum()), float("nan"), float("nan"), float("nan"), float("nan"), float("nan"))
    return out


def main(argv: list[str] | None = None) -> int:
    from locar.sim import load_scenario, simulate

    parser = argparse.ArgumentParser(prog="python -m locar.sim.calibration", description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--seeds", type=int, default=1, help="repeat with seeds seed..seed+N-1 and report each")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    base = scenario.seed if args.seed is None else args.seed
    result = {}
    for seed in range(base, base + args.seeds):
        rec = simulate(scenario, seed=seed, duration_s=args.duration)
        vio = vio_only_errors(rec)
        row = {
            "vio_only_error_3d_m": {"median": float(np.median(vio)), "mean": float(vio.mean()), "p90": float(np.quantile(vio, 0.9)),
                                    "samples": int(vio.size)} if vio.size else None,
            "uwb": {k: asdict(v) for k, v in uwb_error_statistics(rec).items()},
            "ranges": len(rec.ranges),
        }
        result[str(seed)] = row
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
