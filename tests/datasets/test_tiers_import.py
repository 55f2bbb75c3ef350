"""TIERS bag importer: synthetic bags written with rosbags (always) and the shared real bags (when present)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import SHORTBAG, TEST1, need
from tiers_bag_factory import robot_position, write_tiers_bag

from locar.datasets import rosbag
from locar.datasets.frames import positions_zup_to_yup
from locar.datasets.tiers import discover_layout, import_tiers_bag
from locar.errors import DatasetError


def test_synthetic_bag_imports_with_mapping_found_from_data(tmp_path):
    # Node ids deliberately do not follow the robot numbers: the data must reveal the map.
    node_map = {1: "n_3", 2: "n_1", 3: "n_2"}
    bag = write_tiers_bag(tmp_path / "bag", node_of_robot=node_map, bias={"n_1": 0.1, "n_2": 0.25}, odometry=(2,))
    rec = import_tiers_bag(bag, synthesize_vio_preset="none", seed=3)
    info = rec.meta["import"]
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
    rec = import_tiers_bag(bag)
    gt = rec.groundtruth.for_node("turtlebot2")
    t_source = gt.t + rec.meta["import"]["time_origin_unix_s"] - 1_700_000_000.0
    expected = positions_zup_to_yup(np.array([robot_position(2, t) for t in t_source]))
    np.testing.assert_allclose(gt.position, expected, atol=1e-5)
    # Header stamps win over the recorder's clock (which is 20 ms late in the factory).
    assert abs(rec.meta["import"]["clock"]["clock_offset_s"] - 0.02) < 1e-3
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


def test_not_a_bag(tmp_path):
    with pytest.raises(DatasetError, match="no such bag"):
        import_tiers_bag(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a ROS 2 bag"):
        import_tiers_bag(tmp_path / "empty")


# ---- the shared real bags -------------------------------------------------------------------------

def test_real_case4_test1_mapping_and_peers():
    rec = import_tiers_bag(need(TEST1), synthesize_vio_preset="arkit-typical", seed=0)
    info = rec.meta["import"]
    # n_K rides turtlebotK: the data prefer it over all 40,320 assignments.
    assert info["uwb_node_of"] == {f"turtlebot{k}": f"n_{k}" for k in range(1, 8)} | {"n_8": "n_8"}
    ev = info["mapping_evidence"]
    assert ev["assignments_scored"] == 40320
    assert ev["named_score_m"] == ev["score_m"]
    # Every body but turtlebot5 is pinned >= 2x; n_8 sits 0.33 m from n_5, so they are nearly exchangeable.
    assert all(m["ratio"] >= 2.0 for b, m in ev["body_margins"].items() if b != "turtlebot5")
    assert ev["body_margins"]["turtlebot5"]["next_node"] == "n_8"
    assert rec.node("n_8").kind == "static" and not rec.node("n_8").scored
    assert info["mirrored_ranges_merged"] > 7000
    assert len(rec.ranges) > 7000
    assert 33.0 < rec.duration_s < 36.0


def test_real_shortbag_mapping_and_odometry():
    rec = import_tiers_bag(need(SHORTBAG))
    info = rec.meta["import"]
    assert info["uwb_node_of"]["turtlebot1"] == "n_7"  # not n_1: the names would mislead here
    assert {info["uwb_node_of"][f"turtlebot{k}"] for k in (3, 4, 5)} == {"n_3", "n_4", "n_5"}
    ev = info["mapping_evidence"]
    assert ev["margin"] > 1.5 and ev["named_score_m"] > 5 * ev["score_m"]
    assert set(info["vio_source"].values()) == {f"/cali/turtle0{k}/odom" for k in (1, 3, 4, 5)}
    assert info["clock"]["fallback_topics"] == ["/cali/turtle05/odom"]
    assert sorted(n.id for n in rec.nodes if not n.scored) == ["n_1", "n_2", "n_6", "n_8"]


def test_layout_discovery_on_real_bag():
    layout = discover_layout(need(SHORTBAG))
    assert len(layout.ranges) == 28
    assert layout.odometry[1] == "/cali/turtle01/odom"  # calibrated stream preferred over /turtle01/odom
