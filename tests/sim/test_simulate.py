import numpy as np
import pytest

from locar.io.recording import read_recording, recording_differences, write_recording
from locar.sim import simulate, simulate_detailed
from locar.sim.calibration import range_truth, uwb_error_statistics


@pytest.fixture(scope="module")
def short(reference):
    return reference.replace(duration_s=90.0)


@pytest.fixture(scope="module")
def detail(short):
    return simulate_detailed(short)


def test_deterministic_per_seed(short):
    a = simulate(short, seed=4, duration_s=40.0)
    b = simulate(short, seed=4, duration_s=40.0)
    assert recording_differences(a, b) == []
    c = simulate(short, seed=5, duration_s=40.0)
    assert recording_differences(a, c) != []


def test_recording_layout(detail, short):
    rec = detail.recording
    assert rec.ids_of_kind("mobile") == ["u1", "u2", "u3", "u4", "u5"]
    assert len(rec.ids_of_kind("beacon")) == 9 and rec.ids_of_kind("static") == []
    for b in rec.ids_of_kind("beacon"):
        assert rec.node(b).position is not None
    # VIO: mobile users only, ~60 Hz, in their own frames (not the world)
    assert set(rec.vio.node.tolist()) == set(rec.ids_of_kind("mobile"))
    u1 = rec.vio.for_node("u1")
    assert 0.9 * 60 * 90 < len(u1) <= 60 * 90 + 1
    assert np.all(np.diff(rec.vio.t) >= 0)
    gt1 = rec.groundtruth.for_node("u1")
    assert not np.allclose(u1.position[0], gt1.position[0])
    # ground truth: every node, 10 Hz, unit quaternions
    assert set(rec.groundtruth.node.tolist()) == set(rec.node_ids)
    assert len(gt1) == 901 and np.allclose(np.diff(gt1.t), 0.1)
    assert np.allclose(np.linalg.norm(rec.groundtruth.orientation, axis=1), 1.0)
    b1 = rec.groundtruth.for_node("b1")
    assert np.allclose(b1.position, rec.node("b1").position)
    # ranges: sorted, between all kinds of nodes, never self-ranges, plausible values
    r = rec.ranges
    assert len(r) > 1000 and np.all(np.diff(r.t) >= 0)
    assert (r.initiator != r.responder).all()
    kinds = {n.id: n.kind for n in rec.nodes}
    pairs = {(kinds[a], kinds[b]) for a, b in zip(r.initiator, r.responder)}
    assert ("mobile", "mobile") in pairs
    assert ("mobile", "beacon") in pairs or ("beacon", "mobile") in pairs
    assert ("beacon", "beacon") in pairs  # every board runs the same firmware and ranges
    assert set(r.extras) >= {"rssi_dbm", "walls", "slabs"}
    assert r.t.min() >= 0.9  # BLE discovery comes first
    assert r.range_m.max() <= 100.0


def test_ranges_match_truth_plus_the_model(detail):
    rec = detail.recording
    truth = range_truth(rec)
    # ground truth is at 10 Hz and interpolated linearly: off by at most a few cm where a walker turns
    # (two walkers, 0.1 s, 1.5 m/s: the chord deviates by well under 0.075 m each)
    deviation = np.abs(truth - detail.ranges.true_m)
    assert deviation.max() < 0.075 and np.median(deviation) < 0.005
    ok = ~detail.ranges.outlier
    assert np.allclose(rec.ranges.range_m[ok], (detail.ranges.true_m + detail.ranges.noise_m + detail.ranges.bias_m)[ok])
    assert np.array_equal(rec.ranges.extras["walls"], detail.crossings.walls.astype(float))


def test_static_tags_have_groundtruth_but_no_vio(reference):
    s = reference.replace(duration_s=20.0)
    import dataclasses

    s = dataclasses.replace(s, users=dataclasses.replace(s.users, count=1), static_tags=dataclasses.replace(s.static_tags, count=3))
    rec = simulate(s)
    assert rec.ids_of_kind("static") == ["t1", "t2", "t3"]
    assert set(rec.vio.node.tolist()) == {"u1"}
    t1 = rec.groundtruth.for_node("t1")
    assert len(t1) == 201 and np.ptp(t1.position, axis=0).max() == 0.0
    assert rec.node("t1").position is None  # unknown to the estimator


def test_static_tag_placement_key(reference, building):
    import dataclasses

    s = reference.replace(duration_s=5.0)
    s = dataclasses.replace(s, users=dataclasses.replace(s.users, count=1),
                            static_tags=dataclasses.replace(s.static_tags, count=6, placement="corridor"))
    rec = simulate(s)
    for tag in rec.ids_of_kind("static"):
        p = rec.groundtruth.for_node(tag).position[0]
        region = building.regions[building.region_index_at(p[0], p[1], p[2])]
        assert region.kind == "corridor"


def test_antenna_delay_key_adds_a_per_node_constant(reference):
    import dataclasses

    s = dataclasses.replace(reference.replace(duration_s=30.0), uwb=dataclasses.replace(reference.uwb, antenna_delay_mean_m=0.3,
                                                                                         antenna_delay_std_m=0.05))
    d = simulate_detailed(s)
    assert 0.15 < d.antenna_bias_m.mean() < 0.45
    assert d.recording.meta["antenna_bias_m"]["u1"] == pytest.approx(d.antenna_bias_m[0])
    assert np.allclose(d.ranges.antenna_m, d.antenna_bias_m[[d.node_ids.index(x) for x in d.recording.ranges.initiator]]
                       + d.antenna_bias_m[[d.node_ids.index(x) for x in d.recording.ranges.responder]])


def test_write_read_round_trip(detail, tmp_path):
    rec = detail.recording
    write_recording(rec, tmp_path / "rec")
    back = read_recording(tmp_path / "rec")
    assert back.node_ids == rec.node_ids
    assert len(back.vio) == len(rec.vio) and len(back.ranges) == len(rec.ranges)
    assert np.allclose(back.ranges.range_m, rec.ranges.range_m)
    assert back.meta["scenario"] == "paper-3floor-5users"


def test_uwb_statistics_near_the_published_figures(detail):
    """Calibration regression on short runs (docs/simulator.md has the full-run numbers). LOS from the
    open-plan floor: a 90 s reference run has too few independent LOS stretches (the noise is correlated
    over seconds) for a tight check of the mean."""
    from pathlib import Path

    from locar.sim import load_scenario

    open_floor = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "nlos-los-1floor.toml")
    los = uwb_error_statistics(simulate(open_floor, duration_s=120.0))["los"]
    assert los.count > 5000
    assert abs(los.mean) < 0.03 and 0.1 < los.std < 0.25
    stats = uwb_error_statistics(detail.recording)
    nlos = stats["nlos"]
    assert nlos.count > 500
    assert 0.6 < nlos.mean < 1.3 and 0.6 < nlos.std < 1.4
    assert 0.6 < stats["no_direct_path"].median_abs < 1.2


def test_cli_simulate_writes_a_readable_recording(tmp_path, capsys):
    from pathlib import Path

    from locar.cli.main import main

    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "collab-1user-3tags.toml"
    out = tmp_path / "rec"
    assert main(["simulate", str(scenario), "--out", str(out), "--duration", "15", "--seed", "2"]) == 0
    assert "collab-1user-3tags" in capsys.readouterr().out
    rec = read_recording(out)
    assert rec.ids_of_kind("static") == ["t1", "t2", "t3"] and rec.duration_s <= 15.0 + 1e-6
    assert main(["simulate", str(scenario), "--out", str(out), "--duration", "-3"]) == 1
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario.read_text().replace("[uwb]", "[uwb]\nsigma = 0.1"))
    assert main(["simulate", str(bad), "--out", str(out)]) == 1
    assert "uwb.sigma" in capsys.readouterr().err


@pytest.mark.slow
def test_deterministic_across_processes(short):
    """Same digest in a fresh interpreter with another hash seed (no dependence on set/dict order)."""
    import hashlib
    import os
    import subprocess
    import sys

    code = (
        "import hashlib, sys\n"
        "from locar.sim import load_scenario, simulate\n"
        "r = simulate(load_scenario(sys.argv[1]), seed=3, duration_s=12.0)\n"
        "h = hashlib.sha256(r.ranges.range_m.tobytes() + r.vio.position.tobytes() + ''.join(r.ranges.initiator).encode())\n"
        "print(h.hexdigest())\n"
    )
    from pathlib import Path

    path = str(Path(__file__).resolve().parents[2] / "scenarios" / "paper-3floor-5users.toml")
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, check=True, env=env, timeout=120)
    r = simulate(short, seed=3, duration_s=12.0)
    h = hashlib.sha256(r.ranges.range_m.tobytes() + r.vio.position.tobytes() + "".join(r.ranges.initiator).encode())
    assert out.stdout.strip() == h.hexdigest()


def test_plot_plan_writes_a_png(detail, tmp_path):
    from locar.sim.plot import plot_plan

    out = plot_plan(detail, tmp_path / "plan.png", dpi=40)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_scenario_the_simulator_cannot_honour_is_refused_naming_the_key(reference):
    """Found by a QA pass: more beacons than the building has spots for were written at the origin with a
    zero quaternion (a recording eval then refused); a --duration override skipped the file's one-day
    bound (447 GiB asked for); a negative seed failed inside numpy; a 200 x 200 m, 20-floor building
    asked for a 366 GiB route table."""
    import dataclasses

    from locar.errors import ScenarioError

    short_ref = reference.replace(duration_s=2.0)
    tiny = dataclasses.replace(short_ref, building=dataclasses.replace(reference.building, floors=1, width_m=12.0,
                                                                     depth_m=12.0))
    for scenario, kwargs, key in (
        (tiny, {}, "beacons.count"),
        (short_ref, {"duration_s": 1e9}, "duration_s"),
        (short_ref, {"duration_s": float("inf")}, "duration_s"),
        (short_ref, {"seed": -1}, "seed"),
        (dataclasses.replace(short_ref, building=dataclasses.replace(reference.building, floors=20, width_m=200.0,
                                                                   depth_m=200.0, layout="open")), {}, "building"),
    ):
        with pytest.raises(ScenarioError) as err:
            simulate(scenario, **kwargs)
        assert err.value.key == key, err.value


def test_vio_slower_than_the_groundtruth_rate_still_gives_a_readable_recording(reference, tmp_path):
    """At 2 Hz VIO the 10 Hz ground-truth instants fell on the same VIO samples: duplicate rows."""
    import dataclasses

    s = dataclasses.replace(reference.replace(duration_s=5.0), vio=dataclasses.replace(reference.vio, rate_hz=2.0))
    rec = simulate(s)
    write_recording(rec, tmp_path / "rec")
    back = read_recording(tmp_path / "rec")
    u1 = back.groundtruth.for_node("u1").t
    assert len(u1) == 11 and np.all(np.diff(u1) > 0)  # one row per VIO sample, 0 to 5 s
