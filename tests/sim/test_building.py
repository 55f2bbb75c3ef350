import numpy as np
import pytest

from locar.sim import Building
from locar.sim.building import CONCRETE, DRYWALL
from locar.sim.scenario import BuildingSpec


def _room(building, floor=0, kind="room"):
    return next(r for r in building.regions if r.floor == floor and r.kind == kind)


def test_plan_has_the_reference_shape(building):
    assert building.floors == 3
    kinds = [r.kind for r in building.regions if r.floor == 0]
    assert kinds.count("corridor") == 1 and kinds.count("stair") == 2 and kinds.count("room") >= 8
    per_floor = building.wall_material[building.wall_floor == 0]
    assert (per_floor == DRYWALL).sum() > (per_floor == CONCRETE).sum() > 4
    # regions tile the floor: their areas add up to the footprint
    area = sum(r.area for r in building.regions if r.floor == 0)
    assert area == pytest.approx(building.width * building.depth)


def test_los_inside_one_room_crosses_nothing(building):
    r = _room(building)
    p = np.array([[r.x0 + 0.7, 1.3, r.z0 + 0.7]])
    q = np.array([[r.x1 - 0.7, 1.3, r.z1 - 0.7]])
    c = building.crossings(p, q)
    assert (c.drywall[0], c.concrete[0], c.slabs[0]) == (0, 0, 0)
    assert not c.obstructed[0]


def test_los_counts_walls_and_slabs(building):
    h = building.floor_height
    corridor = _room(building, kind="corridor")
    zmid = 0.5 * (corridor.z0 + corridor.z1)
    # from the corridor straight across the whole south band to the outside wall's inner face
    p = np.array([[10.0, 1.3, zmid], [10.0, 1.3, zmid], [10.0, 1.3, zmid]])
    q = np.array([[10.0, 1.3, 0.3], [10.0, 1.3 + h, zmid], [10.0, 1.3 + 2 * h, zmid]])
    c = building.crossings(p, q)
    assert c.walls[0] >= 2  # corridor wall + front/back partition (unless a door is in line)
    assert c.slabs.tolist() == [0, 1, 2]
    assert c.walls[1] == 0  # straight up: no wall, one slab


def test_los_wall_on_the_other_floor_is_not_counted(building):
    """A path that stays on floor 1 does not cross floor 0's walls, even above them."""
    h = building.floor_height
    p = np.array([[10.0, h + 1.0, 1.0]])
    q = np.array([[10.0, h + 1.0, building.depth - 1.0]])
    same = building.crossings(p, q).walls[0]
    below = building.crossings(p - [0, h, 0], q - [0, h, 0]).walls[0]
    assert same == below > 0  # same plan on every floor


def test_numba_counts_match_the_vectorized_hit_matrix(building):
    rng = np.random.default_rng(5)
    lo, hi = [0, 0, 0], [building.width, building.floors * building.floor_height, building.depth]
    p, q = rng.uniform(lo, hi, (3000, 3)), rng.uniform(lo, hi, (3000, 3))
    hits = building.segment_hits(p, q, chunk=700)
    c = building.crossings(p, q)
    assert np.array_equal(c.concrete, (hits & (building.wall_material == CONCRETE)).sum(1))
    assert np.array_equal(c.drywall, (hits & (building.wall_material == DRYWALL)).sum(1))
    assert c.walls.max() > 3


def _route_crossings(building, route):
    return int(building.segment_hits(route[:-1] + [0, 1.3, 0], route[1:] + [0, 1.3, 0]).sum())


def test_routes_between_random_points_never_cross_walls(building):
    rng = np.random.default_rng(11)
    regions = building.walkable_regions()
    for _ in range(150):
        a, b = rng.choice(regions, 2)
        pa, pb = building.random_point(a, rng), building.random_point(b, rng)
        route = building.route(pa, a, pb, b)
        assert np.allclose(route[0], pa) and np.allclose(route[-1], pb)
        assert _route_crossings(building, route) == 0
        # floors change only inside stairwells
        for p, q in zip(route[:-1], route[1:]):
            if abs(p[1] - q[1]) > 1e-9:
                assert building.regions[building.region_index_at(p[0], p[1] + 0.1, p[2])].kind == "stair" or \
                    building.regions[building.region_index_at(q[0], q[1] + 0.1, q[2])].kind == "stair"


def test_a_straight_line_through_a_wall_would_be_caught(building):
    """The check used above does detect walking through a wall (the test can fail)."""
    corridor = next(r for r in building.regions if r.kind == "corridor")
    through = np.array([[12.3, 0.0, corridor.z0 + 1.0], [12.3, 0.0, 0.5]])
    assert _route_crossings(building, through) >= 1


def test_one_floor_and_open_layouts_build_and_route():
    one = Building(BuildingSpec(floors=1))
    assert one.floors == 1 and not any(r.floor > 0 for r in one.regions)
    open_plan = Building(BuildingSpec(floors=2, layout="open"))
    assert open_plan.wall_floor.size < one.wall_floor.size * 2
    rng = np.random.default_rng(2)
    regions = open_plan.walkable_regions()
    for _ in range(40):
        a, b = rng.choice(regions, 2)
        route = open_plan.route(open_plan.random_point(a, rng), a, open_plan.random_point(b, rng), b)
        assert _route_crossings(open_plan, route) == 0


def test_beacons_spread_over_floors(building):
    b = building.beacon_positions(9, 2.4)
    assert b.shape == (9, 3)
    floors = building.floor_of(b[:, 1])
    assert np.bincount(floors).tolist() == [3, 3, 3]
    d = np.linalg.norm(b[:3, None, [0, 2]] - b[None, :3, [0, 2]], axis=2)
    assert d[np.triu_indices(3, 1)].min() > 8.0
