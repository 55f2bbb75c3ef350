"""`locar bench`: rows with the stable keys, through the real CLI entry point (short run)."""

import json

import pytest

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


def test_bench_cli_takes_filter_overrides_from_a_file_and_the_command_line(tmp_path, capsys):
    fragment = tmp_path / "filter.toml"
    fragment.write_text("[filter]\nensemble_members = 3\ndisplay_particles = 8\n")
    runs = {}
    for name, extra in (("file", ["--config", str(fragment)]),
                        ("file+set", ["--config", str(fragment), "--set", "ensemble_members=2"]),
                        ("set", ["--set", "display_particles=8"])):
        out = tmp_path / f"{name}.json"
        assert main(["bench", "--users", "2", "--duration", "4", "--no-heap", "--json", str(out), *extra]) == 0
        runs[name] = json.loads(out.read_text())["rows"][0]["memory_mb"]
    # Memory is the members' arrays: 3 members, then 2 (--set wins over the file), then 1, of 8 x 256 (each
    # member's sets shrink on their own once converged, hence approx).
    assert runs["file"] > runs["file+set"] > runs["set"]
    assert runs["file"] == pytest.approx(1.5 * runs["file+set"], rel=0.1)
    assert runs["file+set"] == pytest.approx(2 * runs["set"], rel=0.1)
    assert main(["bench", "--users", "2", "--set", "ensemble_members=0"]) == 1
    assert "ensemble_members" in capsys.readouterr().err
    for text, suffix in (("[1, 2]", ".json"), ("{not json", ".json"), ("ensemble_members = ", ".toml")):
        bad = tmp_path / f"bad{suffix}"
        bad.write_text(text)
        assert main(["bench", "--users", "2", "--config", str(bad)]) == 1
        assert "--config" in capsys.readouterr().err


def test_bench_cli_rejects_bad_user_lists(capsys):
    assert main(["bench", "--users", "1"]) == 1
    assert main(["bench", "--users", "two"]) == 1


def test_bench_replays_a_simulated_scenario_for_the_display(tmp_path):
    from pathlib import Path

    from locar.bench import bench_users, scenario_stream

    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "paper-3floor-5users.toml"
    display, events, static = scenario_stream(scenario, 3, 20.0)
    assert display == "u1" and static == []
    nodes = {e[2] for e in events if e[0] == "vio"}
    assert nodes == {"u1", "u2", "u3"}  # the file's 5 users replaced by 3
    assert all(e[0] == "vio" or e[2] != "u1" for e in events)  # ranges are named by the peer
    row = bench_users(3, 20.0, scenario=scenario, measure_heap=False)
    assert row.users == 3 and row.cpu_percent > 0.0 and row.ranges_per_s > 0.0
    assert row.ranges_per_s < 20.0  # the simulator's MAC, walls and beacons: fewer than the worst case


def _load_kernel_timings():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "kernel_timings.py"
    spec = importlib.util.spec_from_file_location("kernel_timings", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_kernel_timings_record_each_hot_kernel_and_digest_the_same_bits_twice():
    import locar.core.rbpf as rbpf

    timings = _load_kernel_timings()
    original = rbpf.range_update_kernel
    recorded = timings.capture(3, 12.0, calls=20)
    assert rbpf.range_update_kernel is original  # the recording wrappers are gone again
    for name in ("range_update_kernel", "move_target_particles", "set_moments_kernel"):
        assert len(recorded[name]) == 20, name
    assert recorded["search_window"]  # re-seeding ran too
    first = timings.time_kernels(recorded, repeats=1)
    again = timings.time_kernels(timings.capture(3, 12.0, calls=20), repeats=1)
    assert [row[0] for row in first] == [row[0] for row in again]
    assert all(us > 0.0 for _, _, us, _ in first)
    # The digest is of what the calls wrote: a replay with the same seed writes the same bits.
    assert [row[3] for row in first] == [row[3] for row in again]
