"""``locar eval`` end to end on a short simulated reference scenario, every method (seconds, not minutes)."""

import json
from pathlib import Path

import pytest

from locar.cli.main import main
from locar.machine import describe_machine

REFERENCE = Path(__file__).resolve().parents[2] / "scenarios" / "paper-3floor-5users.toml"
STABLE_METHOD_KEYS = {"error_3d_m", "dpe", "samples", "cpu_s_per_s"}


@pytest.mark.slow
def test_locar_eval_short_reference_run_all_methods(tmp_path):
    out = tmp_path / "r.json"
    report = tmp_path / "report"
    code = main([
        "eval", str(REFERENCE), "--duration", "30", "--seed", "2", "--json", str(out), "--report", str(report),
        "--set", "display_particles=8", "--set", "target_particles=64", "--set", "target_particles_min=32",
    ])
    assert code == 0
    js = json.loads(out.read_text())
    assert list(js)[:4] == ["source", "duration_s", "nodes", "methods"]
    assert js["source"] == str(REFERENCE)
    assert js["nodes"] == 5
    assert list(js["methods"]) == ["locar", "independent", "vio-only", "oracle"]
    for name, entry in js["methods"].items():
        assert STABLE_METHOD_KEYS <= set(entry), name
        assert set(entry["error_3d_m"]) == {"median", "mean", "p90", "p99"}
        assert set(entry["dpe"]) == {"median", "p99"}
        assert entry["samples"] > 0, name
        assert entry["cpu_s_per_s"] >= 0.0
        # The vertical part never exceeds the whole error; the reference building has 4 m floors.
        assert 0.0 <= entry["error_vertical_m"]["median"] <= entry["error_3d_m"]["p90"], name
        assert 0.0 <= entry["floor_off_share"] <= 1.0, name
    assert js["methods"]["vio-only"]["samples"] == 5 * 4 * 6
    for f in ("cdf_error_3d.png", "cdf_dpe.png", "error_vs_distance.png", "error_over_time.png",
              "results.json", "summary.md"):
        assert (report / f).stat().st_size > 0, f
    summary = (report / "summary.md").read_text()
    assert "--set display_particles=8" in summary
    assert f"Computed on {describe_machine()}." in summary
    full = json.loads((report / "results.json").read_text())
    per_display = full["methods"]["locar"]["run"]["per_display"]
    assert set(per_display) == {"u1", "u2", "u3", "u4", "u5"}
    assert all(v["cpu_s"] > 0 for v in per_display.values())
    assert full["methods"]["locar"]["curves"]["error_3d_vs_distance"]["count"]
