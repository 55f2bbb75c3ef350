"""Per-node antenna-delay calibration from a short recording of ranges (``locar calibrate``).

Model: the constant part of the range error of pair (i, j) is ``b_i + b_j``, one bias per board (its
antenna delays). Two estimators:

- **with ground truth** (:func:`calibrate_with_groundtruth`): per-pair lower quartile of ``range - true
  distance`` (``PAIR_QUANTILE``: NLOS only adds distance),
  then weighted least squares for ``b``. Identifiable when the pair graph has an odd cycle (three boards
  that all range each other); with a bipartite graph (e.g. one pair) only sums are determined, and the
  ridge term below splits them evenly.
- **from geometry alone** (:func:`calibrate_from_geometry`): nodes that do not move during the recording
  (static peers, and nodes whose VIO path stays under ``static_path_m``). Unknowns: their horizontal
  positions (2D: the boards are assumed near one height; a 0.3 m height difference changes a 3 m range by
  1.5 cm) and their biases; per-pair lower-quartile ranges ``m_ij = ||p_i - p_j|| + b_i + b_j``. Initialized by
  classical multidimensional scaling, solved with robust nonlinear least squares (scipy).
  Gauge: positions only up to a rigid motion and a reflection (neither changes b). Identifiability:
  n nodes give n(n-1)/2 pair equations for 2n-3 position + n bias unknowns, so n >= 6 fully-connected
  nodes are needed for any redundancy, and a common bias trades off against the scale of the layout
  when all distances are similar. Both weak directions are regularized by a Gaussian prior on each bias
  (mean ``prior_mean_m``, std ``prior_std_m``), and reported through the posterior std of each bias.

Corrections are reported in metres (subtract ``b_i + b_j`` from a range of pair i-j, or configure
``range_bias_m`` per pair) and in DW1000 time units: increasing a board's TX and RX antenna delay by
``u`` units each shortens every range it takes part in by ``u * c * DWT_TIME_UNITS``, about 4.69 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from locar.datasets.range_tables import RangePairs
from locar.errors import DatasetError
from locar.io.model import RangeTable, Recording

SPEED_OF_LIGHT_AIR_MPS = 299_702_547.0
DWT_TIME_UNITS_S = 1.0 / (128.0 * 499.2e6)
METRES_PER_DW_UNIT = SPEED_OF_LIGHT_AIR_MPS * DWT_TIME_UNITS_S
DEFAULT_ANTENNA_DELAY = 16436
# Each pair's constant is taken as the lower quartile of its errors (ranges) over time, not the median:
# NLOS only ever adds distance, and a pair that is blocked part of the time is best judged by its
# unblocked moments, so a wall is not mistaken for an antenna delay (on the simulated office floor with
# calibrated boards the mean |bias| found drops from 0.17 m with medians to 0.05 m; on the TIERS
# line-of-sight data the result is unchanged within 0.02 m). The price: with symmetric noise of std s a
# pair reads 0.674 s low, so each board is under-corrected by about 0.34 s, which the filter's NLOS-tolerant
# likelihood absorbs far better than an over-correction. Pairs with fewer than 20 ranges (glimpses at the
# edge of range, mostly through walls) are left out.
PAIR_QUANTILE = 0.25


def metres_to_dw_units(bias_m: float) -> int:
    """Antenna-delay increment (DW1000 time units, for TX and RX each) that removes ``bias_m`` per range."""
    return int(round(bias_m / METRES_PER_DW_UNIT))


@dataclass(frozen=True)
class Calibration:
    """Per-node range biases.

    ``node_bias_m`` node -> b (m; positive: the board reads long); ``node_bias_std_m`` its standard error;
    ``pairs`` rows per pair: ``{"pair", "n", "measured_m", "model_m"}`` (measured: median error with ground
    truth, or median range minus the fitted distance without); ``rms_before_m``/``rms_after_m``: RMS of the
    per-pair constant errors before/after the correction; ``excluded`` nodes left out and why.
    """

    method: str
    node_bias_m: dict[str, float]
    node_bias_std_m: dict[str, float]
    pairs: list[dict]
    rms_before_m: float
    rms_after_m: float
    notes: list[str] = field(default_factory=list)
    excluded: dict[str, str] = field(default_factory=dict)
    positions_m: dict[str, tuple[float, float]] | None = None

    def dw_units(self) -> dict[str, int]:
        return {n: metres_to_dw_units(b) for n, b in self.node_bias_m.items()}

    def pair_bias(self, a: str, b: str) -> float:
        return self.node_bias_m.get(a, 0.0) + self.node_bias_m.get(b, 0.0)

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "nodes": {
                n: {
                    "bias_m": round(b, 4),
                    "std_m": round(self.node_bias_std_m.get(n, math.nan), 4),
                    "antenna_delay_increment_units": metres_to_dw_units(b),
                    "antenna_delay_units": DEFAULT_ANTENNA_DELAY + metres_to_dw_units(b),
                }
                for n, b in self.node_bias_m.items()
            },
            "pairs": self.pairs,
            "rms_before_m": round(self.rms_before_m, 4),
            "rms_after_m": round(self.rms_after_m, 4),
            "excluded": self.excluded,
            "notes": self.notes,
        }

    def to_toml(self) -> str:
        lines = [f"# Per-node range biases from `locar calibrate` ({self.method}); metres and DW1000 units.",
                 "[node_bias_m]"]
        lines += [f'"{n}" = {b:.4f}' for n, b in self.node_bias_m.items()]
        lines.append("[antenna_delay_increment_units]")
        lines += [f'"{n}" = {u}' for n, u in self.dw_units().items()]
        return "\n".join(lines) + "\n"


def apply_calibration(ranges: RangeTable, calibration: Calibration) -> RangeTable:
    """Ranges with each pair's bias ``b_i + b_j`` subtracted (nodes without a bias: 0)."""
    corr = np.array([calibration.pair_bias(a, b) for a, b in zip(ranges.initiator, ranges.responder)])
    return RangeTable(ranges.t, ranges.initiator, ranges.responder, ranges.range_m - corr, dict(ranges.extras))


def calibrate_recording(rec: Recording, calibration: Calibration) -> Recording:
    """A copy of ``rec`` whose ranges are corrected by ``calibration`` (meta records it)."""
    from dataclasses import replace

    meta = dict(rec.meta)
    meta["calibration"] = {n: round(b, 4) for n, b in calibration.node_bias_m.items()}
    return replace(rec, ranges=apply_calibration(rec.ranges, calibration), meta=meta)


def _pair_table(nodes_a: np.ndarray, nodes_b: np.ndarray, values: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    out: dict[tuple[str, str], list] = {}
    for a, b, v in zip(nodes_a.tolist(), nodes_b.tolist(), values.tolist()):
        key = (a, b) if a <= b else (b, a)
        out.setdefault(key, []).append(v)
    return {k: np.asarray(v) for k, v in out.items()}


def _solve_biases(
    pair_medians: dict[tuple[str, str], float], pair_weights: dict[tuple[str, str], float], ridge: float
) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
    nodes = sorted({n for p in pair_medians for n in p})
    index = {n: k for k, n in enumerate(nodes)}
    keys = sorted(pair_medians)
    a = np.zeros((len(keys), len(nodes)))
    y = np.array([pair_medians[k] for k in keys])
    w = np.sqrt(np.array([pair_weights[k] for k in keys]))
    for r, (i, j) in enumerate(keys):
        a[r, index[i]] = a[r, index[j]] = 1.0
    prior = float(np.median(y)) / 2.0
    # Ridge toward the common half-median: a no-op where the data determine b, an even split where not.
    aw = np.vstack([a * w[:, None], math.sqrt(ridge) * np.eye(len(nodes))])
    yw = np.concatenate([y * w, math.sqrt(ridge) * np.full(len(nodes), prior)])
    b, *_ = np.linalg.lstsq(aw, yw, rcond=None)
    resid = y - a @ b
    dof = max(len(keys) - np.linalg.matrix_rank(a), 1)
    s2 = float(np.sum(w**2 * resid**2) / dof) if len(keys) > len(nodes) else float(np.mean(resid**2) + 1e-6)
    cov = s2 * np.linalg.pinv(aw.T @ aw)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return {n: float(b[index[n]]) for n in nodes}, {n: float(std[index[n]]) for n in nodes}, a


def _odd_cycle(keys: list[tuple[str, str]]) -> bool:
    """True when the pair graph is not bipartite (then every node bias is identifiable)."""
    colour: dict[str, int] = {}
    adj: dict[str, list[str]] = {}
    for i, j in keys:
        adj.setdefault(i, []).append(j)
        adj.setdefault(j, []).append(i)
    for start in adj:
        if start in colour:
            continue
        colour[start] = 0
        stack = [start]
        while stack:
            u = stack.pop()
            for v in adj[u]:
                if v not in colour:
                    colour[v] = 1 - colour[u]
                    stack.append(v)
                elif colour[v] == colour[u]:
                    return True
    return False


def calibrate_with_groundtruth(pairs: RangePairs, *, min_samples: int = 20, ridge: float = 1e-3) -> Calibration:
    """Per-node biases from ranges paired with true distances (module docstring)."""
    table = _pair_table(pairs.initiator, pairs.responder, pairs.error_m)
    table = {k: v for k, v in table.items() if v.size >= min_samples}
    if not table:
        raise DatasetError(f"{pairs.source}: no pair has {min_samples} ranges with ground truth")
    medians = {k: float(np.quantile(v, PAIR_QUANTILE)) for k, v in table.items()}
    weights = {k: 1.0 for k in table}
    bias, std, _ = _solve_biases(medians, weights, ridge)
    notes = []
    if not _odd_cycle(list(table)):
        notes.append("pair graph is bipartite (no three boards ranging each other): only pair sums are "
                     "determined; each sum was split evenly")
    rows, before, after = [], [], []
    for (i, j), m in sorted(medians.items()):
        model = bias[i] + bias[j]
        rows.append({"pair": f"{i}|{j}", "n": int(table[(i, j)].size), "measured_m": round(m, 4),
                     "model_m": round(model, 4)})
        before.append(m)
        after.append(m - model)
    return Calibration(
        "groundtruth", bias, std, rows, float(np.sqrt(np.mean(np.square(before)))),
        float(np.sqrt(np.mean(np.square(after)))), notes,
    )


def _classical_mds(d: np.ndarray, dim: int = 2) -> np.ndarray:
    n = d.shape[0]
    j = np.eye(n) - np.ones((n, n)) / n
    b = -0.5 * j @ (d**2) @ j
    vals, vecs = np.linalg.eigh(b)
    order = np.argsort(vals)[::-1][:dim]
    return vecs[:, order] * np.sqrt(np.maximum(vals[order], 0.0))


def split_static_moving(rec: Recording, static_path_m: float = 0.3) -> tuple[list[str], list[str]]:
    """Ranged nodes of ``rec`` split into static ones (no VIO, or VIO within ``static_path_m`` of its first
    position all along) and moving ones (with VIO)."""
    ranged = sorted(set(rec.ranges.initiator.tolist()) | set(rec.ranges.responder.tolist()))
    static, moving = [], []
    for node in ranged:
        v = rec.vio.for_node(node)
        if len(v) == 0:
            static.append(node)
            continue
        spread = float(np.max(np.linalg.norm(v.position[:, [0, 2]] - v.position[0, [0, 2]], axis=1)))
        (static if spread <= static_path_m else moving).append(node)
    return static, moving


def calibrate_from_geometry(
    rec: Recording,
    *,
    prior_mean_m: float = 0.0,
    prior_std_m: float = 0.5,
    spread_std_m: float = 0.1,
    static_path_m: float = 0.3,
    min_samples: int = 20,
    pair_systematic_m: float = 0.05,
    samples_per_pair: int = 60,
    use_moving: bool = True,
    pair_weight_samples: float = 1.0,
    nlos_weight: float = 0.3,
) -> Calibration:
    """Per-node biases without ground truth (module docstring).

    Static nodes: 2D positions and biases from the per-pair median ranges. Moving nodes (with VIO, when
    ``use_moving``): each gets an unknown planar rigid transform (yaw, origin) of its VIO track into the
    layout, found by a grid over yaw against the static layout (both reflections tried), then everything is
    refined jointly on up to ``samples_per_pair`` ranges per pair involving a moving node (each pair weighted
    as ``pair_weight_samples`` independent ranges: a pair's ranges share most of their error, its
    multipath constant, so a pair is about one equation for the biases). Prior: ``b_i ~ N(beta,
    spread_std_m^2)``, ``beta ~ N(prior_mean_m, prior_std_m^2)``: boards of one kind have similar delays,
    and the common part is left to the data. ``nlos_weight``: a range longer than the model costs this
    fraction of one equally shorter (walls add distance; 0.3 keeps a simulated office's NLOS from being
    taken for antenna delays: mean bias error 0.07 m instead of 0.11 m on calibrated boards).
    """
    from scipy.optimize import least_squares

    static, moving = split_static_moving(rec, static_path_m)
    excluded: dict[str, str] = {}
    if not use_moving:
        excluded = {m: "moves (VIO); left out (use_moving=False)" for m in moving}
        moving = []
    r = rec.ranges
    smask = np.array([a in static and b in static for a, b in zip(r.initiator, r.responder)], dtype=bool)
    table = _pair_table(r.initiator[smask], r.responder[smask], r.range_m[smask])
    table = {k: v for k, v in table.items() if v.size >= min_samples}
    static = sorted({n for k in table for n in k})
    ns = len(static)
    if ns < 3:
        raise DatasetError(
            f"recording {rec.name!r}: geometry-only calibration needs ranges among at least 3 static nodes, "
            f"found {ns}; record a short session with some boards standing still, or use --with-groundtruth"
        )
    sidx = {v: k for k, v in enumerate(static)}
    keys = sorted(table)
    med = np.array([float(np.quantile(table[k], PAIR_QUANTILE)) for k in keys])
    # Pair medians of a few hundred ranges are precise to millimetres; what limits them is each pair's
    # own systematic error (antenna orientation, multipath: about +-0.05 to 0.15 m on the shared data).
    sigma = pair_systematic_m
    ii = np.array([sidx[i] for i, _ in keys])
    jj = np.array([sidx[j] for _, j in keys])
    full = np.full((ns, ns), np.inf)
    np.fill_diagonal(full, 0.0)
    for (i, j), m in zip(keys, med):
        full[sidx[i], sidx[j]] = full[sidx[j], sidx[i]] = max(m - 2 * prior_mean_m, 0.01)
    for k in range(ns):  # missing pairs: shortest paths, enough for an initial layout
        full = np.minimum(full, full[:, [k]] + full[[k], :])
    if not np.all(np.isfinite(full)):
        raise DatasetError(f"recording {rec.name!r}: the static nodes' range graph is not connected")
    pos0 = _classical_mds(full)

    # Samples of pairs with a moving node: (time, node a, node b, range), strided evenly per pair.
    nodes = static + [m for m in moving if m not in static]
    idx = {v: k for k, v in enumerate(nodes)}
    n = len(nodes)
    mm = len(moving)
    vio_xy = {}
    for m in moving:
        v = rec.vio.for_node(m)
        vio_xy[m] = (v.t, v.position[:, [0, 2]])
    samp_a, samp_b, samp_z, samp_w, samp_t = [], [], [], [], []
    if moving:
        mmask = np.array([(a in idx and b in idx) and (a in moving or b in moving)
                          for a, b in zip(r.initiator, r.responder)], dtype=bool)
        pairs_m = _pair_rows(r.initiator[mmask], r.responder[mmask], np.nonzero(mmask)[0])
        for (a, b), rows in sorted(pairs_m.items()):
            rows = rows[np.linspace(0, rows.size - 1, min(rows.size, samples_per_pair)).astype(int)]
            rows = np.unique(rows)
            inside = np.ones(rows.size, dtype=bool)
            for node in (a, b):
                if node in vio_xy:
                    tv = vio_xy[node][0]
                    inside &= (r.t[rows] >= tv[0]) & (r.t[rows] <= tv[-1])
            rows = rows[inside]
            if rows.size < min_samples:
                continue
            samp_a += [idx[a]] * rows.size
            samp_b += [idx[b]] * rows.size
            samp_z.append(r.range_m[rows])
            samp_t.append(r.t[rows])
            samp_w += [1.0 / (sigma * math.sqrt(rows.size / pair_weight_samples))] * rows.size
    sa, sb = np.array(samp_a, dtype=int), np.array(samp_b, dtype=int)
    sz = np.concatenate(samp_z) if samp_z else np.zeros(0)
    st = np.concatenate(samp_t) if samp_t else np.zeros(0)
    sw = np.array(samp_w)
    # VIO horizontal positions of each sample's two ends (zeros for static ends).
    va, vb = np.zeros((sz.size, 2)), np.zeros((sz.size, 2))
    for m in moving:
        tv, xy = vio_xy[m]
        at = np.stack([np.interp(st, tv, xy[:, 0]), np.interp(st, tv, xy[:, 1])], axis=1)
        va[sa == idx[m]] = at[sa == idx[m]]
        vb[sb == idx[m]] = at[sb == idx[m]]
    is_moving = np.array([v in moving for v in nodes])
    slot = np.full(n, -1)
    slot[is_moving] = np.arange(mm)

    def world(x, which, local):
        """Layout positions (K,2) of nodes ``which`` (K,): static -> their position; moving -> origin +
        yaw-rotated VIO-local point ``local`` (K,2)."""
        out = x[: 2 * n].reshape(n, 2)[which].copy()
        mov = is_moving[which]
        if mov.any():
            th = x[3 * n + 1 + slot[which[mov]]]
            c, s_ = np.cos(th), np.sin(th)
            lx, lz = local[mov, 0], local[mov, 1]
            out[mov, 0] += c * lx + s_ * lz
            out[mov, 1] += -s_ * lx + c * lz
        return out

    def residuals(x, asymmetric=True):
        p = x[: 2 * n].reshape(n, 2)
        b = x[2 * n: 3 * n]
        common = x[3 * n]
        w_long = nlos_weight if asymmetric else 1.0
        d = np.linalg.norm(p[ii] - p[jj], axis=1)
        # Asymmetric: a range longer than the model (NLOS adds distance) costs nlos_weight as much as a
        # range shorter than it, so walls pull the biases up less than antenna delays do.
        r_static = (med - d - b[ii] - b[jj]) / sigma
        parts = [np.where(r_static > 0, w_long * r_static, r_static)]
        if sz.size:
            ds = np.linalg.norm(world(x, sa, va) - world(x, sb, vb), axis=1)
            r_moving = (sz - ds - b[sa] - b[sb]) * sw
            parts.append(np.where(r_moving > 0, w_long * r_moving, r_moving))
        parts += [(b - common) / spread_std_m, [(common - prior_mean_m) / prior_std_m]]
        return np.concatenate(parts)

    def initial(layout: np.ndarray) -> np.ndarray:
        x = np.concatenate([np.zeros(2 * n), np.full(n, prior_mean_m), [prior_mean_m], np.zeros(mm)])
        x[: 2 * ns] = layout.ravel()
        # Each moving node alone against the fixed static layout: grid over yaw, origin by least squares.
        for k, m in enumerate(moving):
            rows = ((sa == idx[m]) & (sb < ns)) | ((sb == idx[m]) & (sa < ns))
            if rows.sum() < 3:
                continue
            other = np.where(sa[rows] == idx[m], sb[rows], sa[rows])
            local = np.where((sa[rows] == idx[m])[:, None], va[rows], vb[rows])
            target = layout[other]
            z = sz[rows] - 2 * prior_mean_m
            best = _grid_yaw_origin(local, target, z)
            x[2 * idx[m]: 2 * idx[m] + 2] = best[2]
            x[3 * n + 1 + k] = best[1]
        return x

    n_data = len(keys) + sz.size

    layouts = (pos0, pos0 * np.array([1.0, -1.0])) if mm else (pos0,)
    starts = [initial(layout) for layout in layouts]

    def solve(prior: tuple[float, float], asymmetric: bool):
        nonlocal spread_std_m, prior_std_m
        spread_std_m, prior_std_m = prior
        best_sol = None
        for start in starts:
            x0 = start.copy()
            x0[2 * n: 3 * n + 1] = prior_mean_m
            # lsmr: no dense SVD of the Jacobian per step (slow and thread-hungry on a shared machine).
            sol = least_squares(lambda x: residuals(x, asymmetric), x0, loss="soft_l1", f_scale=3.0, tr_solver="lsmr")
            if best_sol is None or sol.cost < best_sol.cost:
                best_sol = sol
        return best_sol, float(np.sum(best_sol.fun[:n_data] ** 2))

    free_prior = (spread_std_m, prior_std_m)
    # Do the biases explain the ranges better than the layout alone? (calibrated boards must be left
    # alone: fitting n free constants to per-pair multipath would otherwise add error.) Chi-square test
    # of the n bias parameters at 0.1 %, on symmetric fits (under the asymmetric loss "every range reads
    # long" would look cheap), with the pair noise taken as the larger of the assumed systematic error and
    # the free fit's own residual scale. Only if it passes are the biases estimated, asymmetrically.
    _, chi2_free = solve(free_prior, asymmetric=False)
    prior_mean_free = prior_mean_m
    prior_mean_m = 0.0
    sol0, chi2_zero = solve((1e-6, 1e-6), asymmetric=False)
    prior_mean_m = prior_mean_free
    from scipy.stats import chi2 as chi2_dist

    unknowns_free = 3 * n - 3 + (3 * mm - 2 * mm)
    dof = max(n_data - unknowns_free, 1)
    noise_scale = max(1.0, math.sqrt(chi2_free / dof))
    delta = (chi2_zero - chi2_free) / noise_scale**2
    threshold = float(chi2_dist.ppf(0.999, n))
    biases_significant = delta > threshold
    spread_std_m, prior_std_m = free_prior
    sol = solve(free_prior, asymmetric=True)[0] if biases_significant else sol0
    p = sol.x[: 2 * n].reshape(n, 2)
    b = sol.x[2 * n: 3 * n] if biases_significant else np.zeros(n)
    # Gauge: rigid motions leave every residual unchanged -> pinv drops those null directions.
    cov = np.linalg.pinv(sol.jac.T @ sol.jac)
    std = np.sqrt(np.clip(np.diag(cov)[2 * n: 3 * n], 0.0, None))
    d_fit = np.linalg.norm(p[ii] - p[jj], axis=1)
    rows_out, before, after = [], [], []
    for k, (i, j) in enumerate(keys):
        measured = float(med[k] - d_fit[k])
        model = float(b[idx[i]] + b[idx[j]])
        rows_out.append({"pair": f"{i}|{j}", "n": int(table[(i, j)].size), "measured_m": round(measured, 4),
                         "model_m": round(model, 4)})
        before.append(measured)
        after.append(measured - model)
    if sz.size:
        ds = np.linalg.norm(world(sol.x, sa, va) - world(sol.x, sb, vb), axis=1)
        for a_, b_ in sorted(set(zip(sa.tolist(), sb.tolist()))):
            m_ = (sa == a_) & (sb == b_)
            measured = float(np.median(sz[m_] - ds[m_]))
            model = float(b[a_] + b[b_])
            i, j = sorted((nodes[a_], nodes[b_]))
            rows_out.append({"pair": f"{i}|{j}", "n": int(m_.sum()), "measured_m": round(measured, 4),
                             "model_m": round(model, 4)})
            before.append(measured)
            after.append(measured - model)
    unknowns = 2 * n - 3 + n + 3 * mm - 2 * mm  # moving nodes: yaw + origin instead of a position
    equations = len(keys) + len({(a_, b_) for a_, b_ in zip(sa.tolist(), sb.tolist())})
    notes = [
        f"{ns} static + {mm} moving nodes, {equations} pairs; 2D layout up to a rigid motion"
        + (" and reflection" if not mm else "")
        + f"; prior b_i ~ N(beta, {spread_std_m:.2f}^2), beta ~ N({prior_mean_m:.2f}, {prior_std_m:.2f}^2) m",
        f"RMS of pair constants after the fit: {float(np.sqrt(np.mean(np.square(after)))):.3f} m",
    ]
    if equations <= unknowns and not mm:
        notes.append("no redundancy among static pairs: the biases lean on the prior")
    notes.append(
        f"bias significance: chi-square drop {delta:.1f} vs {threshold:.1f} (0.1 % level, {n} biases) -> "
        + ("biases estimated" if biases_significant else "not significant: boards look calibrated, corrections 0")
    )
    return Calibration(
        "geometry", {v: float(b[idx[v]]) for v in nodes}, {v: float(std[idx[v]]) for v in nodes}, rows_out,
        float(np.sqrt(np.mean(np.square(before)))), float(np.sqrt(np.mean(np.square(after)))), notes, excluded,
        {v: (round(float(p[idx[v], 0]), 3), round(float(p[idx[v], 1]), 3)) for v in nodes if v in static},
    )


def _grid_yaw_origin(local: np.ndarray, target: np.ndarray, z: np.ndarray, steps: int = 24) -> tuple:
    """Planar rigid transform placing a moving node's VIO points ``local`` (K,2) so that their distances
    to ``target`` (K,2) match ``z`` (K,): yaw on a grid of ``steps``, origin by robust Gauss-Newton
    (iteratively reweighted, soft-L1 scale 0.3 m), all yaws at once. Returns (cost, yaw, origin (2,))."""
    thetas = np.linspace(0, 2 * np.pi, steps, endpoint=False)
    c, s_ = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    loc = np.stack([c * local[None, :, 0] + s_ * local[None, :, 1], -s_ * local[None, :, 0] + c * local[None, :, 1]], axis=2)
    o = target.mean(axis=0)[None, :] - loc.mean(axis=1)
    for _ in range(20):
        diff = o[:, None, :] + loc - target[None, :, :]
        d = np.maximum(np.linalg.norm(diff, axis=2), 1e-6)
        r = d - z[None, :]
        jac = diff / d[:, :, None]
        w = 1.0 / np.sqrt(1.0 + (r / 0.3) ** 2)
        jtj = np.einsum("tk,tki,tkj->tij", w, jac, jac) + 1e-9 * np.eye(2)
        jtr = np.einsum("tk,tki,tk->ti", w, jac, r)
        o = o - np.linalg.solve(jtj, jtr[:, :, None])[:, :, 0]
    r = np.linalg.norm(o[:, None, :] + loc - target[None, :, :], axis=2) - z[None, :]
    cost = np.sum(2.0 * 0.09 * (np.sqrt(1.0 + (r / 0.3) ** 2) - 1.0), axis=1)
    k = int(np.argmin(cost))
    return float(cost[k]), float(thetas[k]), o[k]


def _pair_rows(a: np.ndarray, b: np.ndarray, rows: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    out: dict[tuple[str, str], list] = {}
    for x, y, k in zip(a.tolist(), b.tolist(), rows.tolist()):
        out.setdefault((x, y) if x <= y else (y, x), []).append(k)
    return {k: np.asarray(v) for k, v in out.items()}


class _SerialSender:
    """``send(port, line) -> reply text`` over :class:`locar.driver.serial_link.SerialLink`, one link per
    port, opened on first use and closed by :meth:`close`."""

    def __init__(self) -> None:
        self._links: dict = {}

    def __call__(self, port: str, line: str) -> str:
        from locar.driver.serial_link import SerialLink

        link = self._links.get(port)
        if link is None:
            link = SerialLink(port)
            link.open(timeout_s=5.0)
            self._links[port] = link
        return "\r\n".join(link.command(line) + ["OK"])

    def close(self) -> None:
        for link in self._links.values():
            link.close()
        self._links.clear()


def write_to_boards(calibration: Calibration, ports: dict[str, str], *, send=None) -> dict[str, int]:
    """Write each node's corrected antenna delay to its board (LocAR firmware ``AT+CALIBRATE``).

    ``ports`` node -> serial port. For each board: read the current value (``AT+CALIBRATE`` answers
    ``+CALIBRATE:<units>``), add the node's increment, write it back and check the echo. ``send(port,
    line) -> reply text`` defaults to :class:`locar.driver.serial_link.SerialLink` commands (errors:
    :class:`locar.errors.CommandError` / :class:`DeviceError` from the driver). Returns node -> value.
    """
    own = send is None
    send = send or _SerialSender()
    try:
        return _write_to_boards(calibration, ports, send)
    finally:
        if own:
            send.close()


def _write_to_boards(calibration: Calibration, ports: dict[str, str], send) -> dict[str, int]:
    import re

    from locar.errors import CommandError, LocarInputError

    unknown = [n for n in ports if n not in calibration.node_bias_m]
    if unknown:
        raise LocarInputError("--write-to", f"no correction for {', '.join(unknown)} in this calibration")
    written = {}
    for node, port in ports.items():
        reply = send(port, "AT+CALIBRATE")
        m = re.search(r"\+CALIBRATE:(\d+)", reply)
        if not m or "OK" not in reply:
            raise CommandError("AT+CALIBRATE", reply.strip() or "no reply")
        value = int(m.group(1)) + metres_to_dw_units(calibration.node_bias_m[node])
        if not 0 <= value <= 65535:
            raise LocarInputError("--write-to", f"{node}: corrected antenna delay {value} is outside 0..65535")
        reply = send(port, f"AT+CALIBRATE {value}")
        if "OK" not in reply:
            raise CommandError(f"AT+CALIBRATE {value}", reply.strip() or "no reply")
        written[node] = value
    return written


def groundtruth_pair_error_rms(rec: Recording, calibration: Calibration | None = None) -> float | None:
    """Judge a calibration against ground truth: RMS over pairs of the median of (range - true distance
    - correction). None when the recording has no pair with ground truth at both ends."""
    from locar.datasets.range_tables import pairs_from_recording

    try:
        pairs = pairs_from_recording(rec)
    except DatasetError:
        return None
    keys = pairs.pair_keys()
    out = []
    for k in sorted(set(keys.tolist())):
        a, b = k.split("|")
        corr = calibration.pair_bias(a, b) if calibration is not None else 0.0
        out.append(float(np.median(pairs.error_m[keys == k])) - corr)
    return float(np.sqrt(np.mean(np.square(out))))
