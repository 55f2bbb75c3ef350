"""Shared scenes for the ground-truth tests: one surveyed wall tag and a 960x540 phone-like camera."""

from __future__ import annotations

import numpy as np
import pytest

from locar.groundtruth.solve import Intrinsics
from locar.groundtruth.tagmap import parse_tag_map

TAG_SIZE_M = 0.1651  # the black square of a tag printed on US letter paper


@pytest.fixture
def wall_tag_map():
    """Two tags: id 7 on a wall facing +z (pose form), id 3 on a wall facing +x (corner form)."""
    # Tag 3: black square centred at (5, 1.4, 1), in the plane x = 5, facing +x: as seen facing it,
    # "right" is -z and "up" is +y.
    h = TAG_SIZE_M / 2
    c = np.array([5.0, 1.4, 1.0])
    corners = [c + [0, h, h], c + [0, h, -h], c + [0, -h, -h], c + [0, -h, h]]
    return parse_tag_map(
        {
            "name": "test-wall",
            "tags": [
                {"id": 7, "size_m": TAG_SIZE_M, "position": [2.0, 1.5, -3.0], "orientation": [0, 0, 0, 1]},
                {"id": 3, "corners": [list(map(float, p)) for p in corners]},
            ],
        }
    )


@pytest.fixture
def camera():
    return Intrinsics(fx=725.0, fy=725.0, cx=480.0, cy=270.0, width=960, height=540)
