"""TIERS bag importer: synthetic bags written with rosbags (always) and the shared real bags (when present)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import SHORTBAG, TEST1, need
from tiers_bag_factory import T0, robot_position, write_tiers_bag

from locar.datasets import rosbag
from locar.datasets.frames import positions_zup_to_yup
from locar.datasets.tiers import discover_layout, import_tiers_bag, import_tiers_bag_report
from locar.errors import DatasetError


def test_synthetic_bag_imports_with_mapping_found_from_data(tmp_path):
    # Node ids deliberately do not follow the robot numbers: the data must reveal the map.
    node_map = {1: "n_3", 2: "n_1", 3: "n_2"}
    bag = write_tiers_bag(tmp_path / "bag", node_of_robot=node_map, bias={"n_1": 0.1, "n_2": 0.25}, odometry=(2,))
    result = import_tiers_bag_report(bag, synthesize_vio_preset="none", seed=3)
    rec, info = result.recording, result.report
    assert info["mocap_body_of"] == {"turtlebot1": "turtlebot1", "turtlebot2": "turtlebot2", "turtlebot3": "turtlebot3"}
    assert info["uwb_node_of"]["turtlebot1"] == "n_3"
    assert info["uwb_node_of"]["turtlebot2"] == "n_1"
    ev = info["mapping_evidence"]
    assert ev["margin"] > 2.0
    assert ev["named_score_m"] > 3 * ev["score_m"]  # the name-based guess is clearly worse
    # Chair is reported, not mapped; the node without mocap is a static, unscored peer.
    assert info["unused_mocap_bodies"] == ["chair"]
    n9 = rec.node("n_9")
    assert n9.kind == "static" and not n9.scored
    assert rec.node("turtlebot1").kind == "mobile" and rec.node("turtlebot1").scored
    assert rec.source_up_axis == "z" and rec.up_axis == "y"
    assert info["vio_source"]["turtlebot2"] == "/cali/turtle02/odom"
    assert info["vio_source"]["turtlebot1"] == "synthesized:none"


def test_ground_truth_is_rotated_to_y_up_and_on_the_source_clock(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))
    result = import_tiers_bag_report(bag)
    rec = result.recording
    gt = rec.groundtruth.for_node("turtlebot2")
    t_source = gt.t + rec.meta["import"]["time_origin_unix_s"] - 1_700_000_000.0
    expected = positions_zup_to_yup(np.array([robot_position(2, t) for t in t_source]))
    np.testing.assert_allclose(gt.position, expected, atol=1e-5)
    # Header stamps win over the recorder's clock (which is 20 ms late in the factory).
    assert abs(result.report["clock"]["clock_offset_s"] - 0.02) < 1e-3
    # Height is +y now: robots drive at z = 0.1 m in ROS.
    np.testing.assert_allclose(gt.position[:, 1], 0.1, atol=1e-6)


def test_ranges_match_mocap_minus_bias(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", bias={"n_1": 0.3}, sigma=0.0, odometry=(1, 2, 3))
    rec = import_tiers_bag(bag)
    from locar.datasets.range_tables import pairs_from_recording

    pairs = pairs_from_recording(rec)
    has_1 = (pairs.initiator == "turtlebot1") | (pairs.responder == "turtlebot1")
    np.testing.assert_allclose(pairs.error_m[has_1], 0.3, atol=0.02)
    np.testing.assert_allclose(pairs.error_m[~has_1], 0.0, atol=0.02)


def test_mirrored_topics_are_merged(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", mirrored=True, odometry=(1, 2, 3))
    plain = write_tiers_bag(tmp_path / "plain", mirrored=False, odometry=(1, 2, 3))
    rec = import_tiers_bag(bag)
    ref = import_tiers_bag(plain)
    assert len(rec.ranges) == len(ref.ranges)
    assert rec.meta["import"]["mirrored_ranges_merged"] == len(ref.ranges)
    np.testing.assert_allclose(rec.ranges.range_m, ref.ranges.range_m)


def test_synthesized_vio_is_seeded_and_preset_checked(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag")
    a = import_tiers_bag(bag, synthesize_vio_preset="arkit-typical", seed=5)
    b = import_tiers_bag(bag, synthesize_vio_preset="arkit-typical", seed=5)
    c = import_tiers_bag(bag, synthesize_vio_preset="arkit-typical", seed=6)
    np.testing.assert_array_equal(a.vio.position, b.vio.position)
    assert not np.allclose(a.vio.position, c.vio.position)
    with pytest.raises(DatasetError, match="unknown VIO preset"):
        import_tiers_bag(bag, synthesize_vio_preset="excellent")
    with pytest.raises(DatasetError, match="--synthesize-vio"):
        import_tiers_bag(bag)


def test_explicit_node_map_is_validated(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))
    with pytest.raises(DatasetError, match="no UWB node"):
        import_tiers_bag(bag, node_map={"turtlebot1": "n_42"})
    with pytest.raises(DatasetError, match="same UWB node"):
        import_tiers_bag(bag, node_map={"turtlebot1": "n_1", "turtlebot2": "n_1"})


def test_missing_range_topics_is_a_clear_error(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", range_type="std_msgs/msg/Float32")
    with pytest.raises(DatasetError, match=r"expects sensor_msgs/msg/Range"):
        import_tiers_bag(bag, synthesize_vio_preset="none")


def test_missing_topic_requested_is_named(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag")
    with pytest.raises(DatasetError, match="missing topic.*/nope"):
        rosbag.read_topics(bag, ["/nope"])


def test_unknown_message_type_is_a_clear_error(tmp_path):
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "bag", version=9) as w:
        conn = w.add_connection(
            "/uwb/tof/n_1/n_2/distance", "acme_msgs/msg/UwbRange", msgdef="float64 range\n", rihs01="RIHS01_" + "0" * 64
        )
        w.write(conn, 1, b"\x00\x01\x00\x00" + b"\x00" * 8)
    with pytest.raises(DatasetError, match="unknown message type 'acme_msgs/msg/UwbRange'"):
        import_tiers_bag(tmp_path / "bag", synthesize_vio_preset="none")


@pytest.mark.parametrize("keep_fraction", [0.0, 0.3, 0.6, 0.9, 0.98])
def test_truncated_bag_is_a_clear_error(tmp_path, keep_fraction):
    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    db = next(cut.glob("*.db3"))
    data = db.read_bytes()
    db.write_bytes(data[: int(len(data) * keep_fraction)])
    with pytest.raises(DatasetError):
        import_tiers_bag(cut)


def test_corrupt_message_bytes_name_the_topic(tmp_path):
    import sqlite3

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("UPDATE messages SET data = X'0001' WHERE id = (SELECT min(id) FROM messages)")
    con.commit()
    con.close()
    with pytest.raises(DatasetError, match="does not decode"):
        import_tiers_bag(bag)


def test_db3_path_is_accepted_and_names_the_recording_after_the_directory(tmp_path):
    bag = write_tiers_bag(tmp_path / "seq7", odometry=(1, 2, 3))
    rec = import_tiers_bag(next(bag.glob("*.db3")))
    assert rec.name == "seq7"


def test_not_a_bag(tmp_path):
    with pytest.raises(DatasetError, match="no such bag"):
        import_tiers_bag(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a ROS 2 bag"):
        import_tiers_bag(tmp_path / "empty")


# ---- the shared real bags -------------------------------------------------------------------------

def test_real_case4_test1_mapping_and_peers():
    result = import_tiers_bag_report(need(TEST1), synthesize_vio_preset="arkit-typical", seed=0)
    rec, info = result.recording, result.report
    # n_K rides turtlebotK: the data prefer it over all 40,320 assignments.
    assert info["uwb_node_of"] == {f"turtlebot{k}": f"n_{k}" for k in range(1, 8)} | {"n_8": "n_8"}
    ev = info["mapping_evidence"]
    assert ev["assignments_scored"] == 40320
    assert ev["named_score_m"] == ev["score_m"]
    # Every body but turtlebot5 is pinned >= 2x; n_8 sits 0.33 m from n_5, so they are nearly exchangeable.
    assert all(m["ratio"] >= 2.0 for b, m in ev["body_margins"].items() if b != "turtlebot5")
    assert ev["body_margins"]["turtlebot5"]["next_node"] == "n_8"
    assert rec.node("n_8").kind == "static" and not rec.node("n_8").scored
    # Every robot is parked in test1: marking them all static would leave no display, so they stay mobile.
    assert info["parked_robots_as_static"] == []
    assert rec.node("turtlebot1").kind == "mobile"
    assert info["mirrored_ranges_merged"] > 7000
    assert len(rec.ranges) > 7000
    assert 33.0 < rec.duration_s < 36.0


def test_real_shortbag_mapping_and_odometry():
    result = import_tiers_bag_report(need(SHORTBAG))
    rec, info = result.recording, result.report
    assert info["uwb_node_of"]["turtlebot1"] == "n_7"  # not n_1: the names would mislead here
    assert {info["uwb_node_of"][f"turtlebot{k}"] for k in (3, 4, 5)} == {"n_3", "n_4", "n_5"}
    ev = info["mapping_evidence"]
    assert ev["margin"] > 1.5 and ev["named_score_m"] > 5 * ev["score_m"]
    assert set(info["vio_source"].values()) == {f"/cali/turtle0{k}/odom" for k in (1, 3, 4, 5)}
    assert info["clock"]["fallback_topics"] == ["/cali/turtle05/odom"]
    assert sorted(n.id for n in rec.nodes if not n.scored) == ["n_1", "n_2", "n_6", "n_8"]
    # The /cali odometry keeps its first orientation while turtlebot1 and 3 drive arcs.
    assert info["odometry_heading_from_track"] == ["turtlebot1", "turtlebot3"]
    # turtlebot4 and 5 stay parked: static tags; the two driving robots are the displays.
    assert sorted(n.id for n in rec.nodes if n.kind == "mobile") == ["turtlebot1", "turtlebot3"]


def test_layout_discovery_on_real_bag():
    layout = discover_layout(need(SHORTBAG))
    assert len(layout.ranges) == 28
    assert layout.odometry[1] == "/cali/turtle01/odom"  # calibrated stream preferred over /turtle01/odom


def test_written_recording_reads_back_and_keeps_the_bag_poses_z_up(tmp_path):
    from locar.io.recording import read_recording, write_recording

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 3))
    rec = import_tiers_bag(bag, synthesize_vio_preset="arkit-typical", seed=1)
    write_recording(rec, tmp_path / "rec", up_axis="z")
    back = read_recording(tmp_path / "rec")
    assert back.source_up_axis == "z"
    assert [n.id for n in back.nodes] == [n.id for n in rec.nodes]
    assert [n.scored for n in back.nodes] == [n.scored for n in rec.nodes]
    np.testing.assert_allclose(back.groundtruth.position, rec.groundtruth.position, atol=1e-9)
    np.testing.assert_allclose(back.vio.position, rec.vio.position, atol=1e-9)
    np.testing.assert_allclose(back.ranges.range_m, rec.ranges.range_m)
    # On disk (declared z up) the ground truth is the bag's mocap pose, untouched.
    import csv

    with open(tmp_path / "rec" / "groundtruth.csv") as fh:
        row = next(r for r in csv.DictReader(fh) if r["node"] == "turtlebot2")
    p = robot_position(2, float(row["t"]) + rec.meta["import"]["time_origin_unix_s"] - 1_700_000_000.0)
    np.testing.assert_allclose([float(row["px"]), float(row["py"]), float(row["pz"])], p, atol=1e-5)
    assert abs(float(row["qz"]) ** 2 + float(row["qw"]) ** 2 - 1.0) < 1e-6  # pure yaw, as the bag has it


def test_frames_agree_with_the_recording_reader():
    from locar.datasets.frames import positions_zup_to_yup, quats_zup_to_yup
    from locar.io import recording

    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3))
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(positions_zup_to_yup(p), recording.z_up_to_y_up_positions(p))
    np.testing.assert_allclose(quats_zup_to_yup(q), recording.z_up_to_y_up_quaternions(q))


def test_cli_import_writes_a_recording_and_report(tmp_path, capsys):
    import json

    from locar.cli.main import main
    from locar.io.recording import read_recording

    bag = write_tiers_bag(tmp_path / "bag", node_of_robot={1: "n_2", 2: "n_1", 3: "n_3"})
    code = main(["import", "rosbag", str(bag), "--out", str(tmp_path / "rec"), "--synthesize-vio", "poor", "--seed", "4"])
    assert code == 0
    out = capsys.readouterr().out
    assert "n_2 on turtlebot1" in out and "per body" in out
    report = json.loads((tmp_path / "rec" / "import_report.json").read_text())
    assert report["uwb_node_of"]["turtlebot1"] == "n_2"
    assert report["vio_model"]["jump_interval_s"] == 60.0
    rec = read_recording(tmp_path / "rec")
    assert rec.meta["import"]["vio_seed"] == 4
    assert main(["import", "rosbag", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x")]) == 1
    assert "no such bag" in capsys.readouterr().err


def test_frozen_odometry_orientation_is_replaced_by_the_track_heading(tmp_path):
    from locar.eval.geometry import quat_to_matrix, yaw_of_matrix

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3), frozen_odometry=True, duration_s=12.0)
    result = import_tiers_bag_report(bag)
    assert result.report["odometry_heading_from_track"] == ["turtlebot1", "turtlebot2", "turtlebot3"]
    rec = result.recording
    for node in ("turtlebot1", "turtlebot3"):
        v, g = rec.vio.for_node(node), rec.groundtruth.for_node(node)
        yv = np.array([yaw_of_matrix(quat_to_matrix(q)) for q in v.orientation[::20]])
        yg = np.interp(v.t[::20], g.t, np.unwrap([yaw_of_matrix(quat_to_matrix(q)) for q in g.orientation]))
        diff = np.angle(np.exp(1j * (yg - yv)))
        assert np.max(np.abs(diff - np.median(diff))) < np.deg2rad(5)  # one constant offset at most
    ok = import_tiers_bag_report(write_tiers_bag(tmp_path / "ok", odometry=(1, 2, 3)))
    assert ok.report["odometry_heading_from_track"] == []


def test_parked_robots_become_static_tags_and_node_subsets(tmp_path):
    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3), parked=(2,))
    rec = import_tiers_bag(bag)
    assert rec.node("turtlebot2").kind == "static" and rec.node("turtlebot2").scored
    assert rec.node("turtlebot1").kind == "mobile"
    assert import_tiers_bag(bag, static_nodes="none").node("turtlebot2").kind == "mobile"
    sub = import_tiers_bag(bag, keep_nodes=["turtlebot1", "turtlebot2"])
    assert [n.id for n in sub.nodes] == ["turtlebot1", "turtlebot2"]
    assert set(sub.ranges.initiator) | set(sub.ranges.responder) == {"turtlebot1", "turtlebot2"}
    assert set(sub.vio.node) <= {"turtlebot1", "turtlebot2"}
    with pytest.raises(DatasetError, match="--nodes: no node"):
        import_tiers_bag(bag, keep_nodes=["turtlebot9"])


def test_synthesized_vio_uses_the_simulator_model(tmp_path):
    from locar.eval.baselines import align_vio_to_world, dead_reckon
    from locar.eval.geometry import trajectories

    bag = write_tiers_bag(tmp_path / "bag", duration_s=10.0)
    errors = {}
    for preset in ("none", "arkit-typical", "poor"):
        rec = import_tiers_bag(bag, synthesize_vio_preset=preset, seed=2)
        vio, gt = trajectories(rec.vio), trajectories(rec.groundtruth)
        g = gt["turtlebot3"]
        world, _ = dead_reckon(vio["turtlebot3"], align_vio_to_world(vio["turtlebot3"], g), g.t[5:-5])
        errors[preset] = float(np.nanmax(np.linalg.norm(world - g.at(g.t[5:-5])[0], axis=1)))
        assert np.median(np.diff(rec.vio.for_node("turtlebot3").t)) == pytest.approx(1 / 60, rel=1e-3)
    assert errors["none"] < 0.01  # perfect odometry, only a random frame
    assert errors["none"] < errors["arkit-typical"] < 1.0


def test_docs_example_for_other_bags_runs(tmp_path, monkeypatch):
    """docs/datasets.md's "A ROS 2 bag with other topics" snippet, on a factory bag with its topic names."""
    from pathlib import Path

    from locar.io.recording import read_recording

    doc = (Path(__file__).resolve().parents[2] / "docs" / "datasets.md").read_text()
    code = doc.split("```python\n")[1].split("```")[0]
    code = (code.replace('"/alice/pose"', '"/vrpn_client_node/turtlebot1/pose"')
                .replace('"/bob/pose"', '"/vrpn_client_node/turtlebot2/pose"')
                .replace('"/uwb/alice_bob"', '"/uwb/tof/n_1/n_2/distance"'))
    write_tiers_bag(tmp_path / "my_bag")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/datasets.md", "exec"), {})
    rec = read_recording(tmp_path / "rec" / "my-run")
    assert [n.id for n in rec.nodes] == ["alice", "bob"] and len(rec.ranges) > 10 and len(rec.vio) > 100


# Input robustness: samples a recording cannot hold are dropped and counted; the result always reads back.

def _import_and_read_back(bag, tmp_path, **options):
    from locar.io.recording import read_recording, write_recording

    result = import_tiers_bag_report(bag, **options)
    write_recording(result.recording, tmp_path / "rec")
    return result.report, read_recording(tmp_path / "rec")


def test_bad_poses_and_repeated_stamps_are_dropped_and_the_recording_reads_back(tmp_path):
    from tiers_bag_factory import edit_messages

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))

    def nan_position(k, m):
        if k % 5:
            return False
        m.pose.position.x = float("nan")

    def zero_quaternion(k, m):
        if k % 7:
            return False
        o = m.pose.pose.orientation
        o.x = o.y = o.z = o.w = 0.0

    def nan_quaternion(k, m):
        if k % 6:
            return False
        m.pose.orientation.w = float("nan")

    def repeat_stamp(k, m):  # messages 10..19 all carry message 10's stamp
        if not 10 < k < 20:
            return False
        m.header.stamp.sec, m.header.stamp.nanosec = int(T0 + 10 / 30), int(round((10 / 30 % 1) * 1e9))

    def backwards(k, m):  # message 30 goes 1 s back
        if k != 30:
            return False
        m.header.stamp.sec -= 1

    assert edit_messages(bag, "/vrpn_client_node/turtlebot1/pose", nan_position) > 0
    assert edit_messages(bag, "/cali/turtle02/odom", zero_quaternion) > 0
    assert edit_messages(bag, "/vrpn_client_node/turtlebot3/pose", nan_quaternion) > 0
    assert edit_messages(bag, "/vrpn_client_node/turtlebot2/pose", repeat_stamp) == 9
    assert edit_messages(bag, "/uwb/tof/n_1/n_2/distance", backwards) == 1
    assert edit_messages(bag, "/cali/turtle01/odom", repeat_stamp) == 9
    report, rec = _import_and_read_back(bag, tmp_path)
    by_topic = report["dropped_by_topic"]
    assert by_topic["bad_values"]["/vrpn_client_node/turtlebot1/pose"] == 48  # 240 poses, every 5th
    assert by_topic["bad_values"]["/cali/turtle02/odom"] == 23  # 160 messages, every 7th
    assert by_topic["bad_values"]["/vrpn_client_node/turtlebot3/pose"] == 40
    assert report["bad_poses_dropped"] == 48 + 23 + 40
    assert by_topic["repeated_stamps"]["/vrpn_client_node/turtlebot2/pose"] >= 9
    assert by_topic["repeated_stamps"]["/uwb/tof/n_1/n_2/distance"] == 1
    assert report["repeated_stamps_dropped"] >= 9 + 9 + 1
    assert np.isfinite(rec.groundtruth.position).all() and np.isfinite(rec.vio.orientation).all()
    assert len(rec.groundtruth.for_node("turtlebot1")) == 240 - 48


def test_a_stamp_far_outside_the_bag_is_dropped(tmp_path):
    from tiers_bag_factory import edit_messages

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))

    def future(k, m):
        if k != 3:
            return False
        m.header.stamp.sec = 2**31 - 1

    edit_messages(bag, "/uwb/tof/n_1/n_2/distance", future)
    edit_messages(bag, "/vrpn_client_node/turtlebot2/pose", future)
    report, rec = _import_and_read_back(bag, tmp_path)
    assert report["out_of_span_samples_dropped"] == 2
    assert rec.duration_s < 9.0 and float(rec.ranges.t.max()) < 9.0


def test_empty_mocap_topic_is_left_out_and_no_usable_ranges_is_a_clear_error(tmp_path):
    from tiers_bag_factory import delete_messages

    bag = write_tiers_bag(tmp_path / "bag", robots=(1, 2, 3), odometry=(1, 2, 3))
    delete_messages(bag, "/vrpn_client_node/turtlebot3/pose")  # metadata.yaml still counts its messages
    report, rec = _import_and_read_back(bag, tmp_path)
    assert report["empty_topics_left_out"] == ["/vrpn_client_node/turtlebot3/pose"]
    assert "turtlebot3" not in report["mocap_body_of"].values()
    delete_messages(bag, "/vrpn_client_node/turtlebot2/pose")
    with pytest.raises(DatasetError, match="need at least two.*left out as empty"):
        import_tiers_bag_report(bag)
    delete_messages(bag, "/uwb/%")
    with pytest.raises(DatasetError, match="no usable range sample"):
        import_tiers_bag_report(bag)
    delete_messages(bag, "%")
    with pytest.raises(DatasetError, match="no usable range sample"):
        import_tiers_bag_report(bag)


def test_huge_mocap_coordinates_are_dropped_before_the_mapping(tmp_path):
    from tiers_bag_factory import edit_messages

    bag = write_tiers_bag(tmp_path / "bag", odometry=(1, 2, 3))
    for k in (1, 2, 3):
        edit_messages(bag, f"/vrpn_client_node/turtlebot{k}/pose",
                      lambda i, m: False if i % 5 else setattr(m.pose.position, "y", 1e300))
    report, rec = _import_and_read_back(bag, tmp_path)
    assert report["bad_poses_dropped"] == 3 * 48
    assert report["uwb_node_of"]["turtlebot1"] == "n_1"
    assert np.abs(rec.groundtruth.position).max() < 100


def test_mapping_without_a_finite_score_is_a_clear_error():
    from locar.datasets.mapping import Trajectory, verify_mapping

    t = np.linspace(0, 5, 50)
    far = np.tile([0.0, 1e300, 0.0], (50, 1))
    bodies = {"a": Trajectory(t, far), "b": Trajectory(t, -far)}
    with pytest.raises(DatasetError, match="no node assignment has a finite score"):
        verify_mapping(bodies, {("n_1", "n_2"): (t, np.full(50, 3.0))})


def test_binary_metadata_is_a_clear_error(tmp_path, capsys):
    from locar.cli.main import main

    bag = write_tiers_bag(tmp_path / "bag")
    (bag / "metadata.yaml").write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(DatasetError, match="metadata.yaml: not a UTF-8 text file"):
        rosbag.list_topics(bag)
    with pytest.raises(DatasetError, match="not a UTF-8"):
        import_tiers_bag_report(bag)
    assert main(["import", "inspect", str(bag)]) == 1
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "rec")]) == 1
    assert main(["fit-range-model", str(bag)]) == 1
    assert main(["calibrate", str(bag)]) == 1
    err = capsys.readouterr().err
    assert err.count("not a UTF-8 text file") == 4 and "Traceback" not in err
