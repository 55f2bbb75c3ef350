"""Ground truth from AprilTag check-ins: surveyed tag maps, tag detection, camera pose solving.

Pure computation (no network, no database) shared by the ground-truth server (``locar_server``) and
SDK users. OpenCV is imported lazily inside the functions that need it.
"""

from locar.groundtruth.solve import (
    CheckInSolution,
    Intrinsics,
    PosePrior,
    Thresholds,
    solve_check_in,
    solve_from_camera_pose,
)
from locar.groundtruth.tagmap import SurveyedTag, TagMap, load_tag_map, parse_tag_map

__all__ = [
    "CheckInSolution",
    "Intrinsics",
    "PosePrior",
    "SurveyedTag",
    "TagMap",
    "Thresholds",
    "load_tag_map",
    "parse_tag_map",
    "solve_check_in",
    "solve_from_camera_pose",
]
