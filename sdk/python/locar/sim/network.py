"""Network between devices: latency, jitter and loss of shared VIO and ranges.

The simulator does not apply these (a recording holds what each device measured, timestamped at the
source); the evaluation's replay does, per receiving display, with :func:`deliver` — pure functions of
their inputs and a seed, so a replay is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.sim.scenario import NetworkSpec


@dataclass(frozen=True)
class NetworkModel:
    """Message delivery between devices.

    ``latency_s`` mean one-way delay, ``jitter_s`` its standard deviation (gamma-distributed, so never
    negative), ``drop_rate`` probability a message is lost, ``vio_rate_hz`` rate at which a device shares
    its VIO pose with its neighbours.
    """

    latency_s: float = 0.100
    jitter_s: float = 0.030
    drop_rate: float = 0.02
    vio_rate_hz: float = 10.0

    def __post_init__(self) -> None:
        from locar.errors import ConfigError

        for name in ("latency_s", "jitter_s", "vio_rate_hz"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0 or (name == "vio_rate_hz" and value == 0):
                raise ConfigError(f"network.{name}", f"must be a finite number >= 0 (rate > 0), got {value!r}")
        if not 0.0 <= self.drop_rate <= 1.0:
            raise ConfigError("network.drop_rate", f"must be in [0, 1], got {self.drop_rate!r}")

    @staticmethod
    def from_spec(spec: NetworkSpec) -> "NetworkModel":
        return NetworkModel(spec.latency_ms / 1000.0, spec.jitter_ms / 1000.0, spec.drop_rate, spec.vio_rate_hz)

    def delays(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` one-way delays (s), mean ``latency_s``, std ``jitter_s``, all >= 0."""
        if self.jitter_s <= 0.0 or self.latency_s <= 0.0:
            return np.full(count, self.latency_s)
        shape = (self.latency_s / self.jitter_s) ** 2
        return rng.gamma(shape, self.latency_s / shape, count)


def deliver(model: NetworkModel, t_send: np.ndarray, seed: int | np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Arrival time and keep-mask of a stream of messages sent at ``t_send`` (N,) s.

    Returns ``(arrival (N,) s, keep (N,) bool)``; a dropped message has ``keep`` False (its arrival time
    is still filled in, so arrays stay aligned). Messages of one stream may arrive out of order, as
    over a real network. Deterministic for a given seed.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t_send = np.asarray(t_send, dtype=float)
    arrival = t_send + model.delays(t_send.size, rng)
    keep = rng.random(t_send.size) >= model.drop_rate
    return arrival, keep


def share_indices(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the samples of a time-sorted stream ``t`` (N,) that a device shares at ``rate_hz``:
    the first sample at or after each tick of a 1/rate_hz clock starting at t[0]."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    ticks = np.arange(t[0], t[-1] + 1e-12, 1.0 / rate_hz)
    idx = np.searchsorted(t, ticks - 1e-9, side="left")
    idx = idx[idx < t.size]
    return np.unique(idx)
