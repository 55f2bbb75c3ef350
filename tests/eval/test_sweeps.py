import json
import shutil
from pathlib import Path

import pytest

from locar.cli.main import main
from locar.machine import describe_machine

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.slow
def test_collab_sweep_writes_plot_and_tables(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    for name in ("collab-1user-3tags.toml", "collab-1user-1tags.toml"):
        shutil.copy(SCENARIOS / name, scen / name)
    code = main(["eval", "--sweep", "collab", "--scenarios", str(scen), "--report", str(tmp_path / "out"),
                 "--duration", "20", "--methods", "locar,independent", "--set", "display_particles=8", "--set", "target_particles=64",
                 "--set", "target_particles_min=32"])
    assert code == 0
    written = json.loads((tmp_path / "out" / "collab.json").read_text())
    assert written["machine"]["numpy"] and "cpu" in written["machine"]
    rows = written["rows"]
    assert [r["static_tags"] for r in rows] == [1, 3]  # sorted by tag count
    assert set(rows[0]["methods"]) == {"locar", "independent"}
    assert (tmp_path / "out" / "collab.png").read_bytes()[:4] == b"\x89PNG"
    md = (tmp_path / "out" / "collab.md").read_text()
    assert "collab-1user-3tags" in md and "locar eval --sweep collab" in md
    assert f"Computed on {describe_machine()}." in md


def test_sweep_needs_report_dir_and_existing_scenarios(tmp_path, capsys):
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(tmp_path)]) == 1
    assert "--report" in capsys.readouterr().err
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(tmp_path), "--report", str(tmp_path / "o")]) == 1
    assert "no nlos-*.toml" in capsys.readouterr().err


def test_tag_subsets_are_distinct_sized_and_seeded():
    import numpy as np

    from locar.errors import ConfigError
    from locar.eval.sweeps import tag_subsets

    tags = [f"t{i}" for i in range(1, 10)]
    a = tag_subsets(tags, [1, 3, 9], 4, np.random.default_rng(7))
    b = tag_subsets(tags, [1, 3, 9], 4, np.random.default_rng(7))
    assert a == b
    assert a[9] == [tuple(sorted(tags))]
    for n in (1, 3):
        assert len(a[n]) == 4 and len(set(a[n])) == 4
        assert all(len(s) == n and len(set(s)) == n and set(s) <= set(tags) for s in a[n])
    # fewer combinations than asked for: all of them
    assert tag_subsets(["t1", "t2", "t3"], [2], 4, np.random.default_rng(0))[2] == [("t1", "t2"), ("t1", "t3"), ("t2", "t3")]
    with pytest.raises(ConfigError, match="1 to 3 tags"):
        tag_subsets(["t1", "t2", "t3"], [5], 4, np.random.default_rng(0))


def test_collab_sweep_evaluates_subsets_of_one_run(tmp_path):
    """The paper's protocol: every row comes from the run with the most tags, on subsets of its tags."""
    scen = tmp_path / "scen"
    scen.mkdir()
    for name in ("collab-1user-3tags.toml", "collab-1user-1tags.toml"):
        shutil.copy(SCENARIOS / name, scen / name)
    assert main(["eval", "--sweep", "collab", "--scenarios", str(scen), "--report", str(tmp_path / "out"),
                 "--duration", "15", "--methods", "independent", "--set", "independent_particles=64"]) == 0
    rows = json.loads((tmp_path / "out" / "collab.json").read_text())["rows"]
    assert [r["static_tags"] for r in rows] == [1, 3]
    assert all(r["source"].endswith("collab-1user-3tags.toml") for r in rows)
    assert rows[0]["subsets"] == [["t1"], ["t2"], ["t3"]]
    assert rows[1]["subsets"] == [["t1", "t2", "t3"]]
    one, three = rows[0]["methods"]["independent"], rows[1]["methods"]["independent"]
    assert len(one["subset_medians"]) == 3 and len(three["subset_medians"]) == 1
    # the three one-tag subsets together score as many (display, tag) samples as the three-tag run
    assert one["expected_samples"] == three["expected_samples"] > 0


def test_a_sweep_over_simulation_seeds_pools_each_scenario(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    shutil.copy(SCENARIOS / "nlos-mixed.toml", scen / "nlos-mixed.toml")
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(scen), "--report", str(tmp_path / "out"),
                 "--duration", "15", "--methods", "independent,vio-only", "--set", "independent_particles=64",
                 "--sim-seeds", "4,5"]) == 0
    rows = json.loads((tmp_path / "out" / "nlos.json").read_text())["rows"]
    assert len(rows) == 1 and rows[0]["simulation_seeds"] == [4, 5]
    vio = rows[0]["methods"]["vio-only"]
    assert len(vio["seed_medians"]) == 2 and vio["seed_medians"][0] != vio["seed_medians"][1]  # two walks
    assert rows[0]["methods"]["independent"]["expected_samples"] > 0
    assert "--sim-seeds 4,5" in (tmp_path / "out" / "nlos.md").read_text()


def test_sim_seeds_need_a_sweep_and_distinct_values(tmp_path, capsys):
    assert main(["eval", str(SCENARIOS / "nlos-mixed.toml"), "--sim-seeds", "1,2"]) == 1
    assert "only with --sweep" in capsys.readouterr().err
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(tmp_path), "--report", str(tmp_path / "o"),
                 "--sim-seeds", "3,3"]) == 1
    assert "distinct" in capsys.readouterr().err


def test_a_sweep_scores_at_the_given_interval(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    shutil.copy(SCENARIOS / "nlos-mixed.toml", scen / "nlos-mixed.toml")
    expected = {}
    for interval in ("5", "10"):
        out = tmp_path / f"out{interval}"
        assert main(["eval", "--sweep", "nlos", "--scenarios", str(scen), "--report", str(out), "--duration", "20",
                     "--methods", "vio-only", "--interval", interval]) == 0
        rows = json.loads((out / "nlos.json").read_text())["rows"]
        expected[interval] = rows[0]["methods"]["vio-only"]["expected_samples"]
    # instants at 5, 10, 15, 20 s against 10, 20 s: half as many (display, target) samples
    assert expected["5"] == 2 * expected["10"] > 0
    assert "--interval 10" in (tmp_path / "out10" / "nlos.md").read_text()
