import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from locar.cli.main import main

REPO = Path(__file__).resolve().parents[2]
REFERENCE = REPO / "scenarios" / "paper-3floor-5users.toml"


def test_embedded_demo_scenario_is_the_reference_scenario():
    from locar.eval.demo import demo_scenario
    from locar.sim import load_scenario

    ours = demo_scenario().to_dict()
    ref = load_scenario(REFERENCE).to_dict()
    for key in ("duration_s", "description"):
        ours.pop(key)
        ref.pop(key)
    assert ours == ref


def _stable(js: dict, methods: list[str]) -> None:
    assert {"source", "duration_s", "nodes", "methods"} <= set(js)
    assert list(js["methods"]) == methods
    for m in methods:
        assert {"error_3d_m", "dpe", "samples", "cpu_s_per_s"} <= set(js["methods"][m])
        assert set(js["methods"][m]["error_3d_m"]) == {"median", "mean", "p90", "p99"}
        assert set(js["methods"][m]["dpe"]) == {"median", "p99"}


@pytest.mark.slow
def test_eval_on_a_recording_directory_with_tum_export(tmp_path, capsys):
    from locar.io.recording import write_recording
    from locar.sim import load_scenario, simulate

    rec = simulate(load_scenario(REFERENCE), duration_s=25.0)
    write_recording(rec, tmp_path / "rec")
    out = tmp_path / "r.json"
    code = main(["eval", str(tmp_path / "rec"), "--methods", "vio-only,oracle", "--json", str(out),
                 "--tum", str(tmp_path / "tum")])
    assert code == 0
    js = json.loads(out.read_text())
    _stable(js, ["vio-only", "oracle"])
    assert js["nodes"] == 5 and js["beacons"] == 9
    assert js["duration_s"] == pytest.approx(25.0, abs=0.2)
    assert js["methods"]["vio-only"]["samples"] == 5 * 4 * 5
    true_files = sorted((tmp_path / "tum").glob("true_*.tum"))
    assert len(true_files) == 20
    assert (tmp_path / "tum" / "vio-only" / true_files[0].name.replace("true_", "est_")).exists()
    first = true_files[0].read_text().splitlines()
    assert first[0].startswith("#") and len(first[1].split()) == 8
    assert "vio-only" in capsys.readouterr().out
    # evo reads the export as written, and its APE (translation, no alignment: the documented
    # `evo_ape tum true_A_B.tum est_A_B.tum`) pooled over the pairs is locar's own 3D error.
    for method in ("vio-only", "oracle"):
        ape = np.concatenate([_evo_ape(f, tmp_path / "tum" / method / f.name.replace("true_", "est_"))
                              for f in true_files])
        assert ape.size == js["methods"][method]["samples"]
        assert np.median(ape) == pytest.approx(js["methods"][method]["error_3d_m"]["median"], abs=1e-6)
        assert np.mean(ape) == pytest.approx(js["methods"][method]["error_3d_m"]["mean"], abs=1e-6)


def _evo_ape(true_file: Path, est_file: Path) -> np.ndarray:
    """Per-instant APE of one pair's estimate, computed by evo itself."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    if not est_file.exists():
        return np.zeros(0)
    ref = file_interface.read_tum_trajectory_file(str(true_file))
    est = file_interface.read_tum_trajectory_file(str(est_file))
    ref, est = sync.associate_trajectories(ref, est, max_diff=1e-3)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return np.asarray(ape.error)


def test_unknown_method_is_refused_by_the_cli(capsys):
    assert main(["eval", str(REFERENCE), "--methods", "locar,warp-drive", "--duration", "5"]) == 1
    assert "unknown method 'warp-drive'" in capsys.readouterr().err


def test_bad_overrides_and_missing_source_are_refused(capsys, tmp_path):
    assert main(["eval", str(REFERENCE), "--set", "target_particles", "--methods", "vio-only"]) == 1
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nope")]) == 1
    assert "not a scenario file" in capsys.readouterr().err
    assert main(["eval"]) == 1


def test_filter_overrides_merge_file_and_set(tmp_path):
    from locar.cli.eval import filter_overrides

    f = tmp_path / "f.toml"
    f.write_text("target_particles = 64\nrange_model = \"paper\"\n")
    merged = filter_overrides(str(f), ["display_particles=4", 'range_model="mixture"'])
    assert merged == {"target_particles": 64, "display_particles": 4, "range_model": "mixture"}
    with open(f, "rb") as fh:
        assert tomllib.load(fh)["target_particles"] == 64
    assert filter_overrides(None, []) is None


def test_demo_writes_its_report(tmp_path):
    from locar.eval.demo import run_demo
    from locar.eval.report import PLOTS

    result, paths = run_demo(tmp_path / "rep", duration_s=15.0, methods=("vio-only",), workers=1)
    assert result.recording.name == "paper-3floor-5users"
    names = {p.name for p in paths}
    assert set(PLOTS) <= names and "summary.md" in names
    assert "locar demo --duration 15" in (tmp_path / "rep" / "summary.md").read_text()


def test_json_to_stdout_is_pure_json(capsys):
    assert main(["eval", str(REFERENCE), "--methods", "vio-only", "--duration", "10", "--json", "-"]) == 0
    js = json.loads(capsys.readouterr().out)
    _stable(js, ["vio-only"])
    assert js["duration_s"] == pytest.approx(10.0, abs=0.2)
