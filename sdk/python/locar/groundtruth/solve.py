"""Camera pose from one AprilTag check-in: IPPE on the tag's 4 corners, ambiguity handled.

Pure computation (numpy + OpenCV's solver), no I/O: the ground-truth server and the SDK share it.

Pixel convention (the contract's, ``Vec2`` in ``proto/locar/v1/types.proto``): image coordinates are
measured from the *top-left corner* of the top-left pixel, so that pixel's centre is (0.5, 0.5) -- the
convention of ARKit intrinsics and of the AprilTag C detector. OpenCV puts that centre at (0, 0).
Corners and intrinsics given together in one convention give the same pose (the half-pixel shift
cancels); it matters when corners come from one convention and intrinsics from the other, e.g. an
image detected with OpenCV on the server against an app's intrinsics. :mod:`locar.groundtruth.detect`
therefore returns corners already shifted into the contract convention.

A planar square seen by a pinhole camera has two pose solutions (IPPE returns both): the true one and
its reflection about the line of sight. When both explain the corners about equally well (small or
distant or frontal tags) the check-in is *ambiguous*; it is then resolved by the node's VIO gravity
direction (VIO is gravity-aligned, so the camera's up vector is known independently of the tag) or by
its predicted position, and rejected when neither prior settles it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from locar.errors import LocarInputError
from locar.groundtruth.geometry import CV_FROM_ARKIT, matrix_to_quat, rotation_angle, tag_corners_in_tag_frame
from locar.groundtruth.tagmap import SurveyedTag

# Rejection reasons (stable strings: stored in the database and shown to users).
OK = "ok"
REASON_DEGENERATE = "degenerate_corners"
REASON_TOO_SMALL = "tag_too_small"
REASON_REPROJECTION = "reprojection_error"
REASON_AMBIGUOUS = "ambiguous"
REASON_OBLIQUE = "too_oblique"
REASON_TOO_FAR = "too_far"
REASON_INCONSISTENT_VIO = "inconsistent_with_vio"
REASON_NOT_DETECTED = "no_tag_detected"
REASON_UNKNOWN_TAG = "unknown_tag"
REASON_SOLVER = "solver_failed"

#: Focal lengths accepted, px: a phone camera's is 500-6000 px; a value of about 1 is a normalised focal
#: length given by mistake, and beyond these bounds the pose solver's arithmetic degenerates.
MIN_FOCAL_PX = 10.0
MAX_FOCAL_PX = 1.0e6

_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in the contract pixel convention (see module doc): focal lengths and principal
    point in pixels, image size in pixels (0 = unknown), OpenCV distortion coefficients (may be empty)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 0
    height: int = 0
    distortion: tuple[float, ...] = ()

    def validate(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise LocarInputError(f"intrinsics.{name}_px", f"must be finite, got {value}")
        if not (MIN_FOCAL_PX <= self.fx <= MAX_FOCAL_PX and MIN_FOCAL_PX <= self.fy <= MAX_FOCAL_PX):
            raise LocarInputError("intrinsics.fx_px", f"focal lengths must be within {MIN_FOCAL_PX:g}-{MAX_FOCAL_PX:g} px "
                                  f"(pixels, not normalised units), got {self.fx}, {self.fy}")
        if max(abs(self.cx), abs(self.cy)) > MAX_FOCAL_PX:
            raise LocarInputError("intrinsics.cx_px", f"the principal point must be within +-{MAX_FOCAL_PX:g} px, "
                                  f"got {self.cx}, {self.cy}")
        if self.width < 0 or self.height < 0:
            raise LocarInputError("intrinsics.width_px", "image size cannot be negative")
        if not all(math.isfinite(k) for k in self.distortion):
            raise LocarInputError("intrinsics.distortion", "coefficients must be finite")
        if len(self.distortion) not in (0, 4, 5, 8, 12, 14):
            raise LocarInputError("intrinsics.distortion", "OpenCV takes 4, 5, 8, 12 or 14 coefficients")

    def camera_matrix_opencv(self) -> np.ndarray:
        """(3,3) K in OpenCV's pixel-centre convention (principal point shifted by -0.5)."""
        return np.array([[self.fx, 0.0, self.cx - 0.5], [0.0, self.fy, self.cy - 0.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Thresholds:
    """When a check-in counts as high-confidence. Pixels are RMS over the 4 corners."""

    # Sub-pixel detections of a sharp tag fit to ~0.1 px; a single corner misplaced by 6-10 px (blur,
    # occlusion) still fits a tilted pose to ~1 px while moving the camera by 0.2-0.4 m at 1 m
    # (tests/groundtruth/test_solve.py), hence a tight bound.
    max_reprojection_error_px: float = 0.6
    # Accuracy follows the tag's size in the image: with 60+ px per side the camera position is good
    # to ~2 cm (p90), below 40 px to ~10 cm (`python3 -m locar.groundtruth.bench`, docs/servers.md).
    min_tag_side_px: float = 60.0
    # Corner noise below this is indistinguishable from zero when comparing the two IPPE solutions.
    reprojection_noise_floor_px: float = 0.3
    # Ambiguous when max(best error, floor) / second-best error exceeds this.
    max_ambiguity_ratio: float = 0.5
    # Angle between the tag normal and the ray to the camera.
    max_view_angle_deg: float = 75.0
    max_distance_m: float = 15.0
    # A solution must agree with the VIO gravity direction within this angle...
    gravity_tolerance_deg: float = 12.0
    # ...and beat the other solution by at least this margin to resolve an ambiguity.
    gravity_margin_deg: float = 4.0
    # Two solutions this close to each other make the ambiguity harmless (near-frontal views).
    candidates_agree_m: float = 0.03
    candidates_agree_deg: float = 2.0


@dataclass(frozen=True)
class PosePrior:
    """What else is known about the camera at the check-in instant.

    ``vio_rotation``: (3,3) camera (ARKit) -> VIO frame rotation; only its gravity direction is used,
    VIO frames being gravity-aligned with arbitrary yaw. ``predicted_position`` (3,) and
    ``predicted_rotation`` (3,3), building frame: e.g. the last check-in propagated with VIO, with
    1-sigma ``position_sigma_m`` / ``rotation_sigma_deg``.
    """

    vio_rotation: np.ndarray | None = None
    predicted_position: np.ndarray | None = None
    position_sigma_m: float = 0.5
    # (3,3) camera (ARKit) -> building frame, e.g. the VIO orientation mapped through the yaw found at
    # the node's previous check-in. Unlike gravity it also sees a flip about the vertical axis.
    predicted_rotation: np.ndarray | None = None
    rotation_sigma_deg: float = 5.0


@dataclass(frozen=True)
class PoseCandidate:
    """One IPPE solution: camera pose in the building frame (ARKit camera) and its RMS error (px)."""

    position: np.ndarray
    rotation: np.ndarray
    camera_from_tag_rotation: np.ndarray
    camera_from_tag_translation: np.ndarray
    reprojection_error_px: float

    @property
    def orientation(self) -> np.ndarray:
        return matrix_to_quat(self.rotation)


@dataclass(frozen=True)
class CheckInSolution:
    """The outcome of solving one check-in.

    ``accepted`` is True only for high-confidence solutions (``reason == "ok"``); otherwise ``reason``
    is one of the ``REASON_*`` codes and ``detail`` explains it. ``position`` (3,) m and ``rotation``
    (3,3) / ``orientation`` (qx,qy,qz,qw): the camera (ARKit convention) in the building frame, set
    whenever a pose could be computed, also for rejected check-ins (for diagnosis).
    """

    accepted: bool
    reason: str
    detail: str
    tag_id: int
    position: np.ndarray | None = None
    rotation: np.ndarray | None = None
    reprojection_error_px: float = math.nan
    alternative_error_px: float = math.nan
    ambiguity_ratio: float = math.nan
    ambiguous: bool = False
    resolved_by: str = ""
    tag_side_px: float = math.nan
    distance_m: float = math.nan
    view_angle_rad: float = math.nan
    candidates: tuple[PoseCandidate, ...] = field(default=())

    @property
    def orientation(self) -> np.ndarray | None:
        return None if self.rotation is None else matrix_to_quat(self.rotation)


def _reject(tag_id: int, reason: str, detail: str, **kwargs) -> CheckInSolution:
    return CheckInSolution(False, reason, detail, tag_id, **kwargs)


def validate_corners(corners_px: object, intrinsics: Intrinsics | None = None) -> np.ndarray:
    """(4,2) float corners or ``LocarInputError('corners_px', ...)``: shape, finiteness, image bounds."""
    try:
        corners = np.asarray(corners_px, dtype=float)
    except (TypeError, ValueError) as err:
        raise LocarInputError("corners_px", "expected 4 (x, y) pixel pairs") from err
    if corners.shape != (4, 2):
        raise LocarInputError("corners_px", f"expected 4 corners (x, y), got shape {corners.shape}")
    if not np.all(np.isfinite(corners)):
        raise LocarInputError("corners_px", "corners must be finite numbers (got NaN or inf)")
    if intrinsics is not None and intrinsics.width > 0 and intrinsics.height > 0:
        margin = 0.1 * max(intrinsics.width, intrinsics.height)
        inside = (
            (corners[:, 0] >= -margin)
            & (corners[:, 0] <= intrinsics.width + margin)
            & (corners[:, 1] >= -margin)
            & (corners[:, 1] <= intrinsics.height + margin)
        )
        if not np.all(inside):
            raise LocarInputError(
                "corners_px", f"corners lie outside the {intrinsics.width}x{intrinsics.height} image"
            )
    return corners


def _quad_is_convex_clockwise(corners: np.ndarray) -> tuple[bool, float]:
    """Whether TL, TR, BR, BL form a convex quad with consistent winding; also its area (px^2)."""
    edges = np.roll(corners, -1, axis=0) - corners
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    x, y = corners[:, 0], corners[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    # Image y points down, so TL -> TR -> BR -> BL of a tag seen from its front turns with cross > 0.
    return bool(np.all(cross > 0)), area


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _project_world(points_world: np.ndarray, position: np.ndarray, rotation: np.ndarray, k: np.ndarray, dist) -> np.ndarray:
    """(N,2) OpenCV-convention pixels of world points seen by an ARKit camera (camera -> world ``rotation``)."""
    import cv2

    r_cv_world = (rotation @ CV_FROM_ARKIT).T
    rvec, _ = cv2.Rodrigues(r_cv_world)
    tvec = -r_cv_world @ position
    projected, _ = cv2.projectPoints(points_world.reshape(-1, 1, 3), rvec, tvec, k, dist)
    return projected.reshape(-1, 2)


def refine_with_gravity(
    image_points_cv: np.ndarray, k: np.ndarray, dist, tag: SurveyedTag, vio_rotation: np.ndarray, start: PoseCandidate,
    iterations: int = 15,
) -> PoseCandidate:
    """Camera pose with its tilt fixed to VIO's gravity: 4 unknowns (yaw offset of the VIO frame, position).

    ``world_from_camera = R_y(yaw) @ vio_rotation`` (VIO frames are gravity-aligned, so they differ from
    the building frame by a yaw only); Gauss-Newton on the 8 corner residuals from ``start``. A frontal
    tag leaves its tilt weakly observed (both IPPE solutions sit a few degrees off either side of the
    truth); VIO measures that tilt directly. ``image_points_cv`` (4,2) in OpenCV's pixel convention.
    """
    vio_r = np.asarray(vio_rotation, float)
    r0 = start.rotation @ vio_r.T
    params = np.array([math.atan2(r0[0, 2] - r0[2, 0], r0[0, 0] + r0[2, 2]), *start.position])

    def residual(x: np.ndarray) -> np.ndarray:
        return (_project_world(tag.corners, x[1:], _yaw_matrix(x[0]) @ vio_r, k, dist) - image_points_cv).reshape(-1)

    steps = np.array([1e-6, 1e-6, 1e-6, 1e-6])
    for _ in range(iterations):
        r = residual(params)
        jac = np.column_stack([(residual(params + np.eye(4)[i] * steps[i]) - r) / steps[i] for i in range(4)])
        delta, *_ = np.linalg.lstsq(jac, -r, rcond=None)
        params = params + delta
        if np.abs(delta).max() < 1e-9:
            break
    rotation = _yaw_matrix(params[0]) @ vio_r
    r_final = residual(params)
    rms = float(np.sqrt(np.mean(np.sum(r_final.reshape(-1, 2) ** 2, axis=1))))
    camera_from_tag = rotation.T @ tag.rotation
    return PoseCandidate(params[1:].copy(), rotation, camera_from_tag, rotation.T @ (tag.position - params[1:]), rms)


def solve_check_in(
    corners_px: object,
    intrinsics: Intrinsics,
    tag: SurveyedTag,
    *,
    prior: PosePrior | None = None,
    thresholds: Thresholds = Thresholds(),
) -> CheckInSolution:
    """Solve the camera pose of one check-in and decide whether it is high-confidence.

    ``corners_px``: (4,2) pixel corners of ``tag``'s black square in LocAR order (TL, TR, BR, BL as
    printed), contract pixel convention. Raises ``LocarInputError`` for malformed input (wrong shape,
    NaN, bad intrinsics); every other problem is a rejected :class:`CheckInSolution`.
    """
    import cv2  # OpenCV is heavy; the SDK imports this module without needing it at import time.

    intrinsics.validate()
    corners = validate_corners(corners_px, intrinsics)
    sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    side_px = float(sides.min())
    convex, area = _quad_is_convex_clockwise(corners)
    if not convex or area < 1.0:
        return _reject(tag.id, REASON_DEGENERATE, "corners do not form a convex quad in TL, TR, BR, BL order",
                       tag_side_px=side_px)
    if side_px < thresholds.min_tag_side_px:
        return _reject(
            tag.id, REASON_TOO_SMALL,
            f"tag side is {side_px:.1f} px, below {thresholds.min_tag_side_px:.0f} px: move closer",
            tag_side_px=side_px,
        )

    object_points = tag_corners_in_tag_frame(tag.size_m)
    image_points = (corners - 0.5).reshape(4, 1, 2)  # contract -> OpenCV pixel convention
    k = intrinsics.camera_matrix_opencv()
    dist = np.asarray(intrinsics.distortion, float) if intrinsics.distortion else None
    try:
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            object_points, image_points, k, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
    except cv2.error as err:
        return _reject(tag.id, REASON_SOLVER, f"IPPE failed: {err}", tag_side_px=side_px)
    if count < 1:
        return _reject(tag.id, REASON_SOLVER, "IPPE found no solution", tag_side_px=side_px)

    candidates = []
    for i in range(count):
        r_cv_tag, _ = cv2.Rodrigues(rvecs[i])
        t_cv_tag = np.asarray(tvecs[i], float).reshape(3)
        if t_cv_tag[2] <= 0:
            continue  # tag behind the camera: not a physical solution
        world_from_cv = tag.rotation @ r_cv_tag.T
        position = tag.position - world_from_cv @ t_cv_tag
        candidates.append(
            PoseCandidate(
                position=position,
                rotation=world_from_cv @ CV_FROM_ARKIT,
                camera_from_tag_rotation=CV_FROM_ARKIT @ r_cv_tag,
                camera_from_tag_translation=CV_FROM_ARKIT @ t_cv_tag,
                reprojection_error_px=float(np.asarray(errors).reshape(-1)[i]),
            )
        )
    if not candidates:
        return _reject(tag.id, REASON_SOLVER, "no solution puts the tag in front of the camera", tag_side_px=side_px)
    candidates.sort(key=lambda c: c.reprojection_error_px)
    best = candidates[0]
    alternative = candidates[1] if len(candidates) > 1 else None
    e1 = best.reprojection_error_px
    e2 = alternative.reprojection_error_px if alternative is not None else math.inf
    ratio = max(e1, thresholds.reprojection_noise_floor_px) / e2 if e2 > 0 else 1.0
    ambiguous = alternative is not None and ratio > thresholds.max_ambiguity_ratio

    chosen, resolved_by = best, "reprojection"
    gravity_angles: list[float] = []
    if prior is not None and prior.vio_rotation is not None:
        up_vio = np.asarray(prior.vio_rotation, float).T @ _UP
        gravity_angles = [
            float(np.arccos(np.clip(np.dot(c.rotation.T @ _UP, up_vio), -1.0, 1.0))) for c in candidates
        ]
    tol = math.radians(thresholds.gravity_tolerance_deg)
    margin = math.radians(thresholds.gravity_margin_deg)
    if ambiguous:
        resolved_by = ""
        other = candidates[1]
        if (
            np.linalg.norm(best.position - other.position) <= thresholds.candidates_agree_m
            and rotation_angle(best.rotation, other.rotation) <= math.radians(thresholds.candidates_agree_deg)
        ):
            resolved_by = "candidates_agree"
        if not resolved_by and len(gravity_angles) == 2:
            order = np.argsort(gravity_angles)
            if gravity_angles[order[0]] <= tol and gravity_angles[order[1]] - gravity_angles[order[0]] >= margin:
                chosen, resolved_by = candidates[int(order[0])], "vio_gravity"
            elif gravity_angles[order[0]] <= tol:
                # Both tilts agree with gravity (a near-frontal view): solve again with VIO's tilt fixed,
                # from both solutions. Gravity settles a flip about a horizontal axis, not one about the
                # vertical: if the two constrained fits still differ and fit alike, it stays ambiguous.
                refined = sorted(
                    (refine_with_gravity(image_points.reshape(4, 2), k, dist, tag, prior.vio_rotation, c) for c in candidates),
                    key=lambda c: c.reprojection_error_px,
                )
                r1, r2 = refined[0], refined[-1]
                same = (np.linalg.norm(r1.position - r2.position) <= thresholds.candidates_agree_m
                        and rotation_angle(r1.rotation, r2.rotation) <= math.radians(thresholds.candidates_agree_deg))
                distinct = r2.reprojection_error_px > 0 and (
                    max(r1.reprojection_error_px, thresholds.reprojection_noise_floor_px) / r2.reprojection_error_px
                    <= thresholds.max_ambiguity_ratio
                )
                # The constrained fit also absorbs VIO's own tilt error (~0.5 deg moves the corners by
                # a few tenths of a pixel after re-fitting), hence the looser bound.
                if (same or distinct) and r1.reprojection_error_px <= 2.0 * thresholds.max_reprojection_error_px:
                    chosen, resolved_by = r1, "vio_gravity_refined"
        if not resolved_by and prior is not None and prior.predicted_rotation is not None:
            a = [rotation_angle(c.rotation, np.asarray(prior.predicted_rotation, float)) for c in candidates]
            order = np.argsort(a)
            if a[order[1]] - a[order[0]] >= 2.0 * math.radians(prior.rotation_sigma_deg):
                chosen, resolved_by = candidates[int(order[0])], "predicted_rotation"
        if not resolved_by and prior is not None and prior.predicted_position is not None:
            d = [float(np.linalg.norm(c.position - np.asarray(prior.predicted_position, float))) for c in candidates]
            order = np.argsort(d)
            if d[order[1]] - d[order[0]] >= 2.0 * prior.position_sigma_m:
                chosen, resolved_by = candidates[int(order[0])], "predicted_position"

    to_camera = chosen.position - tag.position
    distance = float(np.linalg.norm(to_camera))
    view_angle = float(np.arccos(np.clip(np.dot(to_camera / distance, tag.normal), -1.0, 1.0)))
    # e1 stays IPPE's unconstrained fit: it measures the detection, whatever prior picked the pose.
    refined_pose = not any(chosen is c for c in candidates)
    common = dict(
        position=chosen.position,
        rotation=chosen.rotation,
        reprojection_error_px=e1,
        alternative_error_px=e2,
        ambiguity_ratio=ratio,
        ambiguous=ambiguous,
        resolved_by=resolved_by,
        tag_side_px=side_px,
        distance_m=distance,
        view_angle_rad=view_angle,
        candidates=tuple(candidates),
    )
    if e1 > thresholds.max_reprojection_error_px:
        return _reject(
            tag.id, REASON_REPROJECTION,
            f"reprojection error {e1:.2f} px exceeds {thresholds.max_reprojection_error_px:.2f} px "
            "(wrong tag size, wrong intrinsics or a misdetection)",
            **common,
        )
    if ambiguous and not resolved_by:
        return _reject(
            tag.id, REASON_AMBIGUOUS,
            f"both pose solutions fit ({e1:.2f} vs {e2:.2f} px) and no VIO prior settles it: "
            "view the tag from closer or more obliquely",
            **common,
        )
    if gravity_angles:
        chosen_angle = 0.0 if refined_pose else gravity_angles[next(i for i, c in enumerate(candidates) if c is chosen)]
        if chosen_angle > 2.0 * tol:
            return _reject(
                tag.id, REASON_INCONSISTENT_VIO,
                f"camera tilt disagrees with VIO gravity by {math.degrees(chosen_angle):.1f} deg",
                **common,
            )
    if view_angle > math.radians(thresholds.max_view_angle_deg):
        return _reject(
            tag.id, REASON_OBLIQUE,
            f"tag seen {math.degrees(view_angle):.0f} deg off its normal (max {thresholds.max_view_angle_deg:.0f})",
            **common,
        )
    if distance > thresholds.max_distance_m:
        return _reject(tag.id, REASON_TOO_FAR, f"camera {distance:.1f} m from the tag", **common)
    return CheckInSolution(True, OK, "", tag.id, **common)


def solve_from_camera_pose(
    camera_from_tag_rotation: np.ndarray,
    camera_from_tag_translation: np.ndarray,
    tag: SurveyedTag,
    *,
    thresholds: Thresholds = Thresholds(),
) -> CheckInSolution:
    """World camera pose from an app-solved tag pose (ARKit camera convention).

    ``camera_from_tag_rotation`` (3,3) and ``camera_from_tag_translation`` (3,) m map tag-frame points
    into the ARKit camera frame. Without corners nothing can be said about reprojection or ambiguity;
    only geometry (tag in front of the camera, distance, view angle) is checked.
    """
    r = np.asarray(camera_from_tag_rotation, float)
    t = np.asarray(camera_from_tag_translation, float).reshape(3)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.all(np.isfinite(t)):
        raise LocarInputError("camera_from_tag", "must be a finite pose")
    if abs(np.linalg.det(r) - 1.0) > 1e-3 or np.abs(r.T @ r - np.eye(3)).max() > 1e-3:
        raise LocarInputError("camera_from_tag.orientation", "not a rotation (quaternion norm must be 1)")
    if t[2] >= 0:
        return _reject(tag.id, REASON_SOLVER, "the tag is behind the camera (ARKit cameras look along -z)")
    world_from_camera = tag.rotation @ r.T
    position = tag.position - world_from_camera @ t
    to_camera = position - tag.position
    distance = float(np.linalg.norm(to_camera))
    view_angle = float(np.arccos(np.clip(np.dot(to_camera / distance, tag.normal), -1.0, 1.0)))
    common = dict(position=position, rotation=world_from_camera, distance_m=distance, view_angle_rad=view_angle,
                  resolved_by="app")
    if view_angle > math.radians(thresholds.max_view_angle_deg):
        return _reject(tag.id, REASON_OBLIQUE, f"tag seen {math.degrees(view_angle):.0f} deg off its normal", **common)
    if distance > thresholds.max_distance_m:
        return _reject(tag.id, REASON_TOO_FAR, f"camera {distance:.1f} m from the tag", **common)
    return CheckInSolution(True, OK, "", tag.id, **common)


def pose_error(position_a, rotation_a, position_b, rotation_b) -> tuple[float, float]:
    """(position error m, rotation error rad) between two poses; a test and diagnostics helper."""
    return float(np.linalg.norm(np.asarray(position_a) - np.asarray(position_b))), rotation_angle(rotation_a, rotation_b)
