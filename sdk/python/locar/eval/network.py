"""The network between devices as the replay sees it: the simulator's :class:`locar.sim.NetworkModel`
(latency, gamma jitter, loss, VIO sharing rate), built from the scenario's ``[network]`` table for
simulated sources and with the design defaults (100 ms latency, 30 ms jitter, 2 % loss, 10 Hz) for
recordings (or the ``[network]`` table a recording's ``meta.toml`` carries, as simulated recordings do)."""

from __future__ import annotations


def default_network():
    from locar.sim import NetworkModel

    return NetworkModel()


def network_of_scenario(scenario):
    from locar.sim import NetworkModel

    return NetworkModel.from_spec(scenario.network)


def network_of_recording(recording):
    """The network a recording declares in its meta (``[network]`` with latency_s, jitter_s, drop_rate,
    vio_rate_hz), else the defaults."""
    from locar.errors import ConfigError
    from locar.sim import NetworkModel

    table = recording.meta.get("network") if isinstance(recording.meta, dict) else None
    if not isinstance(table, dict):
        return default_network()
    known = {"latency_s", "jitter_s", "drop_rate", "vio_rate_hz"}
    try:
        return NetworkModel(**{k: float(v) for k, v in table.items() if k in known})
    except (TypeError, ValueError) as err:
        raise ConfigError("meta.network", f"invalid network table {table!r}: {err}") from err
