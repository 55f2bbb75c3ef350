"""The evaluation metrics of design.md 4, as pure functions returning immutable results.

Every position here is a target position expressed in the display's *camera frame* (x right, y up, the
camera looks along -z), in metres: ``est`` from a method, ``true`` from ground truth, both (N, 3).

- 3D geometric error: ``||est - true||``.
- Display-proportional error (DPE, the paper's "Evaluation Metrics"): the camera is turned to look straight at the true
  target; the error vector ``e = est - true`` is split into ``eps_xy`` (across the view direction, what moves
  the overlay on screen) and ``eps_z`` (along the view direction, positive = the estimate lies *farther*
  than the truth, so ``|dist + eps_z|`` is the depth of the estimate); then
  ``DPE = eps_xy / |dist + eps_z| * f_x / H_x``: the on-screen offset as a fraction of the display width.
- Vertical error: ``|e_up|``, the error's component along gravity (the display's true orientation turns
  the camera-frame error into the world frame, +y up). In a multi-floor building an estimate more than
  half a floor off vertically draws the teammate on the wrong floor, whatever its horizontal accuracy:
  ``floor_off_share`` is the share of scored samples with ``|e_up| > floor_height / 2``.
- Convergence time, error vs true distance, error vs time.

Arrays inside results are read-only views, so a result can be shared without being changed behind a
caller's back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Below this depth (m) the projection is meaningless (estimate at the camera centre); clamp so that one
# degenerate sample yields a huge but finite DPE instead of inf/NaN poisoning the statistics.
DPE_MIN_DEPTH_M = 0.01

# Error-vs-distance bins (m), matching the paper's 0.2 to 27 m pair distances.
DEFAULT_DISTANCE_EDGES: tuple[float, ...] = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, np.inf)

CONVERGENCE_THRESHOLD_M = 1.0

# Floor height assumed when a source does not give its building's (the reference building's, and the
# filter's default ``floor_height_m``).
DEFAULT_FLOOR_HEIGHT_M = 4.0


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera of the display: focal length ``focal_px`` and horizontal resolution ``width_px``
    (both pixels). Default: iPad-class, f_x = 1600 px, H_x = 1920 px."""

    focal_px: float = 1600.0
    width_px: float = 1920.0

    def __post_init__(self) -> None:
        from locar.errors import ConfigError

        if not (np.isfinite(self.focal_px) and self.focal_px > 0):
            raise ConfigError("camera.focal_px", f"must be a positive number of pixels, got {self.focal_px!r}")
        if not (np.isfinite(self.width_px) and self.width_px > 0):
            raise ConfigError("camera.width_px", f"must be a positive number of pixels, got {self.width_px!r}")


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        from locar.errors import LocarInputError

        raise LocarInputError(name, f"expected an (N, 3) array of positions, got shape {a.shape}")
    return a


def error_3d(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    """3D geometric error (N,) m between estimated and true camera-frame positions (N, 3)."""
    est = _as_points(est, "est")
    true = _as_points(true, "true")
    return _frozen(np.linalg.norm(est - true, axis=1))


def vertical_error(est: np.ndarray, true: np.ndarray, display_orientation: np.ndarray) -> np.ndarray:
    """|vertical component| (N,) m of the error between camera-frame positions (N, 3), given the display's
    true orientations (N, 4) (qx, qy, qz, qw, camera to a gravity-aligned frame with +y up)."""
    est = _as_points(est, "est")
    true = _as_points(true, "true")
    q = np.asarray(display_orientation, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.shape != (est.shape[0], 4):
        from locar.errors import LocarInputError

        raise LocarInputError("display_orientation", f"expected an (N, 4) array of quaternions, got shape {q.shape}")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    # Second row of the rotation matrix: the world +y component of a camera-frame vector.
    up = np.stack([2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)], axis=1)
    return _frozen(np.abs(np.sum(up * (est - true), axis=1)))


def floor_off_share(vertical: np.ndarray | None, floor_height_m: float) -> float:
    """Share of the scored (finite) vertical errors (m) above half a floor; NaN when there are none."""
    if vertical is None:
        return float("nan")
    v = np.asarray(vertical, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.mean(v > 0.5 * floor_height_m)) if v.size else float("nan")


@dataclass(frozen=True)
class DpeResult:
    """Per-sample DPE parts (N,): ``eps_xy`` m, ``eps_z`` m, ``distance`` m (true), ``dpe`` (fraction)."""

    eps_xy: np.ndarray
    eps_z: np.ndarray
    distance: np.ndarray
    dpe: np.ndarray


def display_proportional_error(
    est: np.ndarray, true: np.ndarray, camera: CameraModel = CameraModel()
) -> DpeResult:
    """DPE of estimated vs true camera-frame positions (N, 3), see the module docstring.

    The camera's roll about its view axis does not change ``eps_xy`` (a norm across that axis), so only the
    view direction (from the camera to the true target) has to be fixed. A target exactly at the camera
    (distance 0) is viewed along the camera's own -z.
    """
    est = _as_points(est, "est")
    true = _as_points(true, "true")
    distance = np.linalg.norm(true, axis=1)
    view = np.empty_like(true)
    at_camera = distance < 1e-9
    view[~at_camera] = true[~at_camera] / distance[~at_camera, None]
    view[at_camera] = (0.0, 0.0, -1.0)
    e = est - true
    eps_z = np.sum(e * view, axis=1)
    eps_xy = np.linalg.norm(e - eps_z[:, None] * view, axis=1)
    depth = np.maximum(np.abs(distance + eps_z), DPE_MIN_DEPTH_M)
    dpe = eps_xy / depth * (camera.focal_px / camera.width_px)
    return DpeResult(_frozen(eps_xy), _frozen(eps_z), _frozen(distance), _frozen(dpe))


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a sample of errors: median, mean, p90, p99 and the count (NaN stats when empty)."""

    median: float
    mean: float
    p90: float
    p99: float
    count: int

    @staticmethod
    def of(values: np.ndarray) -> "ErrorStats":
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            nan = float("nan")
            return ErrorStats(nan, nan, nan, nan, 0)
        p50, p90, p99 = np.percentile(v, [50.0, 90.0, 99.0])
        return ErrorStats(float(p50), float(v.mean()), float(p90), float(p99), int(v.size))


def convergence_time(t: np.ndarray, errors: np.ndarray, threshold_m: float = CONVERGENCE_THRESHOLD_M) -> float | None:
    """First time (same clock as ``t``) from which the error stays under ``threshold_m`` for every later
    sample of the series; ``None`` when the last sample is not under it (never converged).

    ``t`` (N,) s and ``errors`` (N,) m of one (display, target) pair; a missing estimate (NaN) counts as not
    under the threshold.
    """
    t = np.asarray(t, dtype=float)
    errors = np.asarray(errors, dtype=float)
    if t.shape != errors.shape:
        from locar.errors import LocarInputError

        raise LocarInputError("errors", f"shape {errors.shape} does not match t {t.shape}")
    if t.size == 0:
        return None
    order = np.argsort(t, kind="stable")
    t, errors = t[order], errors[order]
    bad = ~(errors < threshold_m)  # NaN is "bad"
    if bad[-1]:
        return None
    if not bad.any():
        return float(t[0])
    last_bad = int(np.flatnonzero(bad)[-1])
    return float(t[last_bad + 1])


@dataclass(frozen=True)
class BinnedErrors:
    """Errors grouped by a key: ``edges`` (B+1,), per bin ``count`` (B,), ``median``, ``mean``, ``p90`` (B,)
    (NaN for empty bins)."""

    edges: np.ndarray
    count: np.ndarray
    median: np.ndarray
    mean: np.ndarray
    p90: np.ndarray

    @property
    def centers(self) -> np.ndarray:
        lo, hi = self.edges[:-1], self.edges[1:]
        finite_hi = np.where(np.isfinite(hi), hi, lo + (lo[-1] - lo[-2] if lo.size > 1 else 1.0))
        return (lo + finite_hi) / 2.0


def binned(keys: np.ndarray, values: np.ndarray, edges: np.ndarray) -> BinnedErrors:
    """Group ``values`` (N,) by ``keys`` (N,) into bins ``[edges[i], edges[i+1])`` and summarize each."""
    keys = np.asarray(keys, dtype=float)
    values = np.asarray(values, dtype=float)
    edges = np.asarray(edges, dtype=float)
    nb = edges.size - 1
    count = np.zeros(nb, dtype=int)
    med = np.full(nb, np.nan)
    mean = np.full(nb, np.nan)
    p90 = np.full(nb, np.nan)
    ok = np.isfinite(values) & np.isfinite(keys)
    index = np.searchsorted(edges, keys[ok], side="right") - 1
    vals = values[ok]
    for b in range(nb):
        v = vals[index == b]
        count[b] = v.size
        if v.size:
            med[b], p90[b] = np.percentile(v, [50.0, 90.0])
            mean[b] = v.mean()
    return BinnedErrors(_frozen(edges), _frozen(count), _frozen(med), _frozen(mean), _frozen(p90))


def error_vs_distance(
    distance: np.ndarray, errors: np.ndarray, edges: tuple[float, ...] = DEFAULT_DISTANCE_EDGES
) -> BinnedErrors:
    """Errors (N,) binned by true display-target distance (N,) m."""
    return binned(distance, errors, np.asarray(edges, dtype=float))


def error_vs_time(t_rel: np.ndarray, errors: np.ndarray, bin_s: float = 60.0) -> BinnedErrors:
    """Errors (N,) binned by time since the session start ``t_rel`` (N,) s, bins ``bin_s`` wide."""
    t_rel = np.asarray(t_rel, dtype=float)
    if bin_s <= 0:
        from locar.errors import LocarInputError

        raise LocarInputError("bin_s", f"must be positive, got {bin_s}")
    top = float(np.nanmax(t_rel)) if t_rel.size else 0.0
    edges = np.arange(0.0, top + bin_s, bin_s)
    if edges.size < 2:
        edges = np.array([0.0, bin_s])
    if edges[-1] <= top:
        edges = np.append(edges, edges[-1] + bin_s)
    return binned(t_rel, errors, edges)


@dataclass(frozen=True)
class PairConvergence:
    display: str
    target: str
    time_s: float | None  # since session start; None = never converged


@dataclass(frozen=True)
class MethodMetrics:
    """Everything computed for one method on one evaluation: per-sample arrays (N,) aligned with the plan's
    rows (``error_3d`` m, ``dpe``; NaN where the method had no estimate), summary statistics over the scored
    samples, per-pair convergence, binned curves."""

    error_3d: np.ndarray
    dpe: np.ndarray
    error_stats: ErrorStats
    dpe_stats: ErrorStats
    samples: int
    expected: int
    convergence: tuple[PairConvergence, ...]
    by_distance_error: BinnedErrors
    by_distance_dpe: BinnedErrors
    by_time_error: BinnedErrors
    extras: dict = field(default_factory=dict)
    # Given the display's orientation (score(..., display_orientation=...)); None otherwise.
    vertical_error: np.ndarray | None = None
    floor_height_m: float = DEFAULT_FLOOR_HEIGHT_M

    @property
    def vertical_stats(self) -> ErrorStats:
        return ErrorStats.of(np.zeros(0) if self.vertical_error is None else self.vertical_error)

    @property
    def floor_off_share(self) -> float:
        return floor_off_share(self.vertical_error, self.floor_height_m)

    @property
    def coverage(self) -> float:
        return self.samples / self.expected if self.expected else float("nan")

    @property
    def median_convergence_s(self) -> float | None:
        times = [c.time_s for c in self.convergence if c.time_s is not None]
        if not times:
            return None
        return float(np.median(times))

    @property
    def converged_fraction(self) -> float:
        if not self.convergence:
            return float("nan")
        return sum(c.time_s is not None for c in self.convergence) / len(self.convergence)


def score(
    t_rel: np.ndarray,
    display: np.ndarray,
    target: np.ndarray,
    true_cam: np.ndarray,
    est_cam: np.ndarray,
    camera: CameraModel = CameraModel(),
    time_bin_s: float = 60.0,
    display_orientation: np.ndarray | None = None,
    floor_height_m: float = DEFAULT_FLOOR_HEIGHT_M,
) -> MethodMetrics:
    """All metrics of one method. Inputs aligned by row (N,): ``t_rel`` s since the session start,
    ``display``/``target`` ids, ``true_cam`` and ``est_cam`` (N, 3) camera-frame positions (``est_cam`` rows
    all-NaN where the method produced no estimate); ``display_orientation`` (N, 4) the display's true
    orientation, for the vertical error and ``floor_off_share`` (more than ``floor_height_m / 2`` off)."""
    t_rel = np.asarray(t_rel, dtype=float)
    display = np.asarray(display, dtype=object)
    target = np.asarray(target, dtype=object)
    true_cam = _as_points(true_cam, "true_cam") if len(t_rel) else np.zeros((0, 3))
    est_cam = _as_points(est_cam, "est_cam") if len(t_rel) else np.zeros((0, 3))
    have = np.all(np.isfinite(est_cam), axis=1)
    err = np.full(t_rel.size, np.nan)
    dpe_all = np.full(t_rel.size, np.nan)
    if have.any():
        err[have] = error_3d(est_cam[have], true_cam[have])
        dpe_all[have] = display_proportional_error(est_cam[have], true_cam[have], camera).dpe
    distance = np.linalg.norm(true_cam, axis=1) if t_rel.size else np.zeros(0)
    vertical = None
    if display_orientation is not None:
        if not (np.isfinite(floor_height_m) and floor_height_m > 0):
            from locar.errors import LocarInputError

            raise LocarInputError("floor_height_m", f"must be a positive number of metres, got {floor_height_m!r}")
        vertical = np.full(t_rel.size, np.nan)
        if have.any():
            q = np.asarray(display_orientation, dtype=float).reshape(-1, 4)
            vertical[have] = vertical_error(est_cam[have], true_cam[have], q[have])
    pairs = sorted({(str(d), str(g)) for d, g in zip(display.tolist(), target.tolist())})
    conv = []
    for d, g in pairs:
        m = (display == d) & (target == g)
        conv.append(PairConvergence(d, g, convergence_time(t_rel[m], err[m])))
    return MethodMetrics(
        error_3d=_frozen(err),
        dpe=_frozen(dpe_all),
        error_stats=ErrorStats.of(err),
        dpe_stats=ErrorStats.of(dpe_all),
        samples=int(have.sum()),
        expected=int(t_rel.size),
        convergence=tuple(conv),
        by_distance_error=error_vs_distance(distance, err),
        by_distance_dpe=error_vs_distance(distance, dpe_all),
        by_time_error=error_vs_time(t_rel, err, time_bin_s),
        vertical_error=None if vertical is None else _frozen(vertical),
        floor_height_m=float(floor_height_m),
    )
