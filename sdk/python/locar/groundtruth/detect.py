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


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header without decoding, or None if neither format.

    Lets a server refuse a decompression bomb (a small file claiming gigapixels) before allocating it.
    """
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 <= len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            length = int.from_bytes(data[i + 2 : i + 4], "big")
            # SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC) carry the frame size.
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(data[i + 5 : i + 7], "big")
            i += 2 + length
        return None
    return None


def decode_image(data: bytes) -> np.ndarray:
    """Decode a PNG or JPEG image to an (H, W) uint8 grey image.

    Raises ``LocarInputError('image', ...)`` for other formats, undecodable bytes, or images larger
    than ``MAX_IMAGE_PIXELS`` (checked from the header, before decoding).
    """
    import cv2

    if not data:
        raise LocarInputError("image", "empty image")
    size = image_size(data)
    if size is None:
        raise LocarInputError("image", "not a PNG or JPEG image")
    if size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise LocarInputError("image", f"image is {size[0]}x{size[1]}, more than {MAX_IMAGE_PIXELS} pixels")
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
