"""Remote teammates' published estimates (field devices, phones of another ``locar serve`` instance) in a
team's fusion: ``EstimatesEvent`` through ``TeamState`` and ``fuse_team_ticks``, no filter sees them."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from locar.convert import estimate_to_proto
from locar.core.config import FilterConfig
from locar.core.estimate import PeerEstimate
from locar.core.team_fusion import TeamViews
from locar.errors import LocarInputError
from locar.localizer import RelativeLocalizer
from locar.v1 import envelope_pb2, types_pb2
from locar_server.localization import MAX_REMOTE_ESTIMATES, MqttBridge
from locar_server.localization_convert import tick_batches
from locar_server.localization_team import (
    EstimatePacer, EstimatesEvent, TeamState, TickOutput, VioEvent, fuse_team_ticks,
)

# Three phones in a world; phone n's VIO frame is the world turned by YAW[n] about +y, origin at ORIGIN[n].
YAW = {"a": 0.3, "b": -1.2, "c": 2.0}
ORIGIN = {"a": np.array([1.0, 0.0, 0.0]), "b": np.array([-2.0, 0.0, 5.0]), "c": np.array([4.0, 0.0, -3.0])}
WORLD = {"a": np.array([0.0, 1.3, 0.0]), "b": np.array([6.0, 1.3, 2.0]), "c": np.array([-3.0, 1.3, 4.0])}


def turn(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))


def in_frame(node, x_world):
    return turn(YAW[node]).T @ (x_world - ORIGIN[node])


def estimate(display, target, t, error=(0.0, 0.0, 0.0), cov=0.05):
    """``display``'s estimate of ``target``: exact but for ``error`` (m, display frame)."""
    return PeerEstimate(target, t, in_frame(display, WORLD[target]) + np.array(error), YAW[target] - YAW[display],
                        np.eye(3) * cov, 0.02, True, None, target_vio_position=in_frame(target, WORLD[target]))


def tick_of_a(t, error):
    own = {"b": estimate("a", "b", t, error, cov=1.0)}
    return TickOutput("a", t, dict(own), own=own, frame=(in_frame("a", WORLD["a"]), turn(0.0)))


def error_of(tick):
    fused = tick.estimates["b"]
    return float(np.linalg.norm(fused.position - in_frame("a", WORLD["b"])))


def test_remote_teammates_estimates_join_the_fusion_of_a_local_phone_in_time_order():
    configs = {"a": FilterConfig()}
    remote = [
        EstimatesEvent(9.5, "b", (estimate("b", "a", 9.5),)),
        EstimatesEvent(9.8, "c", (estimate("c", "a", 9.8), estimate("c", "b", 9.8))),
        # after the tick: must not be used for it, but kept for the next ticks
        EstimatesEvent(10.5, "c", (estimate("c", "a", 10.5, error=(9.0, 0.0, 0.0)),)),
    ]
    alone = fuse_team_ticks([tick_of_a(10.0, (2.0, 0.0, 0.0))], TeamViews(), set(), configs)
    assert alone[0].estimates["b"].sources == 1  # no teammate on this instance: the filter's own

    views = TeamViews()
    (fused,) = fuse_team_ticks([tick_of_a(10.0, (2.0, 0.0, 0.0))], views, set(), configs, remote)
    assert fused.estimates["b"].sources == 3  # b's view of a inverted, c's two views composed
    assert error_of(fused) < 0.5 * error_of(alone[0])
    assert fused.own["b"].sources == 1  # what the server publishes stays the filter's own
    assert views.newest("c", "a").t == 10.5  # the later batch is in the views for the next ticks


def test_a_remote_estimate_batch_reaches_the_fusion_and_never_a_filter():
    state = TeamState("team-a", make_localizer=lambda node, **site: RelativeLocalizer(node, seed=0))
    phone = state.add_phone("a", rate_hz=1.0)
    q = (0.0, 0.0, 0.0, 1.0)
    for k in range(30):
        state.push("a", VioEvent(0.1 * k, "a", (0.05 * k, 0.0, 0.0), q), local=True)
    state.push("c", EstimatesEvent(1.2, "c", (estimate("c", "a", 1.2), estimate("c", "b", 1.2))), local=False)
    events, until = state.release()
    assert any(isinstance(e, EstimatesEvent) for e in events)
    state.process(events, until)
    released_vio = sum(isinstance(e, VioEvent) for e in events)  # the remote source holds the last ones back
    assert released_vio >= 25 and phone.events_fed == released_vio and phone.events_refused == 0
    assert state.team_views.newest("c", "b") is not None


def test_a_remote_batch_is_validated_and_its_fused_estimates_are_skipped():
    def envelope(*messages):
        return envelope_pb2.Envelope(estimate_batch=types_pb2.EstimateBatch(display_id="c", time_s=3.0, estimates=messages))

    bridge = types.SimpleNamespace(fused_ignored=0)  # the method's only state: no broker needed
    own, fused = estimate_to_proto(estimate("c", "a", 3.0), "c"), estimate_to_proto(estimate("c", "b", 3.0), "c")
    fused.sources = 3
    event = MqttBridge._estimates_event(bridge, envelope(own, fused), "c")
    assert event.node == "c" and event.t == 3.0 and [e.target for e in event.estimates] == ["a"]
    assert bridge.fused_ignored == 1
    assert MqttBridge._estimates_event(bridge, envelope(fused), "c") is None
    with pytest.raises(LocarInputError):  # c's estimates published on b's topic
        MqttBridge._estimates_event(bridge, envelope(own), "b")
    broken = estimate_to_proto(estimate("c", "a", 3.0), "c")
    broken.position_m.x = float("nan")
    with pytest.raises(LocarInputError):
        MqttBridge._estimates_event(bridge, envelope(broken), "c")
    with pytest.raises(LocarInputError):
        MqttBridge._estimates_event(bridge, envelope(*[own] * (MAX_REMOTE_ESTIMATES + 1)), "c")


def test_own_estimates_are_converted_for_publication_only_when_due():
    pacer = EstimatePacer(1.0)
    published = []
    for k in range(25):  # 10 Hz ticks over 2.4 s of data time
        tick = tick_of_a(10.0 + 0.1 * k, (0.0, 0.0, 0.0))
        drawn, out = tick_batches(tick, pacer)
        assert drawn.display_id == "a" and len(drawn.estimates) == 1
        if out is not None:
            published.append(round(out.time_s, 6))
            assert [e.sources for e in out.estimates] == [1]  # the filter's own, never a fused one
    assert published == [10.0, 11.0, 12.0]
    assert tick_batches(tick_of_a(20.0, (0.0, 0.0, 0.0)), None)[1] is None  # nothing publishes
