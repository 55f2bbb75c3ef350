import dataclasses

import numpy as np
import pytest

from locar.errors import ConfigError, LocarInputError
from locar.eval.geometry import Trajectory, matrix_to_quat, quat_to_matrix, to_camera_frame, yaw_matrix, yaw_of_matrix
from locar.eval.metrics import (
    CameraModel,
    ErrorStats,
    binned,
    convergence_time,
    display_proportional_error,
    error_3d,
    error_vs_distance,
    error_vs_time,
    score,
    vertical_error,
)


def test_error_3d_is_euclidean_norm():
    est = np.array([[1.0, 2.0, -3.0], [0.0, 0.0, 0.0]])
    true = np.array([[1.0, 2.0, -7.0], [3.0, 4.0, 0.0]])
    np.testing.assert_allclose(error_3d(est, true), [4.0, 5.0])


def test_dpe_lateral_error_straight_ahead_hand_computed():
    # Target 5 m straight ahead (camera looks along -z), estimate 0.5 m to the right:
    # eps_xy = 0.5, eps_z = 0, DPE = 0.5 / 5 * 1600 / 1920 = 0.083333...
    r = display_proportional_error(np.array([[0.5, 0.0, -5.0]]), np.array([[0.0, 0.0, -5.0]]))
    assert r.eps_xy[0] == pytest.approx(0.5)
    assert r.eps_z[0] == pytest.approx(0.0)
    assert r.dpe[0] == pytest.approx(0.5 / 5.0 * 1600.0 / 1920.0)


def test_dpe_points_the_camera_at_the_true_target():
    # Target 4 m to the camera's right (off-axis); estimate 1 m farther along that line and 0.3 m up.
    # Pointed at the truth: eps_z = +1 (farther), eps_xy = 0.3, DPE = 0.3 / |4 + 1| * f/H.
    true = np.array([[4.0, 0.0, 0.0]])
    est = np.array([[5.0, 0.3, 0.0]])
    cam = CameraModel(focal_px=1000.0, width_px=2000.0)
    r = display_proportional_error(est, true, cam)
    assert r.eps_z[0] == pytest.approx(1.0)
    assert r.eps_xy[0] == pytest.approx(0.3)
    assert r.distance[0] == pytest.approx(4.0)
    assert r.dpe[0] == pytest.approx(0.3 / 5.0 * 0.5)


def test_dpe_paper_example_same_error_smaller_on_screen_when_far():
    near = display_proportional_error(np.array([[0.5, 0.0, -1.0]]), np.array([[0.0, 0.0, -1.0]])).dpe[0]
    far = display_proportional_error(np.array([[0.5, 0.0, -10.0]]), np.array([[0.0, 0.0, -10.0]])).dpe[0]
    assert near == pytest.approx(0.5 * 1600 / 1920)
    assert far == pytest.approx(0.05 * 1600 / 1920)


def test_dpe_degenerate_depth_is_finite():
    # Estimate at the camera centre: depth 0 -> clamped, finite.
    r = display_proportional_error(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, -2.0]]))
    assert np.isfinite(r.dpe[0])


def test_camera_model_rejects_bad_values():
    with pytest.raises(ConfigError, match="focal_px"):
        CameraModel(focal_px=0.0)
    with pytest.raises(ConfigError, match="width_px"):
        CameraModel(width_px=-1.0)


def test_bad_shapes_are_refused():
    with pytest.raises(LocarInputError):
        error_3d(np.zeros((2, 2)), np.zeros((2, 2)))


def test_convergence_time_first_time_error_stays_below_threshold():
    t = np.array([0.0, 5.0, 10.0, 15.0, 20.0, 25.0])
    err = np.array([3.0, 0.5, 1.5, 0.9, 0.4, 0.2])
    assert convergence_time(t, err) == 15.0
    assert convergence_time(t, np.full(6, 0.1)) == 0.0
    assert convergence_time(t, np.array([0.1, 0.1, 0.1, 0.1, 0.1, 2.0])) is None
    # A missing estimate (NaN) breaks convergence like a large error.
    assert convergence_time(t, np.array([0.1, 0.1, np.nan, 0.1, 0.1, 0.1])) == 15.0
    assert convergence_time(np.zeros(0), np.zeros(0)) is None


def test_error_stats_and_nan_handling():
    s = ErrorStats.of(np.array([1.0, 2.0, 3.0, np.nan]))
    assert (s.median, s.mean, s.count) == (2.0, 2.0, 3)
    assert np.isnan(ErrorStats.of(np.array([])).median)


def test_binned_by_distance_and_time():
    b = error_vs_distance(np.array([1.0, 1.5, 6.0, 40.0]), np.array([0.1, 0.3, 1.0, 5.0]))
    assert b.count[0] == 2 and b.median[0] == pytest.approx(0.2)
    assert b.count[-1] == 1
    assert b.count.sum() == 4
    tb = error_vs_time(np.array([0.0, 30.0, 61.0, 125.0]), np.array([1.0, 2.0, 3.0, 4.0]), bin_s=60.0)
    np.testing.assert_array_equal(tb.count, [2, 1, 1])
    manual = binned(np.array([0.5, 1.5]), np.array([10.0, 20.0]), np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(manual.mean, [10.0, 20.0])


def test_results_are_immutable():
    r = display_proportional_error(np.array([[0.5, 0.0, -5.0]]), np.array([[0.0, 0.0, -5.0]]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.dpe = np.zeros(1)  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.dpe[0] = 1.0


def test_score_counts_missing_estimates_and_pairs():
    t = np.array([5.0, 10.0, 5.0, 10.0])
    d = np.array(["a", "a", "a", "a"], dtype=object)
    g = np.array(["b", "b", "c", "c"], dtype=object)
    true = np.array([[0, 0, -2.0], [0, 0, -2.0], [1.0, 0, 0], [1.0, 0, 0]])
    est = true + np.array([[0.2, 0, 0], [0.1, 0, 0], [np.nan] * 3, [0, 0.3, 0]])
    m = score(t, d, g, true, est)
    assert m.samples == 3 and m.expected == 4
    assert m.error_stats.median == pytest.approx(0.2)
    conv = {(c.display, c.target): c.time_s for c in m.convergence}
    assert conv == {("a", "b"): 5.0, ("a", "c"): 10.0}


def test_geometry_round_trips():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = quat_to_matrix(q)
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(m)), m, atol=1e-12)
    theta = rng.uniform(-3, 3, 10)
    np.testing.assert_allclose(yaw_of_matrix(yaw_matrix(theta)), theta, atol=1e-12)
    # camera frame: display at origin facing +x (yaw +90 deg turns -z to -x... so use -90 deg)
    qd = matrix_to_quat(yaw_matrix(np.array([-np.pi / 2])))
    cam = to_camera_frame(np.zeros((1, 3)), qd, np.array([[3.0, 0.0, 0.0]]))
    np.testing.assert_allclose(cam, [[0.0, 0.0, -3.0]], atol=1e-12)


def test_trajectory_interpolates_and_never_extrapolates():
    q = matrix_to_quat(yaw_matrix(np.array([0.0, 1.0])))
    tr = Trajectory.from_arrays(np.array([0.0, 2.0]), np.array([[0.0, 0, 0], [2.0, 0, 0]]), q)
    pos, quat = tr.at(np.array([1.0, 3.0]))
    np.testing.assert_allclose(pos[0], [1.0, 0, 0])
    np.testing.assert_allclose(yaw_of_matrix(quat_to_matrix(quat[0])), 0.5)
    assert np.isnan(pos[1]).all()


def test_dpe_agrees_with_the_overlay_module():
    # Two independent implementations of design.md 4's DPE (vectorized here, scalar in locar.overlay).
    from locar.overlay import display_proportional_error as overlay_dpe

    rng = np.random.default_rng(11)
    true = rng.normal(0.0, 6.0, (50, 3))
    est = true + rng.normal(0.0, 1.0, (50, 3))
    ours = display_proportional_error(est, true).dpe
    theirs = [overlay_dpe(e, t) for e, t in zip(est, true)]
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)


def test_vertical_error_is_the_error_along_gravity_whatever_the_camera_pose():
    rng = np.random.default_rng(11)
    n = 200
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # any pose, tilted and rolled
    r = quat_to_matrix(q)  # camera -> world
    true_world = rng.uniform(-10.0, 10.0, (n, 3))
    err_world = np.column_stack([rng.normal(0, 1, n), rng.choice([-4.2, -0.3, 0.0, 0.5, 4.1], n), rng.normal(0, 1, n)])
    true_cam = np.einsum("nji,nj->ni", r, true_world)  # R^T p
    est_cam = np.einsum("nji,nj->ni", r, true_world + err_world)
    np.testing.assert_allclose(vertical_error(est_cam, true_cam, q), np.abs(err_world[:, 1]), atol=1e-9)

    est_cam[:20] = np.nan  # no estimate: not scored
    m = score(np.arange(n, dtype=float), np.full(n, "a", dtype=object), np.full(n, "b", dtype=object),
              true_cam, est_cam, display_orientation=q, floor_height_m=4.0)
    off = np.abs(err_world[20:, 1]) > 2.0
    assert m.floor_off_share == pytest.approx(off.mean())
    assert m.vertical_stats.count == n - 20
    assert np.isnan(m.vertical_error[:20]).all()
    assert m.vertical_stats.median == pytest.approx(np.median(np.abs(err_world[20:, 1])))
    # Without an orientation the split is not made.
    plain = score(np.arange(n, dtype=float), np.full(n, "a", dtype=object), np.full(n, "b", dtype=object),
                  true_cam, est_cam)
    assert plain.vertical_error is None and np.isnan(plain.floor_off_share)


def test_vertical_error_refuses_bad_orientations_and_floor_heights():
    with pytest.raises(LocarInputError, match="display_orientation"):
        vertical_error(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((3, 4)))
    with pytest.raises(LocarInputError, match="floor_height_m"):
        score(np.zeros(1), np.array(["a"], dtype=object), np.array(["b"], dtype=object), np.zeros((1, 3)),
              np.zeros((1, 3)), display_orientation=np.array([[0.0, 0.0, 0.0, 1.0]]), floor_height_m=0.0)
