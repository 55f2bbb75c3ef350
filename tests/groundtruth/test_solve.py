"""IPPE pose solving against exact projections (no image): frames, ambiguity, rejections."""

import math

import numpy as np
import pytest

from locar.errors import LocarInputError
from locar.groundtruth.geometry import look_at_arkit, matrix_to_quat, quat_to_matrix, rotation_angle
from locar.groundtruth.render import project_points
from locar.groundtruth.solve import (
    REASON_AMBIGUOUS,
    REASON_DEGENERATE,
    REASON_INCONSISTENT_VIO,
    REASON_OBLIQUE,
    REASON_REPROJECTION,
    REASON_TOO_SMALL,
    Intrinsics,
    PosePrior,
    Thresholds,
    solve_check_in,
    solve_from_camera_pose,
)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        r = quat_to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(matrix_to_quat(r), q, atol=1e-9)


def test_exact_corners_give_the_exact_arkit_camera_pose(wall_tag_map, camera):
    tag = wall_tag_map.tags[7]
    position = tag.position + np.array([0.4, -0.2, 1.0])
    rotation = look_at_arkit(position, tag.position + [0.05, 0.02, 0])
    corners = project_points(tag.corners, position, rotation, camera)
    solution = solve_check_in(corners, camera, tag)
    assert solution.accepted, solution.detail
    np.testing.assert_allclose(solution.position, position, atol=1e-6)
    np.testing.assert_allclose(solution.rotation, rotation, atol=1e-6)
    # ARKit convention: the camera looks along its -z axis, at the tag.
    forward = -solution.rotation[:, 2]
    to_tag = (tag.position - solution.position) / np.linalg.norm(tag.position - solution.position)
    assert np.dot(forward, to_tag) > 0.99
    assert solution.rotation[1, 1] > 0.9  # camera +y is (nearly) world up
    assert solution.distance_m == pytest.approx(np.linalg.norm(position - tag.position))


def test_corner_surveyed_tag_on_another_wall(wall_tag_map, camera):
    tag = wall_tag_map.tags[3]  # faces +x
    position = tag.position + np.array([1.2, 0.1, 0.5])
    rotation = look_at_arkit(position, tag.position)
    solution = solve_check_in(project_points(tag.corners, position, rotation, camera), camera, tag)
    assert solution.accepted, solution.detail
    np.testing.assert_allclose(solution.position, position, atol=1e-6)


def test_half_pixel_convention_matters_when_only_the_corners_are_shifted(wall_tag_map, camera):
    tag = wall_tag_map.tags[7]
    position = tag.position + np.array([0.3, 0.1, 0.8])
    rotation = look_at_arkit(position, tag.position)
    corners = project_points(tag.corners, position, rotation, camera)
    exact = solve_check_in(corners, camera, tag)
    # The same shift on corners and principal point cancels...
    shifted_k = Intrinsics(camera.fx, camera.fy, camera.cx - 0.5, camera.cy - 0.5, camera.width, camera.height)
    both = solve_check_in(corners - 0.5, shifted_k, tag)
    np.testing.assert_allclose(both.position, exact.position, atol=1e-6)
    # ...a shift of the corners alone (OpenCV corners against contract intrinsics) moves the pose.
    # A uniform half-pixel shift is absorbed by a rotation of about 0.5 px / f (0.04 deg here).
    wrong = solve_check_in(corners - 0.5, camera, tag)
    assert math.degrees(rotation_angle(wrong.rotation, rotation)) > 0.03


def test_frontal_small_tag_is_ambiguous_unless_vio_gravity_resolves_it(wall_tag_map, camera):
    tag = wall_tag_map.tags[7]
    rng = np.random.default_rng(5)
    # Tilted camera 2.5 m away, nearly frontal: the mirrored IPPE solution fits almost as well.
    position = tag.position + np.array([0.3, 0.25, 2.5])
    rotation = look_at_arkit(position, tag.position)
    corners = project_points(tag.corners, position, rotation, camera) + rng.normal(0, 0.15, (4, 2))
    # The tag is ~48 px wide, below the default accuracy bound; this test is about ambiguity only.
    small_ok = Thresholds(min_tag_side_px=20.0)
    plain = solve_check_in(corners, camera, tag, thresholds=small_ok)
    assert plain.ambiguous and not plain.accepted and plain.reason == REASON_AMBIGUOUS
    assert len(plain.candidates) == 2
    resolved = solve_check_in(corners, camera, tag, prior=PosePrior(vio_rotation=rotation), thresholds=small_ok)
    assert resolved.accepted and resolved.resolved_by == "vio_gravity"
    # 2.5 m from a 55 px tag the tilt is weakly observed: ~0.1 m is what 0.15 px of noise allows.
    assert np.linalg.norm(resolved.position - position) < 0.2
    # The VIO frame has an arbitrary yaw: only gravity matters, so a yawed VIO rotation works too.
    yaw = quat_to_matrix([0, math.sin(1.0), 0, math.cos(1.0)])
    also = solve_check_in(corners, camera, tag, prior=PosePrior(vio_rotation=yaw @ rotation), thresholds=small_ok)
    assert also.accepted and also.resolved_by == "vio_gravity"
    # A predicted position near the truth resolves it as well.
    by_position = solve_check_in(corners, camera, tag, prior=PosePrior(predicted_position=position, position_sigma_m=0.1),
                                 thresholds=small_ok)
    assert by_position.accepted and by_position.resolved_by == "predicted_position"


def test_vio_that_contradicts_the_solution_rejects_it(wall_tag_map, camera):
    tag = wall_tag_map.tags[7]
    position = tag.position + np.array([0.5, 0.0, 0.9])
    rotation = look_at_arkit(position, tag.position)
    corners = project_points(tag.corners, position, rotation, camera)
    rolled = rotation @ quat_to_matrix([0, 0, math.sin(0.35), math.cos(0.35)])  # 40 deg of roll
    solution = solve_check_in(corners, camera, tag, prior=PosePrior(vio_rotation=rolled))
    assert not solution.accepted and solution.reason == REASON_INCONSISTENT_VIO


def test_low_confidence_detections_are_rejected_with_a_reason(wall_tag_map, camera):
    tag = wall_tag_map.tags[7]
    position = tag.position + np.array([0.2, 0.0, 1.0])
    rotation = look_at_arkit(position, tag.position)
    corners = project_points(tag.corners, position, rotation, camera)
    # Tiny: the tag 8 m away.
    far = tag.position + np.array([0.0, 0.0, 8.0])
    tiny = solve_check_in(project_points(tag.corners, far, look_at_arkit(far, tag.position), camera), camera, tag)
    assert tiny.reason == REASON_TOO_SMALL and "px" in tiny.detail
    # One corner off by 6 or 15 px: no pose explains the quad well enough.
    for shift in ([6.0, 6.0], [-6.0, 6.0], [15.0, 0.0]):
        bad = corners.copy()
        bad[2] += shift
        assert solve_check_in(bad, camera, tag).reason == REASON_REPROJECTION, shift
    # Corner order reversed (mirror image / wrong convention).
    assert solve_check_in(corners[::-1], camera, tag).reason == REASON_DEGENERATE
    # Grazing view.
    side = tag.position + np.array([0.7, 0.0, 0.12])
    # (foreshortened to ~29 px, so the size bound is lowered to reach the angle check)
    oblique = solve_check_in(project_points(tag.corners, side, look_at_arkit(side, tag.position), camera), camera, tag,
                             thresholds=Thresholds(min_tag_side_px=20.0))
    assert oblique.reason == REASON_OBLIQUE


@pytest.mark.parametrize(
    "corners",
    [
        [[1, 2], [3, 4], [5, 6]],
        [[1, 2], [3, 4], [5, 6], [float("nan"), 1]],
        [[1, 2], [3, 4], [5, 6], [float("inf"), 1]],
        [[1, 2], [3, 4], [5, 6], [5000, 1]],
        "abcd",
    ],
)
def test_malformed_corners_raise_input_errors(wall_tag_map, camera, corners):
    with pytest.raises(LocarInputError) as err:
        solve_check_in(corners, camera, wall_tag_map.tags[7])
    assert err.value.field == "corners_px"


def test_bad_intrinsics_raise_input_errors(wall_tag_map):
    with pytest.raises(LocarInputError) as err:
        solve_check_in([[0, 0], [1, 0], [1, 1], [0, 1]], Intrinsics(0, 700, 480, 270), wall_tag_map.tags[7])
    assert err.value.field.startswith("intrinsics")
    with pytest.raises(LocarInputError):
        solve_check_in([[0, 0], [1, 0], [1, 1], [0, 1]], Intrinsics(700, 700, float("nan"), 270), wall_tag_map.tags[7])
    # positive but absurd: the solver's arithmetic degenerates (a NaN "ambiguous" verdict otherwise)
    for k, field in ((Intrinsics(1e-300, 1e-300, 480, 270), "intrinsics.fx_px"),
                     (Intrinsics(1.0, 1.0, 0.5, 0.5), "intrinsics.fx_px"),  # normalised units, not pixels
                     (Intrinsics(700, 1e9, 480, 270), "intrinsics.fx_px"),
                     (Intrinsics(700, 700, 1e300, 270), "intrinsics.cx_px")):
        with pytest.raises(LocarInputError) as err:
            solve_check_in([[0, 0], [1, 0], [1, 1], [0, 1]], k, wall_tag_map.tags[7])
        assert err.value.field == field


def test_app_solved_camera_from_tag(wall_tag_map):
    tag = wall_tag_map.tags[7]
    position = tag.position + np.array([0.3, -0.1, 1.2])
    rotation = look_at_arkit(position, tag.position)
    # camera_from_tag = camera_from_world @ world_from_tag
    r_cam_tag = rotation.T @ tag.rotation
    t_cam_tag = rotation.T @ (tag.position - position)
    solution = solve_from_camera_pose(r_cam_tag, t_cam_tag, tag)
    assert solution.accepted
    np.testing.assert_allclose(solution.position, position, atol=1e-9)
    np.testing.assert_allclose(solution.rotation, rotation, atol=1e-9)
    with pytest.raises(LocarInputError):
        solve_from_camera_pose(r_cam_tag * 2, t_cam_tag, tag)


def test_square_on_views_are_resolved_by_solving_with_vio_gravity(wall_tag_map, camera):
    # Square-on at 1 m with 0.1 px of corner noise: both IPPE solutions sit a few degrees off either
    # side of the truth and agree with gravity alike; fixing the tilt to VIO's (itself 0.5 deg off)
    # gives the pose back.
    tag = wall_tag_map.tags[7]
    rng = np.random.default_rng(8)
    refined = 0
    for _ in range(10):
        position = tag.position + np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 1.0])
        rotation = look_at_arkit(position, tag.position)
        corners = project_points(tag.corners, position, rotation, camera) + rng.normal(0, 0.1, (4, 2))
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        vio = quat_to_matrix([*(axis * math.sin(math.radians(0.25))), math.cos(math.radians(0.25))]) @ rotation
        solution = solve_check_in(corners, camera, tag, prior=PosePrior(vio_rotation=vio))
        assert solution.accepted, solution.detail
        assert np.linalg.norm(solution.position - position) < 0.05
        refined += solution.resolved_by == "vio_gravity_refined"
        if solution.resolved_by.startswith("vio"):
            assert not solve_check_in(corners, camera, tag).accepted  # without VIO: rejected as ambiguous
    assert refined >= 3


from hypothesis import given, settings
from hypothesis import strategies as st

from locar.groundtruth.tagmap import parse_tag_map

_coord = st.one_of(st.floats(min_value=-1e4, max_value=1e4), st.sampled_from([float("nan"), float("inf"), -float("inf")]))


_TAG = parse_tag_map({"tags": [{"id": 7, "size_m": 0.1651, "position": [2.0, 1.5, -3.0], "orientation": [0, 0, 0, 1]}]}).tags[7]
_CAMERA = Intrinsics(fx=725.0, fy=725.0, cx=480.0, cy=270.0, width=960, height=540)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=0, max_size=6))
def test_arbitrary_corners_give_a_solution_or_an_input_error(corners):
    # Garbage in: never a crash, never an accepted pose from a quad that is not a plausible tag.
    try:
        solution = solve_check_in(corners, _CAMERA, _TAG)
    except LocarInputError as err:
        assert err.field == "corners_px"
        return
    assert solution.reason
    if solution.accepted:
        assert np.all(np.isfinite(solution.position)) and solution.reprojection_error_px <= 0.6
