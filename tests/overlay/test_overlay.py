import math

import numpy as np
import pytest

from locar.errors import LocarInputError
from locar.overlay import Intrinsics, display_proportional_error, place, project, render_overlays

K = Intrinsics(fx=1600, fy=1600, cx=960, cy=720, width_px=1920, height_px=1440)


def test_point_straight_ahead_projects_to_principal_point():
    assert project([0, 0, -5], K) == (960.0, 720.0, 5.0)


def test_right_and_up_move_the_pixel_right_and_up():
    u, v, depth = project([1.0, 0.5, -4.0], K)
    assert u == pytest.approx(960 + 1600 * 1.0 / 4.0)
    assert v == pytest.approx(720 - 1600 * 0.5 / 4.0)
    assert depth == 4.0


def test_point_behind_camera_has_no_pixel():
    u, v, depth = project([0, 0, 3], K)
    assert math.isnan(u) and math.isnan(v) and depth == -3


def test_on_screen_marker_and_off_screen_arrow_on_the_border():
    inside = place([0.2, 0.1, -3], K)
    assert inside.on_screen and inside.arrow_angle_rad is None
    right = place([10, 0, -1], K, margin_px=32)
    assert not right.on_screen and right.u == pytest.approx(1920 - 32) and right.v == pytest.approx(720)
    assert right.arrow_angle_rad == pytest.approx(0.0)
    behind_left = place([-1, 0, 5], K)
    assert not behind_left.on_screen and behind_left.u == pytest.approx(32)
    above = place([0, 5, -1], K)
    assert above.v == pytest.approx(32) and above.arrow_angle_rad == pytest.approx(math.pi / 2)


def test_dpe_matches_the_papers_example_shape():
    # Same 0.5 m lateral error, at 1 m and 10 m: DPE shrinks with distance (paper, Fig. ARmetric).
    near = display_proportional_error([0.5, 0, -1], [0, 0, -1])
    far = display_proportional_error([0.5, 0, -10], [0, 0, -10])
    assert near == pytest.approx(0.5 / 1 * 1600 / 1920)
    assert far == pytest.approx(0.5 / 10 * 1600 / 1920)


def test_dpe_does_not_depend_on_where_the_display_looks():
    # DPE is defined with the camera turned to the true target: rotating both points together keeps it.
    rng = np.random.default_rng(0)
    true = np.array([3.0, 0.4, -2.0])
    est = true + np.array([0.3, -0.2, 0.5])
    ref = display_proportional_error(est, true)
    for _ in range(5):
        a = rng.uniform(0, 2 * math.pi)
        R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        assert display_proportional_error(R @ est, R @ true) == pytest.approx(ref)


def test_dpe_depth_error_only_is_zero_and_farther_estimate_shrinks_it():
    assert display_proportional_error([0, 0, -7], [0, 0, -5]) == pytest.approx(0.0)
    closer = display_proportional_error([0.5, 0, -4], [0, 0, -5])
    farther = display_proportional_error([0.5, 0, -6], [0, 0, -5])
    assert farther < closer


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, 0], "abc"])
def test_bad_points_are_refused(bad):
    with pytest.raises(LocarInputError):
        place(bad, K)


def test_render_draws_markers_and_arrows():
    img = np.zeros((360, 480, 3), np.uint8)
    out = render_overlays(img, [("alice", [0.2, 0.0, -4.0], 0.5), ("bob", [-10, 0, 2], 1.0)], K)
    assert out.shape == img.shape and out.any() and not img.any()


@pytest.mark.parametrize(
    "k",
    [
        Intrinsics(fx=30, fy=30, cx=20, cy=20, width_px=40, height_px=40),  # smaller than twice the margin
        Intrinsics(cx=0.5, cy=0.5, width_px=1, height_px=1),
        Intrinsics(cx=5000),  # principal point outside the image
        Intrinsics(cy=-100),
    ],
)
@pytest.mark.parametrize("p", [[10, 0, -1], [-3, 2, 1], [0, -5, -1], [0, 0, 0]])
def test_off_screen_arrow_lands_inside_any_image(k, p):
    pl = place(p, k)
    assert not pl.on_screen
    assert 0 <= pl.u <= k.width_px and 0 <= pl.v <= k.height_px


def test_huge_margin_is_capped_and_bad_margins_are_refused():
    pl = place([10, 0, -1], K, margin_px=1e6)
    assert not pl.on_screen and (pl.u, pl.v) == (960, 720)
    assert place([10, 0, -1], K, margin_px=0).u == pytest.approx(1920)
    for bad in (float("nan"), float("inf"), -1, "abc"):
        with pytest.raises(LocarInputError) as err:
            place([10, 0, -1], K, margin_px=bad)
        assert err.value.field == "margin_px"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"width_px": float("nan")}, "width_px"),
        ({"height_px": float("nan")}, "height_px"),
        ({"width_px": float("inf")}, "width_px"),
        ({"height_px": 0}, "height_px"),
        ({"fx": float("nan")}, "fx"),
        ({"fy": float("inf")}, "fy"),
    ],
)
def test_non_finite_intrinsics_are_refused(kwargs, field):
    with pytest.raises(LocarInputError) as err:
        Intrinsics(**kwargs)
    assert err.value.field == field


@pytest.mark.parametrize("sigma", [float("nan"), float("inf"), -0.5, "abc", None])
def test_render_refuses_bad_sigma(sigma):
    img = np.zeros((360, 480, 3), np.uint8)
    with pytest.raises(LocarInputError) as err:
        render_overlays(img, [("alice", [0, 0, -3], 0.3), ("bob", [0, 0, -3], sigma)], K)
    assert err.value.field == "overlays[1].sigma_m"


def test_render_caps_huge_circles_and_draws_on_tiny_images():
    img = np.zeros((360, 480, 3), np.uint8)
    for p in ([0, 0, -3], [-1.725, 1.275, -3]):  # image centre, and near the top-left corner
        huge = render_overlays(img, [("bob", p, 1e12)], K)
        # same picture as a ring of radius 133333 px (fits a C int): the ring is off the image either way
        assert np.array_equal(huge, render_overlays(img, [("bob", p, 1e3)], K)) and huge.any()
    tiny = Intrinsics(cx=0.5, cy=0.5, width_px=1, height_px=1)
    assert render_overlays(np.zeros((1, 1, 3), np.uint8), [("bob", [5, 0, -3], 0.3)], tiny).shape == (1, 1, 3)


@pytest.mark.parametrize("shape", [(0, 0, 3), (0, 480, 3), (360, 0, 3)])
def test_render_refuses_empty_images(shape):
    with pytest.raises(LocarInputError) as err:
        render_overlays(np.zeros(shape, np.uint8), [("bob", [0, 0, -3], 0.3)], K)
    assert err.value.field == "image"
