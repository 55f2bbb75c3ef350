"""Synthetic camera images of a surveyed AprilTag at a known camera pose.

Used by the tests and by anyone checking a detector + solver end to end: the tag is drawn with
``cv2.aruco.generateImageMarker`` (plus a white quiet zone), warped into the image with the exact
homography of the pinhole projection, rendered at ``supersample`` x resolution and area-averaged
down so edges are anti-aliased like a real camera's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.groundtruth.geometry import CV_FROM_ARKIT, tag_corners_in_tag_frame
from locar.groundtruth.solve import Intrinsics
from locar.groundtruth.tagmap import SurveyedTag

# tag36h11 is 8 x 8 cells including its black border (6 x 6 data bits + 1 border cell each side).
TAG36H11_CELLS = 8


@dataclass(frozen=True)
class RenderedView:
    """``image`` (H,W) uint8 and ``corners_px`` (4,2): the exact projected black-square corners,
    LocAR order, contract pixel convention."""

    image: np.ndarray
    corners_px: np.ndarray


def project_points(points_world: np.ndarray, camera_position: np.ndarray, camera_rotation: np.ndarray,
                   intrinsics: Intrinsics) -> np.ndarray:
    """(N,2) contract-convention pixels of (N,3) world points seen by an ARKit camera
    (``camera_rotation``: camera -> world). No distortion."""
    p_arkit = (np.asarray(points_world, float) - np.asarray(camera_position, float)) @ np.asarray(camera_rotation)
    p_cv = p_arkit @ CV_FROM_ARKIT.T
    if np.any(p_cv[:, 2] <= 1e-6):
        raise ValueError("a point is behind the camera")
    u = intrinsics.fx * p_cv[:, 0] / p_cv[:, 2] + intrinsics.cx
    v = intrinsics.fy * p_cv[:, 1] / p_cv[:, 2] + intrinsics.cy
    return np.column_stack([u, v])


def render_tag_view(
    tag: SurveyedTag,
    camera_position: np.ndarray,
    camera_rotation: np.ndarray,
    intrinsics: Intrinsics,
    *,
    rng: np.random.Generator,
    noise_sigma: float = 2.0,
    background: int = 110,
    quiet_zone_cells: int = 2,
    supersample: int = 4,
    cell_px: int = 40,
) -> RenderedView:
    """Render what an ARKit camera at ``camera_position`` (3,) / ``camera_rotation`` (3,3, camera ->
    world) sees of ``tag``: a (height, width) grey image with Gaussian pixel noise from ``rng``."""
    import cv2

    width, height = intrinsics.width, intrinsics.height
    if width <= 0 or height <= 0:
        raise ValueError("render_tag_view needs intrinsics with width and height")
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, tag.id, TAG36H11_CELLS * cell_px, borderBits=1)
    pad = quiet_zone_cells * cell_px
    marker = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    side = marker.shape[0]

    # Corners of the padded marker image in the tag frame, then in the camera image.
    padded_size = tag.size_m * (TAG36H11_CELLS + 2 * quiet_zone_cells) / TAG36H11_CELLS
    padded_world = tag_corners_in_tag_frame(padded_size) @ tag.rotation.T + tag.position
    dst = project_points(padded_world, camera_position, camera_rotation, intrinsics) * supersample
    # The marker image spans [0, side] in corner convention; warpPerspective works in OpenCV's centre
    # convention, so both point sets shift by -0.5.
    src = np.array([[0, 0], [side, 0], [side, side], [0, side]], float) - 0.5
    homography = cv2.getPerspectiveTransform(src.astype(np.float32), (dst - 0.5).astype(np.float32))
    big = np.full((height * supersample, width * supersample), background, np.uint8)
    cv2.warpPerspective(marker, homography, (width * supersample, height * supersample), dst=big,
                        flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
    image = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA).astype(float)
    image += rng.normal(0.0, noise_sigma, image.shape)
    corners = project_points(tag.corners, camera_position, camera_rotation, intrinsics)
    return RenderedView(np.clip(np.rint(image), 0, 255).astype(np.uint8), corners)
