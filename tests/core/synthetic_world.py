"""A small synthetic world for estimator tests: trajectories, VIO with drift, ranges with noise.

World frame y up. Each node's VIO frame is its start pose (position, heading) plus an arbitrary extra
rigid yaw/translation (``frame_yaw``/``frame_offset``); VIO = world pose in that frame plus drift.
Independent of ``locar.sim`` on purpose (the tests must not depend on the simulator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def quat_from_yaw_pitch(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """(qx, qy, qz, qw) of R_y(yaw) @ R_x(pitch)."""
    qy = np.array([0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)])
    qx = np.array([math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2)])
    return quat_mul(qy, qx)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass
class Node:
    id: str
    t: np.ndarray              # (N,) s
    position: np.ndarray       # (N, 3) world
    yaw: np.ndarray            # (N,) world heading of the device
    static: bool = False
    frame_yaw: float = 0.0     # extra yaw of the VIO frame
    frame_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    drift_pos: np.ndarray | None = None  # (N, 3) additive VIO position drift (VIO frame)
    drift_yaw: np.ndarray | None = None  # (N,) VIO yaw drift

    def vio(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) positions and (N,4) quaternions in the node's own VIO frame."""
        yaw0 = self.yaw[0] + self.frame_yaw
        r0t = rot_y(-yaw0)
        dyaw = np.zeros(len(self.t)) if self.drift_yaw is None else self.drift_yaw
        rel = self.position - self.position[0]
        pos = np.empty_like(self.position)
        quats = np.empty((len(self.t), 4))
        # Yaw drift rotates the increments progressively.
        p = np.zeros(3)
        for i in range(len(self.t)):
            if i > 0:
                step = rel[i] - rel[i - 1]
                p = p + rot_y(dyaw[i]) @ (r0t @ step)
            pos[i] = p
            quats[i] = quat_from_yaw_pitch(self.yaw[i] - yaw0 + dyaw[i], 0.1 * math.sin(0.7 * self.t[i]))
        if self.drift_pos is not None:
            pos = pos + self.drift_pos
        pos = pos + self.frame_offset
        return pos, quats


def loop_trajectory(t: np.ndarray, center, radius: float, period: float, phase: float = 0.0, height: float = 1.3,
                    wobble: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    a = 2 * math.pi * t / period + phase
    r = radius * (1.0 + wobble * np.sin(3 * a))
    pos = np.stack([center[0] + r * np.cos(a), np.full_like(t, height), center[1] + r * np.sin(a)], axis=1)
    vel = np.gradient(pos, t, axis=0)
    # Device faces its walking direction: heading of the -z axis along the velocity.
    yaw = np.arctan2(-vel[:, 0], -vel[:, 2])
    return pos, yaw


def random_walk_drift(rng: np.random.Generator, n: int, dt: float, sigma_per_sqrt_s: float) -> np.ndarray:
    steps = rng.normal(0.0, sigma_per_sqrt_s * math.sqrt(dt), size=(n, 3))
    steps[:, 1] *= 0.2  # VIO is gravity aligned: little vertical drift
    return np.cumsum(steps, axis=0)


@dataclass
class World:
    display: str
    nodes: dict[str, Node]
    range_sigma: float = 0.1
    range_rate_hz: float = 4.0
    duration: float = 60.0

    def events(self, rng: np.random.Generator, vio_every: int = 1) -> list[tuple]:
        """Sorted events: ("vio", t, node, pos, quat) for mobile nodes and ("range", t, peer, dist)."""
        out: list[tuple] = []
        for node in self.nodes.values():
            if node.static:
                continue
            pos, quats = node.vio()
            for i in range(0, len(node.t), vio_every):
                out.append(("vio", float(node.t[i]), node.id, pos[i], quats[i]))
        disp = self.nodes[self.display]
        peers = [n for n in self.nodes if n != self.display]
        dt = 1.0 / (self.range_rate_hz * len(peers))
        t = 0.05
        j = 0
        while t < self.duration - 0.1:
            peer = self.nodes[peers[j % len(peers)]]
            i = min(int(round(t / (disp.t[1] - disp.t[0]))), len(disp.t) - 1)
            pi = min(i, len(peer.t) - 1)
            d = float(np.linalg.norm(peer.position[pi] - disp.position[i]))
            out.append(("range", float(disp.t[i]) + 1e-4, peer.id, max(0.0, d + rng.normal(0.0, self.range_sigma))))
            j += 1
            t += dt
        out.sort(key=lambda e: (e[1], 0 if e[0] == "vio" else 1, e[2]))
        return out

    def ranges_between(self, rng: np.random.Generator, a: str, b: str, rate_hz: float) -> list[tuple]:
        """("between", t, a, b, distance) events: ranges between two nodes at ``rate_hz``, LOS noise."""
        na, nb = self.nodes[a], self.nodes[b]
        dt_grid = na.t[1] - na.t[0]
        out = []
        for t in np.arange(0.07, self.duration - 0.1, 1.0 / rate_hz):
            i = min(int(round(t / dt_grid)), len(na.t) - 1)
            d = float(np.linalg.norm(na.position[i] - nb.position[min(i, len(nb.t) - 1)]))
            out.append(("between", float(na.t[i]) + 2e-4, a, b, max(0.0, d + rng.normal(0.0, self.range_sigma))))
        return out

    def truth_camera(self, peer: str, t: float) -> np.ndarray:
        """Peer in the display's true camera frame at time t."""
        disp = self.nodes[self.display]
        i = min(int(round(t / (disp.t[1] - disp.t[0]))), len(disp.t) - 1)
        target = self.nodes[peer]
        pi = min(i, len(target.t) - 1)
        pitch = 0.1 * math.sin(0.7 * disp.t[i])
        r = quat_to_matrix(quat_from_yaw_pitch(disp.yaw[i], pitch))
        return r.T @ (target.position[pi] - disp.position[i])


def feed(loc, events, until: float | None = None) -> None:
    for e in events:
        if until is not None and e[1] > until:
            break
        if e[0] == "vio":
            loc.add_vio(e[2], e[1], e[3], e[4])
        elif e[0] == "between":  # ("between", t, a, b, distance): a range between two peers
            loc.add_range_between(e[2], e[3], e[1], e[4])
        else:
            loc.add_range(e[2], e[1], e[3])


def static_node(node_id: str, t: np.ndarray, position) -> Node:
    pos = np.tile(np.asarray(position, dtype=float), (len(t), 1))
    return Node(node_id, t, pos, np.zeros(len(t)), static=True)


def mobile_loop(node_id: str, t: np.ndarray, center, radius: float, period: float, phase: float = 0.0,
                height: float = 1.3, frame_yaw: float = 0.0, frame_offset=(0.0, 0.0, 0.0), wobble: float = 0.0) -> Node:
    pos, yaw = loop_trajectory(t, center, radius, period, phase, height, wobble)
    return Node(node_id, t, pos, yaw, frame_yaw=frame_yaw, frame_offset=np.asarray(frame_offset, dtype=float))
