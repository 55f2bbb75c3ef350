"""``GetSessionStatsResponse.remote`` (field 5) was added without breaking anyone: a client built from
the contract before it reads a new server's response (and keeps the new field when it passes the bytes
on), and a new client reads an old server's response with ``remote`` absent (all counters zero). The
same holds for ``RemoteStats.undecodable_dropped`` (field 8), added after the first seven."""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from locar.v1 import localization_service_pb2 as svc_pb2
from locar.v1 import types_pb2

# GetSessionStatsResponse as it was before `remote`: name -> (number, type).
BEFORE = {
    "team_id": (1, descriptor_pb2.FieldDescriptorProto.TYPE_STRING),
    "nodes": (2, descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE),
    "filter_cpu_s": (3, descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE),
    "session_duration_s": (4, descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE),
}
# RemoteStats as first published, before `undecodable_dropped` (8).
REMOTE_BEFORE = {
    "events_received": 1, "invalid_dropped": 2, "off_clock_dropped": 3, "overflow_dropped": 4,
    "source_limit_dropped": 5, "ranges_shed": 6, "fused_estimates_ignored": 7,
}


def _service_file() -> tuple[descriptor_pool.DescriptorPool, descriptor_pb2.FileDescriptorProto]:
    pool = descriptor_pool.DescriptorPool()
    types = descriptor_pb2.FileDescriptorProto()
    types_pb2.DESCRIPTOR.CopyToProto(types)
    pool.Add(types)
    service = descriptor_pb2.FileDescriptorProto()
    svc_pb2.DESCRIPTOR.CopyToProto(service)
    return pool, service


def _drop_named(items, name: str) -> None:
    """Remove the descriptor entries called ``name`` from a repeated field of a descriptor proto."""
    kept = [item for item in items if item.name != name]
    del items[:]
    items.extend(kept)


def _response_class_before_undecodable():
    """GetSessionStatsResponse whose RemoteStats has only its first seven fields."""
    pool, service = _service_file()
    _drop_named(next(m for m in service.message_type if m.name == "RemoteStats").field, "undecodable_dropped")
    pool.Add(service)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("locar.v1.GetSessionStatsResponse"))


def _old_response_class():
    """GetSessionStatsResponse from the contract without RemoteStats and without field 5."""
    pool, service = _service_file()
    _drop_named(service.message_type, "RemoteStats")
    _drop_named(next(m for m in service.message_type if m.name == "GetSessionStatsResponse").field, "remote")
    pool.Add(service)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("locar.v1.GetSessionStatsResponse"))


def _new_response():
    return svc_pb2.GetSessionStatsResponse(
        team_id="team-a",
        nodes=[svc_pb2.NodeSessionStats(node_id="alice", connected=True, vio_received=10, dropped=1)],
        filter_cpu_s=0.5,
        session_duration_s=12.0,
        remote=svc_pb2.RemoteStats(events_received=40, invalid_dropped=1, off_clock_dropped=2, overflow_dropped=3,
                                   source_limit_dropped=4, ranges_shed=5, fused_estimates_ignored=6,
                                   undecodable_dropped=7),
    )


def test_the_fields_before_remote_keep_their_numbers_and_types():
    fields = {f.name: (f.number, f.type) for f in svc_pb2.GetSessionStatsResponse.DESCRIPTOR.fields}
    assert {name: fields[name] for name in BEFORE} == BEFORE
    assert fields["remote"] == (5, descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE)
    # counters: unsigned, never reused numbers
    remote = svc_pb2.RemoteStats.DESCRIPTOR.fields
    assert all(f.type == descriptor_pb2.FieldDescriptorProto.TYPE_UINT64 for f in remote)
    assert sorted(f.number for f in remote) == list(range(1, len(remote) + 1))
    numbers = {f.name: f.number for f in remote}
    assert {name: numbers[name] for name in REMOTE_BEFORE} == REMOTE_BEFORE
    assert numbers["undecodable_dropped"] == 8


def test_an_old_client_reads_a_new_response_and_keeps_the_new_field():
    Old = _old_response_class()
    assert "remote" not in Old.DESCRIPTOR.fields_by_name
    new = _new_response()
    old = Old.FromString(new.SerializeToString())
    assert (old.team_id, old.filter_cpu_s, old.session_duration_s) == ("team-a", 0.5, 12.0)
    assert [(n.node_id, n.vio_received, n.dropped) for n in old.nodes] == [("alice", 10, 1)]
    # field 5 travels on as an unknown field: re-serialized by the old client, the new one reads it back
    assert svc_pb2.GetSessionStatsResponse.FromString(old.SerializeToString()) == new


def test_a_new_client_reads_an_old_response_with_remote_absent():
    Old = _old_response_class()
    old = Old(team_id="team-a", filter_cpu_s=0.5, session_duration_s=12.0)
    old.nodes.add(node_id="alice", vio_received=10)
    new = svc_pb2.GetSessionStatsResponse.FromString(old.SerializeToString())
    assert new.team_id == "team-a" and [n.node_id for n in new.nodes] == ["alice"]
    assert not new.HasField("remote")
    assert all(getattr(new.remote, f.name) == 0 for f in svc_pb2.RemoteStats.DESCRIPTOR.fields)


def test_a_client_before_undecodable_dropped_reads_a_new_response_and_keeps_it():
    Before = _response_class_before_undecodable()
    assert "undecodable_dropped" not in Before.DESCRIPTOR.fields_by_name["remote"].message_type.fields_by_name
    new = _new_response()
    old = Before.FromString(new.SerializeToString())
    assert {name: getattr(old.remote, name) for name in REMOTE_BEFORE} == {name: getattr(new.remote, name) for name in REMOTE_BEFORE}
    assert svc_pb2.GetSessionStatsResponse.FromString(old.SerializeToString()) == new
    # and a new client reads that older server's RemoteStats with undecodable_dropped zero
    older = Before(team_id="team-a")
    older.remote.invalid_dropped = 3
    back = svc_pb2.GetSessionStatsResponse.FromString(older.SerializeToString())
    assert (back.remote.invalid_dropped, back.remote.undecodable_dropped) == (3, 0)
