from pathlib import Path

from locar.sim.scenario import scenario_keys_markdown

DOC = Path(__file__).resolve().parents[2] / "docs" / "simulator.md"


def test_the_scenario_key_table_in_the_docs_matches_the_code():
    text = DOC.read_text()
    begin, end = "<!-- keys:begin -->\n", "\n<!-- keys:end -->"
    table = text[text.index(begin) + len(begin): text.index(end)]
    assert table == scenario_keys_markdown(), "regenerate with: python -c 'from locar.sim.scenario import scenario_keys_markdown as m; print(m())'"
