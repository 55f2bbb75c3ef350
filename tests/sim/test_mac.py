import numpy as np

from locar.sim.mac import COLLISION, ble_neighbour_lists, ble_rssi_dbm, simulate_mac
from locar.sim.scenario import MacSpec


def _fully_connected(n, duration, spec, p_fail=0.0):
    k = int(duration / spec.ble_check_s) + 1
    nb = np.ones((k, n, n), dtype=bool)
    nb[:, np.arange(n), np.arange(n)] = False
    pf = np.full((int(duration / 0.5) + 1, n, n), p_fail)
    return nb, pf


def _pair_rate(n, seed=0, duration=120.0):
    spec = MacSpec()
    nb, pf = _fully_connected(n, duration, spec)
    ex = simulate_mac(duration, nb, pf, 0.5, spec, np.random.default_rng(seed))
    ok = ex.ok
    pair_counts = np.zeros((n, n))
    np.add.at(pair_counts, (np.minimum(ex.initiator[ok], ex.responder[ok]), np.maximum(ex.initiator[ok], ex.responder[ok])), 1)
    iu = np.triu_indices(n, 1)
    return pair_counts[iu].mean() / duration, ex


def test_per_neighbour_rate_falls_as_neighbours_grow():
    from locar.sim.calibration import mac_pair_rate

    rates = [(n, mac_pair_rate(n)[0]) for n in (2, 3, 5, 8, 12)]
    assert rates[2][1] == _pair_rate(5)[0]
    values = [r for _, r in rates]
    assert all(a > b for a, b in zip(values, values[1:])), rates
    # two nodes polling each other every 100 ms: close to 20 exchanges/s per pair, minus collisions
    assert 12.0 < values[0] <= 20.5
    # about 1/k of each node's 10 Hz per neighbour, both directions: the round robin dominates
    n, r12 = rates[-1]
    assert 0.8 * 20.0 / (n - 1) * 0.6 < r12 < 20.0 / (n - 1)


def test_round_robin_each_node_polls_every_neighbour_evenly_at_the_period():
    spec = MacSpec()
    _, ex = _pair_rate(5, duration=60.0)
    for i in range(5):
        mine = ex.initiator == i
        counts = np.bincount(ex.responder[mine], minlength=5)
        counts = np.delete(counts, i)
        assert counts.max() - counts.min() <= 1
        gaps = np.diff(ex.t[mine])
        assert np.all(gaps >= spec.period_ms / 1000.0 * (1 - 1e-4))
    assert (ex.status == COLLISION).any()


def test_collisions_are_broken_by_the_random_backoff():
    """Two nodes starting in perfect phase collide once, then the backoff separates them."""
    spec = MacSpec(clock_ppm=0.0)
    nb, pf = _fully_connected(2, 30.0, spec)
    rng = np.random.default_rng(0)
    ex = simulate_mac(30.0, nb, pf, 0.5, spec, rng)
    assert ex.ok.mean() > 0.9


def test_channel_failures_lower_the_rate_and_trigger_backoff():
    spec = MacSpec()
    nb, pf = _fully_connected(3, 60.0, spec, p_fail=0.5)
    ex = simulate_mac(60.0, nb, pf, 0.5, spec, np.random.default_rng(1))
    assert 0.35 < ex.ok.mean() < 0.6
    ex_clean = simulate_mac(60.0, nb, np.zeros_like(pf), 0.5, spec, np.random.default_rng(1))
    assert ex.t.size < ex_clean.t.size  # backoff after failures: fewer polls in the same time


def test_ble_discovery_threshold_and_nine_second_eviction():
    spec = MacSpec(ble_shadowing_db=0.5)
    k = 40
    rssi = np.full((k, 3, 3), -200.0)
    strong = ble_rssi_dbm(np.array([5.0]), np.array([0.0]), spec)[0]
    weak = ble_rssi_dbm(np.array([5.0]), np.array([40.0]), spec)[0]  # behind a lot of concrete
    assert strong > spec.ble_rssi_threshold_dbm > weak
    rssi[:, 0, 1] = rssi[:, 1, 0] = strong
    rssi[:, 0, 2] = rssi[:, 2, 0] = weak
    rssi[20:, 0, 1] = rssi[20:, 1, 0] = -200.0  # node 1 walks away at t = 20 s
    nb = ble_neighbour_lists(rssi, spec, np.random.default_rng(0))
    assert not nb[0].any()  # nothing heard yet at t = 0
    assert nb[1:20, 0, 1].all() and not nb[:, 0, 2].any()
    # last heard at 19 s: kept while 9 s have not passed, evicted at the first check after
    assert nb[20:29, 0, 1].all() and not nb[29:, 0, 1].any()


def test_neighbour_list_keeps_only_the_strongest():
    spec = MacSpec(max_neighbours=2, ble_shadowing_db=0.5)
    rssi = np.full((5, 5, 5), -200.0)
    for j, level in zip(range(1, 5), (-60.0, -70.0, -80.0, -65.0)):
        rssi[:, 0, j] = level
    nb = ble_neighbour_lists(rssi, spec, np.random.default_rng(0))
    assert nb[3, 0].tolist() == [False, True, False, False, True]
