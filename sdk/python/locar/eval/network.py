"""The network between devices as the replay sees it: when (and whether) a shared VIO sample arrives.

The replay uses the simulator's :class:`locar.sim.NetworkModel` when it is available, built from the
scenario's ``[network]`` table for simulated sources and from the design defaults (100 ms latency, 30 ms
jitter, 2 % loss) for recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_LATENCY_MS = 100.0
DEFAULT_JITTER_MS = 30.0
DEFAULT_DROP_RATE = 0.02


@dataclass(frozen=True)
class NetworkParams:
    """Latency (ms), jitter (ms, standard deviation) and message loss probability of shared messages."""

    latency_ms: float = DEFAULT_LATENCY_MS
    jitter_ms: float = DEFAULT_JITTER_MS
    drop_rate: float = DEFAULT_DROP_RATE


def deliver(network, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Arrival times (N,) s of messages sent at ``t`` (N,) s; NaN for lost messages.

    ``network`` is a :class:`NetworkParams`, an object with the same three attributes (a scenario's network
    table), or None for the defaults. Arrival never precedes sending; the order of arrivals may differ from
    the order of sending (jitter), as on a real network.
    """
    if network is None:
        network = NetworkParams()
    t = np.asarray(t, dtype=float)
    latency = float(network.latency_ms) / 1000.0
    jitter = float(network.jitter_ms) / 1000.0
    delay = latency + jitter * rng.standard_normal(t.size)
    arrival = t + np.maximum(delay, 0.0)
    lost = rng.random(t.size) < float(network.drop_rate)
    arrival[lost] = np.nan
    return arrival


def network_of_scenario(scenario) -> NetworkParams:
    """The network parameters of a scenario's ``[network]`` table (design defaults for missing keys)."""
    table = getattr(scenario, "network", None)
    if table is None:
        return NetworkParams()
    get = table.get if isinstance(table, dict) else (lambda k, d: getattr(table, k, d))
    return NetworkParams(
        latency_ms=float(get("latency_ms", DEFAULT_LATENCY_MS)),
        jitter_ms=float(get("jitter_ms", DEFAULT_JITTER_MS)),
        drop_rate=float(get("drop_rate", DEFAULT_DROP_RATE)),
    )
