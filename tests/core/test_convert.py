import math

import numpy as np
import pytest

from locar.convert import feed, from_proto, to_proto
from locar.core.config import FilterConfig
from locar.core.estimate import PeerEstimate
from locar.core.samples import RangeSample, VioSample
from locar.errors import LocarInputError
from locar.localizer import RelativeLocalizer
from locar.v1 import envelope_pb2, types_pb2


def test_estimate_round_trip():
    est = PeerEstimate("bob", 12.5, np.array([1.0, 2.0, -3.0]), 3.0 * math.pi, np.diag([0.1, 0.2, 0.3]), 0.05, True,
                       np.array([0.5, 0.1, -4.0]))
    msg = to_proto(est, display_id="alice")
    assert msg.display_id == "alice" and len(msg.position_covariance_m2) == 9
    assert -math.pi < msg.yaw_offset_rad <= math.pi
    back = from_proto(types_pb2.PeerEstimate.FromString(msg.SerializeToString()))
    np.testing.assert_array_equal(back.position, est.position)
    np.testing.assert_array_equal(back.covariance, est.covariance)
    np.testing.assert_array_equal(back.position_camera, est.position_camera)
    assert back.yaw_offset == pytest.approx(math.pi) and back.converged
    no_cam = from_proto(to_proto(PeerEstimate("b", 0.0, np.zeros(3), 0.0, np.eye(3), 0.0, False, None), display_id="a"))
    assert no_cam.position_camera is None
    assert no_cam.target_vio_position is None and no_cam.sources == 1
    fused = PeerEstimate("b", 1.0, np.zeros(3), 0.3, np.eye(3), 0.1, True, None,
                         target_vio_position=np.array([4.0, 1.3, -2.0]), sources=3)
    back = from_proto(types_pb2.PeerEstimate.FromString(to_proto(fused, display_id="a").SerializeToString()))
    np.testing.assert_array_equal(back.target_vio_position, fused.target_vio_position)
    assert back.sources == 3
    assert from_proto(types_pb2.PeerEstimate(target_id="b")).sources == 1  # a sender that predates the field


def test_samples_round_trip_and_tracking_states():
    vio = VioSample("bob", 1.5, np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 0.0, 1.0]), relocalized=True)
    back = from_proto(to_proto(vio))
    assert back.relocalized and back.tracking and back.node == "bob"
    lost = from_proto(to_proto(VioSample("bob", 1.6, np.zeros(3), np.array([0, 0, 0, 1.0]), tracking=False)))
    assert not lost.tracking
    rng = RangeSample("a", "b", 2.0, 4.25, rssi_dbm=-80.0, nlos_hint="nlos")
    rback = from_proto(to_proto(rng))
    assert rback == rng
    assert from_proto(to_proto(RangeSample("a", "b", 2.0, 4.25))).rssi_dbm is None


def test_feed_envelopes_into_a_localizer():
    loc = RelativeLocalizer("alice", FilterConfig(display_particles=4, target_particles=32, target_particles_min=16))
    q = types_pb2.Quaternion(w=1.0)
    for node in ("alice", "bob"):
        env = envelope_pb2.Envelope(vio=types_pb2.VioSample(node_id=node, time_s=0.0, position_m=types_pb2.Vec3(),
                                                            orientation=q, tracking_state=types_pb2.TRACKING_STATE_NORMAL))
        assert feed(loc, env)
    assert feed(loc, envelope_pb2.Envelope(range=types_pb2.RangeSample(initiator_id="bob", responder_id="alice",
                                                                        time_s=0.1, distance_m=3.0)))
    assert not feed(loc, types_pb2.RangeSample(initiator_id="bob", responder_id="carol", time_s=0.1, distance_m=3.0))
    # bob's board reported the same exchange: the envelope's sender says the copy is not alice's own.
    assert not feed(loc, envelope_pb2.Envelope(sender_id="bob", range=types_pb2.RangeSample(
        initiator_id="bob", responder_id="alice", time_s=0.11, distance_m=3.02)))
    assert loc.stats()["duplicate_ranges"] == 1
    assert not feed(loc, envelope_pb2.Envelope(estimate=types_pb2.PeerEstimate()))
    with pytest.raises(LocarInputError) as err:
        feed(loc, types_pb2.VioSample(node_id="bob", time_s=0.2))  # unset orientation: not a unit quaternion
    assert err.value.field == "orientation"
    with pytest.raises(LocarInputError) as err:
        feed(loc, 5)  # nothing a localizer takes
    assert err.value.field == "item"
    loc.flush()
    assert loc.estimate("bob") is not None


def test_every_reader_of_the_contract_takes_an_unknown_tracking_state_as_no_pose():
    """A tracking state this contract does not know (a newer one's) gives no usable pose, like
    NOT_AVAILABLE: the MQTT peer exchange reads it through the same rule as convert."""
    from locar.convert import tracking_usable

    unknown = max(types_pb2.TrackingState.values()) + 7
    assert not tracking_usable(unknown) and not tracking_usable(types_pb2.TRACKING_STATE_NOT_AVAILABLE)
    assert tracking_usable(types_pb2.TRACKING_STATE_NORMAL) and tracking_usable(types_pb2.TRACKING_STATE_RELOCALIZED)
    msg = types_pb2.VioSample(node_id="bob", time_s=1.0, orientation=types_pb2.Quaternion(w=1.0), tracking_state=unknown)
    assert not from_proto(msg).tracking
