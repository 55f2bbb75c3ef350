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
of the estimates it is built from, plus the lateral error its yaw spread makes at its length. Fewer than
``min_teammates`` teammates' candidates (``FilterConfig.team_fusion_min_teammates``, 2) leave the display's own estimate alone: one view
against the display's own is no majority, and when the two disagree neither can be told right.

Output only: fused vectors never enter a filter, and a display publishes its filter's own estimates,
never fused ones, so nothing is counted twice and no teammate's error feeds back into a filter.
An alignment changes as slowly as the VIO drifts, so a teammate's estimate a second old still holds;
older ones than ``max_age_s`` are not used.

Pure numerics: no I/O, no clocks. A display reads its estimates at frame rate, so choosing the fresh
views, building the candidates and fusing them is one numba call over the packed alignment rows
(``FrameAlignment.row``): a dozen numpy operations on a few rows cost twice the arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from locar.core.estimate import PeerEstimate
from locar.limits import MAX_ABS_COVARIANCE_M2, MAX_ABS_POSITION_M


# Layout of a packed alignment row (FrameAlignment.row): what the kernels read.
_T, _COS, _SIN, _TX, _COV, _SPREAD, _YAW, _STATIC = 0, 1, 2, 3, 6, 15, 16, 17
ROW_SIZE = 18
_ORIGIN = np.zeros(3)


@dataclass(frozen=True)
class FrameAlignment:
    """Where a target's VIO frame sits in an estimating display's VIO frame, read from one estimate:
    ``x_display = R_y(yaw) x_target + translation``. For a static target (no frame) ``yaw`` is 0 and
    ``translation`` its position. ``covariance`` (3, 3) is that of the display-to-target vector,
    ``yaw_spread`` rad the yaw offset's; ``t`` s the estimate's time. ``row`` packs it for the kernels."""

    t: float
    yaw: float
    translation: np.ndarray
    covariance: np.ndarray
    yaw_spread: float
    static: bool
    row: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # One list, one array: slice assignments into an empty row cost several times this.
        row = np.array([self.t, math.cos(self.yaw), math.sin(self.yaw), *np.asarray(self.translation).tolist(),
                        *np.asarray(self.covariance, dtype=np.float64).reshape(9).tolist(),
                        self.yaw_spread, self.yaw, float(self.static)])
        row.setflags(write=False)
        object.__setattr__(self, "row", row)

    @classmethod
    def _of_row(cls, row: list[float]) -> "FrameAlignment":
        """The alignment a packed row (``ROW_SIZE`` floats) describes, built around it: ``translation`` and
        ``covariance`` are read-only views of the row, so taking in an estimate allocates one array."""
        packed = np.array(row)
        packed.setflags(write=False)
        alignment = object.__new__(cls)
        for name, value in (("t", row[_T]), ("yaw", row[_YAW]), ("translation", packed[_TX:_TX + 3]),
                            ("covariance", packed[_COV:_COV + 9].reshape(3, 3)), ("yaw_spread", row[_SPREAD]),
                            ("static", row[_STATIC] != 0.0), ("row", packed)):
            object.__setattr__(alignment, name, value)
        return alignment

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(3,) a point of the target's VIO frame in the estimating display's."""
        return _rot_y(self.yaw) @ x + self.translation

    def invert_point(self, x: np.ndarray) -> np.ndarray:
        """(3,) a point of the estimating display's VIO frame in the target's."""
        return _rot_y(self.yaw).T @ (x - self.translation)


def _rot_y(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c)))


def finite_floats(value, length: int, bound: float) -> list[float] | None:
    """``value`` as ``length`` finite floats within +-``bound``, or None."""
    try:
        floats = np.asarray(value, dtype=np.float64).reshape(-1).tolist()
    except (TypeError, ValueError, OverflowError):
        return None
    if len(floats) != length:
        return None
    for v in floats:
        if not -bound <= v <= bound:  # NaN fails it too
            return None
    return floats


def alignment_row_from_floats(t: float, position: list[float], covariance: list[float], yaw: float, spread: float,
                              target_vio: list[float] | None, static: bool) -> list[float] | None:
    """The packed row (``ROW_SIZE`` floats, ``FrameAlignment.row``) of the frame alignment of an estimate
    already taken apart into finite floats (``position`` 3, ``covariance`` 9 row-major, ``target_vio`` 3
    or None); None when it gives none (a mobile target without its VIO position). For a caller that
    validated the fields itself, so each estimate is checked once, and that stores rows
    (:meth:`TeamViews.offer_row`) without building an alignment object per estimate."""
    if static:  # the row of FrameAlignment(t, 0, position, covariance, 0, True): cos 0 = 1, sin 0 = 0
        return [float(t), 1.0, 0.0, *position, *covariance, 0.0, 0.0, 1.0]
    if target_vio is None:
        return None
    # translation = position - R_y(yaw) target_vio
    c, s = math.cos(yaw), math.sin(yaw)
    u0, u1, u2 = target_vio
    return [float(t), c, s, position[0] - (c * u0 + s * u2), position[1] - u1, position[2] - (-s * u0 + c * u2),
            *covariance, spread, yaw, 0.0]


def alignment_from_floats(t: float, position: list[float], covariance: list[float], yaw: float, spread: float,
                          target_vio: list[float] | None, static: bool) -> FrameAlignment | None:
    """The frame alignment of an estimate already taken apart into finite floats (see
    :func:`alignment_row_from_floats`): what :func:`alignment_of` returns for it."""
    row = alignment_row_from_floats(t, position, covariance, yaw, spread, target_vio, static)
    return None if row is None else FrameAlignment._of_row(row)


def alignment_of(estimate: PeerEstimate, static: bool) -> FrameAlignment | None:
    """The frame alignment a published estimate implies (``static``: the target is a static tag, as the
    receiver knows it), or None when it cannot say: a mobile target's estimate without the target VIO
    position it was made at, or a value that is not finite or beyond the input bounds (``locar.limits``).
    Float arithmetic: a display takes in its teammates' estimates of every node every second."""
    position = finite_floats(estimate.position, 3, MAX_ABS_POSITION_M)
    covariance = finite_floats(estimate.covariance, 9, MAX_ABS_COVARIANCE_M2)
    if position is None or covariance is None:
        return None
    yaw, spread = float(estimate.yaw_offset), float(estimate.yaw_spread)
    if not (math.isfinite(yaw) and math.isfinite(spread)):
        return None
    target_vio = None
    if not static:
        if estimate.target_vio_position is None:
            return None
        target_vio = finite_floats(estimate.target_vio_position, 3, MAX_ABS_POSITION_M)
        if target_vio is None:
            return None
    return alignment_from_floats(estimate.t, position, covariance, yaw, spread, target_vio, static)


@njit(cache=True, nogil=True)
def _candidates_kernel(display_vio, target_vio, mobile, to_display, to_target, kind, vectors, covariances, yaws):
    """The teammates' candidates, from row 1 on of ``vectors`` (n+1, 3), ``covariances`` (n+1, 3, 3) and
    ``yaws`` (n+1,) (row 0 is the display's own). Per teammate m: ``to_display[m]`` its alignment row of
    the display, ``to_target[m]`` of the target, ``kind[m]`` 1 = the teammate is the target (invert
    its view of the display), 2 = compose its two views, 0 = skip. Returns how many rows were filled
    (own included)."""
    count = 1
    rc = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for m in range(kind.shape[0]):
        if kind[m] == 0:
            continue
        d = to_display[m]
        c, s = d[_COS], d[_SIN]
        # rc = R_y(yaw_d)^T: the teammate's frame back into the display's
        rc[0, 0], rc[0, 1], rc[0, 2] = c, 0.0, -s
        rc[1, 0], rc[1, 1], rc[1, 2] = 0.0, 1.0, 0.0
        rc[2, 0], rc[2, 1], rc[2, 2] = s, 0.0, c
        point = np.empty(3)
        if kind[m] == 1:  # the target's own view of the display, inverted at the target's VIO position
            for i in range(3):
                point[i] = target_vio[i]
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = d[_COV + 3 * i + j]
            yaws[count] = -d[_YAW]
        else:
            g = to_target[m]
            if mobile:  # the target's VIO position in the teammate's frame: R_y(yaw_t) v_k + t_t
                cg, sg = g[_COS], g[_SIN]
                point[0] = cg * target_vio[0] + sg * target_vio[2] + g[_TX]
                point[1] = target_vio[1] + g[_TX + 1]
                point[2] = -sg * target_vio[0] + cg * target_vio[2] + g[_TX + 2]
                yaws[count] = g[_YAW] - d[_YAW]
            else:
                for i in range(3):
                    point[i] = g[_TX + i]
                yaws[count] = 0.0
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = d[_COV + 3 * i + j] + g[_COV + 3 * i + j]
        for i in range(3):
            point[i] -= d[_TX + i]
        for i in range(3):
            vectors[count, i] = rc[i, 0] * point[0] + rc[i, 1] * point[1] + rc[i, 2] * point[2] - display_vio[i]
        # covariance rotated back, plus the lateral error the view's yaw spread makes at the vector's end
        across0, across2 = vectors[count, 2], -vectors[count, 0]
        spread2 = d[_SPREAD] * d[_SPREAD]
        for i in range(3):
            for j in range(3):
                total = 0.0
                for k in range(3):
                    for q in range(3):
                        total += rc[i, k] * tmp[k, q] * rc[j, q]
                covariances[count, i, j] = total
        covariances[count, 0, 0] += spread2 * across0 * across0
        covariances[count, 0, 2] += spread2 * across0 * across2
        covariances[count, 2, 0] += spread2 * across2 * across0
        covariances[count, 2, 2] += spread2 * across2 * across2
        count += 1
    return count


@njit(cache=True, nogil=True)
def _fuse_kernel(vectors, covariances, yaws, count, mobile, floor_m2, out_vector, out_covariance):
    """Weighted mean of the first ``count`` candidates, weights 1 / (trace + floor_m2); the mixture's
    covariance (theirs plus their spread) into ``out_covariance``. Returns the circular weighted mean
    of the yaws (0 when not ``mobile``)."""
    weights = np.empty(count)
    total = 0.0
    for n in range(count):
        weights[n] = 1.0 / (covariances[n, 0, 0] + covariances[n, 1, 1] + covariances[n, 2, 2] + floor_m2)
        total += weights[n]
    sin_sum = 0.0
    cos_sum = 0.0
    for i in range(3):
        out_vector[i] = 0.0
    for n in range(count):
        weights[n] /= total
        for i in range(3):
            out_vector[i] += weights[n] * vectors[n, i]
        sin_sum += weights[n] * math.sin(yaws[n])
        cos_sum += weights[n] * math.cos(yaws[n])
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for n in range(count):
                acc += weights[n] * (covariances[n, i, j]
                                     + (vectors[n, i] - out_vector[i]) * (vectors[n, j] - out_vector[j]))
            out_covariance[i, j] = acc
    return math.atan2(sin_sum, cos_sum) if mobile else 0.0


@njit(cache=True, nogil=True)
def _fuse_toward_kernel(rows, held, n, d, k, t, max_age_s, static, display_vio, target_vio, own_position,
                        own_covariance, own_yaw, floor_m2, min_used, out_vector, out_covariance, out_yaw):
    """:meth:`TeamViews.packed_toward`, :func:`_candidates_kernel` and :func:`_fuse_kernel` in one call, on
    the views' packed ``rows`` (N, N, ROW_SIZE) and ``held`` (N, N) over their first ``n`` nodes; ``d`` and
    ``k`` the display's and the target's indices (``k`` < 0: the target has no view). Returns how many
    estimates went in (own included), or 0 when fewer than ``min_used`` teammates' candidates apply, and
    then writes nothing. The same arithmetic as the three, in the same order: the same bits."""
    if k < 0:
        return 0
    to_display = np.empty((n, rows.shape[2]))
    to_target = np.empty((n, rows.shape[2]))
    kind = np.zeros(n, dtype=np.int64)
    used = 0
    for m in range(n):
        for f in range(rows.shape[2]):
            to_display[m, f] = rows[m, d, f]
            to_target[m, f] = rows[m, k, f]
        fresh_display = held[m, d] and t - to_display[m, _T] <= max_age_s
        if m == k:
            kind[m] = 1 if (fresh_display and not static) else 0
        elif (fresh_display and held[m, k] and t - to_target[m, _T] <= max_age_s
              and (to_target[m, _STATIC] != 0.0) == static):
            kind[m] = 2
        if kind[m] != 0:
            used += 1
    if used < min_used:
        return 0
    vectors, covariances, yaws = np.empty((n + 1, 3)), np.empty((n + 1, 3, 3)), np.empty(n + 1)
    for i in range(3):
        vectors[0, i] = own_position[i] - display_vio[i]
        for j in range(3):
            covariances[0, i, j] = own_covariance[i, j]
    yaws[0] = own_yaw
    count = _candidates_kernel(display_vio, target_vio, not static, to_display, to_target, kind, vectors,
                               covariances, yaws)
    out_yaw[0] = _fuse_kernel(vectors, covariances, yaws, count, not static, floor_m2, out_vector, out_covariance)
    return count


@dataclass(frozen=True)
class FusedVector:
    """The fused display-to-target vector (3,) in the display's VIO frame, its covariance (3, 3) (the
    weighted spread of the candidates included), the fused yaw offset (rad; None for a static target)
    and how many estimates went in (1: the display's own alone)."""

    vector: np.ndarray
    covariance: np.ndarray
    yaw_offset: float | None
    sources: int


# Stands for the display in team_candidates' own views: node ids are non-empty, so it cannot clash.
_CANDIDATES_DISPLAY = ""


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
    alignment of the target (a teammate whose view of the target is static while the target is mobile,
    or the other way round, is skipped).
    """
    mobile = target_vio is not None
    # The same selection as a fused estimate's: the views packed, then sliced (no freshness limit here).
    views = TeamViews(max_nodes=len(of_display) + len(of_target) + 2)
    for teammate, alignment in of_display.items():
        views.offer(teammate, _CANDIDATES_DISPLAY, alignment)
    for teammate, alignment in of_target.items():
        views.offer(teammate, target, alignment)
    packed = views.packed_toward(_CANDIDATES_DISPLAY, target, math.inf, math.inf, not mobile)
    if packed is None:
        return []
    to_display, to_target, kind, _ = packed
    n = kind.size
    vectors, covariances, yaws = np.zeros((n + 1, 3)), np.zeros((n + 1, 3, 3)), np.zeros(n + 1)
    count = _candidates_kernel(np.asarray(display_vio, dtype=np.float64),
                               np.zeros(3) if target_vio is None else np.asarray(target_vio, dtype=np.float64),
                               mobile, to_display, to_target, kind, vectors, covariances, yaws)
    return [(vectors[n_], covariances[n_], float(yaws[n_]) if mobile else None) for n_ in range(1, count)]


def fuse_vectors(
    candidates: list[tuple[np.ndarray, np.ndarray, float | None]], floor_m2: float
) -> FusedVector:
    """Weighted mean of candidate ``(vector, covariance, yaw)`` triples (the display's own first), with
    weights ``1 / (trace(covariance) + floor_m2)``. The covariance returned is the weighted mixture's:
    the candidates' covariances plus their spread about the mean; the yaw the weighted circular mean
    (None when any candidate has none)."""
    vectors = np.array([c[0] for c in candidates], dtype=np.float64)
    covariances = np.array([c[1] for c in candidates], dtype=np.float64)
    mobile = not any(c[2] is None for c in candidates)
    yaws = np.array([c[2] if mobile else 0.0 for c in candidates], dtype=np.float64)
    vector, covariance = np.empty(3), np.empty((3, 3))
    yaw = _fuse_kernel(vectors, covariances, yaws, len(candidates), mobile, float(floor_m2), vector, covariance)
    return FusedVector(vector, covariance, yaw if mobile else None, len(candidates))


class TeamViews:
    """The newest frame alignment each teammate published per target: what a display fuses from.

    Held packed, as one row per (teammate, target) in a square array over every node seen (at most
    ``max_nodes``), so that a fused estimate slices its inputs instead of looping over the teammates in
    Python; the ``FrameAlignment`` of a row is built when :meth:`newest` asks for it (a display takes in
    every teammate's estimate of every node each second, and reads few of them back as objects). Memory
    follows the nodes seen: 144 bytes per (teammate, target) slot, 0.4 MB for 50 nodes."""

    def __init__(self, max_nodes: int = 256) -> None:
        self.max_nodes = max_nodes
        # teammate -> target -> its alignment object, None until newest() builds it from the packed row
        self._views: dict[str, dict[str, FrameAlignment | None]] = {}
        self._index: dict[str, int] = {}
        self._rows = np.zeros((0, 0, ROW_SIZE))
        self._held = np.zeros((0, 0), dtype=bool)

    def __len__(self) -> int:
        return len(self._views)

    def __contains__(self, teammate: str) -> bool:
        return teammate in self._views

    def teammates(self) -> list[str]:
        """Every teammate a view is held from, sorted."""
        return sorted(self._views)

    def targets_of(self, teammate: str) -> int:
        return len(self._views.get(teammate, ()))

    def digest(self) -> str:
        """Every held alignment, as text: equal digests mean equal views (for state checks in tests)."""
        out = []
        for teammate in sorted(self._views):
            for target in sorted(self._views[teammate]):
                a = self.newest(teammate, target)
                out.append((teammate, target, a.t, a.yaw, a.translation.tolist(), a.covariance.tolist(), a.yaw_spread))
        return repr(out)

    def newest(self, teammate: str, target: str) -> FrameAlignment | None:
        held = self._views.get(teammate)
        if held is None or target not in held:
            return None
        alignment = held[target]
        if alignment is None:
            row = self._rows[self._index[teammate], self._index[target]]
            alignment = held[target] = FrameAlignment._of_row(row.tolist())
        return alignment

    def newest_time(self, teammate: str, target: str) -> float | None:
        """The time (s) of the alignment held for (teammate, target), or None."""
        held = self._views.get(teammate)
        if held is None or target not in held:
            return None
        return float(self._rows[self._index[teammate], self._index[target], _T])

    def _slot(self, node: str) -> int | None:
        """The packed index of ``node`` (a new one if there is room; None when ``max_nodes`` are held)."""
        index = self._index.get(node)
        if index is not None:
            return index
        index = len(self._index)
        if index >= self.max_nodes:
            return None
        capacity = self._held.shape[0]
        if index >= capacity:
            grown = min(max(8, 2 * capacity), self.max_nodes)
            rows = np.zeros((grown, grown, ROW_SIZE))
            held = np.zeros((grown, grown), dtype=bool)
            rows[:capacity, :capacity] = self._rows
            held[:capacity, :capacity] = self._held
            self._rows, self._held = rows, held
        self._index[node] = index
        return index

    def offer(self, teammate: str, target: str, alignment: FrameAlignment) -> bool:
        """Keep ``alignment`` unless the one held for (teammate, target) is as new or newer, or the views
        hold ``max_nodes`` nodes already (False)."""
        return self._keep(teammate, target, alignment.row, alignment)

    def offer_row(self, teammate: str, target: str, row: list[float]) -> bool:
        """:meth:`offer` for an alignment given as its packed row (``ROW_SIZE`` floats, as
        :func:`alignment_row_from_floats` returns)."""
        return self._keep(teammate, target, row, None)

    def _keep(self, teammate: str, target: str, row, alignment: FrameAlignment | None) -> bool:
        previous = self.newest_time(teammate, target)
        if previous is not None and row[_T] <= previous:
            return False
        if len(self._index) + (teammate not in self._index) + (target not in self._index) > self.max_nodes:
            return False
        m, x = self._slot(teammate), self._slot(target)
        self._views.setdefault(teammate, {})[target] = alignment
        self._rows[m, x] = row
        self._held[m, x] = True
        return True

    def slots(self, display: str, target: str) -> tuple[np.ndarray, np.ndarray, int, int, int] | None:
        """What :func:`_fuse_toward_kernel` reads: the packed rows and held flags, how many nodes they hold,
        the display's index and the target's (-1: never viewed); None when no teammate has ever viewed
        the display."""
        d = self._index.get(display)
        if d is None:
            return None
        return self._rows, self._held, len(self._index), d, self._index.get(target, -1)

    def packed_toward(self, display: str, target: str, t: float, max_age_s: float, static: bool
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
        """The candidates' kernel inputs for ``target`` seen from ``display``, from the views no older than
        ``max_age_s`` at time ``t``: every held node's rows toward the display and toward the target,
        and per node 1 (it is the target and views the display), 2 (it views both, the target as static
        as ``static`` says) or 0; and how many are not 0. None when no teammate has ever viewed the
        display. The readable form of the selection :func:`fuse_estimate` makes inside its kernel (kept
        to inspect views; a test holds the two to the same bits)."""
        d = self._index.get(display)
        if d is None:
            return None
        n = len(self._index)
        to_display = np.ascontiguousarray(self._rows[:n, d])
        fresh_display = self._held[:n, d] & (t - to_display[:, _T] <= max_age_s)
        kind = np.zeros(n, dtype=np.int64)
        k = self._index.get(target)
        if k is None:
            return to_display, np.zeros_like(to_display), kind, 0
        to_target = np.ascontiguousarray(self._rows[:n, k])
        both = fresh_display & self._held[:n, k] & (t - to_target[:, _T] <= max_age_s)
        both &= (to_target[:, _STATIC] != 0.0) == static
        kind[both] = 2
        kind[k] = 1 if (fresh_display[k] and not static) else 0
        return to_display, to_target, kind, int(np.count_nonzero(kind))


def fuse_estimate(
    own: PeerEstimate,
    display: str,
    display_vio: np.ndarray,
    display_rotation: np.ndarray | None,
    static: bool,
    views: TeamViews,
    max_age_s: float,
    floor_m2: float,
    min_teammates: int = 1,
) -> PeerEstimate:
    """The display's own estimate fused with its teammates' views (``own`` itself when none applies, or
    when fewer than ``min_teammates`` teammates give a candidate).

    display_vio: (3,) the display's VIO position at ``own.t`` (the one ``own.position`` was made with);
    display_rotation: (3, 3) its device-to-VIO orientation, for the camera-frame position (None: none);
    static: the target is a static tag."""
    mobile = not static
    if mobile and own.target_vio_position is None:
        return own
    slots = views.slots(display, own.target)
    if slots is None:
        return own
    rows, held, n, d, k = slots
    vector, covariance, fused_yaw = np.empty(3), np.empty((3, 3)), np.empty(1)
    display_vio = np.asarray(display_vio, dtype=np.float64)
    target_vio = np.asarray(own.target_vio_position, dtype=np.float64) if mobile else _ORIGIN
    count = _fuse_toward_kernel(rows, held, n, d, k, float(own.t), float(max_age_s), bool(static), display_vio,
                                target_vio, np.asarray(own.position, dtype=np.float64),
                                np.asarray(own.covariance, dtype=np.float64), float(own.yaw_offset), float(floor_m2),
                                max(min_teammates, 1), vector, covariance, fused_yaw)
    if count == 0:
        return own
    yaw = float(fused_yaw[0])
    camera = None
    if own.position_camera is not None and display_rotation is not None:
        camera = display_rotation.T @ vector
    yaw_offset = math.remainder(yaw, 2.0 * math.pi) if mobile else own.yaw_offset
    # Built field by field: dataclasses.replace costs as much as the fusion itself, at frame rate.
    return PeerEstimate(own.target, own.t, display_vio + vector, yaw_offset, covariance, own.yaw_spread,
                        own.converged, camera, own.range_bias, own.target_vio_position, count)
