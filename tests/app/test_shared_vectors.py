"""The JSON vectors the Swift core's XCTests replay must match the Python implementation."""

import json

import pytest

from locar.checkin_flow import Flow, FlowConfig, FlowState, step
from locar.driver.gatt import GattDecodeError, decode_location_data
from locar.overlay import Intrinsics, display_proportional_error, place, project
from locar.testvectors import VECTOR_DIR, render_all


@pytest.mark.parametrize("name", sorted(render_all()))
def test_checked_in_vectors_are_current(name):
    path = VECTOR_DIR / name
    assert path.exists(), f"{path} missing: run python -m locar.testvectors"
    assert path.read_text() == render_all()[name], f"{path} is stale: run python -m locar.testvectors"


def test_overlay_vectors_replay():
    data = json.loads((VECTOR_DIR / "overlay.json").read_text())
    k = Intrinsics(**data["intrinsics"])
    for case in data["cases"]:
        u, v, depth = project(case["p_camera_m"], k)
        assert depth == pytest.approx(case["project"]["depth_m"])
        if case["project"]["u"] is not None:
            assert (u, v) == pytest.approx((case["project"]["u"], case["project"]["v"]))
        pl = place(case["p_camera_m"], k, margin_px=data["margin_px"])
        assert pl.on_screen == case["place"]["on_screen"]
        assert (pl.u, pl.v) == pytest.approx((case["place"]["u"], case["place"]["v"]))
    for case in data["dpe"]:
        assert display_proportional_error(case["est_camera_m"], case["true_camera_m"]) == pytest.approx(case["dpe"])


def test_gatt_vectors_replay():
    data = json.loads((VECTOR_DIR / "gatt.json").read_text())
    for case in data["valid"]:
        d = decode_location_data(bytes.fromhex(case["hex"]))
        assert [x.distance_m for x in d.distances] == [e["distance_m"] for e in case["distances"]]
    for bad in data["invalid_hex"]:
        with pytest.raises(GattDecodeError):
            decode_location_data(bytes.fromhex(bad))


def test_checkin_flow_vectors_replay():
    data = json.loads((VECTOR_DIR / "checkin.json").read_text())
    config = FlowConfig(**data["config"])
    for script in data["scripts"]:
        flow = Flow()
        for s in script["steps"]:
            flow, actions = step(flow, s["event"], config)
            assert (flow.state.value, actions) == (s["state"], s["actions"]), script["name"]


def test_checkin_flow_requires_holding_the_tag():
    flow, actions = step(Flow(), {"type": "round_opened", "round_id": "x", "deadline_s": 10})
    assert flow.state is FlowState.GO_TO_TAG and actions == ["show_instruction"]
    flow, actions = step(flow, {"type": "tag_seen", "t": 1.0, "tag_id": 4, "confidence": 0.99})
    assert flow.state is FlowState.GO_TO_TAG and actions == []
    flow, actions = step(flow, {"type": "tag_seen", "t": 2.2, "tag_id": 4, "confidence": 0.99})
    assert flow.state is FlowState.SUBMITTING and actions == ["submit_check_in"]
    flow, actions = step(flow, {"type": "tick", "t": 11.0})
    assert flow.state is FlowState.IDLE and actions == ["round_over"]
