"""AprilTag 36h11 detection with OpenCV's ArUco module (``cv2.aruco.DICT_APRILTAG_36h11``).

Corners come back in LocAR order (TL, TR, BR, BL of the tag as printed, which is OpenCV's order) and in
the contract's pixel convention (origin at the top-left *corner* of the image, so OpenCV's corners are
shifted by +0.5 px; see :mod:`locar.groundtruth.solve`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locar.errors import LocarInputError

# Images larger than this are refused before decoding (a phone frame is ~12 Mpx at most).
MAX_IMAGE_PIXELS = 40_000_000


@dataclass(frozen=True)
class TagDetection:
    """One detected tag: ``tag_id`` and ``corners_px`` (4,2), LocAR order, contract pixel convention."""

    tag_id: int
    corners_px: np.ndarray


def decode_image(data: bytes) -> np.ndarray:
    """Decode an encoded image (PNG, JPEG, ...) to an (H, W) uint8 grey image.

    Raises ``LocarInputError('image', ...)`` when the bytes are not an image OpenCV can read.
    """
    import cv2

    if not data:
        raise LocarInputError("image", "empty image")
    buf = np.frombuffer(data, dtype=np.uint8)
    image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    if image is None or image.size == 0:
        raise LocarInputError("image", "not a decodable image (send PNG or JPEG bytes)")
    if image.size > MAX_IMAGE_PIXELS:
        raise LocarInputError("image", f"image has {image.size} pixels, more than {MAX_IMAGE_PIXELS}")
    return image


def _detector():
    import cv2

    params = cv2.aruco.DetectorParameters()
    # AprilTag-style refinement is the most accurate on straight tag edges (sub-pixel); measured in
    # tests/groundtruth/test_detect.py against the exact projected corners of rendered tags.
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    return cv2.aruco.ArucoDetector(dictionary, params)


def detect_tags(image: np.ndarray) -> list[TagDetection]:
    """Detect every tag36h11 in ``image`` ((H,W) grey or (H,W,3) BGR uint8), sorted by id."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise LocarInputError("image", f"expected an 8-bit grey or BGR image, got shape {img.shape} {img.dtype}")
    corners, ids, _rejected = _detector().detectMarkers(img)
    if ids is None:
        return []
    found = [
        TagDetection(int(i), np.asarray(c, float).reshape(4, 2) + 0.5)  # OpenCV -> contract convention
        for c, i in zip(corners, ids.reshape(-1))
    ]
    return sorted(found, key=lambda d: d.tag_id)
