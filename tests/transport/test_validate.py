"""Validation of incoming VioSample / RangeSample names the offending field."""

import math

import pytest

from locar.errors import LocarInputError
from locar.transport.validate import (
    check_estimate,
    check_published_estimate,
    check_published_range,
    check_published_vio,
    check_range,
    check_vio,
)
from locar.v1 import types_pb2


def good_vio(**over):
    msg = types_pb2.VioSample(node_id="p1", time_s=1.0, position_m=types_pb2.Vec3(x=1, y=2, z=3),
                              orientation=types_pb2.Quaternion(x=0, y=0, z=0, w=1))
    for path, value in over.items():
        obj = msg
        *parents, leaf = path.split("__")
        for p in parents:
            obj = getattr(obj, p)
        setattr(obj, leaf, value)
    return msg


def test_good_messages_pass():
    check_vio(good_vio())
    check_range(types_pb2.RangeSample(initiator_id="a", responder_id="b", time_s=2.0, distance_m=3.5, quality=80))


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"position_m__x": math.nan}, "vio.position_m.x"),
        ({"position_m__z": math.inf}, "vio.position_m.z"),
        ({"time_s": math.nan}, "vio.time_s"),
        ({"orientation__w": 0.5}, "vio.orientation"),
        ({"node_id": "a/b"}, "vio.node_id"),
        ({"node_id": ""}, "vio.node_id"),
    ],
)
def test_bad_vio_names_the_field(over, field):
    with pytest.raises(LocarInputError) as info:
        check_vio(good_vio(**over))
    assert info.value.field == field


def test_missing_submessages_are_reported():
    with pytest.raises(LocarInputError) as info:
        check_vio(types_pb2.VioSample(node_id="p", time_s=1.0, orientation=types_pb2.Quaternion(w=1)))
    assert info.value.field == "vio.position_m"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"distance_m": -1.0}, "range.distance_m"),
        ({"distance_m": math.nan}, "range.distance_m"),
        ({"distance_m": 5000.0}, "range.distance_m"),
        ({"responder_id": "a"}, "range.responder_id"),
        ({"quality": 101.0}, "range.quality"),
        ({"rssi_dbm": math.inf}, "range.rssi_dbm"),
    ],
)
def test_bad_range_names_the_field(kwargs, field):
    base = dict(initiator_id="a", responder_id="b", time_s=2.0, distance_m=3.0)
    base.update(kwargs)
    with pytest.raises(LocarInputError) as info:
        check_range(types_pb2.RangeSample(**base))
    assert info.value.field == field


def test_a_node_publishes_only_its_own_samples():
    check_published_vio(good_vio(), "p1")
    with pytest.raises(LocarInputError) as err:
        check_published_vio(good_vio(), "p2")  # p2's topic carrying p1's VIO: a spoof
    assert err.value.field == "vio.node_id"
    rng = types_pb2.RangeSample(initiator_id="a", responder_id="b", time_s=2.0, distance_m=3.5)
    check_published_range(rng, "a")
    check_published_range(rng, "b")  # the responder's board reports the exchange too
    with pytest.raises(LocarInputError) as err:
        check_published_range(rng, "c")
    assert err.value.field == "range"
    with pytest.raises(LocarInputError) as err:  # the sample itself is still checked first
        check_published_range(types_pb2.RangeSample(initiator_id="a", responder_id="b", time_s=2.0, distance_m=-1.0), "a")
    assert err.value.field == "range.distance_m"


def good_estimate(**kwargs):
    base = dict(display_id="a", target_id="b", time_s=2.0, position_m=types_pb2.Vec3(x=1, y=0, z=-2),
                position_covariance_m2=[0.5, 0, 0, 0, 0.5, 0, 0, 0, 0.5], yaw_offset_rad=0.3, yaw_spread_rad=0.1,
                target_vio_position_m=types_pb2.Vec3(x=3, y=1, z=0))
    base.update(kwargs)
    return types_pb2.PeerEstimate(**base)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"target_id": "a"}, "estimate.target_id"),
        ({"display_id": "x/y"}, "estimate.display_id"),
        ({"time_s": math.nan}, "estimate.time_s"),
        ({"position_m": None}, "estimate.position_m"),
        ({"position_m": types_pb2.Vec3(y=math.inf)}, "estimate.position_m.y"),
        ({"position_covariance_m2": [1.0] * 4}, "estimate.position_covariance_m2"),
        ({"position_covariance_m2": [math.nan] * 9}, "estimate.position_covariance_m2"),
        ({"yaw_offset_rad": math.inf}, "estimate.yaw_offset_rad"),
        ({"yaw_spread_rad": -0.2}, "estimate.yaw_spread_rad"),
        ({"target_vio_position_m": types_pb2.Vec3(x=math.nan)}, "estimate.target_vio_position_m.x"),
    ],
)
def test_bad_estimate_names_the_field(kwargs, field):
    with pytest.raises(LocarInputError) as info:
        check_estimate(good_estimate(**kwargs))
    assert info.value.field == field


def test_a_node_publishes_only_its_own_estimates():
    check_published_estimate(good_estimate(), "a")
    with pytest.raises(LocarInputError) as err:
        check_published_estimate(good_estimate(), "b")
    assert err.value.field == "estimate.display_id"
