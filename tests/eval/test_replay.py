"""Replay of recordings into RelativeLocalizer (locar, independent), end to end on synthetic data."""

import numpy as np
import pytest

from eval_synthetic import make_recording
from locar.eval.runner import evaluate

SMALL = {"display_particles": 8, "target_particles": 64, "target_particles_min": 32}


@pytest.mark.slow
def test_locar_and_independent_converge_on_a_clean_recording():
    rec = make_recording(mobile=2, static=1, beacons=0, duration_s=60.0, range_sigma_m=0.05)
    result = evaluate(rec, "locar,independent", filter_config=SMALL)
    late = result.plan.t_rel > 40
    for name in ("locar", "independent"):
        m = result.methods[name].metrics
        assert m.samples == len(result.plan)
        assert np.nanmedian(m.error_3d[late]) < 0.5, name
        assert result.methods[name].run.cpu_s_per_s > 0
    per_display = result.methods["locar"].run.extras["per_display"]
    assert set(per_display) == {"m0", "m1"}
    assert all(v["ranges_applied"] > 0 for v in per_display.values())


@pytest.mark.slow
def test_replay_is_deterministic_per_seed_and_independent_of_workers():
    rec = make_recording(mobile=2, static=1, beacons=0, duration_s=20.0)
    one = evaluate(rec, "locar", seed=3, filter_config=SMALL, workers=1).methods["locar"].run.est_cam
    two = evaluate(rec, "locar", seed=3, filter_config=SMALL, workers=2).methods["locar"].run.est_cam
    other = evaluate(rec, "locar", seed=4, filter_config=SMALL, workers=1).methods["locar"].run.est_cam
    np.testing.assert_array_equal(np.nan_to_num(one, nan=-9.0), np.nan_to_num(two, nan=-9.0))
    assert not np.array_equal(np.nan_to_num(one, nan=-9.0), np.nan_to_num(other, nan=-9.0))


@pytest.mark.slow
def test_team_fusion_changes_only_the_output_and_is_deterministic():
    # Four mobiles: every target has two or more teammates' views, so team fusion applies. It must score
    # the same samples as the filters' own estimates, move them, and stay independent of the workers.
    rec = make_recording(mobile=4, static=1, beacons=0, duration_s=40.0, vio_walk_m_per_sqrt_s=0.05)
    own = evaluate(rec, "locar", seed=1, filter_config={**SMALL, "team_fusion": False}).methods["locar"].run
    fused = evaluate(rec, "locar", seed=1, filter_config=SMALL, workers=1).methods["locar"].run
    parallel = evaluate(rec, "locar", seed=1, filter_config=SMALL, workers=2).methods["locar"].run
    np.testing.assert_array_equal(np.isnan(own.est_cam), np.isnan(fused.est_cam))
    moved = np.linalg.norm(np.nan_to_num(fused.est_cam - own.est_cam), axis=1) > 1e-9
    assert moved.mean() > 0.5
    np.testing.assert_array_equal(fused.est_cam, parallel.est_cam)
    # independent, the baseline without collaboration, does not fuse
    ind = evaluate(rec, "independent", seed=1, filter_config=SMALL).methods["independent"].run
    ind_off = evaluate(rec, "independent", seed=1, filter_config={**SMALL, "team_fusion": False}).methods["independent"].run
    np.testing.assert_array_equal(ind.est_cam, ind_off.est_cam)
