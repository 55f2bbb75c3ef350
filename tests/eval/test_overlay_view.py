"""The report's overlay view: a display's camera view with teammates drawn where a method puts them."""

import cv2
import numpy as np

from eval_synthetic import make_recording
from locar.eval.overlay_view import write_overlay_view
from locar.eval.report import write_report
from locar.eval.runner import evaluate


def test_overlay_view_draws_the_estimates_of_the_chosen_method(tmp_path):
    rec = make_recording(mobile=3, static=1, beacons=0, duration_s=60.0)
    result = evaluate(rec, "vio-only")
    assert write_overlay_view(result, tmp_path, method="locar") is None  # not evaluated: no picture
    path = write_overlay_view(result, tmp_path, method="vio-only")
    img = cv2.imread(str(path))
    assert img.shape == (720, 960, 3)
    # markers (green dots) or edge arrows (orange) were drawn over the grey backdrop
    bgr = img.reshape(-1, 3).astype(int)
    green = (bgr[:, 1] > 200) & (bgr[:, 0] < 80) & (bgr[:, 2] < 80)
    orange = (bgr[:, 2] > 200) & (bgr[:, 1] > 90) & (bgr[:, 0] < 60)
    assert green.sum() + orange.sum() > 50
    assert "overlay_view.png" in {p.name for p in write_report(result, tmp_path / "rep")}
