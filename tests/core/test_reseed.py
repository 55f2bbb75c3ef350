"""Window and team re-seeding (locar.core.reseed): the searches find the configuration the ranges say,
on synthetic windows with known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locar.core.config import FilterConfig
from locar.core.range_models import build_range_likelihood
from locar.core.reseed import best_hypotheses, team_cost, team_search

ONE_FLOOR = FilterConfig(floor_levels=0)


def _place(p0, theta, c):
    """Positions p0 + R(theta) c of a target with cumulative anchored VIO c (n, 3)."""
    co, si = math.cos(theta), math.sin(theta)
    return np.stack([p0[0] + c[:, 0] * co + c[:, 2] * si, p0[1] + c[:, 1], p0[2] + c[:, 2] * co - c[:, 0] * si], axis=1)


def _loop(t, centre, radius, period, phase=0.0):
    a = 2 * math.pi * t / period + phase
    return np.stack([centre[0] + radius * np.cos(a), np.zeros_like(t), centre[1] + radius * np.sin(a)], axis=1)


class _Team:
    """Display D on a loop; targets A and B on loops in their own VIO frames (cumulative from 0)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.t = np.arange(0.0, 60.0, 0.5)
        self.display = _loop(self.t, (0.0, 0.0), 3.0, 30.0)
        self.truth = np.array([[8.0, 0.0, 3.0, 0.7], [14.0, 0.0, -6.0, -2.0]])  # p0 (3), theta per target
        raw = [_loop(self.t, (0.0, 0.0), 2.5, 25.0, 1.0), _loop(self.t, (0.0, 0.0), 2.0, 20.0, 2.0)]
        self.cumulative = [c - c[0] for c in raw]
        self.world = [_place(self.truth[i, :3], self.truth[i, 3], self.cumulative[i]) for i in range(2)]
        rows = []  # (time index, a, b): the display ranges A often and B three times; A ranges B often
        for j in range(0, self.t.size, 2):
            rows.append((j, -1, 0))
            rows.append((j + 1, 0, 1))
        for j in (10, 50, 90):
            rows.append((j, -1, 1))
        j = np.array([r[0] for r in rows])
        self.ia = np.array([r[1] for r in rows], dtype=np.int64)
        self.ib = np.array([r[2] for r in rows], dtype=np.int64)
        self.ca = self._ends(self.ia, j)
        self.cb = self._ends(self.ib, j)
        pa, pb = self._world(self.ia, j), self._world(self.ib, j)
        z = np.linalg.norm(pa - pb, axis=1) + rng.normal(0.0, 0.1, j.size)
        z[rng.random(j.size) < 0.1] += rng.exponential(1.0)  # a few ranges read long (NLOS)
        self.z = z

    def _ends(self, node, j):
        return np.stack([self.display[jj] if k < 0 else self.cumulative[k][jj] for k, jj in zip(node, j)])

    def _world(self, node, j):
        return np.stack([self.display[jj] if k < 0 else self.world[k][jj] for k, jj in zip(node, j)])

    def now_error(self, params) -> np.ndarray:
        """Per target, the distance between where params and the truth put it at the window's end (m)."""
        return np.array([np.linalg.norm(_place(params[i, :3], params[i, 3], self.cumulative[i][-1:])[0]
                                        - self.world[i][-1]) for i in range(2)])

    def search(self, start, **options):
        lk = build_range_likelihood(ONE_FLOOR)
        floors = [np.array([self.display[-1, 1] - c[-1, 1]]) for c in self.cumulative]  # the display's floor
        return team_search(self.z, self.ia, self.ib, self.ca, self.cb, start, np.zeros(2, dtype=bool), floors,
                           ONE_FLOOR.range_sigma_m, lk, **options)


def test_the_window_search_recovers_a_targets_heading_and_offset_from_the_display_ranges():
    team = _Team(np.random.default_rng(0))
    direct = team.ia == -1
    direct &= team.ib == 0
    lk = build_range_likelihood(ONE_FLOOR)
    hyps = best_hypotheses(team.z[direct], team.ca[direct], team.cb[direct], np.zeros(1), ONE_FLOOR.range_sigma_m,
                           lk, static=False)
    best = np.array([[hyps[0, 2], hyps[0, 3], hyps[0, 4], hyps[0, 1]], team.truth[1]])
    assert team.now_error(best)[0] < 0.5
    assert abs(math.remainder(hyps[0, 1] - team.truth[0, 3], 2 * math.pi)) < math.radians(5.0)


@pytest.mark.parametrize("search_rows", [1 << 30, 24])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_team_search_moves_a_target_the_display_hardly_ranges_to_where_its_teammate_places_it(seed, search_rows):
    """Also when each target's conditional search sees only an even subsample of its ranges (B has 63)."""
    team = _Team(np.random.default_rng(seed))
    start = team.truth.copy()
    start[1] = (start[1, 0] - 7.0, 0.0, start[1, 2] + 5.0, start[1, 3] + 1.8)  # B confidently wrong
    start_cost, cost, fitted = team.search(start, search_rows=search_rows)
    assert team.now_error(start)[1] > 5.0
    assert start_cost - cost > 3.0  # clears the filter's re-seeding margin
    assert np.all(team.now_error(fitted) < 0.6), team.now_error(fitted)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_wrong_teammate_corrected_by_its_own_window_brings_the_target_placed_from_it(seed):
    """The filter's two searches together. A coordinate search cannot move two targets at once: with A and
    B both wrong but consistent with each other, moving either alone breaks their 60 shared ranges. A's own
    window search (the display ranges it directly) corrects A; the team search then brings B."""
    team = _Team(np.random.default_rng(seed))
    start = team.truth.copy()
    start[0] = (start[0, 0] + 6.0, 0.0, start[0, 2] - 6.0, start[0, 3] - 1.2)  # A wrong...
    start[1] = (start[1, 0] + 6.0, 0.0, start[1, 2] - 6.0, start[1, 3] - 1.2)  # ...and B placed from it
    assert np.all(team.now_error(start) > 4.0)
    direct = (team.ia == -1) & (team.ib == 0)
    lk = build_range_likelihood(ONE_FLOOR)
    hyp = best_hypotheses(team.z[direct], team.ca[direct], team.cb[direct], np.zeros(1), ONE_FLOOR.range_sigma_m,
                          lk, static=False)[0]
    start[0] = (hyp[2], hyp[3], hyp[4], hyp[1])
    _, _, fitted = team.search(start)
    assert np.all(team.now_error(fitted) < 0.6), team.now_error(fitted)


def test_the_team_search_keeps_the_truth_and_its_cost_is_the_windows_likelihood():
    team = _Team(np.random.default_rng(3))
    start_cost, cost, fitted = team.search(team.truth.copy())
    assert cost <= start_cost
    assert np.all(team.now_error(fitted) < 0.3)
    lk = build_range_likelihood(ONE_FLOOR)
    moved = team.truth.copy()
    moved[0, 0] += 2.0
    assert team_cost(team.z, team.ia, team.ib, team.ca, team.cb, moved, lk.model_id, lk.params, lk.tables,
                     lk.inv_slab_height) > start_cost + 10.0


def test_the_team_search_searches_a_target_again_only_after_a_neighbour_moved(monkeypatch):
    """Sweep 1 searches A (most ranges) then B, which moves; sweep 2 searches A again (its neighbour B
    moved) but not B (A did not move since B's search: the same anchors would give the same hypotheses)."""
    import locar.core.reseed as reseed

    team = _Team(np.random.default_rng(0))
    start = team.truth.copy()
    start[1] = (start[1, 0] - 7.0, 0.0, start[1, 2] + 5.0, start[1, 3] + 1.8)
    searched = []  # the number of ranges of each searched target: A has 120 (60 direct), B 63 (3 direct)
    real = reseed.best_hypotheses

    def spy(z, *args, **kwargs):
        searched.append({120: "A", 63: "B"}[z.size])
        return real(z, *args, **kwargs)

    monkeypatch.setattr(reseed, "best_hypotheses", spy)
    _, _, fitted = team.search(start)
    assert np.all(team.now_error(fitted) < 0.6)
    assert searched == ["A", "B", "A"]


def test_hypotheses_closer_than_a_metre_and_ten_degrees_count_once():
    from locar.core.reseed import _pick_distinct

    rows = np.array([  # cost, theta, p0 (3)
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [2.0, math.radians(5.0), 0.5, 0.0, 0.0],  # same hypothesis as the first
        [3.0, math.radians(30.0), 0.5, 0.0, 0.0],  # another heading
        [np.nan, 0.0, 9.0, 0.0, 0.0],  # not a hypothesis
        [4.0, 2 * math.pi - math.radians(5.0), 3.0, 0.0, 0.0],  # another place (headings wrap)
        [5.0, 2 * math.pi - math.radians(5.0), 0.2, 0.0, 0.0],  # the first again, across the wrap
    ])
    order = np.argsort(rows[:, 0])  # NaN last
    assert list(_pick_distinct(rows, order, 3)) == [0, 2, 4]
    assert list(_pick_distinct(rows, order, 5)) == [0, 2, 4]
    assert _pick_distinct(rows[3:4], np.zeros(1, dtype=np.int64), 3).size == 0


def _scalar_gauss_newton(ax, ay, az, z, p0y, x, zz, sigma, iterations):
    """The window search's robust Gauss-Newton for one candidate, in plain Python: the reference that the
    vectorised lanes must reproduce to the bit."""
    huber = 3.0 * sigma
    for _ in range(iterations):
        h00 = h01 = h11 = g0 = g1 = 0.0
        for j in range(len(z)):
            dx, dy, dz = x - ax[j], p0y - ay[j], zz - az[j]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < 1e-6:
                continue
            r = z[j] - d
            w = 1.0 if abs(r) <= huber else huber / abs(r)
            if r > huber:
                w *= 0.5
            jx, jz = dx / d, dz / d
            h00 += w * jx * jx
            h01 += w * jx * jz
            h11 += w * jz * jz
            g0 += w * jx * r
            g1 += w * jz * r
        h00 += 1e-6
        h11 += 1e-6
        det = h00 * h11 - h01 * h01
        if det <= 1e-12:
            break
        sx = (h11 * g0 - h01 * g1) / det
        sz = (h00 * g1 - h01 * g0) / det
        norm = math.sqrt(sx * sx + sz * sz)
        if norm > 5.0:
            sx *= 5.0 / norm
            sz *= 5.0 / norm
        x += sx
        zz += sz
        if norm < 1e-3:
            break
    return x, zz


def test_every_lane_of_the_vectorised_gauss_newton_is_the_scalar_solve_to_the_bit():
    from locar.core.reseed import _solve_horizontal_lanes

    rng = np.random.default_rng(3)
    n, lanes = 40, 13
    truth = rng.uniform(-10.0, 10.0, 2)  # where lane 1's ranges put the target
    ax = rng.uniform(-15.0, 15.0, (n, lanes))
    az = rng.uniform(-15.0, 15.0, (n, lanes))
    ay = rng.uniform(-0.5, 0.5, n)
    p0y = rng.uniform(-3.0, 3.0, lanes)
    z = np.sqrt((truth[0] - ax[:, 1]) ** 2 + (p0y[1] - ay) ** 2 + (truth[1] - az[:, 1]) ** 2) + rng.normal(0.0, 0.1, n)
    z[rng.random(n) < 0.2] += rng.exponential(2.0)  # outliers: Huber weights on both sides of the residual
    x0 = rng.uniform(-20.0, 20.0, lanes)  # far starts: clipped steps
    z0 = rng.uniform(-20.0, 20.0, lanes)
    x0[1], z0[1] = truth + 1.0  # near the solution: converges in a few iterations while others run on
    x0[2], z0[2], p0y[2] = ax[5, 2] + 3e-7, az[5, 2], ay[5]  # starts within 1e-6 of an anchor: skipped range
    ax[:, 3] = ax[0, 3]  # every anchor in one place: the normal equations are singular after one step
    az[:, 3] = az[0, 3]
    ax[:, 4] = np.linspace(-5.0, 5.0, n)  # collinear anchors: the mirror ambiguity
    az[:, 4] = 2.0 * ax[:, 4]
    x, zz = x0.copy(), z0.copy()
    _solve_horizontal_lanes(ax, ay, az, z, p0y, x, zz, 0.1, 12)
    for s in range(lanes):
        expected = _scalar_gauss_newton(ax[:, s], ay, az[:, s], z, p0y[s], x0[s], z0[s], 0.1, 12)
        assert (x[s], zz[s]) == expected, s
    assert np.hypot(x[1] - truth[0], zz[1] - truth[1]) < 0.3  # the lane did solve
