import numpy as np
import pytest

from eval_synthetic import make_recording
from locar.errors import ConfigError
from locar.eval.baselines import run_vio_only
from locar.eval.methods import EvalContext, get_method, method_names, parse_methods
from locar.eval.metrics import score
from locar.eval.plan import build_plan
from locar.io.model import NodeInfo


def test_plan_scores_mobile_displays_against_mobile_and_static_targets_only():
    rec = make_recording(mobile=3, static=1, beacons=2, duration_s=30.0)
    plan = build_plan(rec, interval_s=5.0)
    assert plan.displays == ["m0", "m1", "m2"]
    assert set(plan.targets) == {"m0", "m1", "m2", "s0"}
    # 30 s, every 5 s from t=5: 6 instants x 3 displays x 3 targets
    assert len(plan) == 6 * 3 * 3
    assert not np.any(plan.display == plan.target)
    np.testing.assert_allclose(np.unique(plan.t), [5.0, 10.0, 15.0, 20.0, 25.0, 30.0])


def test_plan_skips_unscored_nodes():
    rec = make_recording(mobile=3, static=1, beacons=0, duration_s=20.0)
    nodes = tuple(NodeInfo(n.id, n.kind, n.position, scored=(n.id != "m2")) for n in rec.nodes)
    from dataclasses import replace

    plan = build_plan(replace(rec, nodes=nodes))
    assert "m2" not in plan.displays and "m2" not in plan.targets


def test_plan_true_camera_frame_matches_geometry():
    rec = make_recording(mobile=2, static=0, beacons=0, duration_s=10.0)
    plan = build_plan(rec)
    np.testing.assert_allclose(np.linalg.norm(plan.true_cam, axis=1),
                               np.linalg.norm(plan.target_position - plan.display_position, axis=1))


def test_plan_rejects_bad_interval():
    rec = make_recording(duration_s=5.0)
    # 1e-6 s asked for gigabytes of rows (found by a QA pass); inf and NaN score nothing
    for interval in (0.0, -1.0, 1e-6, float("inf"), float("nan")):
        with pytest.raises(ConfigError) as err:
            build_plan(rec, interval_s=interval)
        assert err.value.key == "interval_s"
    assert len(build_plan(rec, interval_s=0.01)) > len(build_plan(rec, interval_s=5.0))


def test_vio_only_is_exact_on_noise_free_vio():
    rec = make_recording(mobile=3, static=1, beacons=0, duration_s=60.0)
    plan = build_plan(rec)
    run = run_vio_only(rec, plan, EvalContext())
    m = score(plan.t_rel, plan.display, plan.target, plan.true_cam, run.est_cam)
    assert m.samples == len(plan)
    assert np.nanmax(m.error_3d) < 1e-6
    assert np.nanmax(m.dpe) < 1e-6


def test_vio_only_drifts_with_yaw_drift():
    rec = make_recording(mobile=2, static=0, beacons=0, duration_s=120.0, vio_yaw_drift_rad_per_s=0.002)
    plan = build_plan(rec)
    run = run_vio_only(rec, plan, EvalContext())
    m = score(plan.t_rel, plan.display, plan.target, plan.true_cam, run.est_cam)
    late = plan.t_rel > 90
    early = plan.t_rel < 20
    assert np.median(m.error_3d[late]) > 3 * np.median(m.error_3d[early])
    assert np.median(m.error_3d[late]) > 0.1


def test_method_registry_names_are_stable_and_unknown_refused():
    assert method_names() == ("locar", "independent", "vio-only", "oracle")
    assert parse_methods("vio-only, locar,vio-only") == ("vio-only", "locar")
    with pytest.raises(ConfigError, match="unknown method 'gtsam'"):
        get_method("gtsam")
    with pytest.raises(ConfigError):
        parse_methods("locar,bogus")
    with pytest.raises(ConfigError):
        parse_methods(" , ")


def test_plan_select_keeps_the_chosen_rows_in_order():
    plan = build_plan(make_recording(mobile=2, static=1, beacons=0, duration_s=30.0))
    keep = plan.t_rel >= 12.0
    late = plan.select(keep)
    assert 0 < len(late) < len(plan) and late.t_rel.min() >= 12.0
    np.testing.assert_array_equal(late.true_cam, plan.true_cam[keep])
    assert late.target.tolist() == plan.target[keep].tolist()


def test_warmup_scores_the_same_estimates_as_a_full_run():
    """The methods still run from the session start: a warm-up only leaves the early instants unscored."""
    from locar.eval.runner import evaluate

    rec = make_recording(mobile=2, static=1, beacons=0, duration_s=30.0, range_sigma_m=0.1)
    config = {"independent_particles": 128}
    full = evaluate(rec, "independent", seed=3, filter_config=config)
    late = evaluate(rec, "independent", seed=3, filter_config=config, warmup_s=15.0)
    keep = full.plan.t_rel >= 15.0
    np.testing.assert_array_equal(late.methods["independent"].metrics.error_3d,
                                  full.methods["independent"].metrics.error_3d[keep])
    assert late.to_json()["warmup_s"] == 15.0 and full.to_json()["warmup_s"] == 0.0
    for bad in (-1.0, float("nan"), float("inf"), "10", True):
        with pytest.raises(ConfigError, match="warmup_s"):
            evaluate(rec, "vio-only", warmup_s=bad)
