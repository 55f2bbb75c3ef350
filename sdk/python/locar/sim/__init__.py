"""LocAR simulator: a multi-floor office, people walking with hand-held VIO + UWB devices, a
firmware-like UWB MAC and range-error model; output is a :class:`locar.io.model.Recording`.

Entry points: :func:`load_scenario` (TOML -> :class:`Scenario`), :func:`simulate`
(Scenario -> Recording), :class:`NetworkModel` + :func:`deliver` (applied by the evaluation's replay).
Model details and calibration: ``docs/simulator.md``.
"""

from locar.sim.building import Building, Crossings
from locar.sim.network import NetworkModel, deliver, share_indices
from locar.sim.scenario import Scenario, load_scenario
from locar.sim.simulator import SimulationDetail, building_for, simulate, simulate_detailed

__all__ = [
    "Building",
    "Crossings",
    "NetworkModel",
    "Scenario",
    "SimulationDetail",
    "building_for",
    "deliver",
    "load_scenario",
    "share_indices",
    "simulate",
    "simulate_detailed",
]
