"""Smoke run of the load-test script (the real run is a benchmark: docs/benchmarks.md, "Load")."""

import pytest

from locar_server.loadtest import measure_mqtt_link, run_server_load


@pytest.mark.slow
def test_loadtest_smoke_runs_bounded_and_reports():
    report = run_server_load(teams=1, phones=2, duration_s=2.0, vio_hz=30.0, range_hz=5.0)
    # Every frame was either sent or skipped by its phone (skipped while the previous write waited).
    assert report["vio_sent"] + report["vio_skipped_by_phones"] == 2 * 60 and report["ranges_sent"] > 0
    assert report["samples_accepted_per_s"] == report["samples_sent_per_s"]
    assert report["estimate_batches_per_s"] > 0 and report["latency_ms"]["p50"] > 0
    assert report["server_cpu_s"] > 0 and report["sessions_ended"] == ["StatusCode.OK"]
    assert report["filter_cpu_s"] > 0
    # filter_cpu_s is rounded to 0.01 s in the report, which moves the percentage by up to 100 * 0.005 / 4.
    per_phone = 100.0 * report["filter_cpu_s"] / (2 * 2.0)
    assert report["filter_cpu_percent_per_phone"] == pytest.approx(per_phone, abs=100.0 * 0.005 / 4.0 + 0.005)
    link = measure_mqtt_link(1.0)
    assert link["vio_messages"] == pytest.approx(10, abs=2) and link["range_messages"] == pytest.approx(10, abs=2)
    assert 0 < link["payload_bytes_per_s"] < link["mqtt_bytes_per_s"]
