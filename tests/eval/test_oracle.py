import numpy as np

from eval_synthetic import make_recording
from locar.eval.baselines import run_oracle, trilaterate
from locar.eval.methods import EvalContext
from locar.eval.metrics import score
from locar.eval.plan import build_plan


def test_trilaterate_recovers_a_point_with_one_bad_range():
    anchors = np.array([[0.0, 2.5, 0.0], [10.0, 2.5, 0.0], [0.0, 0.3, 10.0], [10.0, 0.3, 10.0], [5.0, 2.8, 5.0]])
    p = np.array([3.0, 1.3, 4.0])
    z = np.linalg.norm(anchors - p, axis=1)
    z[1] += 3.0  # NLOS excess on one range
    assert np.linalg.norm(trilaterate(anchors, z) - p) < 0.6
    assert np.linalg.norm(trilaterate(anchors, np.linalg.norm(anchors - p, axis=1)) - p) < 1e-3


def test_oracle_localizes_nodes_from_known_beacons():
    rec = make_recording(mobile=3, static=1, beacons=5, duration_s=60.0, range_sigma_m=0.1, seed=2)
    plan = build_plan(rec)
    run = run_oracle(rec, plan, EvalContext(seed=0, oracle_particles=1000))
    m = score(plan.t_rel, plan.display, plan.target, plan.true_cam, run.est_cam)
    assert m.samples >= 0.9 * len(plan)
    assert m.error_stats.median < 1.0
    late = plan.t_rel > 45
    assert np.nanmedian(m.error_3d[late]) < 0.4
    assert np.nanmax(m.error_3d[late]) < 1.0
    # deterministic per seed
    again = run_oracle(rec, plan, EvalContext(seed=0, oracle_particles=1000))
    np.testing.assert_array_equal(np.nan_to_num(run.est_cam, nan=-1), np.nan_to_num(again.est_cam, nan=-1))
