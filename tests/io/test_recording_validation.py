"""Recording directory reader: valid input loads exactly; every defect names file, line and fix."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from locar.errors import (
    BadValueError,
    DuplicateRowError,
    LocarError,
    MissingColumnError,
    NonUnitQuaternionError,
    RecordingError,
    TimeOrderError,
    UnknownNodeError,
)
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.io.recording import read_recording, recording_differences, write_recording

META = """name = "tiny"
up_axis = "y"
site = "lab"
seed = 3

[[nodes]]
id = "a"
kind = "mobile"

[[nodes]]
id = "b"
kind = "mobile"

[[nodes]]
id = "s1"
kind = "static"
scored = false

[[nodes]]
id = "bc"
kind = "beacon"
position = [1.0, 2.0, 3.0]
"""

S = math.sqrt(0.5)
VIO = [
    "t,node,px,py,pz,qx,qy,qz,qw",  # line 1
    "0.0,a,0,0,0,0,0,0,1",  # line 2
    "0.0,b,1,0,0,0,0,0,1",  # line 3
    "0.1,a,0.1,0,0,0,0,0,1",  # line 4
    f"0.1,b,1.1,0,0,0,{S},0,{S}",  # line 5
    "0.2,a,0.2,0,0,0,0,0,1",  # line 6
    "0.2,b,1.2,0,0,0,0,0,1",  # line 7
]
RANGES = [
    "t,initiator,responder,range_m,rssi_dbm",  # line 1
    "0.05,a,b,1.0,-80.5",  # line 2
    "0.06,a,s1,2.0,",  # line 3
    "0.06,b,a,1.0,-81",  # line 4
    "0.15,a,b,1.1,-79",  # line 5
]
GT = [
    "t,node,px,py,pz,qx,qy,qz,qw",
    "0.0,a,5,0,5,0,0,0,1",
    "0.1,b,6,0,5,0,0,0,1",
]


def make_dir(tmp_path: Path, *, meta=META, vio=VIO, ranges=RANGES, gt=GT) -> Path:
    root = tmp_path / "rec"
    root.mkdir()
    if meta is not None:
        (root / "meta.toml").write_text(meta)
    for name, lines in (("vio.csv", vio), ("ranges.csv", ranges), ("groundtruth.csv", gt)):
        if lines is not None:
            (root / name).write_text("\n".join(lines) + "\n")
    return root


def replace(lines: list[str], line: int, text: str) -> list[str]:
    out = list(lines)
    out[line - 1] = text
    return out


def expect(tmp_path, error_type, file: str, line: int | None, fragment: str, **files):
    root = make_dir(tmp_path, **files)
    with pytest.raises(error_type) as info:
        read_recording(root)
    err = info.value
    assert isinstance(err, RecordingError) and isinstance(err, LocarError)
    assert Path(err.path).name == file, err
    assert err.line == line, err
    assert fragment in str(err), err
    if line is not None:
        assert f"{file}:{line}:" in str(err)
    return err


def test_valid_recording_loads(tmp_path):
    rec = read_recording(make_dir(tmp_path))
    assert rec.name == "tiny" and rec.up_axis == "y" and rec.source_up_axis == "y"
    assert rec.meta == {"site": "lab", "seed": 3}
    assert rec.node_ids == ["a", "b", "s1", "bc"]
    assert rec.node("s1") == NodeInfo("s1", "static", None, False)
    assert rec.node("bc").position == (1.0, 2.0, 3.0)
    assert len(rec.vio) == 6 and rec.vio.node.tolist() == ["a", "b", "a", "b", "a", "b"]
    assert rec.vio.orientation[3].tolist() == [0.0, S, 0.0, S]
    assert rec.ranges.range_m.tolist() == [1.0, 2.0, 1.0, 1.1]
    rssi = rec.ranges.extras["rssi_dbm"]
    assert rssi[0] == -80.5 and math.isnan(rssi[1]) and rssi[2] == -81.0
    assert len(rec.groundtruth) == 2


def test_rows_are_sorted_by_time_keeping_per_node_order(tmp_path):
    vio = [VIO[0], "0.2,b,0,0,0,0,0,0,1", "0.0,a,0,0,0,0,0,0,1", "0.1,a,0,0,0,0,0,0,1", "0.3,b,0,0,0,0,0,0,1"]
    rec = read_recording(make_dir(tmp_path, vio=vio))
    assert rec.vio.t.tolist() == [0.0, 0.1, 0.2, 0.3]
    assert rec.vio.node.tolist() == ["a", "a", "b", "b"]


def test_groundtruth_file_is_optional(tmp_path):
    rec = read_recording(make_dir(tmp_path, gt=None))
    assert len(rec.groundtruth) == 0


def test_quoted_ids_take_the_exact_path(tmp_path):
    meta = META.replace('id = "b"', 'id = "b,2"')
    vio = [line.replace(",b,", ',"b,2",') for line in VIO]
    ranges = [RANGES[0], '0.05,a,"b,2",1.0,-80']
    gt = [line.replace(",b,", ',"b,2",') for line in GT]
    rec = read_recording(make_dir(tmp_path, meta=meta, vio=vio, ranges=ranges, gt=gt))
    assert "b,2" in rec.vio.node.tolist()
    assert rec.ranges.responder.tolist() == ["b,2"]


# ---------------------------------------------------------------------------- each defect kind


def test_missing_column(tmp_path):
    vio = [VIO[0].replace(",qw", "")] + [line.rsplit(",", 1)[0] for line in VIO[1:]]
    err = expect(tmp_path, MissingColumnError, "vio.csv", 1, "qw", vio=vio)
    assert "header must contain" in str(err)


def test_missing_range_column(tmp_path):
    ranges = ["t,initiator,responder,distance"] + [",".join(line.split(",")[:4]) for line in RANGES[1:]]
    expect(tmp_path, MissingColumnError, "ranges.csv", 1, "range_m", ranges=ranges)


def test_non_numeric_value(tmp_path):
    expect(tmp_path, BadValueError, "vio.csv", 4, "'abc' is not a number", vio=replace(VIO, 4, "0.1,a,abc,0,0,0,0,0,1"))


def test_non_numeric_time_in_ranges(tmp_path):
    expect(tmp_path, BadValueError, "ranges.csv", 3, "column 't'", ranges=replace(RANGES, 3, "soon,a,s1,2.0,"))


def test_non_numeric_extra_column(tmp_path):
    expect(tmp_path, BadValueError, "ranges.csv", 5, "rssi_dbm", ranges=replace(RANGES, 5, "0.15,a,b,1.1,loud"))


@pytest.mark.parametrize("cell", ["nan", "NaN", "inf", "-inf"])
def test_nan_or_inf(tmp_path, cell):
    expect(tmp_path, BadValueError, "vio.csv", 5, "not a finite number", vio=replace(VIO, 5, f"0.1,b,1.1,{cell},0,0,0,0,1"))


def test_nan_range(tmp_path):
    expect(tmp_path, BadValueError, "ranges.csv", 2, "range_m", ranges=replace(RANGES, 2, "0.05,a,b,nan,-80"))


def test_empty_cell(tmp_path):
    expect(tmp_path, BadValueError, "groundtruth.csv", 3, "column 'pz'", gt=replace(GT, 3, "0.1,b,6,0,,0,0,0,1"))


def test_non_unit_quaternion(tmp_path):
    err = expect(
        tmp_path, NonUnitQuaternionError, "vio.csv", 6, "norm", vio=replace(VIO, 6, "0.2,a,0.2,0,0,0,0,0,0.9")
    )
    assert "normalise" in str(err)


def test_quaternion_within_tolerance_is_accepted(tmp_path):
    rec = read_recording(make_dir(tmp_path, vio=replace(VIO, 6, "0.2,a,0.2,0,0,0,0,0,1.0005")))
    assert rec.vio.orientation[4, 3] == 1.0005  # kept as written, not silently renormalised


def test_unknown_node_in_vio(tmp_path):
    err = expect(tmp_path, UnknownNodeError, "vio.csv", 7, "'zed'", vio=replace(VIO, 7, "0.2,zed,1.2,0,0,0,0,0,1"))
    assert "[[nodes]]" in str(err)


def test_unknown_node_in_ranges(tmp_path):
    expect(tmp_path, UnknownNodeError, "ranges.csv", 4, "'q'", ranges=replace(RANGES, 4, "0.06,b,q,1.0,-81"))


def test_unknown_node_in_groundtruth(tmp_path):
    expect(tmp_path, UnknownNodeError, "groundtruth.csv", 2, "'c'", gt=replace(GT, 2, "0.0,c,5,0,5,0,0,0,1"))


def test_time_going_backwards_within_a_node(tmp_path):
    # b's rows: 0.0, 0.1, then 0.05 on line 7; a's stream stays in order.
    err = expect(tmp_path, TimeOrderError, "vio.csv", 7, "node 'b'", vio=replace(VIO, 7, "0.05,b,1.2,0,0,0,0,0,1"))
    assert "sort the file by t" in str(err)


def test_interleaved_nodes_are_not_a_time_error(tmp_path):
    # Across nodes, time may go backwards in file order (only each node's own stream must increase).
    vio = [VIO[0], "0.5,a,0,0,0,0,0,0,1", "0.1,b,0,0,0,0,0,0,1", "0.6,a,0,0,0,0,0,0,1", "0.2,b,0,0,0,0,0,0,1"]
    assert len(read_recording(make_dir(tmp_path, vio=vio)).vio) == 4


def test_range_time_backwards_within_a_pair(tmp_path):
    ranges = RANGES + ["0.10,a,b,1.0,-80"]  # a->b at 0.15 then 0.10: line 6
    expect(tmp_path, TimeOrderError, "ranges.csv", 6, "pair 'a' -> 'b'", ranges=ranges)


def test_duplicate_vio_row(tmp_path):
    vio = VIO[:4] + ["0.1,a,0.1,0,0,0,0,0,1"] + VIO[4:]  # second (0.1, a) on line 5
    expect(tmp_path, DuplicateRowError, "vio.csv", 5, "duplicate row", vio=vio)


def test_duplicate_range_row(tmp_path):
    ranges = RANGES[:3] + ["0.06,a,s1,2.5,"] + RANGES[3:]
    expect(tmp_path, DuplicateRowError, "ranges.csv", 4, "pair 'a' -> 's1'", ranges=ranges)


def test_both_directions_at_one_time_are_not_duplicates(tmp_path):
    ranges = [RANGES[0], "0.05,a,b,1.0,-80", "0.05,b,a,1.0,-80"]
    assert len(read_recording(make_dir(tmp_path, ranges=ranges)).ranges) == 2


def test_self_range(tmp_path):
    expect(tmp_path, BadValueError, "ranges.csv", 2, "ranges to itself", ranges=replace(RANGES, 2, "0.05,a,a,1.0,-80"))


def test_wrong_field_count(tmp_path):
    expect(tmp_path, BadValueError, "vio.csv", 3, "header has 9 columns", vio=replace(VIO, 3, "0.0,b,1,0,0,0,0,1"))


def test_blank_line_inside_the_file(tmp_path):
    expect(tmp_path, BadValueError, "vio.csv", 4, "empty line", vio=replace(VIO, 4, ""))


def test_error_line_in_slow_path_with_quotes(tmp_path):
    vio = replace(VIO, 6, '0.2,"a",0.2,0,0,0,0,0,x')
    expect(tmp_path, BadValueError, "vio.csv", 6, "'x' is not a number", vio=vio)


def test_duplicate_header_column(tmp_path):
    expect(tmp_path, BadValueError, "vio.csv", 1, "appears twice", vio=[VIO[0] + ",t"] + [v + ",0" for v in VIO[1:]])


def test_missing_csv_file(tmp_path):
    expect(tmp_path, RecordingError, "ranges.csv", None, "file not found", ranges=None)


# ---------------------------------------------------------------------------- meta.toml


def test_missing_meta(tmp_path):
    expect(tmp_path, RecordingError, "meta.toml", None, "meta.toml not found", meta=None)


def test_meta_not_toml(tmp_path):
    expect(tmp_path, RecordingError, "meta.toml", 2, "not valid TOML", meta='name = "x"\nup_axis = \n')


def test_meta_bad_up_axis(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", 2, "up_axis", meta=META.replace('up_axis = "y"', 'up_axis = "x"'))


def test_meta_missing_name(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", None, "'name'", meta=META.replace('name = "tiny"\n', ""))


def test_meta_unknown_node_key(tmp_path):
    meta = META.replace('id = "b"\n', 'id = "b"\npositon = [1, 2, 3]\n')
    expect(tmp_path, BadValueError, "meta.toml", 10, "positon", meta=meta)


def test_meta_bad_kind(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", 14, "kind = 'tag'", meta=META.replace('kind = "static"', 'kind = "tag"'))


def test_meta_beacon_without_position(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", 19, "needs position", meta=META.replace("position = [1.0, 2.0, 3.0]\n", ""))


def test_meta_duplicate_node(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", 10, "declared twice", meta=META.replace('id = "b"', 'id = "a"'))


def test_meta_bad_position(tmp_path):
    expect(tmp_path, BadValueError, "meta.toml", 19, "position", meta=META.replace("[1.0, 2.0, 3.0]", "[1.0, 2.0]"))



def test_meta_position_beyond_the_double_range(tmp_path):
    # TOML integers are unbounded; math.isfinite on 10**400 raised OverflowError.
    meta = META.replace("[1.0, 2.0, 3.0]", "[1.0, 2.0, 1" + "0" * 400 + "]")
    expect(tmp_path, BadValueError, "meta.toml", 19, "position must be [x, y, z] (finite metres)", meta=meta)


def test_meta_not_utf8(tmp_path):
    root = make_dir(tmp_path)
    (root / "meta.toml").write_bytes(META.replace("tiny", "t\xfcny").encode("latin-1"))
    with pytest.raises(RecordingError, match="meta.toml: not a UTF-8 text file"):
        read_recording(root)


def test_meta_is_a_directory(tmp_path):
    root = make_dir(tmp_path, meta=None)
    (root / "meta.toml").mkdir()
    with pytest.raises(RecordingError, match="cannot read meta.toml"):
        read_recording(root)


def test_meta_nested_too_deeply(tmp_path):
    meta = META.replace('seed = 3\n', "seed = " + "[" * 2000 + "]" * 2000 + "\n")
    expect(tmp_path, RecordingError, "meta.toml", None, "nested too deeply", meta=meta)


def test_cell_beyond_the_csv_field_limit(tmp_path):
    vio = replace(VIO, 4, f'0.1,"{"a" * 200_000}",0.1,0,0,0,0,0,1')
    expect(tmp_path, BadValueError, "vio.csv", 4, "field larger than field limit", vio=vio)


# ---------------------------------------------------------------------------- z up


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_z_up_is_rotated_to_y_up_once_on_load(tmp_path):
    meta = META.replace('up_axis = "y"', 'up_axis = "z"')
    # A 90-degree yaw about +z (z-up) must become a 90-degree yaw about +y (y-up).
    q_z = (0.0, 0.0, S, S)
    q_general = (0.1, 0.2, 0.3, math.sqrt(1 - 0.14))
    vio = [VIO[0], f"0.0,a,1,2,3,{q_z[0]},{q_z[1]},{q_z[2]},{q_z[3]}", "0.1,a,4,5,6," + ",".join(map(repr, q_general))]
    rec = read_recording(make_dir(tmp_path, meta=meta, vio=vio))
    assert rec.up_axis == "y" and rec.source_up_axis == "z"
    assert rec.vio.position[0].tolist() == [1.0, 3.0, -2.0]
    assert rec.vio.position[1].tolist() == [4.0, 6.0, -5.0]
    assert rec.node("bc").position == (1.0, 3.0, -2.0)
    c = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)
    assert np.linalg.det(c) == pytest.approx(1.0)
    assert np.allclose(c, _rot_x(-math.pi / 2))  # a proper rotation: -90 degrees about x
    for raw, loaded in ((q_z, rec.vio.orientation[0]), (q_general, rec.vio.orientation[1])):
        expected = c @ _quat_to_matrix(raw) @ c.T
        assert np.allclose(_quat_to_matrix(loaded), expected, atol=1e-12)
    # The yaw now turns about +y: the device's -z (camera axis) maps from -z to -x.
    assert np.allclose(_quat_to_matrix(rec.vio.orientation[0]) @ [0, 0, -1], [-1, 0, 0])
    # Ground truth is rotated too.
    assert rec.groundtruth.position[0].tolist() == [5.0, 5.0, -0.0]


def test_write_z_up_and_read_back_identical(tmp_path):
    rec = read_recording(make_dir(tmp_path))
    out = write_recording(rec, tmp_path / "z", up_axis="z")
    assert 'up_axis = "z"' in (out / "meta.toml").read_text()
    back = read_recording(out)
    assert back.source_up_axis == "z"
    diffs = recording_differences(rec, back)
    assert diffs == ["source_up_axis: 'y' != 'z'"]


def test_write_read_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(7)
    n = 200
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = np.sort(rng.uniform(0, 100, n))
    vio = PoseTable(t, np.array(["a", "b"] * (n // 2), dtype=object), rng.normal(size=(n, 3)) * 1e3, q)
    rssi = rng.normal(-80, 5, n)
    rssi[::7] = np.nan
    ranges = RangeTable(t, np.array(["a"] * n, dtype=object), np.array(["b"] * n, dtype=object), rng.uniform(0, 30, n),
                        {"rssi_dbm": rssi, "first_path_dbm": rng.normal(-90, 2, n)})
    rec = Recording("exact", (NodeInfo("a"), NodeInfo("b")), vio, ranges, PoseTable.empty(),
                    meta={"note": 'quote " and ü', "ratio": 0.1, "table": {"k": [1, 2]}})
    back = read_recording(write_recording(rec, tmp_path / "exact"))
    assert recording_differences(rec, back) == []
