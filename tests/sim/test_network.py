import numpy as np
import pytest

from locar.errors import ConfigError
from locar.sim import NetworkModel, deliver, share_indices
from locar.sim.scenario import NetworkSpec


def test_delivery_is_deterministic_and_has_the_configured_statistics():
    model = NetworkModel.from_spec(NetworkSpec())
    assert (model.latency_s, model.jitter_s, model.drop_rate, model.vio_rate_hz) == (0.1, 0.03, 0.02, 10.0)
    t = np.arange(0.0, 2000.0, 0.01)
    a1, k1 = deliver(model, t, 7)
    a2, k2 = deliver(model, t, np.random.default_rng(7))
    assert np.array_equal(a1, a2) and np.array_equal(k1, k2)
    delay = a1 - t
    assert (delay >= 0).all()
    assert abs(delay.mean() - 0.1) < 0.002 and abs(delay.std() - 0.03) < 0.002
    assert abs((~k1).mean() - 0.02) < 0.002
    a3, _ = deliver(model, t, 8)
    assert not np.array_equal(a1, a3)


def test_zero_jitter_and_validation():
    model = NetworkModel(latency_s=0.05, jitter_s=0.0, drop_rate=0.0)
    arrival, keep = deliver(model, np.array([1.0, 2.0]), 0)
    assert arrival.tolist() == [1.05, 2.05] and keep.all()
    with pytest.raises(ConfigError, match="drop_rate"):
        NetworkModel(drop_rate=1.5)
    with pytest.raises(ConfigError, match="latency_s"):
        NetworkModel(latency_s=float("nan"))


def test_share_indices_decimates_60_hz_to_10_hz():
    t = np.arange(0.0, 10.0, 1.0 / 60.0)
    idx = share_indices(t, 10.0)
    assert idx.size == 100
    assert np.allclose(np.diff(t[idx]), 0.1, atol=1e-9)
    gappy = np.r_[t[:120], t[300:]]  # a VIO stall
    gi = share_indices(gappy, 10.0)
    assert np.all(np.diff(gappy[gi]) >= 0.1 - 1e-9) and gi.size < 100
    assert share_indices(np.zeros(0), 10.0).size == 0
