"""Synthesize VIO from ground truth where a dataset recorded none (``--synthesize-vio PRESET``).

Each node gets its own VIO frame: gravity-aligned (y up), a random yaw and the origin where the node
started, like ARKit after launch. Its trajectory is the ground truth's increments, distorted by a VIO error
model and re-integrated:

- scale error ``s ~ N(1, scale_error_std)`` on every increment (a per-session constant);
- heading error ``psi(t) = yaw_rate * t + random walk (yaw_walk_deg_per_sqrt_s)``, with
  ``yaw_rate ~ N(0, yaw_drift_deg_per_min)``; it rotates both the increments and the orientation;
- position random walk per travelled metre (``walk_m_per_sqrt_m``) and per second (``walk_m_per_sqrt_s``);
- relocalization jumps (Poisson, mean interval ``jump_interval_s``, 0 = none) of 0.2 to 1 m horizontally.

The parameters follow the simulator's VIO model (``locar.sim``, scenario ``[vio]`` keys) where it has one;
every draw comes from the explicit ``numpy.random.Generator``, so a seed fixes the result.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from locar.datasets.frames import normalize_quats, quat_multiply
from locar.errors import DatasetError
from locar.io.model import PoseTable


@dataclass(frozen=True)
class VioErrorModel:
    """VIO error parameters (see module docstring). Angles in degrees (user-facing), lengths in metres."""

    scale_error_std: float = 0.01
    yaw_drift_deg_per_min: float = 0.5
    yaw_walk_deg_per_sqrt_s: float = 0.02
    walk_m_per_sqrt_m: float = 0.01
    walk_m_per_sqrt_s: float = 0.002
    jump_interval_s: float = 0.0
    random_frame: bool = True

    def to_dict(self) -> dict:
        return asdict(self)


# "arkit-typical" matches the reference scenario's [vio] block (design.md 6.1); "poor" is a phone in bad
# light / fast motion; "none" keeps only the random VIO frame (perfect odometry).
VIO_PRESETS: dict[str, VioErrorModel] = {
    "none": VioErrorModel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "arkit-typical": VioErrorModel(),
    "poor": VioErrorModel(
        scale_error_std=0.03,
        yaw_drift_deg_per_min=3.0,
        yaw_walk_deg_per_sqrt_s=0.1,
        walk_m_per_sqrt_m=0.03,
        walk_m_per_sqrt_s=0.01,
        jump_interval_s=60.0,
    ),
}


def vio_preset(name: str) -> VioErrorModel:
    try:
        return VIO_PRESETS[name]
    except KeyError:
        raise DatasetError(f"unknown VIO preset {name!r}; choose one of {', '.join(VIO_PRESETS)}") from None


def _yaw_quat(psi: np.ndarray) -> np.ndarray:
    half = 0.5 * np.asarray(psi, dtype=float)
    z = np.zeros_like(half)
    return np.stack([z, np.sin(half), z, np.cos(half)], axis=-1)


def _rotate_y(v: np.ndarray, psi: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], -s * v[:, 0] + c * v[:, 2]], axis=1)


def synthesize_node_vio(
    t: np.ndarray, position: np.ndarray, orientation: np.ndarray, model: VioErrorModel, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """VIO poses of one node from its ground truth.

    ``t`` (N,) s increasing, ``position`` (N,3) m and ``orientation`` (N,4) in the y-up world frame.
    Returns (position (N,3), orientation (N,4)) in the node's own VIO frame (starts at the origin).
    """
    n = len(t)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 4))
    frame_yaw = rng.uniform(0.0, 2.0 * np.pi) if model.random_frame else 0.0
    scale = 1.0 + model.scale_error_std * rng.standard_normal()
    yaw_rate = np.deg2rad(model.yaw_drift_deg_per_min) / 60.0 * rng.standard_normal()
    dt = np.diff(t, prepend=t[0])
    step = np.diff(position, axis=0, prepend=position[:1])
    path = np.linalg.norm(step, axis=1)
    yaw_walk = np.cumsum(np.deg2rad(model.yaw_walk_deg_per_sqrt_s) * np.sqrt(dt) * rng.standard_normal(n))
    psi = frame_yaw + yaw_rate * (t - t[0]) + yaw_walk
    walk_sigma = np.sqrt(model.walk_m_per_sqrt_m**2 * path + model.walk_m_per_sqrt_s**2 * dt)
    noise = walk_sigma[:, None] * rng.standard_normal((n, 3))
    increments = _rotate_y(scale * step, psi) + noise
    if model.jump_interval_s > 0:
        jumps = rng.random(n) < dt / model.jump_interval_s
        k = int(jumps.sum())
        if k:
            heading = rng.uniform(0, 2 * np.pi, k)
            size = rng.uniform(0.2, 1.0, k)
            increments[jumps, 0] += size * np.cos(heading)
            increments[jumps, 2] += size * np.sin(heading)
    vio_pos = np.cumsum(increments, axis=0)
    vio_q = normalize_quats(quat_multiply(_yaw_quat(psi), orientation))
    return vio_pos, vio_q


def synthesize_vio(
    groundtruth: PoseTable, nodes: list[str], model: VioErrorModel, rng: np.random.Generator
) -> PoseTable:
    """VIO table for ``nodes`` (in that order, each drawing from ``rng`` in turn) from the ground truth."""
    ts, ids, ps, qs = [], [], [], []
    for node in nodes:
        gt = groundtruth.for_node(node)
        if len(gt) == 0:
            raise DatasetError(f"cannot synthesize VIO for {node}: it has no ground truth")
        p, q = synthesize_node_vio(gt.t, gt.position, gt.orientation, model, rng)
        ts.append(gt.t)
        ids.append(np.full(len(gt), node, dtype=object))
        ps.append(p)
        qs.append(q)
    return sort_poses(np.concatenate(ts), np.concatenate(ids), np.concatenate(ps), np.concatenate(qs))


def sort_poses(t: np.ndarray, node: np.ndarray, position: np.ndarray, orientation: np.ndarray) -> PoseTable:
    """A PoseTable sorted by time (stable, so each node's order is kept)."""
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], node[order].astype(object), position[order], orientation[order])
