"""Surveyed AprilTag map: where every check-in tag hangs in the building frame.

A tag map file is TOML or JSON (by extension) with the same structure::

    name = "office-3floor"          # optional
    family = "tag36h11"             # optional, the only family supported
    default_size_m = 0.1651         # optional, used by tags without size_m

    [[tags]]                        # a tag given by its 4 surveyed corners (total station)
    id = 0
    corners = [[x, y, z], [x, y, z], [x, y, z], [x, y, z]]   # top-left, top-right, bottom-right,
                                                             # bottom-left of the black square, as
                                                             # seen facing the printed tag
    [[tags]]                        # or by its pose
    id = 1
    size_m = 0.1651                 # side of the black square (not the white margin)
    position = [x, y, z]            # centre of the black square
    orientation = [qx, qy, qz, qw]  # tag frame -> building frame (tag frame: x right, y up, z out of
                                    # the tag toward the viewer)

Coordinates are metres in the building frame, +y up, within ``MAX_ABS_POSITION_M`` of the origin;
tag sides are between ``MIN_TAG_SIZE_M`` and ``MAX_TAG_SIZE_M``; ``name`` and ``description`` are
strings. Corner surveys are checked for being a square
(within ``SQUARE_TOLERANCE_M``); the tag pose is the least-squares rigid fit of the ideal square to
the surveyed corners, so millimetre survey noise averages out.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locar.errors import ConfigError
from locar.groundtruth.geometry import fit_rigid_transform, matrix_to_quat, quat_to_matrix, tag_corners_in_tag_frame
from locar.limits import MAX_ABS_POSITION_M

SUPPORTED_FAMILIES = ("tag36h11",)
# tag36h11 has 587 codes (ids 0..586).
MAX_TAG_ID = {"tag36h11": 586}
# How far surveyed corners may stray from a perfect square (rigid-fit RMS and side mismatch), metres.
SQUARE_TOLERANCE_M = 0.01
# Printed tags: the black square's side, metres.
MIN_TAG_SIZE_M = 0.01
MAX_TAG_SIZE_M = 10.0
_TOP_KEYS = {"name", "family", "default_size_m", "tags"}
_TAG_KEYS = {"id", "size_m", "corners", "position", "orientation", "description"}


@dataclass(frozen=True)
class SurveyedTag:
    """One tag: ``id``, ``size_m`` (black square side, m), ``world_from_tag`` rotation (3,3) and
    ``position`` (3,) of the tag centre, ``corners`` (4,3) in the building frame (LocAR corner order:
    the measured corners when surveyed that way, else computed from the pose)."""

    id: int
    size_m: float
    rotation: np.ndarray
    position: np.ndarray
    corners: np.ndarray
    description: str = ""

    @property
    def orientation(self) -> np.ndarray:
        """(4,) quaternion (qx, qy, qz, qw), tag frame -> building frame."""
        return matrix_to_quat(self.rotation)

    @property
    def normal(self) -> np.ndarray:
        """(3,) unit vector out of the printed face, building frame."""
        return self.rotation[:, 2].copy()


@dataclass(frozen=True)
class TagMap:
    """All surveyed tags of a building, keyed by id."""

    tags: dict[int, SurveyedTag]
    family: str = "tag36h11"
    name: str = ""

    def __contains__(self, tag_id: int) -> bool:
        return tag_id in self.tags

    def get(self, tag_id: int) -> SurveyedTag | None:
        return self.tags.get(tag_id)

    def nearest(self, position: np.ndarray) -> SurveyedTag:
        """The tag whose centre is closest to ``position`` (3,) building frame."""
        p = np.asarray(position, float)
        return min(self.tags.values(), key=lambda tag: (float(np.linalg.norm(tag.position - p)), tag.id))


def _vector(value: object, n: int, key: str, source: str | None, *, bound: float | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise ConfigError(key, f"expected {n} numbers, got {value!r}", source=source) from err
    if arr.shape != (n,):
        raise ConfigError(key, f"expected {n} numbers, got {value!r}", source=source)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(key, "values must be finite numbers", source=source)
    if bound is not None and float(np.max(np.abs(arr))) > bound:
        raise ConfigError(key, f"coordinates must be within +-{bound:g} m of the building origin, got {value!r}", source=source)
    return arr


def _tag_size(value: object, key: str, source: str | None) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not MIN_TAG_SIZE_M <= value <= MAX_TAG_SIZE_M
    ):
        raise ConfigError(key, f"must be a tag side in metres, {MIN_TAG_SIZE_M:g} to {MAX_TAG_SIZE_M:g}, got {value!r}", source=source)
    return float(value)


def _text(data: dict, key: str, label: str, source: str | None) -> str:
    value = data.get(key, "")
    if not isinstance(value, str):
        raise ConfigError(label, f"must be a string, got {value!r}", source=source)
    return value


def _parse_tag(entry: object, index: int, default_size: float | None, max_id: int, source: str | None) -> SurveyedTag:
    prefix = f"tags[{index}]"
    if not isinstance(entry, dict):
        raise ConfigError(prefix, "each tag must be a table with id and corners or pose", source=source)
    unknown = set(entry) - _TAG_KEYS
    if unknown:
        raise ConfigError(f"{prefix}.{sorted(unknown)[0]}", f"unknown key (allowed: {sorted(_TAG_KEYS)})", source=source)
    tag_id = entry.get("id")
    if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id <= max_id:
        raise ConfigError(f"{prefix}.id", f"must be an integer tag id in 0..{max_id}, got {tag_id!r}", source=source)
    size = _tag_size(entry["size_m"], f"{prefix}.size_m", source) if "size_m" in entry else None
    description = _text(entry, "description", f"{prefix}.description", source)
    has_corners = "corners" in entry
    has_pose = "position" in entry or "orientation" in entry
    if has_corners == has_pose:
        raise ConfigError(prefix, "give either corners = [[x,y,z] x4] or position + orientation", source=source)
    if has_corners:
        corners = entry["corners"]
        if not isinstance(corners, list) or len(corners) != 4:
            raise ConfigError(f"{prefix}.corners", "expected 4 corners [x, y, z] (TL, TR, BR, BL)", source=source)
        world = np.stack([_vector(c, 3, f"{prefix}.corners[{k}]", source, bound=MAX_ABS_POSITION_M) for k, c in enumerate(corners)])
        sides = np.linalg.norm(world - np.roll(world, -1, axis=0), axis=1)
        measured = float(sides.mean())
        if measured < 1e-3:
            raise ConfigError(f"{prefix}.corners", "corners coincide", source=source)
        if not MIN_TAG_SIZE_M <= measured <= MAX_TAG_SIZE_M:
            raise ConfigError(
                f"{prefix}.corners",
                f"side {measured:.4g} m is not a printed tag ({MIN_TAG_SIZE_M:g} to {MAX_TAG_SIZE_M:g} m)",
                source=source,
            )
        if size is None:
            size = measured
        elif abs(size - measured) > SQUARE_TOLERANCE_M:
            raise ConfigError(
                f"{prefix}.size_m",
                f"{size:.4f} m disagrees with the surveyed corners ({measured:.4f} m side)",
                source=source,
            )
        rotation, position, rms = fit_rigid_transform(tag_corners_in_tag_frame(size), world)
        if rms > SQUARE_TOLERANCE_M or float(np.ptp(sides)) > 2 * SQUARE_TOLERANCE_M:
            raise ConfigError(
                f"{prefix}.corners",
                f"corners are not a square of side {size:.4f} m (fit residual {rms * 1000:.1f} mm, sides "
                f"{', '.join(f'{s:.4f}' for s in sides)} m); check the order TL, TR, BR, BL as seen facing the tag",
                source=source,
            )
        return SurveyedTag(tag_id, size, rotation, position, world, description)
    if size is None:
        size = default_size
    if size is None:
        raise ConfigError(f"{prefix}.size_m", "required for a tag given by its pose (or set default_size_m)", source=source)
    if "position" not in entry or "orientation" not in entry:
        raise ConfigError(prefix, "a tag given by its pose needs both position and orientation", source=source)
    position = _vector(entry["position"], 3, f"{prefix}.position", source, bound=MAX_ABS_POSITION_M)
    quat = _vector(entry["orientation"], 4, f"{prefix}.orientation", source)
    if abs(float(np.linalg.norm(quat)) - 1.0) > 1e-3:
        raise ConfigError(f"{prefix}.orientation", "quaternion (qx, qy, qz, qw) must have norm 1", source=source)
    rotation = quat_to_matrix(quat)
    corners = tag_corners_in_tag_frame(size) @ rotation.T + position
    return SurveyedTag(tag_id, size, rotation, position, corners, description)


def parse_tag_map(data: dict, *, source: str | Path | None = None) -> TagMap:
    """Validate a tag map given as a dict (the parsed file). Raises ``ConfigError`` naming the key."""
    src = None if source is None else str(source)
    if not isinstance(data, dict):
        raise ConfigError("tags", "a tag map is a table with a [[tags]] array", source=src)
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(sorted(unknown)[0], f"unknown key (allowed: {sorted(_TOP_KEYS)})", source=src)
    family = data.get("family", "tag36h11")
    if family not in SUPPORTED_FAMILIES:
        raise ConfigError("family", f"unsupported tag family {family!r} (supported: {SUPPORTED_FAMILIES})", source=src)
    default_size = _tag_size(data["default_size_m"], "default_size_m", src) if "default_size_m" in data else None
    name = _text(data, "name", "name", src)
    entries = data.get("tags")
    if not isinstance(entries, list) or not entries:
        raise ConfigError("tags", "the map needs at least one [[tags]] entry", source=src)
    tags: dict[int, SurveyedTag] = {}
    for index, entry in enumerate(entries):
        tag = _parse_tag(entry, index, default_size, MAX_TAG_ID[family], src)
        if tag.id in tags:
            raise ConfigError(f"tags[{index}].id", f"tag id {tag.id} appears twice", source=src)
        tags[tag.id] = tag
    return TagMap(tags=tags, family=family, name=name)


def load_tag_map(path: str | Path) -> TagMap:
    """Read and validate a tag map file (``.toml`` or ``.json``)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise ConfigError("tag_map", "a tag map file must end in .toml or .json", source=p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError("tag_map", f"cannot read {p}: {err.strerror}", source=p) from err
    except UnicodeDecodeError as err:
        raise ConfigError("tag_map", f"not UTF-8 text (bad byte at offset {err.start}): save the file as UTF-8", source=p) from err
    try:
        data = json.loads(text) if suffix == ".json" else tomllib.loads(text)
    except ValueError as err:  # JSONDecodeError, TOMLDecodeError, or an integer of more than 4300 digits
        raise ConfigError("tag_map", f"not valid {suffix[1:].upper()}: {err}", source=p) from err
    except RecursionError as err:
        raise ConfigError("tag_map", f"not valid {suffix[1:].upper()}: nested too deeply", source=p) from err
    return parse_tag_map(data, source=p)


def tag_map_to_dict(tag_map: TagMap) -> dict:
    """Inverse of :func:`parse_tag_map` (corners form), e.g. to write a map a test built."""
    return {
        "name": tag_map.name,
        "family": tag_map.family,
        "tags": [
            {"id": t.id, "size_m": t.size_m, "corners": t.corners.tolist(), **({"description": t.description} if t.description else {})}
            for t in sorted(tag_map.tags.values(), key=lambda t: t.id)
        ],
    }
