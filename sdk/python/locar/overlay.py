"""Overlay math: where a teammate appears on the display, and drawing it.

Frames: the display's *camera frame* is ARKit's — x to the right of the screen, y up, z out of the
screen toward the viewer, so the camera looks along -z. A teammate's position in that frame is
``V_D = D_O^-1 V_O`` (paper section 3.4, what ``RelativeLocalizer.relative_to_display`` returns).
Pixels: u to the right, v down, origin at the top-left corner of the image, principal point
(cx, cy). Pure numpy; OpenCV is imported only by :func:`render_overlays`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from locar.errors import LocarInputError

# iPad-class default camera (design.md 4): f_x = 1600 px on a 1920 px wide image.
DEFAULT_FX_PX = 1600.0
DEFAULT_WIDTH_PX = 1920


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``width_px`` x ``height_px`` is the image size."""

    fx: float = DEFAULT_FX_PX
    fy: float = DEFAULT_FX_PX
    cx: float = DEFAULT_WIDTH_PX / 2
    cy: float = 1440 / 2
    width_px: int = DEFAULT_WIDTH_PX
    height_px: int = 1440

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value) or (name in ("fx", "fy") and value <= 0):
                raise LocarInputError(name, f"must be a finite{' positive' if name in ('fx', 'fy') else ''} number, got {value}")
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise LocarInputError(name, f"image size must be a finite positive number, got {value}")

    def matrix(self) -> np.ndarray:
        """The 3x3 K of OpenCV's convention (camera looking along +z, y down)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def _as_point(p, field: str) -> np.ndarray:
    try:
        arr = np.asarray(p, dtype=float)
    except (TypeError, ValueError) as err:
        raise LocarInputError(field, f"must be 3 finite numbers (metres, camera frame), got {p!r}") from err
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise LocarInputError(field, f"must be 3 finite numbers (metres, camera frame), got {p!r}")
    return arr


def project(p_camera_m, intrinsics: Intrinsics) -> tuple[float, float, float]:
    """Pixel (u, v) of a camera-frame point and its depth in front of the camera (m).

    ``depth <= 0`` means the point is behind the camera plane; u, v are then NaN.
    """
    p = _as_point(p_camera_m, "p_camera_m")
    depth = -p[2]
    if depth <= 1e-9:
        return float("nan"), float("nan"), float(depth)
    u = intrinsics.cx + intrinsics.fx * p[0] / depth
    v = intrinsics.cy - intrinsics.fy * p[1] / depth
    return float(u), float(v), float(depth)


@dataclass(frozen=True)
class Placement:
    """Where to draw a teammate.

    ``on_screen``: a marker at (u, v). Otherwise an edge arrow at (u, v) on the screen border (inset by
    the margin), pointing along ``arrow_angle_rad`` (0 = right, pi/2 = up on screen, counter-clockwise).
    ``distance_m`` is the 3D distance from the camera.
    """

    on_screen: bool
    u: float
    v: float
    arrow_angle_rad: float | None
    distance_m: float


def place(p_camera_m, intrinsics: Intrinsics, *, margin_px: float = 32.0) -> Placement:
    """Marker when the teammate projects inside the image (minus ``margin_px``), edge arrow otherwise.

    The margin is capped at half the image size, so the arrow always lands inside the image.
    """
    p = _as_point(p_camera_m, "p_camera_m")
    try:
        margin = float(margin_px)
    except (TypeError, ValueError) as err:
        raise LocarInputError("margin_px", f"must be a finite number >= 0 (pixels), got {margin_px!r}") from err
    if not math.isfinite(margin) or margin < 0:
        raise LocarInputError("margin_px", f"must be a finite number >= 0 (pixels), got {margin_px!r}")
    distance = float(np.linalg.norm(p))
    u, v, depth = project(p, intrinsics)
    margin_u = min(margin, intrinsics.width_px / 2)
    margin_v = min(margin, intrinsics.height_px / 2)
    lo_u, hi_u = margin_u, intrinsics.width_px - margin_u
    lo_v, hi_v = margin_v, intrinsics.height_px - margin_v
    if depth > 0 and lo_u <= u <= hi_u and lo_v <= v <= hi_v:
        return Placement(True, u, v, None, distance)
    # Direction on screen toward the teammate: the lateral components (x right, y up) of the camera-frame
    # point. This is continuous as the point moves behind the camera, where the projection flips.
    dx, dy = p[0], p[1]
    if abs(dx) < 1e-12 and abs(dy) < 1e-12:
        dx = 1.0  # directly behind: any edge will do; pick the right one deterministically
    angle = math.atan2(dy, dx)
    # Walk from the principal point along the direction (screen v grows downward) to the inset border;
    # from the image centre if the principal point lies outside the inset image.
    ox, oy = intrinsics.cx, intrinsics.cy
    if not (lo_u <= ox <= hi_u and lo_v <= oy <= hi_v):
        ox, oy = intrinsics.width_px / 2, intrinsics.height_px / 2
    ux, uy = math.cos(angle), -math.sin(angle)
    candidates = []
    if ux > 1e-12:
        candidates.append((hi_u - ox) / ux)
    if ux < -1e-12:
        candidates.append((lo_u - ox) / ux)
    if uy > 1e-12:
        candidates.append((hi_v - oy) / uy)
    if uy < -1e-12:
        candidates.append((lo_v - oy) / uy)
    s = min(c for c in candidates if c >= 0)
    return Placement(False, ox + s * ux, oy + s * uy, angle, distance)


def display_proportional_error(est_camera_m, true_camera_m, *, fx_px: float = DEFAULT_FX_PX, width_px: float = DEFAULT_WIDTH_PX) -> float:
    """DPE (design.md 4): with the camera turned to look straight at the true target, the estimate's
    lateral error over its depth, as a fraction of the screen width.

    e = est - true in that camera frame; ``DPE = ||(e_x, e_y)|| / |dist + e_z| * f_x / H_x``.
    """
    est = _as_point(est_camera_m, "est_camera_m")
    true = _as_point(true_camera_m, "true_camera_m")
    dist = float(np.linalg.norm(true))
    if dist < 1e-9:
        raise LocarInputError("true_camera_m", "target coincides with the camera; DPE is undefined")
    # Camera frame looking at the target: -z' along the target direction, y' as close to up as possible.
    back = -true / dist
    up_hint = np.array([0.0, 1.0, 0.0]) if abs(back[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    right = np.cross(up_hint, back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    e = est - true
    ex, ey = float(e @ right), float(e @ up)
    # eps_z is the error along the viewing direction, positive away from the camera, so that
    # |dist + eps_z| is the estimate's depth and the ratio is its on-screen offset (the paper's
    # frame has z into the scene; in ARKit's frame +z points back at the viewer, hence the sign).
    eps_z = -float(e @ back)
    denom = abs(dist + eps_z)
    if denom < 1e-9:
        return float("inf")
    return math.hypot(ex, ey) / denom * fx_px / width_px


def render_overlays(image: np.ndarray, overlays, intrinsics: Intrinsics, *, margin_px: float = 32.0) -> np.ndarray:
    """Draw teammates onto a BGR image (a copy is returned).

    ``overlays``: iterable of ``(label, p_camera_m, sigma_m)``; a marker with name and distance and a
    circle whose radius shows ``sigma_m`` at that depth, or an edge arrow for teammates out of view.
    """
    import cv2

    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.shape[0] == 0 or image.shape[1] == 0:
        shape = getattr(image, "shape", None)
        raise LocarInputError("image", f"must be a non-empty H x W (x 3) image array, got shape {shape}")
    out = image.copy()
    scale_x = out.shape[1] / intrinsics.width_px
    scale_y = out.shape[0] / intrinsics.height_px
    # A ring (2 px, anti-aliased) wider than the image diagonal, centred inside it, draws nothing: cap
    # radii there so cv2 gets a C int.
    max_radius = math.hypot(out.shape[0], out.shape[1]) + 16
    for index, (label, p_cam, sigma_m) in enumerate(overlays):
        try:
            sigma = float(sigma_m)
        except (TypeError, ValueError) as err:
            raise LocarInputError(f"overlays[{index}].sigma_m", f"must be a finite number >= 0 (metres), got {sigma_m!r}") from err
        if not math.isfinite(sigma) or sigma < 0:
            raise LocarInputError(f"overlays[{index}].sigma_m", f"must be a finite number >= 0 (metres), got {sigma_m!r}")
        pl = place(p_cam, intrinsics, margin_px=margin_px)
        center = (int(round(pl.u * scale_x)), int(round(pl.v * scale_y)))
        text = f"{label} {pl.distance_m:.1f} m"
        if pl.on_screen:
            depth = max(-float(np.asarray(p_cam)[2]), 0.1)
            radius = max(6, int(min(intrinsics.fx * sigma / depth * scale_x, max_radius)))
            cv2.circle(out, center, radius, (0, 200, 255), 2, cv2.LINE_AA)
            cv2.circle(out, center, 5, (0, 255, 0), -1, cv2.LINE_AA)
            cv2.putText(out, text, (center[0] + 8, center[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        else:
            assert pl.arrow_angle_rad is not None
            tip = center
            back = (
                int(round(tip[0] - 40 * math.cos(pl.arrow_angle_rad))),
                int(round(tip[1] + 40 * math.sin(pl.arrow_angle_rad))),
            )
            cv2.arrowedLine(out, back, tip, (0, 128, 255), 3, cv2.LINE_AA, tipLength=0.4)
            cv2.putText(out, text, (min(back[0], out.shape[1] - 160), min(max(back[1], 20), out.shape[0] - 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out
