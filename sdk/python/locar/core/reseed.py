"""Window re-seeding: a data-driven proposal that keeps the particle filter out of wrong modes.

A particle filter on (x, y, z, theta) fed by sparse, NLOS-biased ranges (0.5 Hz per pair in the reference
scenario) can collapse early onto a mode that fits the last few ranges but not the whole history; once no
particle is left near the truth, no amount of reweighting brings it back (design.md 3.3 "recovery").
This module scores hypotheses against the recent *window* of ranges instead.

Over a window of n ranges of one pair, with the display's positions D_j (internal frame) and the target's
cumulative anchored VIO positions C_j, a hypothesis (theta, p0) predicts the target at p0 + R(theta) C_j,
so the range is |p0 - a_j| with virtual anchors a_j = D_j - R(theta) C_j. For each theta on a grid and each
floor level of the height prior, p0's vertical part follows from the level and the horizontal part is a
2-D multilateration (linear least squares, then robust Gauss-Newton, from the solution and its mirror image
across the anchors' principal axis). Each candidate's cost is the negative log-likelihood of the window
under the filter's own range model. The best candidates are injected into every set around their current
position, and the filter's weights decide between them and the particles already there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from locar.core.range_models import range_loglik_vertical


def even_subsample(rows: np.ndarray, limit: int) -> np.ndarray:
    """``rows`` itself, or ``limit`` of them evenly spaced (first and last kept): bounds a search's cost
    while keeping the whole window's time span."""
    if rows.size <= limit:
        return rows
    return rows[np.linspace(0, rows.size - 1, limit).round().astype(np.int64)]


# error_model="numpy": a float division by zero gives inf instead of raising ZeroDivisionError. The check
# that raising needs is a branch in every division, and it alone keeps the compiler from vectorising the
# lanes below (measured: no packed division or square root in the machine code with it, three times the
# speed without). No division here can be by zero on a lane whose result is kept.
@njit(cache=True, nogil=True, error_model="numpy")
def _solve_horizontal_lanes(ax, ay, az, z, p0y, x, zz, sigma, iterations):
    """Robust Gauss-Newton for horizontal positions (x, z) given vertical ones; Huber weights.

    One solve per lane s: anchors ``ax[:, s]``, ``az[:, s]`` (n, S), ``ay`` (n,) shared, vertical p0y[s];
    x, zz (S,) hold the starts and are overwritten with the solutions. Each lane runs exactly the scalar
    algorithm (the same operations in the same order, so the same bits); the lanes are the innermost
    loop so that the compiler can run several in one SIMD instruction. A lane that has converged (or
    whose normal equations are singular) keeps its position while the others go on."""
    n, lanes = ax.shape
    huber = 3.0 * sigma
    active = np.ones(lanes, dtype=np.bool_)
    h00 = np.empty(lanes)
    h01 = np.empty(lanes)
    h11 = np.empty(lanes)
    g0 = np.empty(lanes)
    g1 = np.empty(lanes)
    for _ in range(iterations):
        h00[:] = 0.0
        h01[:] = 0.0
        h11[:] = 0.0
        g0[:] = 0.0
        g1[:] = 0.0
        for j in range(n):
            zj = z[j]
            ayj = ay[j]
            # Branch-free, so that it vectorises: a range whose anchor coincides with the position
            # (d < 1e-6) gets weight 0, which adds exactly nothing, as skipping it would.
            for s in range(lanes):
                dx = x[s] - ax[j, s]
                dy = p0y[s] - ayj
                dz = zz[s] - az[j, s]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                degenerate = d < 1e-6
                divisor = 1.0 if degenerate else d
                r = zj - d
                magnitude = abs(r)
                w = 1.0 if magnitude <= huber else huber / magnitude
                w = w * 0.5 if r > huber else w  # long ranges are often NLOS: trust them even less
                w = 0.0 if degenerate else w
                jx = dx / divisor
                jz = dz / divisor
                h00[s] += w * jx * jx
                h01[s] += w * jx * jz
                h11[s] += w * jz * jz
                g0[s] += w * jx * r
                g1[s] += w * jz * r
        running = False
        for s in range(lanes):
            if not active[s]:
                continue
            a00 = h00[s] + 1e-6
            a11 = h11[s] + 1e-6
            a01 = h01[s]
            det = a00 * a11 - a01 * a01
            if det <= 1e-12:
                active[s] = False
                continue
            sx = (a11 * g0[s] - a01 * g1[s]) / det
            sz = (a00 * g1[s] - a01 * g0[s]) / det
            # Limit steps: far from the solution the linearisation is poor.
            norm = math.sqrt(sx * sx + sz * sz)
            if norm > 5.0:
                sx *= 5.0 / norm
                sz *= 5.0 / norm
            x[s] += sx
            zz[s] += sz
            if norm < 1e-3:
                active[s] = False
            else:
                running = True
        if not running:
            break


@njit(cache=True, nogil=True)
def _window_cost(ax, ay, az, z, px, py, pz, model_id, params, tables, inv_slab_height):
    cost = 0.0
    for j in range(ax.shape[0]):
        dx = px - ax[j]
        dy = py - ay[j]
        dz = pz - az[j]
        cost -= range_loglik_vertical(model_id, params, tables, inv_slab_height,
                                      z[j] - math.sqrt(dx * dx + dy * dy + dz * dz), dy)
    return cost


@njit(cache=True, nogil=True)
def search_window(z, display, cumulative, thetas, levels, sigma, model_id, params, tables, inv_slab_height, out):
    """Score (theta, level, start) candidates on a window of ranges.

    z (n,) ranges minus the constant bias; display (n, 3) display positions; cumulative (n, 3) target's
    cumulative anchored VIO positions; thetas (G,); levels (L,) relative heights (m).
    out (G * L * 2, 5): rows (cost, theta, p0x, p0y, p0z).
    """
    n = z.shape[0]
    ax = np.empty(n)
    ay = np.empty(n)
    az = np.empty(n)
    # Every (theta, level, start) candidate is one lane of the Gauss-Newton solve: its anchors (the
    # theta's), vertical position and start.
    lanes = thetas.shape[0] * levels.shape[0] * 2
    lane_ax = np.empty((n, lanes))
    lane_az = np.empty((n, lanes))
    lane_x = np.empty(lanes)
    lane_y = np.empty(lanes)
    lane_z = np.empty(lanes)
    row = 0
    for gi in range(thetas.shape[0]):
        th = thetas[gi]
        c = math.cos(th)
        s = math.sin(th)
        mean_x = 0.0
        mean_y = 0.0
        mean_z = 0.0
        for j in range(n):
            cx = cumulative[j, 0]
            cy = cumulative[j, 1]
            cz = cumulative[j, 2]
            ax[j] = display[j, 0] - (cx * c + cz * s)
            ay[j] = display[j, 1] - cy
            az[j] = display[j, 2] - (cz * c - cx * s)
            mean_x += ax[j]
            mean_y += ay[j]
            mean_z += az[j]
        mean_x /= n
        mean_y /= n
        mean_z /= n
        # Principal horizontal axis of the anchors (for the mirror start).
        sxx = 0.0
        sxz = 0.0
        szz = 0.0
        for j in range(n):
            ux = ax[j] - mean_x
            uz = az[j] - mean_z
            sxx += ux * ux
            sxz += ux * uz
            szz += uz * uz
        angle = 0.5 * math.atan2(2.0 * sxz, sxx - szz)
        ex = math.cos(angle)
        ez = math.sin(angle)
        for li in range(levels.shape[0]):
            p0y = mean_y + levels[li]
            # Linear multilateration: -2 q.p + s = e - |q|^2, unknowns (px, pz, s), centred on the mean.
            m00 = 0.0
            m01 = 0.0
            m02 = 0.0
            m11 = 0.0
            m12 = 0.0
            m22 = 0.0
            b0 = 0.0
            b1 = 0.0
            b2 = 0.0
            for j in range(n):
                qx = ax[j] - mean_x
                qz = az[j] - mean_z
                dy = p0y - ay[j]
                e = z[j] * z[j] - dy * dy
                if e < 0.0:
                    e = 0.0
                rhs = e - qx * qx - qz * qz
                r0 = -2.0 * qx
                r1 = -2.0 * qz
                m00 += r0 * r0
                m01 += r0 * r1
                m02 += r0
                m11 += r1 * r1
                m12 += r1
                m22 += 1.0
                b0 += r0 * rhs
                b1 += r1 * rhs
                b2 += rhs
            m00 += 1e-3
            m11 += 1e-3
            m22 += 1e-3
            # Solve the symmetric 3x3 system by Cramer's rule.
            det = (m00 * (m11 * m22 - m12 * m12) - m01 * (m01 * m22 - m12 * m02) + m02 * (m01 * m12 - m11 * m02))
            if abs(det) > 1e-9:
                px = (b0 * (m11 * m22 - m12 * m12) - m01 * (b1 * m22 - m12 * b2) + m02 * (b1 * m12 - m11 * b2)) / det
                pz = (m00 * (b1 * m22 - m12 * b2) - b0 * (m01 * m22 - m12 * m02) + m02 * (m01 * b2 - b1 * m02)) / det
            else:
                px = 0.0
                pz = 0.0
            # Mirror start: reflect the solution across the anchors' principal axis.
            dot = px * ex + pz * ez
            mx = 2.0 * dot * ex - px
            mz = 2.0 * dot * ez - pz
            for start in range(2):
                sx = px if start == 0 else mx
                sz = pz if start == 0 else mz
                for j in range(n):
                    lane_ax[j, row] = ax[j]
                    lane_az[j, row] = az[j]
                lane_y[row] = p0y
                lane_x[row] = sx + mean_x
                lane_z[row] = sz + mean_z
                out[row, 1] = th
                row += 1
    _solve_horizontal_lanes(lane_ax, ay, lane_az, z, lane_y, lane_x, lane_z, sigma, 12)
    for row in range(lanes):
        for j in range(n):
            ax[j] = lane_ax[j, row]
            az[j] = lane_az[j, row]
        out[row, 0] = _window_cost(ax, ay, az, z, lane_x[row], lane_y[row], lane_z[row], model_id, params, tables,
                                   inv_slab_height)
        out[row, 2] = lane_x[row]
        out[row, 3] = lane_y[row]
        out[row, 4] = lane_z[row]


def best_hypotheses(
    z: np.ndarray,
    display: np.ndarray,
    cumulative: np.ndarray,
    levels: np.ndarray,
    sigma: float,
    likelihood,
    *,
    static: bool,
    count: int = 3,
    coarse_step_rad: float = math.radians(5.0),
    fine_half_width_deg: float = 4.0,
) -> np.ndarray:
    """The ``count`` best distinct hypotheses, rows (cost, theta, p0x, p0y, p0z), best first.

    A coarse theta grid (``coarse_step_rad``) is refined in 1 degree steps within ``fine_half_width_deg``
    of its ``count`` best candidates. Static targets have no theta (a single theta = 0)."""
    if static:
        thetas = np.zeros(1)
    else:
        thetas = np.arange(-math.pi, math.pi, coarse_step_rad)
    out = np.empty((thetas.size * levels.size * 2, 5))
    search_window(z, display, cumulative, thetas, levels, sigma, likelihood.model_id, likelihood.params,
                  likelihood.tables, likelihood.inv_slab_height, out)
    order = np.argsort(out[:, 0])
    if not static:
        # Refining only the best `count` coarse candidates: the fine grid around 3 x count of them cost
        # twice the coarse grid, for the same accuracy (filter seeds 1-3 on three simulations,
        # docs/estimator.md section 12).
        offsets = np.radians(np.arange(-fine_half_width_deg, fine_half_width_deg + 0.5, 1.0))
        refine = []
        for row in out[order[:count]]:
            refine.append(row[1] + offsets)
        fine = np.unique(np.concatenate(refine))
        out_fine = np.empty((fine.size * levels.size * 2, 5))
        search_window(z, display, cumulative, fine, levels, sigma, likelihood.model_id, likelihood.params,
                      likelihood.tables, likelihood.inv_slab_height, out_fine)
        out = np.concatenate([out, out_fine])
        order = np.argsort(out[:, 0])
    chosen = _pick_distinct(out, order, count)
    return out[chosen].copy()


@njit(cache=True, nogil=True)
def _pick_distinct(out, order, count):
    """Indices of the first ``count`` finite rows of ``out`` in ``order`` that are no closer than 1 m and
    10 degrees to an earlier pick (greedy, best first)."""
    chosen = np.empty(count, dtype=np.int64)
    n_chosen = 0
    max_dtheta = math.radians(10.0)
    for idx in order:
        if not math.isfinite(out[idx, 0]):
            continue
        distinct = True
        for c in range(n_chosen):
            other = chosen[c]
            turn = out[idx, 1] - out[other, 1]
            dtheta = abs(turn - 2.0 * math.pi * np.rint(turn / (2.0 * math.pi)))  # math.remainder
            dx = out[idx, 2] - out[other, 2]
            dy = out[idx, 3] - out[other, 3]
            dz = out[idx, 4] - out[other, 4]
            if math.sqrt(dx * dx + dy * dy + dz * dz) < 1.0 and dtheta < max_dtheta:
                distinct = False
                break
        if distinct:
            chosen[n_chosen] = idx
            n_chosen += 1
            if n_chosen >= count:
                break
    return chosen[:n_chosen]


# -- team re-seeding --------------------------------------------------------------------------------------
#
# The per-target search above sees only the display's own ranges to that target. A teammate the display
# rarely ranges (another floor, out of UWB reach) is placed by teammates' ranges alone, through a one-step
# belief propagation that trusts whatever the teammates' sets say; one confidently wrong teammate then drags
# the others with it. The team search fits every target at once to the window's direct *and* teammates'
# ranges, so a hypothesis must agree with the whole team. Parameters per target: (p0x, p0y, p0z, theta),
# the target at p0 + R(theta) C_j as in the per-target search; node index -1 is the display (positions
# given). It is a coordinate search (iterated conditional modes) from the filter's own estimates: each
# target in turn is searched over theta and floors with the other ends of its ranges as anchors at their
# current hypotheses, and kept when the team's cost falls.


@njit(cache=True, nogil=True)
def _team_positions(node, c, params, out):
    """out (n, 3): node j's position for each row; node -1 is the display (c holds its position)."""
    for j in range(node.shape[0]):
        k = node[j]
        if k < 0:
            out[j, 0] = c[j, 0]
            out[j, 1] = c[j, 1]
            out[j, 2] = c[j, 2]
        else:
            co = math.cos(params[k, 3])
            si = math.sin(params[k, 3])
            out[j, 0] = params[k, 0] + c[j, 0] * co + c[j, 2] * si
            out[j, 1] = params[k, 1] + c[j, 1]
            out[j, 2] = params[k, 2] + c[j, 2] * co - c[j, 0] * si


@njit(cache=True, nogil=True)
def team_cost(z, ia, ib, ca, cb, params, model_id, lk_params, tables, inv_slab_height):
    """Negative log-likelihood of a window of ranges (rows: z, ends ia/ib, their positions or cumulative
    VIO ca/cb) under per-target parameters ``params`` (T, 4)."""
    n = z.shape[0]
    pa = np.empty((n, 3))
    pb = np.empty((n, 3))
    _team_positions(ia, ca, params, pa)
    _team_positions(ib, cb, params, pb)
    cost = 0.0
    for j in range(n):
        dx = pb[j, 0] - pa[j, 0]
        dy = pb[j, 1] - pa[j, 1]
        dz = pb[j, 2] - pa[j, 2]
        cost -= range_loglik_vertical(model_id, lk_params, tables, inv_slab_height,
                                      z[j] - math.sqrt(dx * dx + dy * dy + dz * dz), dy)
    return cost


# The team search runs every target's search up to twice every 10 s; its start is the filter's own
# estimate, so a coarser heading grid (10 degrees, refined within +-5) is enough to find a better basin.
TEAM_COARSE_STEP_RAD = math.radians(10.0)
TEAM_FINE_HALF_WIDTH_DEG = 5.0


def team_search(
    z: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    ca: np.ndarray,
    cb: np.ndarray,
    start: np.ndarray,
    static: np.ndarray,
    p0y_candidates: list[np.ndarray],
    sigma: float,
    likelihood,
    *,
    sweeps: int = 2,
    min_ranges: int = 4,
    search_rows: int = 1 << 30,
) -> tuple[float, float, np.ndarray]:
    """Coordinate search of every target's (p0x, p0y, p0z, theta) on a window of ranges.

    z (n,) ranges minus the constant bias; ia, ib (n,) int64 ends (-1 the display, else a row of
    ``start``); ca, cb (n, 3) the display's position or the target's cumulative anchored VIO at each range;
    start (T, 4) the filter's own estimates; static (T,) bool; p0y_candidates[i] the p0y values (floors)
    target i may take. Each target's conditional search sees an even subsample of at most ``search_rows``
    of its ranges (its cost grows with them); every hypothesis is then scored on the whole window.
    Returns (cost of start, cost of the result, result (T, 4))."""
    lk = likelihood
    params = np.array(start, dtype=np.float64)

    def cost_of(p: np.ndarray) -> float:
        return float(team_cost(z, ia, ib, ca, cb, p, lk.model_id, lk.params, lk.tables, lk.inv_slab_height))

    start_cost = best = cost_of(params)
    count = params.shape[0]
    involved = [np.flatnonzero((ia == i) | (ib == i)) for i in range(count)]
    neighbours = [np.setdiff1d(np.concatenate([ia[rows], ib[rows]]), [-1, i]) for i, rows in enumerate(involved)]
    order = np.argsort([-rows.size for rows in involved], kind="stable")
    # A target's conditional search depends only on its neighbours' parameters: when none of them moved
    # since its last search, searching it again would find the same hypotheses, so it is skipped.
    step = 0
    searched_at = np.full(count, -1)
    changed_at = np.full(count, -1)
    for _ in range(sweeps):
        improved = False
        for i in order:
            rows = involved[i]
            if rows.size < min_ranges or p0y_candidates[i].size == 0:
                continue
            if searched_at[i] >= 0 and (neighbours[i].size == 0 or changed_at[neighbours[i]].max() < searched_at[i]):
                continue
            step += 1
            searched_at[i] = step
            rows = even_subsample(rows, search_rows)  # the conditional search on a subsample; the cost on all
            own_is_a = ia[rows] == i
            own = np.where(own_is_a[:, None], ca[rows], cb[rows])
            other = np.where(own_is_a, ib[rows], ia[rows])
            other_c = np.where(own_is_a[:, None], cb[rows], ca[rows])
            anchors = np.empty((rows.size, 3))
            _team_positions(other, other_c, params, anchors)
            mean_y = float(np.mean(anchors[:, 1] - own[:, 1]))
            hyps = best_hypotheses(z[rows], anchors, own, p0y_candidates[i] - mean_y, sigma, lk,
                                   static=bool(static[i]), count=3, coarse_step_rad=TEAM_COARSE_STEP_RAD,
                                   fine_half_width_deg=TEAM_FINE_HALF_WIDTH_DEG)
            for h in hyps:
                trial = params.copy()
                trial[i] = (h[2], h[3], h[4], 0.0 if static[i] else h[1])
                cost = cost_of(trial)
                if cost < best - 1e-9:
                    best, params, improved = cost, trial, True
                    changed_at[i] = step
        if not improved:
            break
    return start_cost, best, params
