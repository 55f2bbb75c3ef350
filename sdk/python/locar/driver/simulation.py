"""Simulation backend: one node's ranges from the SDK simulator, delivered like a board's.

Thin on purpose: the simulator turns a scenario into a :class:`~locar.io.model.Recording` and
:class:`~locar.driver.replay.ReplayLink` plays the node's part of it, so the stack above the driver
(server, CLI, transports) runs without hardware and the truth (``link.recording.groundtruth``) is at
hand for checks.

The simulator is injected (``simulate=locar.sim.simulate``): the import contracts in pyproject.toml
keep drivers and the simulator independent of each other, and whoever wires the application (the
CLI, a test, a server) already holds both::

    from locar.sim import load_scenario, simulate
    link = SimulatedLink(load_scenario("scenarios/collab-1user-1tags.toml"), "u1", simulate=simulate)
"""

from __future__ import annotations

from typing import Callable

from locar.driver.replay import ReplayLink
from locar.io.model import Recording


class SimulatedLink(ReplayLink):
    """``scenario``: what ``simulate`` accepts (a ``locar.sim.Scenario``); ``node``: a simulated node id
    (``u1``, ``t1``, ``b1``...); ``seed``/``duration_s`` are passed to ``simulate``."""

    def __init__(self, scenario, node: str, *, simulate: Callable[..., Recording], seed: int | None = None,
                 duration_s: float | None = None, speed: float = 1.0, time_offset_s: float = 0.0,
                 queue_size: int = 100_000) -> None:
        recording = simulate(scenario, seed=seed, duration_s=duration_s)
        super().__init__(recording, node, speed=speed, time_offset_s=time_offset_s, queue_size=queue_size)
