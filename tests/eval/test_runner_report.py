import io
import json

import numpy as np
import pytest

from eval_synthetic import make_recording
from locar.errors import ConfigError
from locar.eval.progress import ProgressBar
from locar.eval.report import CONVERGENCE_NOTE, PLOTS, format_table, summary_markdown, write_report
from locar.eval.runner import evaluate, truncate

STABLE_TOP = {"source", "duration_s", "nodes", "methods"}
STABLE_METHOD = {"error_3d_m", "dpe", "samples", "cpu_s_per_s"}


def check_stable_json(js: dict, methods: list[str]) -> None:
    assert STABLE_TOP <= set(js)
    assert isinstance(js["source"], str)
    assert isinstance(js["duration_s"], float)
    assert isinstance(js["nodes"], int)
    assert list(js["methods"]) == methods
    for m in methods:
        entry = js["methods"][m]
        assert STABLE_METHOD <= set(entry)
        assert set(entry["error_3d_m"]) == {"median", "mean", "p90", "p99"}
        assert set(entry["dpe"]) == {"median", "p99"}
        assert isinstance(entry["samples"], int)
        assert isinstance(entry["cpu_s_per_s"], float)
    json.dumps(js, allow_nan=False)  # strict JSON: no NaN anywhere


def test_evaluate_vio_only_on_a_recording_object_gives_the_stable_json():
    rec = make_recording(mobile=3, static=1, beacons=0, duration_s=40.0)
    result = evaluate(rec, "vio-only,oracle")
    js = result.to_json()
    check_stable_json(js, ["vio-only"])
    assert js["nodes"] == 4 and js["mobile"] == 3 and js["static"] == 1
    assert js["methods"]["vio-only"]["samples"] == 8 * 3 * 3
    assert js["methods"]["vio-only"]["error_3d_m"]["median"] == pytest.approx(0.0, abs=1e-6)
    # the oracle needs beacons: skipped with a note, not an error
    assert "oracle" in result.skipped and "beacon" in js["skipped"]["oracle"]


def test_truncate_and_duration():
    rec = make_recording(duration_s=30.0)
    short = truncate(rec, 10.0)
    assert short.duration_s == pytest.approx(10.0)
    assert evaluate(rec, "vio-only", duration_s=10.0).to_json()["duration_s"] == pytest.approx(10.0)
    with pytest.raises(ConfigError):
        truncate(rec, 0.0)


def test_unknown_method_and_bad_source_are_refused(tmp_path):
    rec = make_recording(duration_s=5.0)
    with pytest.raises(ConfigError, match="unknown method"):
        evaluate(rec, "locar,teleport")
    with pytest.raises(ConfigError, match="not a scenario file"):
        evaluate(tmp_path / "missing.toml", "vio-only")


def test_report_files_are_written(tmp_path):
    rec = make_recording(mobile=2, static=1, beacons=0, duration_s=130.0, vio_yaw_drift_rad_per_s=0.001)
    result = evaluate(rec, "vio-only")
    paths = write_report(result, tmp_path / "rep", command="test")
    names = {p.name for p in paths}
    assert set(PLOTS) <= names and {"results.json", "summary.md"} <= names
    for p in PLOTS:
        data = (tmp_path / "rep" / p).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    js = json.loads((tmp_path / "rep" / "results.json").read_text())
    check_stable_json(js, ["vio-only"])
    assert js["methods"]["vio-only"]["curves"]["error_3d_vs_time"]["count"][0] > 0
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "| vio-only |" in md and "paper median" not in md  # not the paper's building
    # The convergence figure says what it measures (a time near the run's end is not a broken filter).
    assert CONVERGENCE_NOTE in md and "stays under 1 m to the end of the run" in CONVERGENCE_NOTE
    table = format_table(result)
    assert table.splitlines()[0].startswith("method") and "paper" not in table.splitlines()[0]
    share = result.methods["vio-only"].metrics.floor_off_share
    assert "floor off %" in table.splitlines()[0] and f"{100 * share:.1f}" in table.splitlines()[2]
    from dataclasses import replace

    ref = replace(result, recording=replace(rec, name="paper-3floor-5users"))
    assert "paper median m" in format_table(ref).splitlines()[0]
    md_ref = summary_markdown(ref)
    assert "| vio-only |" in md_ref and "2.50 |" in md_ref and "0.9 m" in md_ref
    assert "Project targets (docs/design.md section 9): " in md_ref and "(design.md" not in md_ref


def test_a_report_without_an_overlay_view_removes_an_older_one(tmp_path, monkeypatch):
    """A report written again into the same folder: when this run has no estimate to draw, the view an
    earlier run left there must not pass for this one's (found by a QA pass)."""
    import locar.eval.overlay_view as overlay_view

    rec = make_recording(mobile=2, static=0, beacons=0, duration_s=30.0)
    result = evaluate(rec, "vio-only")
    out = tmp_path / "rep"
    assert overlay_view.OVERLAY_VIEW_FILE in {p.name for p in write_report(result, out)}
    (out / "notes.txt").write_text("mine")
    monkeypatch.setattr(overlay_view, "write_overlay_view", lambda *a, **k: None)  # as with no estimates
    names = {p.name for p in write_report(result, out)}
    assert overlay_view.OVERLAY_VIEW_FILE not in names and not (out / overlay_view.OVERLAY_VIEW_FILE).exists()
    assert (out / "notes.txt").read_text() == "mine"  # other files are left alone


def test_a_display_without_any_estimate_is_explained_in_the_notes():
    """With no range at all (here: removed; in the field: a network that delivers nothing) the localizer
    methods score no sample: the JSON says why instead of leaving an empty row (found by a QA pass)."""
    import dataclasses

    rec = make_recording(mobile=2, static=0, beacons=0, duration_s=20.0)
    r = rec.ranges
    silent = dataclasses.replace(rec, ranges=dataclasses.replace(
        r, t=r.t[:0], initiator=r.initiator[:0], responder=r.responder[:0], range_m=r.range_m[:0],
        extras={k: v[:0] for k, v in r.extras.items()}))
    notes = evaluate(silent, "independent").to_json()["methods"]["independent"]["notes"]
    assert len(notes) == 2 and all("no estimate at any scored instant" in n for n in notes)
    assert evaluate(rec, "independent").to_json()["methods"]["independent"]["notes"] == []


def test_progress_bar_only_on_a_tty():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = io.StringIO()
    ProgressBar(quiet)("locar", 0.5)
    assert quiet.getvalue() == ""
    tty = Tty()
    bar = ProgressBar(tty)
    bar("locar", 1.0)
    bar.close()
    assert "100.0%" in tty.getvalue() and tty.getvalue().endswith("\n")


def test_building_prior_follows_the_recordings_building_and_explicit_settings_win(monkeypatch):
    from dataclasses import replace

    import locar.eval.runner as runner
    from eval_synthetic import make_recording
    from locar.eval.methods import MethodRun, MethodSpec

    rec = make_recording(mobile=2, duration_s=5.0)
    assert runner.building_prior(replace(rec, meta={})) == {}
    assert runner.building_prior(replace(rec, meta={"building": {"floors": 1, "floor_height_m": 3.5}})) == {
        "floor_levels": 0, "floor_height_m": 3.5}
    assert runner.building_prior(replace(rec, meta={"building": {"floors": "two"}})) == {}
    seen = []

    def spy(recording, plan, context):
        seen.append(context.filter_config)
        return MethodRun(np.full((len(plan), 3), np.nan), 0.0, 1.0)

    monkeypatch.setattr(runner, "get_method", lambda name: MethodSpec(name, spy, False, "spy"))
    one_floor = replace(rec, meta={"building": {"floors": 1}})
    runner.evaluate(one_floor, "locar")
    runner.evaluate(one_floor, "locar", filter_config={"floor_levels": 3})
    assert [c.floor_levels for c in seen] == [0, 3]
