"""The simulated multi-floor office: floor plan, line-of-sight query and navigation graph.

World frame (SDK convention): x across the width, z across the depth, **+y up**; floor ``f`` spans
``y in [f * floor_height, (f + 1) * floor_height)``. Every floor has the same plan:

- ``office`` layout: one corridor along x through the middle; on each side a band of rooms split into
  columns (``room_width_m``), each column a front room (door to the corridor) and a back room (door to
  the front room). Two stairwells (concrete walls) take the front room of the first column north of the
  corridor and of the last column south of it. Interior walls are drywall, a share of them concrete;
  the outer walls are concrete; floors are separated by concrete slabs.
- ``open`` layout: the same regions without interior walls, except the two stairwells.

Walls are vertical 2D segments per floor (door openings are gaps between segments). The plan is also a
set of axis-aligned rectangular *regions* (rooms, corridor, stairwells) whose walls lie on their
boundaries only, so a straight segment between two points of one region never crosses a wall; portals
(door openings, open boundaries) link regions. The navigation graph is built from that: waypoints inside
each region, an approach point on each side of every portal, and stair nodes linking floors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from locar.errors import ScenarioError
from locar.sim.scenario import BuildingSpec

log = logging.getLogger(__name__)

DRYWALL = 0
CONCRETE = 1
MATERIALS = ("drywall", "concrete")

REGION_KINDS = ("corridor", "room", "stair")

_DOOR_WIDTH_M = 1.0
_MARGIN_M = 0.6  # walkers and tags keep this far from every wall (shoulders, furniture)
_WAYPOINT_SPACING_M = 3.0
_EPS = 1e-6
# Walk-graph nodes a building may have: its all-pairs route table takes 12 n^2 bytes (6000: 0.4 GB, about
# 10 s to build). The reference building has 729.
MAX_GRAPH_NODES = 6000


@dataclass(frozen=True)
class Region:
    """An axis-aligned walkable rectangle on one floor: x in [x0, x1], z in [z0, z1] (metres)."""

    floor: int
    kind: str
    x0: float
    z0: float
    x1: float
    z1: float

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.z1 - self.z0)

    def contains(self, x: float, z: float, margin: float = 0.0) -> bool:
        return self.x0 + margin - _EPS <= x <= self.x1 - margin + _EPS and self.z0 + margin - _EPS <= z <= self.z1 - margin + _EPS


@dataclass(frozen=True)
class Crossings:
    """What a straight radio path crosses: per query, counts of drywall walls, concrete walls, slabs."""

    drywall: np.ndarray  # (M,) int
    concrete: np.ndarray  # (M,) int
    slabs: np.ndarray  # (M,) int

    @property
    def walls(self) -> np.ndarray:
        return self.drywall + self.concrete

    @property
    def obstructed(self) -> np.ndarray:
        return (self.walls + self.slabs) > 0


class Building:
    """A floor plan with walls (per floor), regions, portals and a navigation graph.

    Wall arrays (length W): ``wall_floor`` int, ``wall_a``/``wall_b`` (W, 2) endpoints as (x, z),
    ``wall_material`` in {DRYWALL, CONCRETE}.
    """

    def __init__(self, spec: BuildingSpec) -> None:
        self.spec = spec
        self.floors = spec.floors
        self.floor_height = spec.floor_height_m
        self.width = spec.width_m
        self.depth = spec.depth_m
        rng = np.random.default_rng(spec.layout_seed)
        walls, regions = _office_plan(spec, rng)
        self.regions: tuple[Region, ...] = tuple(regions)
        wf, wa, wb, wm = [], [], [], []
        for floor in range(self.floors):
            for (ax, az, bx, bz, mat) in walls:
                wf.append(floor)
                wa.append((ax, az))
                wb.append((bx, bz))
                wm.append(mat)
        self.wall_floor = np.asarray(wf, dtype=np.int64)
        self.wall_a = np.asarray(wa, dtype=float).reshape(-1, 2)
        self.wall_b = np.asarray(wb, dtype=float).reshape(-1, 2)
        self.wall_material = np.asarray(wm, dtype=np.int64)
        self._build_graph()

    # ------------------------------------------------------------------ geometry queries
    def floor_of(self, y: np.ndarray) -> np.ndarray:
        """Floor index (clipped to the building) of heights ``y`` (m)."""
        return np.clip(np.floor(np.asarray(y, dtype=float) / self.floor_height), 0, self.floors - 1).astype(np.int64)

    def segment_hits(self, p: np.ndarray, q: np.ndarray, *, chunk: int = 8192) -> np.ndarray:
        """Which walls each 3D segment p->q crosses: (M, W) bool.

        A wall of floor f is hit when the 2D segments intersect and the segment's height at the
        intersection lies within floor f's band (walls are vertical and one floor high).
        """
        p = np.atleast_2d(np.asarray(p, dtype=float))
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.zeros((p.shape[0], self.wall_floor.size), dtype=bool)
        for s in range(0, p.shape[0], chunk):
            out[s : s + chunk] = self._hits_chunk(p[s : s + chunk], q[s : s + chunk])
        return out

    def _hits_chunk(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        ax, az = self.wall_a[:, 0], self.wall_a[:, 1]
        ex, ez = self.wall_b[:, 0] - ax, self.wall_b[:, 1] - az
        px, pz, py = p[:, 0:1], p[:, 2:3], p[:, 1:2]
        dx, dz, dy = q[:, 0:1] - px, q[:, 2:3] - pz, q[:, 1:2] - py
        denom = dx * ez - dz * ex
        apx, apz = ax - px, az - pz
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (apx * ez - apz * ex) / denom  # along p->q
            v = (apx * dz - apz * dx) / denom  # along the wall
            hit = (np.abs(denom) > 1e-12) & (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)
            y_at = py + u * dy
        floor_at = np.floor(np.where(hit, y_at, -1.0) / self.floor_height)
        return hit & (floor_at == self.wall_floor)

    def crossings(self, p: np.ndarray, q: np.ndarray) -> Crossings:
        """Line-of-sight query between 3D points p (M, 3) and q (M, 3), world frame, metres.

        Returns walls crossed by material and slabs crossed (the floor-index difference). Same test as
        :meth:`segment_hits` (which returns the full hit matrix), as a numba loop: no (M, W) temporaries.
        """
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(p, dtype=float)))
        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=float)))
        dry, con = _count_crossings(p, q, self.wall_a, self.wall_b, self.wall_floor, self.wall_material, self.floor_height)
        slabs = np.abs(self.floor_of(p[:, 1]) - self.floor_of(q[:, 1]))
        return Crossings(dry, con, slabs)

    def region_index_at(self, x: float, y: float, z: float) -> int:
        """Index of the region containing a point (-1 if none)."""
        floor = int(self.floor_of(np.array([y]))[0])
        for k, r in enumerate(self.regions):
            if r.floor == floor and r.contains(x, z):
                return k
        return -1

    def random_point(self, region_index: int, rng: np.random.Generator, margin: float = _MARGIN_M) -> np.ndarray:
        """Uniform point in a region, ``margin`` from its walls, at the floor's base height."""
        r = self.regions[region_index]
        m = min(margin, 0.45 * (r.x1 - r.x0), 0.45 * (r.z1 - r.z0))
        return np.array([rng.uniform(r.x0 + m, r.x1 - m), r.floor * self.floor_height, rng.uniform(r.z0 + m, r.z1 - m)])

    def walkable_regions(self, floors: int | None = None) -> np.ndarray:
        """Indices of regions people go to (rooms and corridors, not stairwells) on the lowest floors."""
        floors = self.floors if floors is None else floors
        return np.array([k for k, r in enumerate(self.regions) if r.kind != "stair" and r.floor < floors], dtype=np.int64)

    # ------------------------------------------------------------------ navigation graph
    def _build_graph(self) -> None:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import shortest_path

        h = self.floor_height
        nodes: list[tuple[float, float, float]] = []
        node_region: list[int] = []  # region of the node (-1: portal point, on a boundary)
        region_nodes: list[list[int]] = [[] for _ in self.regions]
        edges: list[tuple[int, int, float]] = []

        def add_node(x: float, y: float, z: float, region: int) -> int:
            nodes.append((x, y, z))
            node_region.append(region)
            if region >= 0:
                region_nodes[region].append(len(nodes) - 1)
            return len(nodes) - 1

        for k, r in enumerate(self.regions):
            y = r.floor * h
            for x in _grid(r.x0, r.x1):
                for z in _grid(r.z0, r.z1):
                    add_node(x, y, z, k)
        # portals: open stretches of boundaries shared by two regions of one floor
        self.portals: list[tuple[int, int, np.ndarray]] = []
        for (ka, kb, point, normal) in _portals(self.regions, self.wall_a, self.wall_b, self.wall_floor):
            y = self.regions[ka].floor * h
            p = add_node(point[0], y, point[1], -1)
            a = add_node(point[0] - normal[0] * _MARGIN_M, y, point[1] - normal[1] * _MARGIN_M, ka)
            b = add_node(point[0] + normal[0] * _MARGIN_M, y, point[1] + normal[1] * _MARGIN_M, kb)
            edges += [(a, p, _MARGIN_M), (p, b, _MARGIN_M)]
            self.portals.append((ka, kb, np.array([point[0], y, point[1]])))
        # stairs: the stairwell of floor f joins the one above through a landing half a floor up
        stair_cost = 2.0  # climbing is slower than walking; also keeps stairs for floor changes
        for k, r in enumerate(self.regions):
            if r.kind != "stair" or r.floor + 1 >= self.floors:
                continue
            above = next(j for j, s in enumerate(self.regions) if s.kind == "stair" and s.floor == r.floor + 1
                         and abs(s.x0 - r.x0) < _EPS and abs(s.z0 - r.z0) < _EPS)
            cx = 0.5 * (r.x0 + r.x1)
            z_near, z_far = _stair_ends(r, self.depth)
            low = add_node(cx, r.floor * h, z_near, k)
            landing = add_node(cx, (r.floor + 0.5) * h, z_far, -1)
            high = add_node(cx, (r.floor + 1) * h, z_near, above)
            for a, b in ((low, landing), (landing, high)):
                edges.append((a, b, stair_cost * float(np.linalg.norm(np.subtract(nodes[a], nodes[b])))))
        if len(nodes) > MAX_GRAPH_NODES:  # refused before the pairs below (the edges alone take minutes)
            n = len(nodes)
            # the all-pairs route table would hold 12 n^2 bytes (the reference building: 729 nodes, 6 MB)
            raise ScenarioError("building", f"too large to simulate: {n} walk-graph nodes, at most {MAX_GRAPH_NODES} "
                                f"({12 * n * n / 2**30:.1f} GiB of routes); use fewer floors, smaller floors or more "
                                f"walls (open floors need the most nodes)")
        # every pair of nodes inside one (convex) region is joined by a straight corridor of air
        for members in region_nodes:
            for i, a in enumerate(members):
                for b in members[i + 1 :]:
                    edges.append((a, b, float(np.linalg.norm(np.subtract(nodes[a], nodes[b])))))
        self.node_xyz = np.asarray(nodes, dtype=float)
        self.node_region = np.asarray(node_region, dtype=np.int64)
        self.region_nodes = tuple(np.asarray(m, dtype=np.int64) for m in region_nodes)
        n = len(nodes)
        e = np.asarray(edges, dtype=float)
        graph = coo_matrix((np.r_[e[:, 2], e[:, 2]], (np.r_[e[:, 0], e[:, 1]].astype(int), np.r_[e[:, 1], e[:, 0]].astype(int))), shape=(n, n)).tocsr()
        self.edges = e[:, :2].astype(np.int64)
        self._dist, self._pred = shortest_path(graph, method="D", directed=False, return_predecessors=True)
        log.debug("building: %d regions, %d walls, %d graph nodes", len(self.regions), self.wall_floor.size, n)

    def route(self, start: np.ndarray, start_region: int, goal: np.ndarray, goal_region: int) -> np.ndarray:
        """Shortest walkable polyline from ``start`` (in region ``start_region``) to ``goal``: (K, 3)
        points at floor-base height (y = floor * floor_height, ramps on stairs), endpoints included."""
        start = np.asarray(start, dtype=float)
        goal = np.asarray(goal, dtype=float)
        if start_region == goal_region:
            return np.vstack([start, goal])
        sa = self.region_nodes[start_region]
        gb = self.region_nodes[goal_region]
        cost = (np.linalg.norm(self.node_xyz[sa] - start, axis=1)[:, None] + self._dist[np.ix_(sa, gb)]
                + np.linalg.norm(self.node_xyz[gb] - goal, axis=1)[None, :])
        i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
        if not np.isfinite(cost[i, j]):
            raise ValueError(f"no route between regions {start_region} and {goal_region}")
        a, b = int(sa[i]), int(gb[j])
        chain = [b]
        while chain[-1] != a:
            chain.append(int(self._pred[a, chain[-1]]))
        chain.reverse()
        return np.vstack([start, self.node_xyz[chain], goal])

    # ------------------------------------------------------------------ placement helpers
    def beacon_positions(self, count: int, height_m: float, floors: int | None = None) -> np.ndarray:
        """``count`` beacon positions spread over the floors (round robin) and, per floor, far apart:
        greedy k-centre over the centres of the rooms on the corridor (corridor points too if there are
        not enough), starting at the candidate farthest from the floor's centre (three beacons make a
        wide triangle across both sides of the corridor), mirrored through the centre on odd floors so
        that the floors' beacons are not stacked. Deterministic from the plan. (count, 3)."""
        floors = self.floors if floors is None else floors
        out = []
        per_floor = [count // floors + (1 if f < count % floors else 0) for f in range(floors)]
        for f, n in enumerate(per_floor):
            if n == 0:
                continue
            corridors = [r for r in self.regions if r.floor == f and r.kind == "corridor"]
            # rooms opening on the corridor: beacons there see the corridor (and through it much of the
            # floor); back rooms would leave most of the floor behind two walls
            cands = [[0.5 * (r.x0 + r.x1), 0.5 * (r.z0 + r.z1)] for r in self.regions if r.floor == f and r.kind == "room"
                     and any(abs(r.z1 - c.z0) < _EPS or abs(r.z0 - c.z1) < _EPS for c in corridors)]
            if len(cands) < n:
                for c in corridors:
                    cz = 0.5 * (c.z0 + c.z1)
                    cands += [[x, cz] for x in np.linspace(c.x0 + 2.0, c.x1 - 2.0, 5)]
            pts = np.asarray(cands, dtype=float)
            if f % 2 == 1:
                pts = np.array([self.width, self.depth]) - pts  # point-mirrored plan: candidates stay valid
            centre = np.array([0.5 * self.width, 0.5 * self.depth])
            chosen = [int(np.argmax(np.linalg.norm(pts - centre, axis=1)))]
            while len(chosen) < min(n, len(pts)):
                d = np.min(np.linalg.norm(pts[:, None, :] - pts[chosen][None, :, :], axis=2), axis=1)
                chosen.append(int(np.argmax(d)))
            for k in chosen:
                out.append((pts[k, 0], f * self.floor_height + height_m, pts[k, 1]))
        return np.asarray(out, dtype=float).reshape(-1, 3)

    @cached_property
    def summary(self) -> dict:
        return {
            "floors": self.floors,
            "floor_height_m": float(self.floor_height),
            "regions": len(self.regions),
            "walls_per_floor": int(self.wall_floor.size // self.floors),
            "concrete_walls_per_floor": int((self.wall_material == CONCRETE).sum() // self.floors),
            "graph_nodes": int(self.node_xyz.shape[0]),
        }


@njit(cache=True)
def _count_crossings(p, q, wall_a, wall_b, wall_floor, wall_material, floor_height):
    m = p.shape[0]
    dry = np.zeros(m, dtype=np.int64)
    con = np.zeros(m, dtype=np.int64)
    for k in range(m):
        px, py, pz = p[k, 0], p[k, 1], p[k, 2]
        dx, dy, dz = q[k, 0] - px, q[k, 1] - py, q[k, 2] - pz
        for w in range(wall_floor.size):
            ax, az = wall_a[w, 0], wall_a[w, 1]
            ex, ez = wall_b[w, 0] - ax, wall_b[w, 1] - az
            denom = dx * ez - dz * ex
            if abs(denom) <= 1e-12:
                continue
            apx, apz = ax - px, az - pz
            u = (apx * ez - apz * ex) / denom
            if u < 0.0 or u > 1.0:
                continue
            v = (apx * dz - apz * dx) / denom
            if v < 0.0 or v > 1.0:
                continue
            if np.floor((py + u * dy) / floor_height) != wall_floor[w]:
                continue
            if wall_material[w] == 1:
                con[k] += 1
            else:
                dry[k] += 1
    return dry, con


def _grid(lo: float, hi: float) -> np.ndarray:
    """Waypoint coordinates across [lo, hi], ``_MARGIN_M`` from both ends, about 3 m apart."""
    a, b = lo + _MARGIN_M, hi - _MARGIN_M
    if b <= a:
        return np.array([0.5 * (lo + hi)])
    n = max(1, int(round((b - a) / _WAYPOINT_SPACING_M)) + 1)
    return np.linspace(a, b, n) if n > 1 else np.array([0.5 * (a + b)])


def _stair_ends(r: Region, depth: float) -> tuple[float, float]:
    """z of the stairwell's door-side end and far end (the flights run along z)."""
    door_side_is_z0 = r.z0 > 0.5 * depth  # north stairwell: the corridor is at its z0 side
    near = r.z0 + 1.2 if door_side_is_z0 else r.z1 - 1.2
    far = r.z1 - 1.0 if door_side_is_z0 else r.z0 + 1.0
    return near, far


def _office_plan(spec: BuildingSpec, rng: np.random.Generator) -> tuple[list[tuple], list[Region]]:
    """Walls (ax, az, bx, bz, material) of one floor and the regions of every floor."""
    W, D, c = spec.width_m, spec.depth_m, spec.corridor_width_m
    open_plan = spec.layout == "open"
    zc0, zc1 = 0.5 * (D - c), 0.5 * (D + c)
    n_cols = max(2, int(round(W / spec.room_width_m)))
    edges = np.linspace(0.0, W, n_cols + 1)
    jitter = rng.uniform(-0.15, 0.15, n_cols - 1) * (W / n_cols)
    edges[1:-1] += jitter
    walls: list[tuple] = []

    def material(force_concrete: bool = False) -> int:
        if force_concrete:
            return CONCRETE
        return CONCRETE if rng.random() < spec.concrete_wall_fraction else DRYWALL

    def wall_with_door(a: tuple[float, float], b: tuple[float, float], door_at: float | None, mat: int) -> None:
        """A straight wall a->b (axis-aligned) with a door gap centred ``door_at`` along it."""
        (ax, az), (bx, bz) = a, b
        length = abs(bx - ax) + abs(bz - az)
        if door_at is None:
            walls.append((ax, az, bx, bz, mat))
            return
        ux, uz = (bx - ax) / length, (bz - az) / length
        s0, s1 = door_at - 0.5 * _DOOR_WIDTH_M, door_at + 0.5 * _DOOR_WIDTH_M
        walls.append((ax, az, ax + ux * s0, az + uz * s0, mat))
        walls.append((ax + ux * s1, az + uz * s1, bx, bz, mat))

    # outer walls
    for a, b in (((0, 0), (W, 0)), ((W, 0), (W, D)), ((W, D), (0, D)), ((0, D), (0, 0))):
        walls.append((float(a[0]), float(a[1]), float(b[0]), float(b[1]), CONCRETE))
    regions_one_floor: list[tuple[str, float, float, float, float]] = [("corridor", 0.0, zc0, W, zc1)]
    for band in ("south", "north"):
        band_depth = zc0 if band == "south" else D - zc1
        for col in range(n_cols):
            x0, x1 = float(edges[col]), float(edges[col + 1])
            stair = (band == "north" and col == 0) or (band == "south" and col == n_cols - 1)
            front_depth = 7.0 if stair else band_depth * rng.uniform(0.45, 0.6)
            front_depth = min(front_depth, band_depth - 2.5)
            if band == "south":
                zf0, zf1, zb0, zb1 = zc0 - front_depth, zc0, 0.0, zc0 - front_depth
                corridor_line, split_line = zc0, zc0 - front_depth
            else:
                zf0, zf1, zb0, zb1 = zc1, zc1 + front_depth, zc1 + front_depth, D
                corridor_line, split_line = zc1, zc1 + front_depth
            regions_one_floor.append(("stair" if stair else "room", x0, zf0, x1, zf1))
            regions_one_floor.append(("room", x0, zb0, x1, zb1))
            width = x1 - x0
            door1 = rng.uniform(0.9, width - 0.9) if not stair else 0.5 * width
            door2 = rng.uniform(0.9, width - 0.9)
            if stair or not open_plan:
                wall_with_door((x0, corridor_line), (x1, corridor_line), door1, material(stair))
                wall_with_door((x0, split_line), (x1, split_line), door2, material(stair))
            # column separator (right side of this column), no door: rooms open to the corridor only
            if col < n_cols - 1:
                nxt_stair = (band == "south" and col + 1 == n_cols - 1)
                z_front = (zf0, zf1)
                z_back = (zb0, zb1)
                if not open_plan or stair or nxt_stair:
                    walls.append((x1, z_front[0], x1, z_front[1], material(stair or nxt_stair)))
                if not open_plan:
                    walls.append((x1, z_back[0], x1, z_back[1], material()))
    regions: list[Region] = []
    for floor in range(spec.floors):
        for kind, x0, z0, x1, z1 in regions_one_floor:
            regions.append(Region(floor, kind, x0, z0, x1, z1))
    return walls, regions


def _portals(regions, wall_a, wall_b, wall_floor):
    """Open stretches of boundaries shared by two regions on one floor.

    Yields (region_a, region_b, (x, z) portal centre, unit normal from a into b). Long open stretches
    get a portal every ~3 m; a door gap gets one in its middle.
    """
    floor0 = wall_floor == 0
    wa, wb = wall_a[floor0], wall_b[floor0]
    for ia, a in enumerate(regions):
        for ib in range(ia + 1, len(regions)):
            b = regions[ib]
            if a.floor != b.floor:
                continue
            for axis in (0, 1):  # 0: shared line x = const, 1: z = const
                lo_a, hi_a = (a.x0, a.x1) if axis == 0 else (a.z0, a.z1)
                lo_b, hi_b = (b.x0, b.x1) if axis == 0 else (b.z0, b.z1)
                if abs(hi_a - lo_b) < _EPS:
                    line, normal_sign = hi_a, 1.0
                elif abs(hi_b - lo_a) < _EPS:
                    line, normal_sign = lo_a, -1.0
                else:
                    continue
                o_a = (a.z0, a.z1) if axis == 0 else (a.x0, a.x1)
                o_b = (b.z0, b.z1) if axis == 0 else (b.x0, b.x1)
                s0, s1 = max(o_a[0], o_b[0]), min(o_a[1], o_b[1])
                if s1 - s0 < _DOOR_WIDTH_M - _EPS:
                    continue
                # walls lying on this line cover parts of [s0, s1]
                on_line = (np.abs(wa[:, axis] - line) < _EPS) & (np.abs(wb[:, axis] - line) < _EPS)
                covered = sorted((min(p[1 - axis], q[1 - axis]), max(p[1 - axis], q[1 - axis])) for p, q in zip(wa[on_line], wb[on_line]))
                free, cursor = [], s0
                for c0, c1 in covered:
                    if c1 <= cursor or c0 >= s1:
                        continue
                    if c0 > cursor:
                        free.append((cursor, min(c0, s1)))
                    cursor = max(cursor, c1)
                if cursor < s1:
                    free.append((cursor, s1))
                for f0, f1 in free:
                    length = f1 - f0
                    if length < _DOOR_WIDTH_M - 1e-3:
                        continue
                    if length <= 2 * _MARGIN_M + _DOOR_WIDTH_M:
                        centres = [0.5 * (f0 + f1)]
                    else:
                        n = max(1, int(length // _WAYPOINT_SPACING_M))
                        centres = list(np.linspace(f0 + _MARGIN_M + 0.5, f1 - _MARGIN_M - 0.5, n)) if n > 1 else [0.5 * (f0 + f1)]
                    for s in centres:
                        point = (line, s) if axis == 0 else (s, line)
                        normal = (normal_sign, 0.0) if axis == 0 else (0.0, normal_sign)
                        yield ia, ib, point, normal
