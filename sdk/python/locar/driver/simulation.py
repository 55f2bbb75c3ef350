"""Simulation backend: one node's ranges from the SDK simulator, delivered like a board's.

Thin on purpose: :func:`locar.sim.simulate` writes a :class:`~locar.io.model.Recording` and
:class:`~locar.driver.replay.ReplayLink` plays the node's part of it, so the stack above the driver
(server, CLI, transports) runs without hardware and the truth (``link.recording.groundtruth``) is at
hand for checks.
"""

from __future__ import annotations

from pathlib import Path

from locar.driver.replay import ReplayLink


class SimulatedLink(ReplayLink):
    """``scenario``: a :class:`locar.sim.Scenario` or the path of a scenario TOML file; ``node``: one of
    the simulated node ids (``u1``, ``t1``, ``b1``...). ``seed``/``duration_s`` as in ``simulate``."""

    def __init__(self, scenario, node: str, *, seed: int | None = None, duration_s: float | None = None,
                 speed: float = 1.0, time_offset_s: float = 0.0, queue_size: int = 100_000) -> None:
        from locar.sim import load_scenario, simulate  # lazy: the simulator pulls numba

        if isinstance(scenario, (str, Path)):
            scenario = load_scenario(scenario)
        recording = simulate(scenario, seed=seed, duration_s=duration_s)
        super().__init__(recording, node, speed=speed, time_offset_s=time_offset_s, queue_size=queue_size)
