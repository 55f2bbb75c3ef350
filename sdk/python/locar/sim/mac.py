"""Firmware-like medium access for UWB ranging (the paper's section 5.1 and its public firmware).

- BLE discovery: every node advertises every ``ble_advertising_ms``; a scanner hears an advertisement
  when its RSSI (log-distance path loss from ``ble_rssi_at_1m_dbm`` with exponent
  ``ble_path_loss_exponent``, minus the same wall/slab losses as UWB, plus ``ble_shadowing_db``
  Gaussian shadowing) clears ``ble_rssi_threshold_dbm``. Every ``ble_check_s`` the neighbour list drops
  nodes not heard for ``ble_eviction_s`` and keeps the ``max_neighbours`` strongest.
- Polling: every T_UWB (``period_ms``, each board's crystal off by up to ``clock_ppm``) a node starts
  one DS-TWR exchange (``exchange_ms`` of air time) with the next neighbour in its list, round robin.
- Collisions: two exchanges overlapping in time that share a node (the same responder, or a node that
  is busy initiating) both fail.
- Channel failures: an exchange fails with the link's failure probability (see
  :func:`locar.sim.uwb.link_failure_probability`).
- After a failed exchange the next poll is delayed by ``backoff_offset_ms + Exp(backoff_mean_ms)``
  (slotted-ALOHA-like), which breaks repeated collisions between nodes in phase.

So a node with k neighbours polls each about 1/(k T_UWB) times a second, and each pair gets about twice
that (both ends poll), minus failures: per-neighbour rates fall as neighbours grow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from locar.sim.scenario import MacSpec

OK = 1
CHANNEL_FAILURE = 0
COLLISION = 2


@dataclass(frozen=True)
class Exchanges:
    """Every exchange attempted: ``t`` (E,) start s, ``initiator``/``responder`` (E,) node indices,
    ``status`` (E,) in {OK, CHANNEL_FAILURE, COLLISION}. Sorted by start time."""

    t: np.ndarray
    initiator: np.ndarray
    responder: np.ndarray
    status: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.status == OK


def ble_rssi_dbm(distance_m: np.ndarray, wall_loss_db: np.ndarray, spec: MacSpec) -> np.ndarray:
    """Mean BLE RSSI (dBm) of a link at ``distance_m`` with ``wall_loss_db`` of obstruction."""
    d = np.maximum(np.asarray(distance_m, dtype=float), 0.1)
    return spec.ble_rssi_at_1m_dbm - 10.0 * spec.ble_path_loss_exponent * np.log10(d) - wall_loss_db


def ble_neighbour_lists(rssi_dbm: np.ndarray, spec: MacSpec, rng: np.random.Generator) -> np.ndarray:
    """Neighbour tables over time from mean RSSI.

    ``rssi_dbm`` (K, N, N): mean RSSI between every pair at check instants k * ble_check_s (k = 0..K-1).
    Returns (K, N, N) bool: entry [k, i, j] = j is in i's list during [k, k+1) * ble_check_s. At k = 0
    nothing has been heard yet (discovery takes a check period or two).
    """
    from scipy.special import ndtr

    k_count, n, _ = rssi_dbm.shape
    adverts = max(1, int(round(spec.ble_check_s * 1000.0 / spec.ble_advertising_ms)))
    sigma = max(spec.ble_shadowing_db, 1e-9)
    p_one = ndtr((rssi_dbm - spec.ble_rssi_threshold_dbm) / sigma)
    p_heard = 1.0 - (1.0 - p_one) ** adverts
    heard = rng.random(rssi_dbm.shape) < p_heard
    heard[0] = False
    eye = np.eye(n, dtype=bool)
    last = np.full((n, n), -np.inf)
    out = np.zeros((k_count, n, n), dtype=bool)
    for k in range(k_count):
        now = k * spec.ble_check_s
        last = np.where(heard[k] & ~eye, now, last)
        alive = (now - last) <= spec.ble_eviction_s
        if spec.max_neighbours < n - 1:
            score = np.where(alive, rssi_dbm[k], -np.inf)
            keep_rank = np.argsort(np.argsort(-score, axis=1, kind="stable"), axis=1, kind="stable") < spec.max_neighbours
            alive &= keep_rank
        out[k] = alive
    return out


@njit(cache=True)
def _mac_kernel(t_end, period, exchange_s, backoff_offset_s, neighbours, check_s, p_fail, grid_s, u_fail, e_backoff, phase):
    n = period.size
    k_count = neighbours.shape[0]
    g_count = p_fail.shape[0]
    draws = u_fail.shape[1]
    cap = 16
    for i in range(n):
        cap += int(t_end / period[i]) + 4
    out_t = np.empty(cap)
    out_i = np.empty(cap, dtype=np.int64)
    out_j = np.empty(cap, dtype=np.int64)
    out_s = np.empty(cap, dtype=np.int64)
    next_t = phase.copy()
    rr = np.zeros(n, dtype=np.int64)
    used = np.zeros(n, dtype=np.int64)
    nb = np.empty(n, dtype=np.int64)
    count = 0
    while count < cap:
        i = np.argmin(next_t)
        t = next_t[i]
        if t >= t_end:
            break
        k = min(int(t / check_s), k_count - 1)
        m = 0
        for j in range(n):
            if neighbours[k, i, j]:
                nb[m] = j
                m += 1
        if m == 0:
            next_t[i] = t + period[i]
            continue
        j = nb[rr[i] % m]
        rr[i] += 1
        c = used[i] % draws
        used[i] += 1
        collided = False
        q = count - 1
        while q >= 0 and out_t[q] > t - exchange_s:
            a = out_i[q]
            b = out_j[q]
            if a == i or a == j or b == i or b == j:
                collided = True
                if out_s[q] == 1:
                    # it looked fine when it started; now it collides: its initiator backs off too
                    ca = used[a] % draws
                    used[a] += 1
                    next_t[a] = out_t[q] + period[a] + backoff_offset_s + e_backoff[a, ca]
                out_s[q] = 2
            q -= 1
        g = min(int(t / grid_s), g_count - 1)
        if collided:
            status = 2
        elif u_fail[i, c] < p_fail[g, i, j]:
            status = 0
        else:
            status = 1
        out_t[count] = t
        out_i[count] = i
        out_j[count] = j
        out_s[count] = status
        count += 1
        next_t[i] = t + period[i]
        if status != 1:
            next_t[i] += backoff_offset_s + e_backoff[i, c]
    return out_t[:count], out_i[:count], out_j[:count], out_s[:count]


def simulate_mac(duration_s: float, neighbours: np.ndarray, p_fail: np.ndarray, grid_s: float, spec: MacSpec,
                 rng: np.random.Generator) -> Exchanges:
    """Run the polling schedule.

    ``neighbours`` (K, N, N) bool from :func:`ble_neighbour_lists` (check period ``spec.ble_check_s``);
    ``p_fail`` (G, N, N) channel failure probability on a grid of ``grid_s`` seconds.
    """
    n = neighbours.shape[1]
    period = spec.period_ms / 1000.0 * (1.0 + rng.uniform(-1.0, 1.0, n) * spec.clock_ppm * 1e-6)
    phase = rng.uniform(0.0, spec.period_ms / 1000.0, n)
    draws = int(duration_s / (spec.period_ms / 1000.0)) + 64
    u_fail = rng.random((n, draws))
    e_backoff = rng.exponential(max(spec.backoff_mean_ms, 1e-9) / 1000.0, (n, draws))
    t, i, j, s = _mac_kernel(float(duration_s), period, spec.exchange_ms / 1000.0, spec.backoff_offset_ms / 1000.0,
                             np.ascontiguousarray(neighbours), float(spec.ble_check_s), np.ascontiguousarray(p_fail, dtype=np.float64),
                             float(grid_s), u_fail, e_backoff, phase)
    return Exchanges(t, i, j, s)
