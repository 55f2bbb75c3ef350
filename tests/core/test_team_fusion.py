"""Team fusion (locar.core.team_fusion): frame alignments from published estimates, the teammates'
candidate vectors, and their weighted fusion."""

import math

import numpy as np
import pytest

from locar.core.estimate import PeerEstimate
from locar.core.team_fusion import (
    FrameAlignment,
    TeamViews,
    alignment_of,
    fuse_estimate,
    fuse_vectors,
    team_candidates,
)


def rot_y(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))


# A world of three phones (a, b, c) and a tag: each phone's VIO frame is the world turned by a yaw and
# shifted; x_world = R(yaw) x_vio + origin.
FRAMES = {"a": (0.4, np.array([1.0, 0.0, -2.0])), "b": (-1.9, np.array([-3.0, 0.5, 4.0])),
          "c": (2.8, np.array([6.0, -0.3, 1.0]))}
WORLD = {"a": np.array([0.0, 1.3, 0.0]), "b": np.array([5.0, 1.4, 3.0]), "c": np.array([-4.0, 5.3, 7.0]),
         "tag": np.array([2.0, 0.8, -6.0])}


def vio_position(node):
    yaw, origin = FRAMES[node]
    return rot_y(yaw).T @ (WORLD[node] - origin)


def exact_estimate(display, target, t=10.0, cov=0.01, yaw_spread=0.0):
    """What a perfect filter on ``display`` publishes about ``target``."""
    yaw_d, origin_d = FRAMES[display]
    position = rot_y(yaw_d).T @ (WORLD[target] - origin_d)
    if target == "tag":
        return PeerEstimate(target, t, position, 0.0, np.eye(3) * cov, 0.0, True, None)
    yaw_t, _ = FRAMES[target]
    return PeerEstimate(target, t, position, yaw_t - yaw_d, np.eye(3) * cov, yaw_spread, True, None,
                        target_vio_position=vio_position(target))


def true_vector(display, target):
    """The display-to-target vector in the display's VIO frame."""
    return rot_y(FRAMES[display][0]).T @ (WORLD[target] - WORLD[display])


def test_an_exact_estimate_gives_the_frames_alignment():
    alignment = alignment_of(exact_estimate("a", "b"), static=False)
    x_b = np.array([0.3, -1.0, 2.5])  # any point of b's frame lands where the world says
    expected = rot_y(FRAMES["a"][0]).T @ (rot_y(FRAMES["b"][0]) @ x_b + FRAMES["b"][1] - FRAMES["a"][1])
    np.testing.assert_allclose(alignment.apply(x_b), expected, atol=1e-12)
    np.testing.assert_allclose(alignment.invert_point(alignment.apply(x_b)), x_b, atol=1e-12)
    tag = alignment_of(exact_estimate("a", "tag"), static=True)
    assert tag.static and tag.yaw == 0.0
    np.testing.assert_allclose(tag.translation, exact_estimate("a", "tag").position)


def test_an_estimate_that_cannot_give_an_alignment_is_refused():
    mobile_without_vio = PeerEstimate("b", 1.0, np.zeros(3), 0.2, np.eye(3), 0.1, False, None)
    assert alignment_of(mobile_without_vio, static=False) is None
    nan = PeerEstimate("b", 1.0, np.array([np.nan, 0.0, 0.0]), 0.2, np.eye(3), 0.1, False, None,
                       target_vio_position=np.zeros(3))
    assert alignment_of(nan, static=False) is None


@pytest.mark.parametrize("target", ["b", "tag"])
def test_every_teammate_candidate_is_the_true_vector_when_the_teammates_are_exact(target):
    of_display = {j: alignment_of(exact_estimate(j, "a"), static=False) for j in ("b", "c")}
    of_target = {"c": alignment_of(exact_estimate("c", target), static=target == "tag")}
    if target == "tag":
        of_target["b"] = alignment_of(exact_estimate("b", "tag"), static=True)
    candidates = team_candidates(vio_position("a"), None if target == "tag" else vio_position(target),
                                 of_display, of_target, target)
    # b = the target itself (reverse) or a teammate that sees the tag; c composes its two estimates
    assert len(candidates) == 2
    for vector, covariance, yaw in candidates:
        np.testing.assert_allclose(vector, true_vector("a", target), atol=1e-9)
        assert np.all(np.linalg.eigvalsh(covariance) > 0)
        if target == "tag":
            assert yaw is None
        else:
            assert math.isclose(math.remainder(yaw - (FRAMES[target][0] - FRAMES["a"][0]), 2 * math.pi), 0.0,
                                abs_tol=1e-12)


def test_a_yaw_spread_widens_a_candidate_across_its_line_of_sight():
    of_display = {"b": alignment_of(exact_estimate("b", "a", yaw_spread=0.1), static=False)}
    (vector, covariance, _), = team_candidates(vio_position("a"), vio_position("b"), of_display, {}, "b")
    horizontal = np.array([vector[0], 0.0, vector[2]])
    across = np.array([vector[2], 0.0, -vector[0]]) / np.linalg.norm(horizontal)
    along = horizontal / np.linalg.norm(horizontal)
    assert across @ covariance @ across == pytest.approx(0.01 + (0.1 * np.linalg.norm(horizontal)) ** 2)
    assert along @ covariance @ along == pytest.approx(0.01)


def test_fusion_weights_candidates_by_their_covariance():
    sharp = (np.array([1.0, 0.0, 0.0]), np.eye(3) * 0.01, 0.0)
    broad = (np.array([5.0, 0.0, 0.0]), np.eye(3) * 100.0, 0.0)
    fused = fuse_vectors([sharp, broad], floor_m2=0.0)
    assert 1.0 < fused.vector[0] < 1.01 and fused.sources == 2
    equal = fuse_vectors([(np.array([0.0, 0.0, 0.0]), np.eye(3), 0.1), (np.array([2.0, 0.0, 0.0]), np.eye(3), 0.3)], 0.3)
    np.testing.assert_allclose(equal.vector, [1.0, 0.0, 0.0])
    assert equal.yaw_offset == pytest.approx(0.2)
    # the mixture's covariance holds the candidates' disagreement, not only their own covariances
    assert equal.covariance[0, 0] == pytest.approx(1.0 + 1.0)
    wrapped = fuse_vectors([(np.zeros(3), np.eye(3), math.pi - 0.1), (np.zeros(3), np.eye(3), -math.pi + 0.1)], 0.0)
    assert abs(abs(wrapped.yaw_offset) - math.pi) < 1e-9  # the circular mean, not 0


def test_team_views_keep_the_newest_alignment_and_forget_stale_ones():
    views = TeamViews()
    new = alignment_of(exact_estimate("b", "a", t=10.0), static=False)
    old = alignment_of(exact_estimate("b", "a", t=9.0), static=False)
    assert views.offer("b", "a", new)
    assert not views.offer("b", "a", old) and views.newest("b", "a") is new
    assert views.offer("c", "a", alignment_of(exact_estimate("c", "a", t=10.0), static=False))
    assert views.teammates() == ["b", "c"] and len(views) == 2
    # b's view of the display a, as a candidate for b itself: used while fresh, not once stale
    assert views.packed_toward("a", "b", t=14.0, max_age_s=5.0, static=False)[3] == 1
    assert views.packed_toward("a", "b", t=15.5, max_age_s=5.0, static=False)[3] == 0


def test_fuse_estimate_moves_an_own_estimate_towards_exact_teammates_and_returns_it_alone_otherwise():
    truth = true_vector("a", "b")
    own = PeerEstimate("b", 10.0, vio_position("a") + truth + np.array([2.0, 0.0, 0.0]), FRAMES["b"][0] - FRAMES["a"][0],
                       np.eye(3) * 1.0, 0.05, True, np.zeros(3), target_vio_position=vio_position("b"))
    views = TeamViews()
    alone = fuse_estimate(own, "a", vio_position("a"), np.eye(3), False, views, 5.0, 0.3)
    assert alone is own
    for j in ("b", "c"):
        views.offer(j, "a", alignment_of(exact_estimate(j, "a"), static=False))
    views.offer("c", "b", alignment_of(exact_estimate("c", "b"), static=False))
    fused = fuse_estimate(own, "a", vio_position("a"), np.eye(3), False, views, 5.0, 0.3)
    assert fused.sources == 3
    # b's inverted view and c's composed one: two teammates, so a minimum of three leaves own alone
    assert fuse_estimate(own, "a", vio_position("a"), np.eye(3), False, views, 5.0, 0.3, min_teammates=3) is own
    assert fuse_estimate(own, "a", vio_position("a"), np.eye(3), False, views, 5.0, 0.3, min_teammates=2).sources == 3
    error_own = np.linalg.norm(own.position - vio_position("a") - truth)
    error_fused = np.linalg.norm(fused.position - vio_position("a") - truth)
    assert error_fused < 0.5 * error_own
    np.testing.assert_allclose(fused.position_camera, fused.position - vio_position("a"))  # identity rotation
    # the teammates' estimates expire: at 16 s they are 6 s old
    later = fuse_estimate(PeerEstimate(**{**own.__dict__, "t": 16.0}), "a", vio_position("a"), np.eye(3), False,
                          views, 5.0, 0.3)
    assert later.sources == 1


def test_an_alignment_taken_from_an_estimate_packs_the_row_its_fields_give():
    for target, static in (("b", False), ("tag", True)):
        got = alignment_of(exact_estimate("a", target, yaw_spread=0.03), static=static)
        rebuilt = FrameAlignment(got.t, got.yaw, got.translation.copy(), got.covariance.copy(), got.yaw_spread, got.static)
        np.testing.assert_array_equal(got.row, rebuilt.row)  # bit for bit
        assert isinstance(got.static, bool) and got.static == static
        assert not got.translation.flags.writeable and not got.covariance.flags.writeable


def test_team_views_take_packed_rows_and_build_the_alignment_only_when_asked():
    views = TeamViews()
    for target, static in (("b", False), ("tag", True)):
        alignment = alignment_of(exact_estimate("c", target, t=10.0, yaw_spread=0.03), static=static)
        assert views.offer_row("c", target, alignment.row.tolist())
        assert views.newest_time("c", target) == 10.0
        held = views.newest("c", target)
        np.testing.assert_array_equal(held.row, alignment.row)  # bit for bit, fields included
        assert held.yaw == alignment.yaw and held.static == static and held.t == 10.0
        np.testing.assert_array_equal(held.translation, alignment.translation)
        assert views.newest("c", target) is held  # built once
    # as offer(): an older or equally old row is refused and leaves the view as it was
    stale = alignment_of(exact_estimate("c", "b", t=10.0), static=False)
    assert not views.offer_row("c", "b", stale.row.tolist())
    assert views.newest_time("c", "b") == 10.0 and views.newest_time("c", "a") is None
    assert views.newest_time("x", "b") is None and views.newest("x", "b") is None


def test_frame_alignment_is_immutable():
    alignment = FrameAlignment(0.0, 0.1, np.zeros(3), np.eye(3), 0.0, False)
    with pytest.raises(AttributeError):
        alignment.yaw = 0.2


def test_team_views_hold_at_most_max_nodes_and_grow_with_them():
    views = TeamViews(max_nodes=3)
    alignment = alignment_of(exact_estimate("b", "a"), static=False)
    assert views.offer("b", "a", alignment) and views.offer("c", "a", alignment)
    assert not views.offer("d", "a", alignment)  # a fourth node: refused, nothing stored
    assert views.newest("d", "a") is None and len(views) == 2
    big = TeamViews()
    for k in range(20):  # past the first capacity (8 nodes): the packed rows move with the growth
        big.offer(f"m{k}", "a", alignment_of(exact_estimate("b", "a", t=float(k)), static=False))
    to_display, _, kind, used = big.packed_toward("a", "x", 10.0, 100.0, False)
    assert to_display.shape == (21, 18) and used == 0 and not kind.any()
    np.testing.assert_array_equal(to_display[0], big.newest("m0", "a").row)  # m0 took the first slot
    np.testing.assert_array_equal(to_display[20], big.newest("m19", "a").row)


def _fused_the_readable_way(own, display, display_vio, rotation, static, views, max_age_s, floor_m2, min_teammates):
    """fuse_estimate as it was written before its selection moved into one kernel: packed_toward, then
    the candidates' and the fusion's kernels (the reference the one-kernel path must equal bit for bit)."""
    from locar.core.team_fusion import _candidates_kernel, _fuse_kernel

    packed = views.packed_toward(display, own.target, own.t, max_age_s, static)
    if packed is None or packed[3] < max(min_teammates, 1):
        return None
    to_display, to_target, kind, _ = packed
    n = kind.size
    vectors, covariances, yaws = np.empty((n + 1, 3)), np.empty((n + 1, 3, 3)), np.empty(n + 1)
    vectors[0] = own.position
    vectors[0] -= display_vio
    covariances[0] = own.covariance
    yaws[0] = own.yaw_offset
    target_vio = np.zeros(3) if static else own.target_vio_position
    count = _candidates_kernel(display_vio, target_vio, not static, to_display, to_target, kind, vectors,
                               covariances, yaws)
    vector, covariance = np.empty(3), np.empty((3, 3))
    yaw = _fuse_kernel(vectors, covariances, yaws, count, not static, floor_m2, vector, covariance)
    return vector, covariance, yaw, count


def test_fuse_estimate_selects_and_fuses_as_packed_toward_and_the_two_kernels_do_to_the_bit():
    rng = np.random.default_rng(7)
    nodes = ["a", "b", "c", "d", "e", "tag"]
    views = TeamViews()
    for teammate in nodes[:5]:
        for target in nodes:
            if target == teammate or rng.random() < 0.2:
                continue  # some views never published
            static = target == "tag" or rng.random() < 0.1  # now and then a row of the wrong kind
            cov = rng.normal(size=(3, 3)) * 0.3
            row_estimate = PeerEstimate(target, float(rng.uniform(0.0, 12.0)), rng.normal(size=3) * 5.0,
                                        float(rng.uniform(-3.0, 3.0)), cov @ cov.T, float(rng.uniform(0.0, 0.3)),
                                        True, None, target_vio_position=None if static else rng.normal(size=3))
            assert views.offer(teammate, target, alignment_of(row_estimate, static=static))
    compared = fused_some = 0
    for display in nodes[:5]:
        for target in nodes:
            if target == display:
                continue
            static = target == "tag"
            for t, min_teammates in ((10.0, 1), (12.5, 2), (14.0, 1), (30.0, 1)):
                cov = rng.normal(size=(3, 3))
                own = PeerEstimate(target, t, rng.normal(size=3) * 4.0, 0.0 if static else float(rng.uniform(-3, 3)),
                                   cov @ cov.T, 0.1, True, np.zeros(3),
                                   target_vio_position=None if static else rng.normal(size=3))
                display_vio = rng.normal(size=3)
                got = fuse_estimate(own, display, display_vio, np.eye(3), static, views, 5.0, 0.3, min_teammates)
                want = _fused_the_readable_way(own, display, display_vio, np.eye(3), static, views, 5.0, 0.3,
                                               min_teammates)
                compared += 1
                if want is None:
                    assert got is own
                    continue
                fused_some += 1
                vector, covariance, yaw, count = want
                assert got.sources == count
                np.testing.assert_array_equal(got.position, display_vio + vector)
                np.testing.assert_array_equal(got.covariance, covariance)
                if not static:
                    assert got.yaw_offset == math.remainder(yaw, 2.0 * math.pi)
    assert fused_some > 10 and compared - fused_some > 10  # both outcomes were exercised
