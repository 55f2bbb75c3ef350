"""Team fusion: a display's estimate of a target combined with its teammates' estimates.

Every display runs its own filter on nearly the same ranges and VIO, and each filter commits to one
history of resampling and re-seeding: two filters fed the same data disagree by about half their error
(docs/estimator.md section 12, "Monte Carlo variance and ensembles"). The teammates' filters are such
independent runs, already paid for. So every display publishes its filter's own estimates (the
``PeerEstimate`` messages of the contract) and combines, for each target ``k``:

- its own display-to-``k`` vector;
- from ``k`` itself: ``k``'s estimate of the display ``i`` gives the alignment ``T_ki`` of the two VIO
  frames (``x_k = R_y(yaw) x_i + translation``), so ``k`` sits at ``T_ki^-1 (v_k)``, ``v_k`` being
  ``k``'s current VIO position;
- from every other teammate ``j`` that estimates both: ``T_ji^-1 T_jk (v_k)`` (a static ``k`` has no
  VIO frame: ``T_ji^-1`` of its estimated position).

The candidates are averaged with weights ``1 / (trace(cov) + floor)``; a candidate's covariance is that
of the estimates it is built from, plus the lateral error its yaw spread makes at its length.

Output only: fused vectors never enter a filter, and a display publishes its filter's own estimates,
never fused ones, so nothing is counted twice and no teammate's error feeds back into a filter.
An alignment changes as slowly as the VIO drifts, so a teammate's estimate a second old still holds;
older ones than ``max_age_s`` are not used.

Pure numerics: no I/O, no clocks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from locar.core.estimate import PeerEstimate


@dataclass(frozen=True)
class FrameAlignment:
    """Where a target's VIO frame sits in an estimating display's VIO frame, read from one estimate:
    ``x_display = R_y(yaw) x_target + translation``. For a static target (no frame) ``yaw`` is 0 and
    ``translation`` its position. ``covariance`` (3, 3) is that of the display-to-target vector,
    ``yaw_spread`` rad the yaw offset's; ``t`` s the estimate's time."""

    t: float
    yaw: float
    translation: np.ndarray
    covariance: np.ndarray
    yaw_spread: float
    static: bool

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(3,) a point of the target's VIO frame in the estimating display's."""
        return _rot_y(self.yaw) @ x + self.translation

    def invert_point(self, x: np.ndarray) -> np.ndarray:
        """(3,) a point of the estimating display's VIO frame in the target's."""
        return _rot_y(self.yaw).T @ (x - self.translation)


def _rot_y(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))


def alignment_of(estimate: PeerEstimate, static: bool) -> FrameAlignment | None:
    """The frame alignment a published estimate implies (``static``: the target is a static tag, as the
    receiver knows it), or None when it cannot say: a mobile target's estimate without the target VIO
    position it was made at, or a non-finite value."""
    position = np.asarray(estimate.position, dtype=np.float64)
    covariance = np.asarray(estimate.covariance, dtype=np.float64)
    if position.shape != (3,) or covariance.shape != (3, 3):
        return None
    if not (np.isfinite(position).all() and np.isfinite(covariance).all()
            and math.isfinite(estimate.yaw_offset) and math.isfinite(estimate.yaw_spread)):
        return None
    if static:
        return FrameAlignment(float(estimate.t), 0.0, position.copy(), covariance, 0.0, True)
    if estimate.target_vio_position is None:
        return None
    target_vio = np.asarray(estimate.target_vio_position, dtype=np.float64)
    if target_vio.shape != (3,) or not np.isfinite(target_vio).all():
        return None
    yaw = float(estimate.yaw_offset)
    translation = position - _rot_y(yaw) @ target_vio
    return FrameAlignment(float(estimate.t), yaw, translation, covariance, float(estimate.yaw_spread), False)


@dataclass(frozen=True)
class FusedVector:
    """The fused display-to-target vector (3,) in the display's VIO frame, its covariance (3, 3) (the
    weighted spread of the candidates included), the fused yaw offset (rad; None for a static target)
    and how many estimates went in (1: the display's own alone)."""

    vector: np.ndarray
    covariance: np.ndarray
    yaw_offset: float | None
    sources: int


def _lateral_covariance(vector: np.ndarray, yaw_spread: float) -> np.ndarray:
    """Covariance (3, 3) a yaw error of ``yaw_spread`` rad makes at the end of ``vector``: across it,
    horizontally, ``yaw_spread`` times its horizontal length."""
    across = np.array((vector[2], 0.0, -vector[0]))
    return (yaw_spread * yaw_spread) * np.outer(across, across)


def team_candidates(
    display_vio: np.ndarray,
    target_vio: np.ndarray | None,
    of_display: Mapping[str, FrameAlignment],
    of_target: Mapping[str, FrameAlignment],
    target: str,
) -> list[tuple[np.ndarray, np.ndarray, float | None]]:
    """The teammates' display-to-target vectors, each ``(vector, covariance, yaw_offset)``.

    display_vio: (3,) the display's current VIO position; target_vio: (3,) the target's (None for a
    static target); of_display: teammate -> its alignment of the display; of_target: teammate -> its
    alignment of the target (the target's own entry, if any, is ignored: it does not estimate itself).
    """
    out = []
    for teammate, toward_display in of_display.items():
        rot_back = _rot_y(toward_display.yaw).T
        if teammate == target:
            if target_vio is None:
                continue
            # The target's own estimate of the display: invert it at the target's current position.
            vector = toward_display.invert_point(target_vio) - display_vio
            covariance = rot_back @ toward_display.covariance @ rot_back.T
            yaw = -toward_display.yaw
        else:
            toward_target = of_target.get(teammate)
            if toward_target is None or toward_target.static != (target_vio is None):
                continue
            in_teammate = toward_target.translation if target_vio is None else toward_target.apply(target_vio)
            vector = toward_display.invert_point(in_teammate) - display_vio
            covariance = rot_back @ (toward_display.covariance + toward_target.covariance) @ rot_back.T
            yaw = None if target_vio is None else toward_target.yaw - toward_display.yaw
        covariance = covariance + _lateral_covariance(vector, toward_display.yaw_spread)
        out.append((vector, covariance, yaw))
    return out


def fuse_vectors(
    candidates: list[tuple[np.ndarray, np.ndarray, float | None]], floor_m2: float
) -> FusedVector:
    """Weighted mean of candidate ``(vector, covariance, yaw)`` triples (the display's own first), with
    weights ``1 / (trace(covariance) + floor_m2)``. The covariance returned is the weighted mixture's:
    the candidates' covariances plus their spread about the mean."""
    vectors = np.array([c[0] for c in candidates], dtype=np.float64)
    covariances = np.array([c[1] for c in candidates], dtype=np.float64)
    weights = 1.0 / (np.trace(covariances, axis1=1, axis2=2) + floor_m2)
    weights /= weights.sum()
    mean = weights @ vectors
    spread = vectors - mean
    covariance = np.einsum("n,nij->ij", weights, covariances) + np.einsum("n,ni,nj->ij", weights, spread, spread)
    yaws = [c[2] for c in candidates]
    if any(y is None for y in yaws):
        yaw = None
    else:
        yaw = math.atan2(float(weights @ np.sin(yaws)), float(weights @ np.cos(yaws)))
    return FusedVector(mean, covariance, yaw, len(candidates))


class TeamViews:
    """The newest frame alignment each teammate published per target: what a display fuses from."""

    def __init__(self) -> None:
        self._views: dict[str, dict[str, FrameAlignment]] = {}

    def __len__(self) -> int:
        return len(self._views)

    def __contains__(self, teammate: str) -> bool:
        return teammate in self._views

    def targets_of(self, teammate: str) -> int:
        return len(self._views.get(teammate, ()))

    def digest(self) -> str:
        """Every held alignment, as text: equal digests mean equal views (for state checks in tests)."""
        return repr([(teammate, target, a.t, a.yaw, a.translation.tolist(), a.covariance.tolist(), a.yaw_spread)
                     for teammate, held in sorted(self._views.items()) for target, a in sorted(held.items())])

    def newest(self, teammate: str, target: str) -> FrameAlignment | None:
        return self._views.get(teammate, {}).get(target)

    def offer(self, teammate: str, target: str, alignment: FrameAlignment) -> bool:
        """Keep ``alignment`` unless the one held for (teammate, target) is as new or newer (False)."""
        held = self._views.setdefault(teammate, {})
        previous = held.get(target)
        if previous is not None and alignment.t <= previous.t:
            return False
        held[target] = alignment
        return True

    def toward(self, display: str, target: str, t: float, max_age_s: float
               ) -> tuple[dict[str, FrameAlignment], dict[str, FrameAlignment]]:
        """Per teammate, its alignment of ``display`` and of ``target``, each no older than ``max_age_s``
        at time ``t`` (teammates without a fresh view of the display are left out of both)."""
        of_display, of_target = {}, {}
        for teammate, held in self._views.items():
            toward_display = held.get(display)
            if toward_display is None or t - toward_display.t > max_age_s:
                continue
            of_display[teammate] = toward_display
            toward_target = held.get(target)
            if toward_target is not None and t - toward_target.t <= max_age_s:
                of_target[teammate] = toward_target
        return of_display, of_target


def fuse_estimate(
    own: PeerEstimate,
    display: str,
    display_vio: np.ndarray,
    display_rotation: np.ndarray | None,
    static: bool,
    views: TeamViews,
    max_age_s: float,
    floor_m2: float,
) -> PeerEstimate:
    """The display's own estimate fused with its teammates' views (``own`` itself when none applies).

    display_vio: (3,) the display's VIO position at ``own.t`` (the one ``own.position`` was made with);
    display_rotation: (3, 3) its device-to-VIO orientation, for the camera-frame position (None: none);
    static: the target is a static tag."""
    of_display, of_target = views.toward(display, own.target, own.t, max_age_s)
    if not of_display:
        return own
    candidates = team_candidates(display_vio, None if static else own.target_vio_position, of_display,
                                 of_target, own.target)
    if not candidates:
        return own
    own_vector = np.asarray(own.position, dtype=np.float64) - display_vio
    fused = fuse_vectors([(own_vector, np.asarray(own.covariance, dtype=np.float64),
                           None if static else own.yaw_offset), *candidates], floor_m2)
    camera = None
    if own.position_camera is not None and display_rotation is not None:
        camera = display_rotation.T @ fused.vector
    yaw = own.yaw_offset if fused.yaw_offset is None else math.remainder(fused.yaw_offset, 2.0 * math.pi)
    return dataclasses.replace(own, position=display_vio + fused.vector, covariance=fused.covariance,
                               position_camera=camera, yaw_offset=yaw, sources=fused.sources)
