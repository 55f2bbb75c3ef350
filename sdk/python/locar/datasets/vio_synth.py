"""Synthesize VIO from ground truth where a dataset recorded none (``--synthesize-vio PRESET``).

The error model is the simulator's (:func:`locar.sim.vio.simulate_vio`, parameters
:class:`locar.sim.scenario.VioSpec`, documented in docs/simulator.md): a random VIO frame (yaw, origin),
scale error, yaw drift and random walk, position random walk per second and per metre, relocalization
jumps and tracking losses. Ground truth (any rate) is resampled onto the model's regular grid
(``rate_hz``, linear in position, normalized-linear in orientation); a node "moves" where its true
horizontal speed exceeds 5 cm/s. Rows lost to simulated tracking losses are not emitted, as in the
simulator. Every draw comes from the explicit ``numpy.random.Generator``: a seed fixes the result.

Presets: ``arkit-typical`` = the simulator's defaults (the reference scenario's VIO, calibrated so that
``vio-only`` lands near the paper's 2.5 m over 15 minutes); ``poor`` = 3x scale error, 6x yaw drift,
3x random walks, a jump a minute; ``none`` = perfect odometry in a random frame (no error terms).
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from locar.errors import DatasetError
from locar.io.model import PoseTable

MOVING_SPEED_MPS = 0.05


def vio_presets() -> dict:
    """Preset name -> :class:`locar.sim.scenario.VioSpec`."""
    from locar.sim.scenario import VioSpec

    typical = VioSpec()
    return {
        "none": replace(
            typical, scale_error_std=0.0, yaw_drift_deg_per_min=0.0, jump_interval_s=0.0,
            yaw_random_walk_deg_per_sqrt_min=0.0, position_random_walk_m_per_sqrt_s=0.0,
            velocity_bias_walk_m_per_s_per_sqrt_s=0.0, distance_noise_fraction=0.0,
            tracking_loss_interval_s=0.0, fast_motion_gain_per_mps=0.0,
        ),
        "arkit-typical": typical,
        "poor": replace(
            typical, scale_error_std=3 * typical.scale_error_std, yaw_drift_deg_per_min=6 * typical.yaw_drift_deg_per_min,
            jump_interval_s=60.0, yaw_random_walk_deg_per_sqrt_min=3 * typical.yaw_random_walk_deg_per_sqrt_min,
            position_random_walk_m_per_sqrt_s=3 * typical.position_random_walk_m_per_sqrt_s,
            distance_noise_fraction=3 * typical.distance_noise_fraction, tracking_loss_interval_s=60.0,
        ),
    }


VIO_PRESET_NAMES = ("arkit-typical", "poor", "none")


def vio_preset(name: str):
    presets = vio_presets()
    try:
        return presets[name]
    except KeyError:
        raise DatasetError(f"unknown VIO preset {name!r}; choose one of {', '.join(presets)}") from None


def spec_to_dict(spec) -> dict:
    return asdict(spec)


def _resample(t: np.ndarray, position: np.ndarray, orientation: np.ndarray, rate_hz: float):
    grid = np.arange(t[0], t[-1] + 0.5 / rate_hz, 1.0 / rate_hz)
    grid = grid[grid <= t[-1] + 1e-9]
    pos = np.stack([np.interp(grid, t, position[:, k]) for k in range(3)], axis=1)
    q = orientation.copy()
    for i in range(1, len(q)):  # one hemisphere, so component-wise interpolation is a valid nlerp
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    quat = np.stack([np.interp(grid, t, q[:, k]) for k in range(4)], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return grid, pos, quat


def synthesize_node_vio(t: np.ndarray, position: np.ndarray, orientation: np.ndarray, spec, rng: np.random.Generator):
    """VIO of one node from its ground truth: ``t`` (N,) s increasing, ``position`` (N,3) m, ``orientation``
    (N,4), y-up world. Returns (t (M,), position (M,3), orientation (M,4)) in the node's own VIO frame on
    the model's grid, tracking-loss rows removed."""
    from locar.sim.vio import simulate_vio

    if len(t) < 2:
        raise DatasetError("cannot synthesize VIO from fewer than two ground-truth poses")
    grid, pos, quat = _resample(t, position, orientation, spec.rate_hz)
    speed = np.r_[0.0, np.linalg.norm(np.diff(pos[:, [0, 2]], axis=0), axis=1) * spec.rate_hz]
    track = simulate_vio(grid, pos, quat, speed > MOVING_SPEED_MPS, spec, rng)
    ok = track.tracking
    return grid[ok], track.position[ok], track.orientation[ok]


def synthesize_vio(groundtruth: PoseTable, nodes: list[str], spec, rng: np.random.Generator) -> PoseTable:
    """VIO table for ``nodes`` (in that order, each drawing from ``rng`` in turn) from the ground truth."""
    ts, ids, ps, qs = [], [], [], []
    for node in nodes:
        gt = groundtruth.for_node(node)
        if len(gt) == 0:
            raise DatasetError(f"cannot synthesize VIO for {node}: it has no ground truth")
        node_rng = np.random.default_rng(rng.integers(2**63))
        t, p, q = synthesize_node_vio(gt.t, gt.position, gt.orientation, spec, node_rng)
        ts.append(t)
        ids.append(np.full(len(t), node, dtype=object))
        ps.append(p)
        qs.append(q)
    return sort_poses(np.concatenate(ts), np.concatenate(ids), np.concatenate(ps), np.concatenate(qs))


def sort_poses(t: np.ndarray, node: np.ndarray, position: np.ndarray, orientation: np.ndarray) -> PoseTable:
    """A PoseTable sorted by time (stable, so each node's order is kept)."""
    order = np.argsort(t, kind="stable")
    return PoseTable(t[order], node[order].astype(object), position[order], orientation[order])
