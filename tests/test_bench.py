"""`locar bench`: rows with the stable keys, through the real CLI entry point (short run)."""

import json

from locar.bench import synthetic_stream
from locar.cli.main import main


def test_synthetic_stream_follows_the_firmware_schedule():
    events = synthetic_stream(4, 10.0, seed=1)
    vio = [e for e in events if e[0] == "vio"]
    ranges = [e for e in events if e[0] == "range"]
    assert len(vio) == 4 * 600
    # The display polls at 10 Hz and each of 3 peers polls it once per 3 rounds: ~20 ranges/s heard.
    assert 180 <= len(ranges) <= 200
    assert {e[2] for e in ranges} == {"u1", "u2", "u3"}
    assert all(events[i][1] <= events[i + 1][1] for i in range(len(events) - 1))


def test_bench_cli_writes_rows_with_stable_keys(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--users", "2,3", "--duration", "8", "--no-heap", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["users"] for r in rows] == [2, 3]
    for r in rows:
        for key in ("users", "cpu_percent", "memory_mb", "realtime_factor", "particle_updates_per_s"):
            assert key in r
        assert r["cpu_percent"] > 0 and r["memory_mb"] > 0 and r["realtime_factor"] > 1
    assert "users" in capsys.readouterr().out


def test_bench_cli_rejects_bad_user_lists(capsys):
    assert main(["bench", "--users", "1"]) == 1
    assert main(["bench", "--users", "two"]) == 1
