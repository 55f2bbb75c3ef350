"""Repeating the filters with several seeds on one simulation (``locar eval --filter-seeds``)."""

import json
from pathlib import Path

import numpy as np
import pytest

from locar.cli.main import main
from locar.errors import ConfigError
from locar.eval.runner import evaluate, evaluate_seeds

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "nlos-mixed.toml"  # scenario seed 1
SMALL = {"display_particles": 8, "target_particles": 64, "target_particles_min": 32}


@pytest.fixture(scope="module")
def two_seeds():
    return evaluate_seeds(SCENARIO, "locar,independent", [1, 5], duration_s=40.0, filter_config=SMALL)


def test_the_scenario_seed_as_filter_seed_reproduces_a_plain_evaluation(two_seeds):
    plain = evaluate(SCENARIO, "locar,independent", duration_s=40.0, filter_config=SMALL)
    for name in ("locar", "independent"):
        np.testing.assert_array_equal(two_seeds.results[0].methods[name].metrics.error_3d,
                                      plain.methods[name].metrics.error_3d)


def test_seeds_share_the_simulation_and_the_statistics_pool_their_samples(two_seeds):
    first, second = two_seeds.results
    np.testing.assert_array_equal(first.plan.true_cam, second.plan.true_cam)  # one simulation
    a = np.asarray(first.methods["locar"].metrics.error_3d)
    b = np.asarray(second.methods["locar"].metrics.error_3d)
    assert not np.array_equal(a, b, equal_nan=True)  # the filters did differ
    js = two_seeds.to_json()
    assert js["filter_seeds"] == [1, 5] and js["simulation_seed"] == 1
    loc = js["methods"]["locar"]
    both = np.concatenate([a, b])
    assert loc["error_3d_m"]["median"] == pytest.approx(np.nanmedian(both), abs=1e-6)
    assert loc["samples"] == int(np.isfinite(both).sum()) and loc["expected_samples"] == both.size
    medians = [np.nanmedian(a), np.nanmedian(b)]
    assert loc["per_seed"]["median"] == pytest.approx(medians, abs=1e-6)
    assert loc["median_mean"] == pytest.approx(np.mean(medians), abs=1e-6)
    assert loc["median_spread"] == pytest.approx(abs(medians[0] - medians[1]), abs=1e-6)
    vertical = np.concatenate([np.asarray(r.methods["locar"].metrics.vertical_error) for r in two_seeds.results])
    assert loc["error_vertical_m"]["median"] == pytest.approx(np.nanmedian(vertical), abs=1e-6)
    shares = [r.methods["locar"].metrics.floor_off_share for r in two_seeds.results]
    counts = [r.methods["locar"].metrics.samples for r in two_seeds.results]
    assert loc["floor_off_share"] == pytest.approx(np.dot(shares, counts) / sum(counts), abs=1e-6)
    assert loc["floor_off_share"] == pytest.approx(np.mean(vertical[np.isfinite(vertical)] > 2.0), abs=1e-6)


def test_the_simulation_seed_is_the_scenarios_not_the_first_filter_seed(tmp_path):
    # Filter seed 1 on a seed-1 scenario hid this: the JSON and the table named the first filter seed.
    scenario = SCENARIO.parent / "mobility-random.toml"  # scenario seed 2
    kwargs = {"duration_s": 5.0, "filter_config": SMALL}
    assert evaluate_seeds(scenario, "independent", [7], **kwargs).to_json()["simulation_seed"] == 2
    assert evaluate_seeds(scenario, "independent", [7], 3, **kwargs).to_json()["simulation_seed"] == 3
    recording = evaluate(scenario, "independent", **kwargs).recording
    assert evaluate_seeds(recording, "independent", [7], **kwargs).to_json()["simulation_seed"] is None


def test_repeated_or_missing_seeds_are_refused():
    with pytest.raises(ConfigError, match="repeat"):
        evaluate_seeds(SCENARIO, "independent", [2, 2], duration_s=5.0)
    with pytest.raises(ConfigError, match="at least one"):
        evaluate_seeds(SCENARIO, "independent", [], duration_s=5.0)


def test_cli_prints_each_seed_and_writes_json(tmp_path, capsys):
    out = tmp_path / "seeds.json"
    code = main(["eval", str(SCENARIO), "--duration", "20", "--methods", "independent", "--filter-seeds", "3,4",
                 "--set", "independent_particles=64", "--json", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "filter seeds 3,4" in printed and "median per seed" in printed
    js = json.loads(out.read_text())
    assert js["filter_seeds"] == [3, 4] and len(js["methods"]["independent"]["per_seed"]["median"]) == 2


@pytest.mark.parametrize("args, message", [
    (["--filter-seeds", "1,x"], "comma-separated integers"),
    (["--filter-seeds", ","], "at least one seed"),
    (["--filter-seeds", "1,2", "--report", "r"], "--report writes one run"),
    (["--filter-seeds", "1,2", "--sweep", "collab", "--report", "r"], "a sweep runs each scenario once"),
    (["--warmup", "60", "--sweep", "collab", "--report", "r"], "sweeps score full runs"),
    (["--warmup", "-5"], "warmup_s"),
])
def test_cli_refuses_bad_filter_seed_arguments(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", str(SCENARIO), "--duration", "5", *args]) == 1
    assert message in capsys.readouterr().err
