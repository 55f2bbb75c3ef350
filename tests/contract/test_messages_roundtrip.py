"""Every message of the contract survives serialize -> parse, and the service shapes are as documented."""

from __future__ import annotations

import math

import pytest
from google.protobuf.descriptor import FieldDescriptor

from locar.v1 import (
    envelope_pb2,
    groundtruth_service_pb2,
    groundtruth_service_pb2_grpc,
    localization_service_pb2,
    localization_service_pb2_grpc,
    types_pb2,
)

MODULES = [types_pb2, envelope_pb2, localization_service_pb2, groundtruth_service_pb2]


def _all_message_classes():
    from google.protobuf import message_factory

    out = []
    for module in MODULES:
        for name, desc in module.DESCRIPTOR.message_types_by_name.items():
            out.append(pytest.param(message_factory.GetMessageClass(desc), id=desc.full_name))
    return out


def _fill(message, depth: int = 0, counter: list[int] | None = None) -> None:
    """Sets every field to a distinct non-default value (first oneof member only)."""
    counter = counter if counter is not None else [0]
    seen_oneofs = set()
    for field in message.DESCRIPTOR.fields:
        oneof = field.containing_oneof
        # Real oneofs: fill only the first member. Synthetic ones ("_rssi_dbm", proto3 optional) always.
        if oneof is not None and not oneof.name.startswith("_"):
            if oneof.name in seen_oneofs:
                continue
            seen_oneofs.add(oneof.name)
        counter[0] += 1
        n = counter[0]
        is_repeated = field.is_repeated
        if field.message_type is not None and field.message_type.GetOptions().map_entry:
            getattr(message, field.name)["key_" + str(n)] = n + 0.25
            continue
        if field.type == FieldDescriptor.TYPE_MESSAGE:
            if depth > 4:
                continue
            target = getattr(message, field.name).add() if is_repeated else getattr(message, field.name)
            _fill(target, depth + 1, counter)
            if not is_repeated:
                target.SetInParent()
            continue
        value = _value(field, n)
        if is_repeated:
            getattr(message, field.name).extend([value, value])
        else:
            setattr(message, field.name, value)


def _value(field, n):
    t = field.type
    if t in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return n + 0.5
    if t == FieldDescriptor.TYPE_BOOL:
        return True
    if t == FieldDescriptor.TYPE_STRING:
        return f"s{n}-ü"
    if t == FieldDescriptor.TYPE_BYTES:
        return bytes([n % 256, 0, 255])
    if t == FieldDescriptor.TYPE_ENUM:
        return field.enum_type.values[-1].number
    return n


@pytest.mark.parametrize("cls", _all_message_classes())
def test_message_round_trips(cls):
    message = cls()
    _fill(message)
    data = message.SerializeToString()
    assert data, f"{cls.DESCRIPTOR.full_name} serialized to nothing: the filler missed its fields"
    parsed = cls()
    parsed.ParseFromString(data)
    assert parsed == message
    assert parsed.SerializeToString(deterministic=True) == message.SerializeToString(deterministic=True)


def test_envelope_carries_every_payload_kind():
    names = {f.name for f in envelope_pb2.Envelope.DESCRIPTOR.oneofs_by_name["payload"].fields}
    assert {"vio", "range", "estimate", "announcement", "check_in", "check_in_round"} <= names
    for name in names:
        env = envelope_pb2.Envelope(team_id="t", sender_id="a")
        getattr(env, name).SetInParent()
        again = envelope_pb2.Envelope.FromString(env.SerializeToString())
        assert again.WhichOneof("payload") == name


def test_optional_range_fields_have_presence():
    r = types_pb2.RangeSample(initiator_id="a", responder_id="b", time_s=1.0, distance_m=2.0)
    again = types_pb2.RangeSample.FromString(r.SerializeToString())
    assert not again.HasField("rssi_dbm") and not again.HasField("quality")
    r.rssi_dbm = 0.0  # zero is a value, not absence
    again = types_pb2.RangeSample.FromString(r.SerializeToString())
    assert again.HasField("rssi_dbm") and again.rssi_dbm == 0.0


def test_doubles_are_exact_on_the_wire():
    values = [math.pi, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, float("inf")]
    for v in values:
        s = types_pb2.VioSample(time_s=v)
        assert types_pb2.VioSample.FromString(s.SerializeToString()).time_s == v


def test_service_shapes():
    loc = localization_service_pb2.DESCRIPTOR.services_by_name["LocalizationService"]
    session = loc.methods_by_name["Session"]
    assert session.client_streaming and session.server_streaming
    for name in ("GetEstimates", "GetSessionStats"):
        m = loc.methods_by_name[name]
        assert not m.client_streaming and not m.server_streaming
        assert m.input_type.name == f"{name}Request" and m.output_type.name == f"{name}Response"
    gt = groundtruth_service_pb2.DESCRIPTOR.services_by_name["GroundTruthService"]
    assert set(gt.methods_by_name) >= {"CheckIn", "OpenRound", "GetRound", "WatchRounds"}
    watch = gt.methods_by_name["WatchRounds"]
    assert watch.server_streaming and not watch.client_streaming
    # The grpc modules expose stubs and servicer bases under the usual names.
    assert hasattr(localization_service_pb2_grpc, "LocalizationServiceStub")
    assert hasattr(localization_service_pb2_grpc, "add_LocalizationServiceServicer_to_server")
    assert hasattr(groundtruth_service_pb2_grpc, "GroundTruthServiceServicer")


def test_enums_have_unspecified_zero():
    for module in MODULES:
        for enum in module.DESCRIPTOR.enum_types_by_name.values():
            assert enum.values_by_number[0].name.endswith("_UNSPECIFIED"), enum.full_name
