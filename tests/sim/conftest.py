from pathlib import Path

import pytest

from locar.sim import Scenario, building_for, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="session")
def reference() -> Scenario:
    return load_scenario(SCENARIOS / "paper-3floor-5users.toml")


@pytest.fixture(scope="session")
def building(reference):
    return building_for(reference.building)
