"""Recording <-> protobuf log conversion is lossless; invalid logs fail with the message index."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from locar.errors import (
    BadValueError,
    FramingError,
    NonUnitQuaternionError,
    RecordingError,
    TimeOrderError,
    UnknownNodeError,
)
from locar.io.convert import convert
from locar.io.delimited import read_delimited_file, write_delimited_file
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.io.pblog import envelopes_to_recording, read_pblog, recording_to_envelopes, write_pblog
from locar.io.recording import read_recording, recording_differences, write_recording
from locar.v1 import envelope_pb2, types_pb2

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
node_ids = st.text(
    alphabet=st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), min_size=1, max_size=6
).filter(lambda s: s == s.strip())


def _quaternion(draw) -> list[float]:
    while True:
        q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
        n = np.linalg.norm(q)
        if n > 0.1:
            return (q / n).tolist()


def _times(draw, max_size: int) -> list[float]:
    return sorted(set(draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False), max_size=max_size))))


def _pose_table(draw, ids: list[str], max_rows: int) -> PoseTable:
    rows = []
    for node in ids:
        for t in _times(draw, max_rows):
            rows.append((t, node, [draw(finite) for _ in range(3)], _quaternion(draw)))
    if not rows:
        return PoseTable.empty()
    order = np.argsort([r[0] for r in rows], kind="stable")
    rows = [rows[i] for i in order]
    return PoseTable(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows], dtype=object),
        np.array([r[2] for r in rows]).reshape(-1, 3),
        np.array([r[3] for r in rows]).reshape(-1, 4),
    )


maybe_nan = st.one_of(st.just(math.nan), st.floats(-200, 200, allow_nan=False))


@st.composite
def recordings(draw) -> Recording:
    ids = draw(st.lists(node_ids, min_size=2, max_size=4, unique=True))
    nodes = []
    for node_id in ids:
        kind = draw(st.sampled_from(["mobile", "static", "beacon"]))
        position = tuple(draw(finite) for _ in range(3)) if kind == "beacon" else None
        nodes.append(NodeInfo(node_id, kind, position, draw(st.booleans())))
    vio = _pose_table(draw, ids, 4)
    groundtruth = _pose_table(draw, ids[:2], 3)
    extra_names = draw(st.lists(st.sampled_from(["rssi_dbm", "quality", "first_path_dbm"]), unique=True))
    rows = []
    for _ in range(draw(st.integers(0, 3))):
        a, b = draw(st.permutations(ids))[:2]
        for t in _times(draw, 3):
            rows.append((t, a, b, draw(finite), [draw(maybe_nan) for _ in extra_names]))
    # One stream per ordered pair: drop repeated (t, pair) drawn by chance.
    seen, unique_rows = set(), []
    for r in rows:
        if (r[0], r[1], r[2]) not in seen:
            seen.add((r[0], r[1], r[2]))
            unique_rows.append(r)
    unique_rows.sort(key=lambda r: r[0])
    n = len(unique_rows)
    ranges = RangeTable(
        np.array([r[0] for r in unique_rows], dtype=float),
        np.array([r[1] for r in unique_rows], dtype=object),
        np.array([r[2] for r in unique_rows], dtype=object),
        np.array([r[3] for r in unique_rows], dtype=float),
        {name: np.array([r[4][k] for r in unique_rows], dtype=float).reshape(n) for k, name in enumerate(extra_names)},
    )
    meta = draw(st.dictionaries(
        st.sampled_from(["seed", "site", "scenario", "notes", "gain"]),
        st.one_of(st.integers(-10**6, 10**6), finite, st.text(max_size=8), st.booleans(),
                  st.lists(st.integers(0, 9), max_size=3)),
        max_size=3,
    ))
    return Recording(
        name=draw(st.text(min_size=1, max_size=8)), nodes=tuple(nodes), vio=vio, ranges=ranges,
        groundtruth=groundtruth, source_up_axis=draw(st.sampled_from(["y", "z"])), meta=meta,
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(rec=recordings())
def test_recording_to_pblog_to_recording_is_identical(rec, tmp_path):
    path = tmp_path / "rec.pblog"
    write_pblog(rec, path)
    assert recording_differences(rec, read_pblog(path)) == []


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(rec=recordings(), up_axis=st.sampled_from(["y", "z"]))
def test_directory_to_pblog_and_back_is_identical(rec, up_axis, tmp_path):
    # The directory form adds source_up_axis = up_axis; everything else must survive both formats.
    directory = tmp_path / f"rec-{up_axis}"
    if directory.exists():
        for f in directory.iterdir():
            f.unlink()
    loaded = read_recording(write_recording(rec, directory, up_axis=up_axis))
    assert recording_differences(rec, loaded) == (
        [] if rec.source_up_axis == up_axis else [f"source_up_axis: {rec.source_up_axis!r} != {up_axis!r}"]
    )
    path = tmp_path / "dir.pblog"
    write_pblog(loaded, path)
    assert recording_differences(loaded, read_pblog(path)) == []


def test_control_characters_in_names_and_meta_survive_the_directory_form(tmp_path):
    # TOML forbids raw control characters and DEL (U+007F) in strings; JSON escaping covers all but DEL.
    text = "a\x7fb\x01\n\"\\"
    rec = Recording(text, (NodeInfo("a"), NodeInfo("b")), _simple().vio, _simple().ranges, PoseTable.empty(),
                    meta={"notes": text, "site": {text: text}})
    loaded = read_recording(write_recording(rec, tmp_path / "rec"))
    assert recording_differences(rec, loaded) == []


def _simple() -> Recording:
    vio = PoseTable(np.array([0.0, 0.0, 0.5]), np.array(["a", "b", "a"], dtype=object), np.zeros((3, 3)),
                    np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    ranges = RangeTable(np.array([0.1]), np.array(["a"], dtype=object), np.array(["b"], dtype=object), np.array([2.0]))
    return Recording("simple", (NodeInfo("a"), NodeInfo("b")), vio, ranges, PoseTable.empty())


def test_log_layout_header_announcements_then_samples_by_time(tmp_path):
    path = tmp_path / "x.pblog"
    assert write_pblog(_simple(), path) == 1 + 2 + 3 + 1
    kinds = [e.WhichOneof("payload") for e in read_delimited_file(path, envelope_pb2.Envelope)]
    assert kinds == ["recording_header", "announcement", "announcement", "vio", "vio", "range", "vio"]


def test_log_without_header_infers_nodes(tmp_path):
    envelopes = [e for e in recording_to_envelopes(_simple()) if e.WhichOneof("payload") in ("vio", "range")]
    envelopes.append(envelope_pb2.Envelope(notice=types_pb2.SessionNotice(message="skipped")))
    rec = envelopes_to_recording(envelopes, source=tmp_path / "live.pblog")
    assert rec.name == "live" and rec.node_ids == ["a", "b"] and len(rec.vio) == 3 and len(rec.ranges) == 1


def _log_with(tmp_path, mutate):
    envelopes = list(recording_to_envelopes(_simple()))
    mutate(envelopes)
    path = tmp_path / "bad.pblog"
    write_delimited_file(path, envelopes)
    return path


def test_unannounced_node_names_the_message(tmp_path):
    def mutate(envs):
        envs[4].vio.node_id = "ghost"  # message 5
    with pytest.raises(UnknownNodeError) as info:
        read_pblog(_log_with(tmp_path, mutate))
    assert info.value.line == 5 and "ghost" in str(info.value)


def test_non_unit_quaternion_in_log(tmp_path):
    def mutate(envs):
        envs[3].vio.orientation.w = 2.0  # message 4
    with pytest.raises(NonUnitQuaternionError) as info:
        read_pblog(_log_with(tmp_path, mutate))
    assert info.value.line == 4


def test_time_backwards_in_log(tmp_path):
    def mutate(envs):
        envs[6].vio.time_s = -1.0  # a: 0.0 then -1.0 (message 7)
    with pytest.raises(TimeOrderError) as info:
        read_pblog(_log_with(tmp_path, mutate))
    assert info.value.line == 7


def test_truncated_log_is_a_framing_error(tmp_path):
    path = tmp_path / "t.pblog"
    write_pblog(_simple(), path)
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(FramingError):
        read_pblog(path)


# A log must hold only what a recording directory can: read_pblog used to accept these, then
# converting to a directory failed with an AttributeError (or wrote a meta.toml the reader refuses).


def _beacon(position: types_pb2.Vec3 | None, node_id: str = "c") -> envelope_pb2.Envelope:
    a = types_pb2.NodeAnnouncement(node_id=node_id, kind=types_pb2.NODE_KIND_BEACON)
    if position is not None:
        a.position_m.CopyFrom(position)
    return envelope_pb2.Envelope(announcement=a)


@pytest.mark.parametrize(
    "mutate, line, fragment",
    [
        (lambda envs: envs.insert(3, _beacon(types_pb2.Vec3(x=math.nan))), 4, "position must be [x, y, z] (finite metres)"),
        (lambda envs: envs.insert(3, _beacon(types_pb2.Vec3(z=math.inf))), 4, "position must be [x, y, z] (finite metres)"),
        (lambda envs: envs.insert(3, _beacon(None)), 4, "beacon 'c' needs position"),
        (lambda envs: envs.insert(3, _beacon(types_pb2.Vec3(), node_id=" c")), 4, "id must be a non-empty string"),
        (lambda envs: envs.insert(3, _beacon(types_pb2.Vec3(), node_id="a")), 4, "node 'a' is declared twice"),
        (lambda envs: envs[0].recording_header.__setattr__("extra_meta_json", "[1, 2]"), 1, "must be a JSON object"),
        (lambda envs: envs[0].recording_header.__setattr__("extra_meta_json", '{"name": "x"}'), 1, "reserved"),
        (lambda envs: envs[0].recording_header.__setattr__("extra_meta_json", "[" * 100_000 + "]" * 100_000), 1,
         "extra_meta_json is not valid JSON"),
        (lambda envs: envs[0].recording_header.__setattr__("name", ""), 1, "recording_header.name is empty"),
    ],
    ids=["nan-position", "inf-position", "beacon-without-position", "id-with-space", "duplicate-id",
         "meta-not-an-object", "meta-reserved-key", "meta-nested-deeply", "empty-name"],
)
def test_log_content_a_recording_directory_refuses_is_refused(tmp_path, mutate, line, fragment):
    path = _log_with(tmp_path, mutate)
    with pytest.raises(BadValueError) as info:
        read_pblog(path)
    assert info.value.line == line and fragment in str(info.value), info.value
    with pytest.raises(BadValueError):
        convert(path, tmp_path / "out")


def test_meta_too_deep_for_toml_is_refused_on_conversion(tmp_path):
    def mutate(envs):
        envs[0].recording_header.extra_meta_json = '{"k": ' + "[" * 900 + "]" * 900 + "}"
    path = _log_with(tmp_path, mutate)
    with pytest.raises(RecordingError, match="nested too deeply"):  # by the JSON reader or the TOML writer
        convert(path, tmp_path / "out")


def test_log_without_announcements_refuses_an_empty_node_id(tmp_path):
    envelopes = [e for e in recording_to_envelopes(_simple()) if e.WhichOneof("payload") == "vio"]
    envelopes[1].vio.node_id = ""  # message 2
    path = tmp_path / "live.pblog"
    write_delimited_file(path, envelopes)
    with pytest.raises(BadValueError) as info:
        read_pblog(path)
    assert info.value.line == 2 and "id must be a non-empty string" in str(info.value), info.value


def test_directory_given_for_a_log_is_a_recording_error(tmp_path):
    (tmp_path / "dir.pblog").mkdir()
    with pytest.raises(RecordingError, match="is a directory"):
        read_pblog(tmp_path / "dir.pblog")
    with pytest.raises(RecordingError, match="is a directory"):
        write_pblog(_simple(), tmp_path / "dir.pblog")
