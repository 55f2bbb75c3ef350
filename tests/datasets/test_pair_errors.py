"""The per-pair breakdown used in docs/evaluation.md agrees with locar eval's own medians."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_recordings import make_recording

from locar.datasets.pair_errors import main, pair_errors


def test_pooled_pair_median_matches_the_evaluation(tmp_path, capsys):
    from locar.eval.runner import evaluate
    from locar.io.recording import write_recording

    rng = np.random.default_rng(11)
    rec = make_recording(rng, {"a": 0.0, "b": 0.0, "c": 0.0, "d": 0.0}, moving=("a", "b"), duration_s=20.0)
    write_recording(rec, tmp_path / "rec")
    out = pair_errors(str(tmp_path / "rec"), "independent", [0], 1.0)
    res = evaluate(str(tmp_path / "rec"), "independent", seed=0, interval_s=1.0)
    # Same samples, same errors: the pooled median over all pairs is the evaluation's median.
    assert out["independent"]["pooled"][0] == pytest.approx(res.methods["independent"].metrics.error_stats.median)
    assert ("a", "b") in out["independent"] and ("b", "a") in out["independent"]
    only = pair_errors(str(tmp_path / "rec"), "independent", [0], 1.0, pairs=[("a", "b")])
    assert set(only["independent"]) == {("a", "b"), ("b", "a"), "pooled"}
    assert main([str(tmp_path / "rec"), "--methods", "independent", "--pairs", "a:b"]) == 0
    assert "pooled median" in capsys.readouterr().out
