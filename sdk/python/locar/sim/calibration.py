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


def mac_pair_rate(nodes: int, *, duration_s: float = 120.0, seed: int = 0, spec=None) -> tuple[float, float]:
    """Mean successful exchanges per second per pair, and the share of exchanges lost to collisions,
    for ``nodes`` boards all in range of each other on a clean channel (the MAC alone)."""
    from locar.sim.mac import COLLISION, simulate_mac
    from locar.sim.scenario import MacSpec

    spec = MacSpec() if spec is None else spec
    k = int(duration_s / spec.ble_check_s) + 1
    neighbours = np.ones((k, nodes, nodes), dtype=bool)
    neighbours[:, np.arange(nodes), np.arange(nodes)] = False
    p_fail = np.zeros((int(duration_s / 0.5) + 1, nodes, nodes))
    ex = simulate_mac(duration_s, neighbours, p_fail, 0.5, spec, np.random.default_rng(seed))
    pairs = nodes * (nodes - 1) / 2
    return float(ex.ok.sum() / duration_s / pairs), float(np.mean(ex.status == COLLISION)) if ex.t.size else 0.0


def calibration_row(rec: Recording) -> dict:
    """The calibration figures of one recording (see :func:`main`)."""
    vio = vio_only_errors(rec)
    uwb = uwb_error_statistics(rec)
    r = rec.ranges
    mobile = rec.ids_of_kind("mobile")
    mm = np.isin(r.initiator, mobile) & np.isin(r.responder, mobile)
    n_mobile_pairs = len(mobile) * (len(mobile) - 1) / 2
    duration = max(rec.duration_s, 1e-9)
    return {
        "vio_only_error_3d_m": {"median": float(np.median(vio)), "mean": float(vio.mean()), "p90": float(np.quantile(vio, 0.9)),
                                "samples": int(vio.size)} if vio.size else None,
        "uwb": {k: asdict(v) for k, v in uwb.items()},
        "ranges": len(r),
        "los_share": uwb["los"].count / max(uwb["all"].count, 1),
        "mobile_pair_rate_hz": float(mm.sum() / duration / n_mobile_pairs) if n_mobile_pairs else None,
    }


def error_autocorrelation(t: np.ndarray, group: np.ndarray, err: np.ndarray, lags_s: tuple[float, ...],
                          tol_s: float = 0.05) -> list[float]:
    """Correlation of a range error with the same pair's error ``lag`` seconds later, per lag.

    ``t`` (M,) s, ``group`` (M,) pair key, ``err`` (M,) m. Each pair's own mean is removed first (a
    constant per-pair bias is not correlation over time); sample pairs are matched within ``tol_s``.
    """
    out = []
    t = np.asarray(t, dtype=float)
    err = np.asarray(err, dtype=float)
    centred = np.empty_like(err)
    groups = np.unique(group)
    for g in groups:
        m = group == g
        centred[m] = err[m] - err[m].mean()
    for lag in lags_s:
        xs, ys = [], []
        for g in groups:
            idx = np.flatnonzero(group == g)
            idx = idx[np.argsort(t[idx], kind="stable")]
            tg = t[idx]
            k = np.searchsorted(tg, tg + lag)
            k = np.clip(k, 0, tg.size - 1)
            ok = np.abs(tg[k] - tg - lag) <= tol_s
            ok &= k != np.arange(tg.size)
            xs.append(centred[idx][ok])
            ys.append(centred[idx][k[ok]])
        x, y = np.concatenate(xs), np.concatenate(ys)
        out.append(float(np.corrcoef(x, y)[0, 1]) if x.size > 10 else float("nan"))
    return out


def tiers_processed_errors(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, pair key, error) of the TIERS cooperative-MRS processed CSV (real UWB vs mocap ranges)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    key = data["node1"].astype(np.int64) * 1000 + data["node2"].astype(np.int64)
    return data["timestamp"] - data["timestamp"].min(), key, data["uwb_range"] - data["mocap_range"]


PUBLISHED = {
    "los": "-0.01 +- 0.15 (IDLab); median abs 0.22 (Kolakowski)",
    "nlos_drywall": "median abs 0.35 (Kolakowski NLOS)",
    "no_direct_path": "median abs 0.90 (Kolakowski no direct path)",
    "nlos": "+0.94 +- 0.94, heavy-tailed (IDLab through walls)",
}

VIO_ABLATIONS: dict[str, dict] = {
    "all terms (as configured)": {},
    "no heading drift / heading random walk": {"yaw_drift_deg_per_min": 0.0, "yaw_random_walk_deg_per_sqrt_min": 0.0},
    "no position noise (white, per metre, velocity bias)": {"position_random_walk_m_per_sqrt_s": 0.0, "distance_noise_fraction": 0.0,
                                                             "velocity_bias_walk_m_per_s_per_sqrt_s": 0.0},
    "no relocalization jumps or tracking losses": {"jump_interval_s": 0.0, "tracking_loss_interval_s": 0.0},
    "no scale error": {"scale_error_std": 0.0},
}


def _print_vio_ablation(scenario, first_seed, seeds: int, duration) -> None:
    import dataclasses

    from locar.sim import simulate

    base = scenario.seed if first_seed is None else first_seed
    print(f"| {scenario.name}: VIO terms | " + " | ".join(f"seed {s}" for s in range(base, base + seeds)) + " | mean |")
    print("|---|" + "---|" * (seeds + 1))
    for label, changes in VIO_ABLATIONS.items():
        variant = dataclasses.replace(scenario, vio=dataclasses.replace(scenario.vio, **changes))
        medians = [float(np.median(vio_only_errors(simulate(variant, seed=s, duration_s=duration)))) for s in range(base, base + seeds)]
        print(f"| {label} | " + " | ".join(f"{m:.2f}" for m in medians) + f" | {np.mean(medians):.2f} |")


def main(argv: list[str] | None = None) -> int:
    import time

    from locar.sim import load_scenario, simulate

    parser = argparse.ArgumentParser(prog="python -m locar.sim.calibration", description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="scenario files")
    parser.add_argument("--mac", action="store_true", help="print the MAC's per-pair rate vs number of boards")
    parser.add_argument("--correlation", metavar="TIERS_CSV", default=None,
                        help="range-error autocorrelation of a real TIERS processed CSV beside the simulated LOS ranges")
    parser.add_argument("--exchanges", action="store_true",
                        help="share of attempted exchanges that succeed / fail on the channel / collide")
    parser.add_argument("--vio-ablation", action="store_true",
                        help="vio-only median with each VIO error term switched off (over --seeds seeds)")
    parser.add_argument("--seed", type=int, default=None, help="first seed (default: each scenario's own)")
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--seeds", type=int, default=1, help="repeat with seeds seed..seed+N-1 and report each")
    parser.add_argument("--table", action="store_true", help="print a Markdown table instead of JSON")
    parser.add_argument("--uwb", action="store_true", help="print the range error by path class beside the published figures")
    args = parser.parse_args(argv)
    if args.mac:
        print("| boards in range | exchanges/s per pair | collisions |")
        print("|---|---|---|")
        for n in (2, 3, 5, 8, 10, 12, 15, 20):
            rate, coll = mac_pair_rate(n)
            print(f"| {n} | {rate:.2f} | {100 * coll:.1f} % |")
    if args.correlation:
        lags = (0.05, 1.0, 2.0, 4.0)
        t, key, err = tiers_processed_errors(args.correlation)
        real = error_autocorrelation(t, key, err, lags, tol_s=0.03)
        print("| source | " + " | ".join(f"lag {lag:g} s" for lag in lags) + " |")
        print("|---|" + "---|" * len(lags))
        print(f"| real: {args.correlation.split('/')[-1]} (per-pair mean removed) | " + " | ".join(f"{c:.2f}" for c in real) + " |")
        for path in args.scenarios:
            from locar.sim import simulate_detailed

            scenario = load_scenario(path)
            d = simulate_detailed(scenario, seed=args.seed, duration_s=args.duration)
            r = d.recording.ranges
            los = ~d.crossings.obstructed & ~d.ranges.outlier
            lo = np.minimum(r.initiator, r.responder)
            hi = np.maximum(r.initiator, r.responder)
            key_sim = np.array([f"{a}-{b}" for a, b in zip(lo, hi)], dtype=object)
            # LOS stretches only: an obstruction changes the error's regime, not its noise correlation
            sim = error_autocorrelation(r.t[los], key_sim[los], d.ranges.noise_m[los], lags, tol_s=0.03)
            print(f"| simulated LOS noise: {scenario.name} | " + " | ".join(f"{c:.2f}" for c in sim) + " |")
        return 0
    if args.exchanges:
        from locar.sim import simulate_detailed
        from locar.sim.mac import CHANNEL_FAILURE, COLLISION, OK

        print("| scenario@seed | attempted | succeeded | channel failure | collision |")
        print("|---|---|---|---|---|")
        for path in args.scenarios:
            scenario = load_scenario(path)
            seed = scenario.seed if args.seed is None else args.seed
            st = simulate_detailed(scenario, seed=seed, duration_s=args.duration).exchanges.status
            print(f"| {scenario.name}@{seed} | {st.size} | {np.mean(st == OK):.2f} | {np.mean(st == CHANNEL_FAILURE):.2f} | "
                  f"{np.mean(st == COLLISION):.2f} |")
        return 0
    if args.vio_ablation:
        for path in args.scenarios:
            _print_vio_ablation(load_scenario(path), args.seed, args.seeds, args.duration)
        return 0
    result: dict = {}
    for path in args.scenarios:
        scenario = load_scenario(path)
        base = scenario.seed if args.seed is None else args.seed
        for seed in range(base, base + args.seeds):
            started = time.perf_counter()
            rec = simulate(scenario, seed=seed, duration_s=args.duration)
            elapsed = time.perf_counter() - started
            row = calibration_row(rec)
            row["simulate_s"] = elapsed
            result[f"{scenario.name}@{seed}"] = row
    if not result:
        return 0
    if args.uwb:
        for key, row in result.items():
            print(f"| {key}: path class | ranges | mean m | std m | median m | median abs m | p90 abs m | published |")
            print("|---|---|---|---|---|---|---|---|")
            for cls, st in row["uwb"].items():
                if cls == "outliers":
                    print(f"| gross outliers (> 9 m) | {st['count']} | | | | | | rare, tens of metres |")
                    continue
                print(f"| {cls} | {st['count']} | {st['mean']:+.3f} | {st['std']:.3f} | {st['median']:+.3f} | {st['median_abs']:.3f} | "
                      f"{st['p90_abs']:.3f} | {PUBLISHED.get(cls, '')} |")
        return 0
    if not args.table:
        print(json.dumps(result, indent=1))
        return 0
    print("| scenario@seed | simulate s | vio-only median m | ranges | LOS share | LOS err m | NLOS err m | "
          "no-direct-path median abs m | mobile pair rate Hz |")
    print("|---|---|---|---|---|---|---|---|---|")
    for key, row in result.items():
        u = row["uwb"]
        vio = row["vio_only_error_3d_m"]
        rate = row["mobile_pair_rate_hz"]
        print(f"| {key} | {row['simulate_s']:.1f} | {vio['median']:.2f} | {row['ranges']} | {row['los_share']:.2f} | "
              f"{u['los']['mean']:+.2f} +- {u['los']['std']:.2f} | {u['nlos']['mean']:+.2f} +- {u['nlos']['std']:.2f} | "
              f"{u['no_direct_path']['median_abs']:.2f} | {'-' if rate is None else f'{rate:.2f}'} |")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
