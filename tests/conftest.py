"""Shared fixtures: a real mosquitto broker on a free loopback port.

``mosquitto_broker``: anonymous broker, fresh per test.
``make_mosquitto_broker(users=None, admin_users=())``: factory for brokers with a password file
(username = team id, password = team token) and an ACL confining each team to ``locar/v1/<team>/#``.
Every broker has ``.url`` (``mqtt://127.0.0.1:PORT``), ``.host``, ``.port``, ``.restart()``, ``.stop()``,
``.start()``. Tests skip with a clear reason when mosquitto is not installed.
"""

from __future__ import annotations

import pytest
from hypothesis import settings

from locar.transport.mosquitto import MosquittoBroker, find_mosquitto

# Property tests search the same examples on every run (a test's own @settings inherit this profile):
# a fresh CI machine must not find a different input than the one that passed here. A random search is
# a deliberate act: pytest --hypothesis-profile=explore.
settings.register_profile("deterministic", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("deterministic")


def pytest_addoption(parser):
    parser.addoption("--hardware", action="store_true", default=False,
                     help="also run tests that need a real MDEK1001 board (see docs/driver.md)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs a real MDEK1001 board: run pytest with --hardware (docs/driver.md)")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def make_mosquitto_broker(tmp_path):
    if find_mosquitto() is None:
        pytest.skip("mosquitto is not installed (scripts/install-test-deps.sh installs it)")
    brokers: list[MosquittoBroker] = []

    def make(users: dict[str, str] | None = None, admin_users: tuple[str, ...] = ()) -> MosquittoBroker:
        broker = MosquittoBroker(users=users, admin_users=admin_users, workdir=tmp_path / f"mosquitto{len(brokers)}")
        brokers.append(broker)
        return broker.start()

    yield make
    for broker in brokers:
        broker.close()


@pytest.fixture
def mosquitto_broker(make_mosquitto_broker):
    return make_mosquitto_broker()
