"""Transports between devices and servers: MQTT (paho-mqtt 2.x) topics and the device-side peer exchange.

``locar.transport.topics``   topic names ``locar/v1/{team}/{node}/{kind}`` and QoS per kind
``locar.transport.mqtt``     ``MqttTransport``: connect/auth/TLS, reconnect with backoff, resubscription,
                             protobuf payloads, malformed messages dropped and counted
``locar.transport.peer``     ``PeerExchange``: publishes one device's VIO (10 Hz) and ranges, feeds its
                             neighbours' into a ``RelativeLocalizer``
``locar.transport.mosquitto`` a private mosquitto process for tests and benchmarks
"""
