"""Small synthetic recordings built in memory for the evaluation tests (no simulator needed).

Mobile nodes walk smooth closed curves at hand height on one floor, facing where they walk; each node's VIO
frame is the world rotated about +y by a per-node yaw and shifted, so noise-free VIO is an exact rigid
transform of the ground truth. Ranges are true distances plus seeded Gaussian noise, round robin at 10 Hz.
"""

from __future__ import annotations

import numpy as np

from locar.eval.geometry import matrix_to_quat, quat_to_matrix, yaw_matrix
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording


def yaw_quat(theta: np.ndarray) -> np.ndarray:
    return matrix_to_quat(yaw_matrix(np.asarray(theta, dtype=float)))


def make_recording(
    *,
    mobile: int = 3,
    static: int = 1,
    beacons: int = 4,
    duration_s: float = 60.0,
    gt_rate_hz: float = 30.0,
    vio_rate_hz: float = 60.0,
    range_sigma_m: float = 0.05,
    vio_yaw_drift_rad_per_s: float = 0.0,
    vio_walk_m_per_sqrt_s: float = 0.0,
    seed: int = 0,
) -> Recording:
    rng = np.random.default_rng(seed)
    nodes: list[NodeInfo] = []
    t_gt = np.arange(0.0, duration_s + 1e-9, 1.0 / gt_rate_hz)
    t_vio = np.arange(0.0, duration_s + 1e-9, 1.0 / vio_rate_hz)
    gt_rows: list[tuple] = []
    vio_rows: list[tuple] = []
    positions_at: dict[str, callable] = {}

    def walker(i: int):
        cx, cz = 4.0 * i, 2.0 * i
        radius = 3.0 + i
        omega = 0.15 + 0.05 * i

        def pos(t):
            a = omega * t + i
            return np.stack([cx + radius * np.cos(a), 1.3 + 0.05 * np.sin(0.7 * t), cz + radius * np.sin(a)], axis=-1)

        def heading(t):
            a = omega * t + i
            # velocity direction (-sin, 0, cos); camera looks along -z, so yaw with -z_cam = velocity
            vx, vz = -np.sin(a), np.cos(a)
            return np.arctan2(-vx, -vz)

        return pos, heading

    for i in range(mobile):
        nid = f"m{i}"
        nodes.append(NodeInfo(nid, "mobile"))
        pos, heading = walker(i)
        positions_at[nid] = pos
        gt_rows.append((nid, t_gt, pos(t_gt), yaw_quat(heading(t_gt))))
        phi = rng.uniform(-np.pi, np.pi)
        origin = pos(np.array([0.0]))[0] + rng.normal(0, 1.0, 3)
        p_world = pos(t_vio)
        yaw_world = heading(t_vio)
        drift = vio_yaw_drift_rad_per_s * t_vio
        r_inv = yaw_matrix(-phi)
        p_vio = (p_world - origin) @ r_inv.T
        if vio_yaw_drift_rad_per_s:
            steps = np.diff(p_vio, axis=0, prepend=p_vio[:1])
            steps = np.einsum("nij,nj->ni", yaw_matrix(drift), steps)
            p_vio = p_vio[0] + np.cumsum(steps, axis=0)
        if vio_walk_m_per_sqrt_s:
            dt = 1.0 / vio_rate_hz
            p_vio = p_vio + np.cumsum(rng.normal(0, vio_walk_m_per_sqrt_s * np.sqrt(dt), p_vio.shape), axis=0)
        q_vio = yaw_quat(yaw_world - phi + drift)
        vio_rows.append((nid, t_vio, p_vio, q_vio))
    for j in range(static):
        nid = f"s{j}"
        nodes.append(NodeInfo(nid, "static"))
        p = np.array([2.0 + 3.0 * j, 1.1, -1.0 - j])
        positions_at[nid] = lambda t, p=p: np.broadcast_to(p, (np.size(t), 3))
        gt_rows.append((nid, np.array([0.0]), p[None, :], yaw_quat(np.zeros(1))))
    corners = [(-8.0, 2.5, -8.0), (14.0, 2.5, -8.0), (14.0, 0.3, 14.0), (-8.0, 0.3, 14.0), (3.0, 2.8, 3.0)]
    for b in range(beacons):
        nid = f"b{b}"
        p = np.array(corners[b % len(corners)], dtype=float)
        nodes.append(NodeInfo(nid, "beacon", tuple(p.tolist())))
        positions_at[nid] = lambda t, p=p: np.broadcast_to(p, (np.size(t), 3))

    # Ranges: every mobile and static node initiates round robin to every other node at 10 Hz.
    ids = [n.id for n in nodes]
    initiators = [n.id for n in nodes if n.kind != "beacon"]
    r_t, r_i, r_r, r_m = [], [], [], []
    for k, nid in enumerate(initiators):
        peers = [p for p in ids if p != nid]
        times = np.arange(0.05 + 0.013 * k, duration_s, 0.1)
        for n, t in enumerate(times):
            peer = peers[n % len(peers)]
            d = float(np.linalg.norm(positions_at[nid](np.array([t]))[0] - positions_at[peer](np.array([t]))[0]))
            r_t.append(t)
            r_i.append(nid)
            r_r.append(peer)
            r_m.append(max(0.0, d + rng.normal(0.0, range_sigma_m)))
    order = np.argsort(r_t, kind="stable")
    ranges = RangeTable(
        np.asarray(r_t)[order],
        np.asarray(r_i, dtype=object)[order],
        np.asarray(r_r, dtype=object)[order],
        np.asarray(r_m)[order],
    )
    return Recording(
        name="synthetic",
        nodes=tuple(nodes),
        vio=_table(vio_rows),
        ranges=ranges,
        groundtruth=_table(gt_rows),
    )


def _table(rows) -> PoseTable:
    t = np.concatenate([r[1] for r in rows])
    node = np.concatenate([np.full(r[1].size, r[0], dtype=object) for r in rows])
    pos = np.concatenate([np.asarray(r[2], dtype=float) for r in rows])
    quat = np.concatenate([r[3] for r in rows])
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], node[order], pos[order], quat[order])


def rotation_of(q: np.ndarray) -> np.ndarray:
    return quat_to_matrix(q)
