"""Shared test vectors for the iOS reference app's pure Swift core.

The Swift core (projection, placement, DPE, GATT decoding, check-in flow) cannot be compiled on the
project's Linux machines, so its behaviour is pinned by JSON vectors that this module generates from
the Python implementation; the Python tests check the checked-in files are current and the Swift
XCTests replay them. Regenerate with ``python -m locar.testvectors``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

VECTOR_DIR = Path(__file__).resolve().parents[3] / "apps" / "ios-reference" / "TestVectors"


def _overlay_vectors() -> dict:
    from locar.overlay import Intrinsics, display_proportional_error, place, project

    k = Intrinsics(fx=1600, fy=1600, cx=960, cy=720, width_px=1920, height_px=1440)
    rng = np.random.default_rng(7)
    points = [[0, 0, -5], [1, 0.5, -4], [10, 0, -1], [-1, 0, 5], [0, 5, -1], [0.3, -2, -2], [0, 0, 3]]
    points += rng.uniform(-8, 8, size=(13, 3)).round(3).tolist()
    cases = []
    for p in points:
        u, v, depth = project(p, k)
        pl = place(p, k, margin_px=32)
        cases.append({
            "p_camera_m": p,
            "project": {"u": None if np.isnan(u) else u, "v": None if np.isnan(v) else v, "depth_m": depth},
            "place": {"on_screen": pl.on_screen, "u": pl.u, "v": pl.v, "arrow_angle_rad": pl.arrow_angle_rad, "distance_m": pl.distance_m},
        })
    dpe = []
    for _ in range(12):
        true = rng.uniform(-10, 10, 3).round(3)
        est = (true + rng.normal(0, 0.8, 3)).round(3)
        dpe.append({"est_camera_m": est.tolist(), "true_camera_m": true.tolist(), "fx_px": 1600, "width_px": 1920,
                    "dpe": display_proportional_error(est, true, fx_px=1600, width_px=1920)})
    return {"intrinsics": {"fx": 1600, "fy": 1600, "cx": 960, "cy": 720, "width_px": 1920, "height_px": 1440},
            "margin_px": 32, "cases": cases, "dpe": dpe}


def _gatt_vectors() -> dict:
    from locar.driver.gatt import decode_location_data, encode_location_data

    values = [
        encode_location_data([(0x1A2B, 3.456, 100), (5, 12.0, 80)]),
        encode_location_data([]),
        encode_location_data([(7, 0.25, 99)], position=(1.0, -2.0, 1.5, 77)),
    ]
    good = []
    for v in values:
        d = decode_location_data(v)
        good.append({"hex": v.hex(), "position_m": d.position_m, "distances": [
            {"node_address": x.node_address, "distance_m": x.distance_m, "quality": x.quality} for x in d.distances]})
    bad = ["", "09", "01", "0102" + "00" * 7, "00" + "00" * 5, "0100ff"]
    return {"valid": good, "invalid_hex": bad}


def _checkin_vectors() -> dict:
    from locar.checkin_flow import Flow, FlowConfig, step

    scripts = {
        "accepted after holding the tag": [
            {"type": "round_opened", "round_id": "r1", "instruction": "Go to tag 3", "deadline_s": 60},
            {"type": "tag_seen", "t": 10.0, "tag_id": 3, "confidence": 0.9},
            {"type": "tag_seen", "t": 10.5, "tag_id": 3, "confidence": 0.95},
            {"type": "tag_seen", "t": 11.1, "tag_id": 3, "confidence": 0.93},
            {"type": "submit_result", "accepted": True},
            {"type": "round_closed", "round_id": "r1"},
        ],
        "low confidence and lost tag restart the hold": [
            {"type": "round_opened", "round_id": "r2", "instruction": "Go to tag 1", "deadline_s": 30},
            {"type": "tag_seen", "t": 1.0, "tag_id": 1, "confidence": 0.9},
            {"type": "tag_lost", "t": 1.5},
            {"type": "tag_seen", "t": 1.6, "tag_id": 1, "confidence": 0.5},
            {"type": "tag_seen", "t": 2.0, "tag_id": 1, "confidence": 0.9},
            {"type": "tag_seen", "t": 2.5, "tag_id": 2, "confidence": 0.9},
            {"type": "tag_seen", "t": 3.6, "tag_id": 2, "confidence": 0.9},
            {"type": "submit_result", "accepted": False, "reason": "ambiguous pose"},
            {"type": "tick", "t": 31.0},
        ],
        "events before a round are ignored": [
            {"type": "tag_seen", "t": 0.0, "tag_id": 1, "confidence": 1.0},
            {"type": "submit_result", "accepted": True},
            {"type": "bogus"},
        ],
    }
    out = []
    config = FlowConfig()
    for name, events in scripts.items():
        flow = Flow()
        steps = []
        for e in events:
            flow, actions = step(flow, e, config)
            steps.append({"event": e, "state": flow.state.value, "actions": actions, "message": flow.message})
        out.append({"name": name, "steps": steps})
    return {"config": {"min_confidence": config.min_confidence, "hold_s": config.hold_s}, "scripts": out}


GENERATORS = {"overlay.json": _overlay_vectors, "gatt.json": _gatt_vectors, "checkin.json": _checkin_vectors}


VECTOR_SIGNIFICANT_DIGITS = 12


def _rounded(value):
    """Every float to VECTOR_SIGNIFICANT_DIGITS. Float results can differ in the last bit between CPUs
    (numpy picks SIMD paths by machine): the overlay.json written on an earlier machine differed from this
    one's in two DPE values. The checked-in files must not depend on the machine that wrote them, and the
    Swift tests compare to 1e-9 at the finest."""
    if isinstance(value, float):
        return float(f"{value:.{VECTOR_SIGNIFICANT_DIGITS}g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    return value


def render_all() -> dict[str, str]:
    return {name: json.dumps(_rounded(gen()), indent=1, sort_keys=True) + "\n" for name, gen in GENERATORS.items()}


def write_all(directory: Path = VECTOR_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in render_all().items():
        path = directory / name
        path.write_text(text)
        paths.append(path)
    return paths


if __name__ == "__main__":  # pragma: no cover
    for path in write_all():
        print(path)
