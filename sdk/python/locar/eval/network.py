"""The network between devices as the replay sees it: the simulator's :class:`locar.sim.NetworkModel`
(latency, gamma jitter, loss, VIO sharing rate), built from the scenario's ``[network]`` table for
simulated sources and with the design defaults (100 ms latency, 30 ms jitter, 2 % loss, 10 Hz) for
recordings, whose own network is unknown."""

from __future__ import annotations


def default_network():
    from locar.sim import NetworkModel

    return NetworkModel()


def network_of_scenario(scenario):
    from locar.sim import NetworkModel

    return NetworkModel.from_spec(scenario.network)
