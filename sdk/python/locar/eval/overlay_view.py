"""What a user would see: one display's camera view with its teammates drawn by a method's estimates.

The report's ``overlay_view.png`` picks the (display, ground-truth instant) with the most teammates truly
in the camera's field of view (latest on ties), projects
every teammate's *estimated* position with the display's true camera pose (markers / edge arrows from
:mod:`locar.overlay`) and the *true* position as a white cross, on a plain backdrop of the default
iPad-class camera (design.md 4) scaled to 960 x 720.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from locar.overlay import Intrinsics, project, render_overlays

OVERLAY_VIEW_FILE = "overlay_view.png"


def _backdrop(height: int, width: int) -> np.ndarray:
    # a floor/ceiling gradient split at the horizon, so the picture reads as a camera view
    img = np.zeros((height, width, 3), np.uint8)
    rows = np.linspace(0.0, 1.0, height)[:, None]
    img[..., 0] = (60 + 60 * rows).astype(np.uint8)
    img[..., 1] = (55 + 50 * rows).astype(np.uint8)
    img[..., 2] = (50 + 40 * rows).astype(np.uint8)
    img[height // 2 - 1 : height // 2 + 1] = (110, 110, 110)
    return img


def write_overlay_view(result, out_dir: str | Path, method: str = "locar") -> Path | None:
    """Render ``overlay_view.png`` for ``method`` (None when it has no estimate at that instant)."""
    import cv2

    if method not in result.methods:
        return None
    plan = result.plan
    est = result.methods[method].run.est_cam
    k = Intrinsics()
    valid = np.flatnonzero(np.all(np.isfinite(est), axis=1))
    if valid.size == 0:
        return None
    # teammates truly in view (in front of the camera and inside the image), per (display, instant)
    depth = -plan.true_cam[valid, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.cx + k.fx * plan.true_cam[valid, 0] / depth
        v = k.cy - k.fy * plan.true_cam[valid, 1] / depth
    in_view = (depth > 0) & (u >= 0) & (u < k.width_px) & (v >= 0) & (v < k.height_px)
    groups: dict[tuple[str, float], list[int]] = {}
    for r, seen in zip(valid.tolist(), in_view.tolist()):
        groups.setdefault((str(plan.display[r]), float(plan.t[r])), []).append(r)
    score = {g: sum(in_view[np.searchsorted(valid, rs)]) for g, rs in groups.items()}
    display, t_last = max(groups, key=lambda g: (score[g], g[1]))
    rows = np.array(groups[(display, t_last)])
    width, height = 960, 720
    ring = result.methods[method].metrics.error_stats.median
    ring = 0.5 if ring is None or not math.isfinite(ring) else float(ring)
    overlays = [(str(plan.target[r]), est[r], ring) for r in rows]
    img = render_overlays(_backdrop(height, width), overlays, k)
    sx, sy = width / k.width_px, height / k.height_px
    for r in rows:
        u, v, depth = project(plan.true_cam[r], k)
        if depth > 0 and 0 <= u < k.width_px and 0 <= v < k.height_px:
            c = (int(u * sx), int(v * sy))
            cv2.drawMarker(img, c, (255, 255, 255), cv2.MARKER_CROSS, 18, 2, cv2.LINE_AA)
    caption = f"{display}'s view at t = {t_last - plan.start_time:.0f} s: {method} estimates (ring = median error), truth = white cross"
    cv2.putText(img, caption, (10, height - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    path = Path(out_dir) / OVERLAY_VIEW_FILE
    cv2.imwrite(str(path), img)
    return path
