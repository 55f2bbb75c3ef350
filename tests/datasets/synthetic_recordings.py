"""Synthetic recordings with known per-node range biases, for calibration and fitting tests."""

from __future__ import annotations

import numpy as np

from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording


def make_recording(
    rng: np.random.Generator,
    biases: dict[str, float],
    *,
    moving: tuple[str, ...] = (),
    duration_s: float = 20.0,
    sigma: float = 0.05,
    pair_systematic: float = 0.0,
    extent_m: float = 8.0,
) -> Recording:
    """Nodes at random positions (y up, height ~1 m); ``moving`` ones walk circles and carry VIO (their
    own frame: random yaw and origin); every pair ranges at 5 Hz: true distance + b_i + b_j + a per-pair
    constant N(0, pair_systematic) + N(0, sigma) noise. Ground truth for every node."""
    ids = sorted(biases)
    pos = {n: np.array([rng.uniform(0, extent_m), 1.0 + rng.uniform(-0.1, 0.1), rng.uniform(0, extent_m)]) for n in ids}
    t = np.arange(0.0, duration_s, 0.1)

    def track(n):
        if n not in moving:
            return np.repeat(pos[n][None, :], t.size, axis=0)
        r, w, ph = rng.uniform(1.0, 2.5), rng.uniform(0.2, 0.4), rng.uniform(0, 6.28)
        p = np.repeat(pos[n][None, :], t.size, axis=0).copy()
        p[:, 0] += r * np.cos(w * t + ph)
        p[:, 2] += r * np.sin(w * t + ph)
        return p

    tracks = {n: track(n) for n in ids}
    q_id = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    gt = [(t, np.full(t.size, n, dtype=object), tracks[n], q_id) for n in ids]
    vio = []
    for n in moving:
        yaw = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        rel = tracks[n] - tracks[n][0]
        local = np.stack([c * rel[:, 0] + s * rel[:, 2], rel[:, 1], -s * rel[:, 0] + c * rel[:, 2]], axis=1)
        vio.append((t, np.full(t.size, n, dtype=object), local + rng.normal(0, 3, 3), q_id))
    rt, ri, rj, rz = [], [], [], []
    tr = np.arange(0.05, duration_s - 0.1, 0.2)
    for a_i, a in enumerate(ids):
        for b in ids[a_i + 1:]:
            pa = np.stack([np.interp(tr, t, tracks[a][:, k]) for k in range(3)], axis=1)
            pb = np.stack([np.interp(tr, t, tracks[b][:, k]) for k in range(3)], axis=1)
            d = np.linalg.norm(pa - pb, axis=1)
            z = d + biases[a] + biases[b] + rng.normal(0, pair_systematic) + rng.normal(0, sigma, tr.size)
            rt.append(tr)
            ri.append(np.full(tr.size, a, dtype=object))
            rj.append(np.full(tr.size, b, dtype=object))
            rz.append(z)

    def table(rows):
        if not rows:
            return PoseTable.empty()
        tt, nn, pp, qq = (np.concatenate(x) for x in zip(*rows))
        o = np.argsort(tt, kind="stable")
        return PoseTable(tt[o], nn[o], pp[o], qq[o])

    t_r, i_r, j_r, z_r = (np.concatenate(x) for x in (rt, ri, rj, rz))
    o = np.argsort(t_r, kind="stable")
    nodes = tuple(NodeInfo(n, "mobile" if n in moving else "static", None, True) for n in ids)
    return Recording("synthetic", nodes, table(vio), RangeTable(t_r[o], i_r[o], j_r[o], z_r[o]), table(gt))


def true_pair_error_rms(rec: Recording, calibration=None) -> float:
    """RMS over pairs of the median (range - true distance - correction)."""
    from locar.datasets.calibration import groundtruth_pair_error_rms

    return groundtruth_pair_error_rms(rec, calibration)
