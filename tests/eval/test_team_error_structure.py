"""scripts/team_error_structure.py: the figures docs/estimator.md quotes from it (section 12, "What the
team's filters share") rest on its fused estimates being the eval's, on the same replays."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from locar.eval.runner import evaluate

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "scenarios" / "paper-3floor-5users.toml"


def _script():
    spec = importlib.util.spec_from_file_location("team_error_structure", ROOT / "scripts" / "team_error_structure.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_script_fuses_what_locar_eval_fuses_and_splits_its_error():
    script = _script()
    rows = script.view_errors(str(REFERENCE), 1, 60.0, workers=1, duration_s=120.0)["rows"]
    result = evaluate(REFERENCE, methods="locar", seed=1, duration_s=120.0, warmup_s=60.0)
    scored = result.methods["locar"].metrics
    fused = [float(np.linalg.norm(r["fused"] - r["truth"])) for r in rows]
    # the same scored instants, and every fused error the eval's (to rounding: a rotation apart)
    assert len(fused) == scored.samples
    assert np.median(fused) == pytest.approx(scored.error_stats.median, abs=1e-9)
    assert np.percentile(fused, 90) == pytest.approx(scored.error_stats.p90, abs=1e-9)
    # every teammate's view is there: four targets, each with its inverted view and up to three composed
    assert all(len(r["inverted"]) <= 1 and len(r["composed"]) <= 3 for r in rows)
    assert sum(len(r["composed"]) for r in rows) > len(rows)
    figures = script.structure(rows)
    for share in ("display-common translation share (chance)", "display-common turn + translation share (chance)"):
        common, chance = (float(x.strip("()")) for x in figures[share].split())
        assert 0.0 <= common <= 1.0 and chance in (0.25, 0.38)
    own, others, mean = (float(x) for x in figures["node error: own node / other nodes / mean over filters m"].split(" / "))
    assert 0.0 < own and 0.0 < others and 0.0 < mean
