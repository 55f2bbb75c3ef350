"""In-memory form of a recording (design.md 6.2), shared by the simulator, importers, servers and eval.

Arrays are column-oriented numpy arrays, so millions of VIO rows stay cheap. Frames follow the SDK
convention once loaded: +y up (ARKit). A recording read from a ``up_axis = "z"`` directory has already
been rotated by the reader; ``Recording.up_axis`` therefore always reads ``"y"`` in memory, and
``source_up_axis`` remembers what the files declared.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from locar.errors import LocarInputError

NodeKind = Literal["mobile", "static", "beacon"]
NODE_KINDS: tuple[str, ...] = ("mobile", "static", "beacon")


@dataclass(frozen=True)
class NodeInfo:
    """A node declared in ``meta.toml``.

    ``position`` (world frame, metres, y up in memory) is set only for beacons.
    ``scored`` is False for nodes kept as peers but excluded from scoring (no ground truth).
    """

    id: str
    kind: NodeKind = "mobile"
    position: tuple[float, float, float] | None = None
    scored: bool = True


@dataclass(frozen=True)
class PoseTable:
    """Timestamped 6DoF poses: ``t`` (N,) s, ``node`` (N,) str, ``position`` (N,3) m,
    ``orientation`` (N,4) unit quaternions (qx, qy, qz, qw).

    Used for ``vio.csv`` (each node in its own VIO frame) and ``groundtruth.csv`` (world frame).
    Rows are sorted by time (stable), per-node order preserved.
    """

    t: np.ndarray
    node: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty() -> "PoseTable":
        return PoseTable(np.zeros(0), np.zeros(0, dtype=object), np.zeros((0, 3)), np.zeros((0, 4)))

    def for_node(self, node: str) -> "PoseTable":
        mask = self.node == node
        return PoseTable(self.t[mask], self.node[mask], self.position[mask], self.orientation[mask])

    def nodes(self) -> list[str]:
        return sorted(set(self.node.tolist()))


@dataclass(frozen=True)
class RangeTable:
    """Range samples: ``t`` (N,) s, ``initiator``/``responder`` (N,) str, ``range_m`` (N,) m.

    ``extras`` holds optional per-row columns (e.g. ``rssi_dbm``), each an (N,) float array.
    """

    t: np.ndarray
    initiator: np.ndarray
    responder: np.ndarray
    range_m: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty() -> "RangeTable":
        e = np.zeros(0, dtype=object)
        return RangeTable(np.zeros(0), e, e.copy(), np.zeros(0))


@dataclass(frozen=True)
class Recording:
    """A whole recording: nodes, VIO, ranges, ground truth, all on one clock (seconds)."""

    name: str
    nodes: tuple[NodeInfo, ...]
    vio: PoseTable
    ranges: RangeTable
    groundtruth: PoseTable
    up_axis: Literal["y"] = "y"
    source_up_axis: Literal["y", "z"] = "y"
    meta: dict = field(default_factory=dict)

    def node(self, node_id: str) -> NodeInfo:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    @property
    def node_ids(self) -> list[str]:
        return [n.id for n in self.nodes]

    def ids_of_kind(self, kind: str) -> list[str]:
        return [n.id for n in self.nodes if n.kind == kind]

    def without_nodes(self, node_ids) -> "Recording":
        """The same recording as if ``node_ids`` had never been there: their declarations, VIO and ground
        truth rows and every range they took part in are gone; the rest is untouched (rows keep their
        order, so the other nodes' data is bit-identical). Raises LocarInputError naming an unknown id."""
        drop = set(node_ids)
        unknown = sorted(drop - set(self.node_ids))
        if unknown:
            raise LocarInputError("node_ids", f"unknown node(s) {', '.join(unknown)}; the recording has {', '.join(self.node_ids)}")
        if not drop:
            return self

        def keep_poses(p: PoseTable) -> PoseTable:
            m = ~np.isin(p.node, list(drop))
            return PoseTable(p.t[m], p.node[m], p.position[m], p.orientation[m])

        r = self.ranges
        m = ~(np.isin(r.initiator, list(drop)) | np.isin(r.responder, list(drop)))
        ranges = RangeTable(r.t[m], r.initiator[m], r.responder[m], r.range_m[m], {k: v[m] for k, v in r.extras.items()})
        return replace(
            self, nodes=tuple(n for n in self.nodes if n.id not in drop), vio=keep_poses(self.vio), ranges=ranges,
            groundtruth=keep_poses(self.groundtruth),
        )

    @property
    def duration_s(self) -> float:
        ts = [a for a in (self.vio.t, self.ranges.t, self.groundtruth.t) if a.size]
        if not ts:
            return 0.0
        return float(max(a.max() for a in ts) - min(a.min() for a in ts))

    @property
    def start_time(self) -> float:
        ts = [a.min() for a in (self.vio.t, self.ranges.t, self.groundtruth.t) if a.size]
        return float(min(ts)) if ts else 0.0
