"""``locar demo``: the main job on an embedded default, no files needed.

Simulates a shortened run of the reference scenario ``paper-3floor-5users`` (design.md 5: 3 floors,
5 users walking freely, 9 beacons for the oracle), evaluates every method on it, and writes the report.
The scenario is embedded below (a test keeps it identical to ``scenarios/paper-3floor-5users.toml`` apart
from the duration), so an installed package needs no repository checkout.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from locar.eval.methods import DEFAULT_METHODS

DEMO_DURATION_S = 600.0
DEMO_OUT = "locar-report"

# The reference scenario (scenarios/paper-3floor-5users.toml), shortened to DEMO_DURATION_S.
DEMO_SCENARIO_TOML = f"""
name = "paper-3floor-5users"
description = "5 users walking freely across 3 floors of a 30 x 31 m office (demo: shortened run)"
seed = 1
duration_s = {DEMO_DURATION_S}

[building]
floors = 3
floor_height_m = 4.0
width_m = 30.0
depth_m = 31.0

[users]
count = 5
pattern = "random"

[static_tags]
count = 0

[beacons]
count = 9

[vio]
scale_error_std = 0.01
yaw_drift_deg_per_min = 0.5
jump_interval_s = 300.0

[uwb]
sigma_m = 0.10
nlos_bias_scale = 1.0
max_range_m = 30.0
outlier_rate = 0.005

[network]
latency_ms = 100.0
jitter_ms = 30.0
drop_rate = 0.02
"""


def demo_scenario(duration_s: float | None = None):
    """The embedded reference scenario as a validated :class:`locar.sim.Scenario`."""
    from locar.sim.scenario import Scenario

    data = tomllib.loads(DEMO_SCENARIO_TOML)
    if duration_s is not None:
        data["duration_s"] = float(duration_s)
    return Scenario.from_dict(data, source="<embedded demo scenario>")


def run_demo(out_dir: str | Path = DEMO_OUT, *, duration_s: float = DEMO_DURATION_S, seed: int | None = None,
             methods=DEFAULT_METHODS, workers: int = 2, filter_config=None, progress=None):
    """Simulate the embedded scenario, evaluate ``methods``, write the report into ``out_dir``.
    Returns ``(EvalResult, written paths)``."""
    from locar.eval.report import write_report
    from locar.eval.runner import evaluate
    from locar.sim import simulate

    scenario = demo_scenario(duration_s)
    sim_seed = scenario.seed if seed is None else int(seed)
    recording = simulate(scenario, seed=sim_seed, duration_s=duration_s)
    from locar.eval.network import network_of_scenario

    result = evaluate(recording, methods, sim_seed, filter_config=filter_config, workers=workers,
                      progress=progress, network=network_of_scenario(scenario))
    command = f"locar demo --duration {duration_s:g}" + (f" --seed {seed}" if seed is not None else "")
    paths = write_report(result, out_dir, command=command)
    return result, paths
