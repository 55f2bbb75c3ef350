"""The broker fixture itself: a real mosquitto that restarts on the same port and enforces team auth."""

import socket
import threading

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion


def _connect_result(broker, username=None, password=None) -> int:
    """Reason code value of a CONNACK (0 = accepted)."""
    done = threading.Event()
    result: list[int] = []
    client = mqtt.Client(CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv311)
    if username is not None:
        client.username_pw_set(username, password)

    def on_connect(_client, _userdata, _flags, reason_code, _props):
        result.append(reason_code.value)
        done.set()

    client.on_connect = on_connect
    client.connect(broker.host, broker.port)
    client.loop_start()
    try:
        assert done.wait(5.0)
    finally:
        client.loop_stop()
        client.disconnect()
    return result[0]


def test_broker_accepts_and_restarts_on_the_same_port(mosquitto_broker):
    port = mosquitto_broker.port
    with socket.create_connection((mosquitto_broker.host, port), timeout=1):
        pass
    mosquitto_broker.restart()
    assert mosquitto_broker.running and mosquitto_broker.port == port
    assert _connect_result(mosquitto_broker) == 0


def test_password_broker_refuses_wrong_token(make_mosquitto_broker):
    broker = make_mosquitto_broker(users={"team-a": "token-a"})
    assert _connect_result(broker, "team-a", "token-a") == 0
    assert _connect_result(broker, "team-a", "wrong") != 0
    assert _connect_result(broker) != 0
