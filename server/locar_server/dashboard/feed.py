"""Feeds a :class:`DashboardState` from the team's MQTT topics (every kind, every node)."""

from __future__ import annotations

from locar.transport.mqtt import MqttMessage, MqttTransport
from locar.transport.topics import KINDS, QOS, subscription
from locar_server.dashboard.state import DashboardState


def subscribe_dashboard(state: DashboardState, broker_url: str, *, username: str | None = None, password: str | None = None) -> MqttTransport:
    """Connect to the broker and fold every message of ``state.team`` into ``state``."""

    def on_message(message: MqttMessage) -> None:
        if message.team == state.team:
            state.ingest(message.envelope, source=message.node)  # whose clock stamped it

    transport = MqttTransport(broker_url, username=username, password=password, on_message=on_message)
    for kind in KINDS:
        transport.subscribe(subscription(state.team, kind), qos=QOS[kind])
    transport.connect()
    return transport
