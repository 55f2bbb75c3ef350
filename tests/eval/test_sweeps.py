import json
import shutil
from pathlib import Path

import pytest

from locar.cli.main import main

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
    rows = json.loads((tmp_path / "out" / "collab.json").read_text())["rows"]
    assert [r["static_tags"] for r in rows] == [1, 3]  # sorted by tag count
    assert set(rows[0]["methods"]) == {"locar", "independent"}
    assert (tmp_path / "out" / "collab.png").read_bytes()[:4] == b"\x89PNG"
    md = (tmp_path / "out" / "collab.md").read_text()
    assert "collab-1user-3tags" in md and "locar eval --sweep collab" in md


def test_sweep_needs_report_dir_and_existing_scenarios(tmp_path, capsys):
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(tmp_path)]) == 1
    assert "--report" in capsys.readouterr().err
    assert main(["eval", "--sweep", "nlos", "--scenarios", str(tmp_path), "--report", str(tmp_path / "o")]) == 1
    assert "no nlos-*.toml" in capsys.readouterr().err
