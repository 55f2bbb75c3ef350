"""Rendered AprilTag images -> OpenCV detection -> IPPE: poses within a few centimetres."""

import numpy as np
import pytest

from locar.errors import LocarInputError
from locar.groundtruth.detect import decode_image, detect_tags, image_size
from locar.groundtruth.geometry import look_at_arkit, quat_to_matrix, rotation_angle
from locar.groundtruth.render import render_tag_view
from locar.groundtruth.solve import PosePrior, solve_check_in


def _random_view(tag, rng, distance=(0.6, 1.6)):
    offset = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), 0.0])
    position = tag.position + tag.rotation @ (offset + [0, 0, rng.uniform(*distance)])
    return position, look_at_arkit(position, tag.position + rng.normal(0, 0.05, 3))


def test_detected_corners_are_unbiased_in_the_contract_convention(wall_tag_map, camera):
    # Mean corner error ~0 proves the +0.5 px shift: without it every corner would be off by -0.5.
    rng = np.random.default_rng(11)
    tag = wall_tag_map.tags[7]
    errors = []
    for _ in range(6):
        position, rotation = _random_view(tag, rng)
        view = render_tag_view(tag, position, rotation, camera, rng=rng)
        (detection,) = detect_tags(view.image)
        assert detection.tag_id == 7
        errors.append(detection.corners_px - view.corners_px)
    errors = np.concatenate(errors)
    assert np.all(np.abs(errors.mean(axis=0)) < 0.1)
    assert np.sqrt(np.mean(errors**2)) < 0.35


def test_rendered_check_ins_solve_to_a_few_centimetres(wall_tag_map, camera):
    rng = np.random.default_rng(12)
    solved = resolved_by_rotation = 0
    for tag in wall_tag_map.tags.values():
        for _ in range(5):
            position, rotation = _random_view(tag, rng)
            view = render_tag_view(tag, position, rotation, camera, rng=rng)
            detections = [d for d in detect_tags(view.image) if d.tag_id == tag.id]
            assert len(detections) == 1
            # A first check-in knows only VIO gravity (the VIO frame's yaw is arbitrary)...
            solution = solve_check_in(detections[0].corners_px, camera, tag, prior=PosePrior(vio_rotation=rotation))
            if solution.reason == "ambiguous":
                # ...a flip about the vertical is invisible to gravity; a later check-in also has the
                # orientation predicted through the previous one (here: the truth off by 3 degrees).
                assert solution.alternative_error_px < 1.0
                tilt = quat_to_matrix([np.sin(np.radians(1.5)), 0, 0, np.cos(np.radians(1.5))])
                prior = PosePrior(vio_rotation=rotation, predicted_rotation=rotation @ tilt)
                solution = solve_check_in(detections[0].corners_px, camera, tag, prior=prior)
                assert solution.resolved_by == "predicted_rotation"
                resolved_by_rotation += 1
            assert solution.accepted, solution.detail
            assert np.linalg.norm(solution.position - position) < 0.03
            assert np.degrees(rotation_angle(solution.rotation, rotation)) < 2.0
            solved += 1
    assert solved == 10
    assert resolved_by_rotation <= 3


def test_garbage_images_have_no_tags(camera):
    rng = np.random.default_rng(13)
    noise = rng.integers(0, 256, (camera.height, camera.width), dtype=np.uint8)
    assert detect_tags(noise) == []
    assert detect_tags(np.full((100, 100), 128, np.uint8)) == []


def test_decode_image_rejects_non_images():
    import cv2

    ok, png = cv2.imencode(".png", np.full((20, 30), 200, np.uint8))
    assert ok and decode_image(png.tobytes()).shape == (20, 30)
    with pytest.raises(LocarInputError):
        decode_image(b"")
    with pytest.raises(LocarInputError):
        decode_image(b"\x89PNG not really")
    ok, jpeg = cv2.imencode(".jpg", np.full((20, 30), 200, np.uint8))
    assert image_size(jpeg.tobytes()) == (30, 20) and image_size(png.tobytes()) == (30, 20)
    assert decode_image(jpeg.tobytes()).shape == (20, 30)
    with pytest.raises(LocarInputError, match="PNG or JPEG"):
        decode_image(cv2.imencode(".bmp", np.zeros((4, 4), np.uint8))[1].tobytes())
    # A decompression bomb: a valid PNG header claiming 100k x 100k pixels is refused unread.
    bomb = bytearray(png.tobytes())
    bomb[16:24] = (100_000).to_bytes(4, "big") * 2
    with pytest.raises(LocarInputError, match="more than"):
        decode_image(bytes(bomb))
