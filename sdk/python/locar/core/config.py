"""Filter configuration: one frozen dataclass, validated when built, unknown keys rejected.

Every tunable of the estimator lives here as a plain field, so a TOML/JSON fragment (for example the
range-model parameters fitted on real data by ``locar fit-range-model``) can be loaded with
:meth:`FilterConfig.from_dict` and overlaid with :meth:`FilterConfig.replace`.
Units: metres, seconds, radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from locar.errors import ConfigError

RANGE_MODELS: tuple[str, ...] = ("mixture", "paper", "gaussian")
RESAMPLING_SCHEMES: tuple[str, ...] = ("systematic", "stratified", "residual")
HEIGHT_PRIORS: tuple[str, ...] = ("multi_floor", "single_floor", "none")
MAX_ENSEMBLE_MEMBERS = 8
# Bounds on what sizes the filter's memory: particle counts, and the parameters its lookup tables are
# gridded by (the range table's step is min(range_sigma_m / 20, 5 mm) over a span growing with
# range_band_m and nlos_bias_mean_m; the height table's step is min(height_sigma_m / 10, 2 cm) over the
# floor levels). Far beyond any building or board; at the edges the tables stay under ~20 MB.
# Upper bounds on the motion noises, 50 to 1000 times their defaults: beyond them the particles scatter
# over kilometres and the estimates are noise (display_noise_scale=1e39 gave medians of 1e36 m).
NOISE_BOUNDS = {
    "display_noise_scale": 100.0,
    "vio_sigma_per_sqrt_m": 1.0,
    "vio_sigma_per_sqrt_s": 1.0,
    "vio_yaw_sigma_per_sqrt_s": 1.0,
    "vio_yaw_sigma_per_sqrt_m": 1.0,
    "display_yaw_sigma_per_sqrt_s": 1.0,
    "relative_sigma_per_sqrt_s": 1.0,
    "drift_sigma_per_sqrt_s": 0.1,
    "range_bias_sigma_per_sqrt_s": 1.0,
    "vio_vertical_noise_ratio": 10.0,
    "roughening": 10.0,
}
SIZE_BOUNDS = {
    "display_particles": (1, 4096),
    "target_particles": (1, 65_536),
    "target_particles_min": (1, 65_536),
    "independent_particles": (0, 1_000_000),
    "range_sigma_m": (0.02, 10.0),
    "range_band_m": (0.0, 10.0),
    "nlos_bias_mean_m": (0.0, 10.0),
    "slab_nlos_mean_m": (0.0, 10.0),
    "height_sigma_m": (0.05, 10.0),
    "floor_levels": (0, 199),  # a join's site may say up to 200 floors (locar serve)
    "floor_height_m": (0.5, 10.0),
}


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of the collaborative RBPF (and of the ``independent`` baseline built from it).

    Particle counts
        display_particles: M, particles of the display's own position (``locar`` only).
        target_particles: K, particles per target set per display particle while a target is uncertain.
        target_particles_min: K used once a target has converged (adaptive_particles).
        independent_particles: particles per target of the ``independent`` baseline; 0 means M*K, the
            same budget per target as the RBPF.
        ensemble_members: how many independently seeded filters the localizer runs on the same events,
            reporting their equal-weight mixture (1: one filter). Compute and memory grow with it; see
            docs/estimator.md section 9 for what it buys.
    Range likelihood (``range_model``: "mixture" default, "paper", "gaussian")
        range_sigma_m: LOS noise std. range_band_m: half-width of the flat top of the mixture's LOS core.
        range_bias_m: constant bias subtracted from every range (calibration offset).
        nlos_prob: weight of the positive-bias NLOS component (mixture); P_nlos floor of the paper model.
        nlos_bias_mean_m: mean of the exponential NLOS excess distance.
        slab_nlos_prob / slab_nlos_mean_m: a range between devices n floors apart (mixture model, multi-floor
            height prior, floor_levels > 0) crosses n concrete slabs: its NLOS weight is slab_nlos_prob and
            its mean excess n * slab_nlos_mean_m. slab_nlos_prob = 0 uses the same-floor model everywhere.
        outlier_prob / outlier_range_m: uniform floor over [0, outlier_range_m].
        range_correlation_s / range_decorrelation_m: tempering of repeated same-pair ranges: each range's
            log-likelihood is scaled by 1/n, n = decayed count of recent ranges of that pair (decay over
            this time, or over this much relative motion). tempering_min_exponent bounds the scale.
    Motion (VIO) model
        vio_sigma_per_sqrt_m / vio_sigma_per_sqrt_s: position random walk per sqrt(path metre) and per
            sqrt(second); vio_vertical_noise_ratio scales it for y (VIO is gravity aligned and measures
            height changes well). vio_yaw_sigma_per_sqrt_s / vio_yaw_sigma_per_sqrt_m: yaw-offset random walk.
        display_yaw_sigma_per_sqrt_s / relative_sigma_per_sqrt_s: the display's heading drift rotates every
            target about the display, and a slow relative random walk moves it; applied to a target's sets
            for the time since its previous range (static targets have no other process noise).
        vio_max_speed_mps / vio_reset_min_jump_m: a VIO step faster than this (and longer than the jump
            minimum) is a reset (relocalization), not motion. tracking_loss_speed_mps: position noise
            rate while a node's VIO was lost.
        extrapolation_max_s: how far a node's last VIO pose is extrapolated to a range's timestamp.
    Resampling: resampling scheme, resample_threshold (ESS/K of a target set), display_resample_threshold
        (ESS/M of the display particles), roughening coefficient and floors.
    display_noise_scale multiplies the motion noise of the display particles (``locar`` only): 2 for VIO
        that drifts as phones' does (the reference scenario's), 1 for VIO that barely drifts
        (docs/estimator.md section 12 measures both).
    Height prior (design.md 3.3): height_prior, floor_height_m, floor_levels (levels above and below),
        height_sigma_m (device height spread), height_prior_weight (exponent applied per range update);
        single_level_prior_weight replaces it when the prior has one level (single_floor, or floor_levels 0).
        floor_constraint: with multi_floor, the building has floor_levels + 1 floors, so a vertical offset
        that would put the display or the target outside the building (given how many floors each has
        climbed since it started) costs floor_constraint_penalty nats per range.
    Recovery (augmented MCL): recovery_alpha_slow/fast averages of the predictive density; when
        w_fast / w_slow drops below recovery_ratio, a fraction up to recovery_max_fraction of every set is
        replaced by particles from the current range shell.
    Window re-seeding (locar.core.reseed): every reseed_interval ranges of a target (0 disables) and at
        most once per reseed_period_s, score
        hypotheses on the ranges of the last reseed_window_s (at least reseed_min_ranges, an even subsample
        of at most reseed_max_ranges); when the best
        beats the filter's estimate by reseed_margin_nats, replace reseed_fraction of every set by particles
        around the best hypotheses. A runner-up within reseed_ambiguity_nats marks the target ambiguous
        (not converged).
        team_reseed: also, at most once per team_reseed_period_s, fit every target at once to the window's
        direct and teammates' ranges (at most team_reseed_max_ranges; each target's own search on at most
        reseed_max_ranges of them), starting from the filter's own estimates; targets the joint fit moves
        get particles around it when it beats the filter's estimates
        by reseed_margin_nats (locar.core.reseed.team_search).
    Outputs: converged_position_m (sqrt of covariance trace), converged_yaw_rad, min_display_baseline_m.
    Range-bias self-calibration: estimate_range_bias adds a per-target bias dimension with a uniform prior
        on [0, range_bias_prior_max_m] and random walk range_bias_sigma_per_sqrt_s.
    Teammates' ranges (ranges between two peers, shared over the network): peer_ranges enables them;
        each updates both peers' sets with the likelihood averaged over peer_range_samples draws of the
        other's set, once the other's spread is below peer_range_gate_m, with exponent peer_range_weight
        times the pair's tempering. peer_range_budget_hz caps how many are applied per second (a token
        bucket that starts with one second's worth and holds at most two), so the cost stays bounded
        however large the team; the rest are counted and dropped.
    Events: reorder_window_s.
    Team fusion (``locar`` only; locar.core.team_fusion): with team_fusion, a display's estimate of a target
        is averaged with the ones its teammates' published estimates imply (given with
        ``RelativeLocalizer.add_teammate_estimates``), each weighted by 1 / (trace of its covariance +
        team_fusion_floor_m2); estimates older than team_fusion_max_age_s are not used, and a target for
        which fewer than team_fusion_min_teammates teammates give a view keeps the filter's own estimate.
        Output only: the filter never sees them.
    """

    display_particles: int = 24
    target_particles: int = 256
    target_particles_min: int = 96
    adaptive_particles: bool = True
    independent_particles: int = 0
    ensemble_members: int = 1

    range_model: str = "mixture"
    range_sigma_m: float = 0.3
    range_band_m: float = 0.10
    range_bias_m: float = 0.0
    nlos_prob: float = 0.7
    nlos_bias_mean_m: float = 3.0
    slab_nlos_prob: float = 0.9
    slab_nlos_mean_m: float = 2.0
    outlier_prob: float = 0.02
    outlier_range_m: float = 300.0
    range_tempering: bool = True
    range_correlation_s: float = 1.0
    range_decorrelation_m: float = 1.0
    tempering_min_exponent: float = 0.1

    vio_sigma_per_sqrt_m: float = 0.02
    vio_sigma_per_sqrt_s: float = 0.01
    vio_vertical_noise_ratio: float = 0.2
    vio_yaw_sigma_per_sqrt_s: float = 0.01
    vio_yaw_sigma_per_sqrt_m: float = 0.005
    display_yaw_sigma_per_sqrt_s: float = 0.0
    relative_sigma_per_sqrt_s: float = 0.0
    vio_max_speed_mps: float = 5.0
    vio_reset_min_jump_m: float = 0.15
    tracking_loss_speed_mps: float = 0.5
    extrapolation_max_s: float = 0.3

    resampling: str = "systematic"
    resample_threshold: float = 0.5
    display_resample_threshold: float = 0.2
    display_noise_scale: float = 2.0
    drift_sigma_per_sqrt_s: float = 0.0003
    roughening: float = 0.5
    roughening_min_m: float = 0.005
    roughening_min_rad: float = 0.002

    height_prior: str = "multi_floor"
    floor_height_m: float = 4.0
    floor_levels: int = 2
    height_sigma_m: float = 0.3
    height_prior_weight: float = 0.05
    single_level_prior_weight: float = 0.5
    floor_constraint: bool = True
    floor_constraint_penalty: float = 2.0

    recovery_alpha_slow: float = 0.01
    recovery_alpha_fast: float = 0.2
    recovery_max_fraction: float = 0.05
    recovery_ratio: float = 0.3

    reseed_interval: int = 8
    reseed_period_s: float = 8.0
    reseed_min_ranges: int = 12
    reseed_max_ranges: int = 48
    reseed_window_s: float = 90.0
    reseed_margin_nats: float = 3.0
    reseed_fraction: float = 0.3
    reseed_ambiguity_nats: float = 2.0
    team_reseed: bool = True
    team_reseed_period_s: float = 10.0
    team_reseed_max_ranges: int = 256

    converged_position_m: float = 1.0
    converged_yaw_rad: float = 0.3
    min_display_baseline_m: float = 1.0

    estimate_range_bias: bool = False
    range_bias_prior_max_m: float = 0.8
    range_bias_sigma_per_sqrt_s: float = 0.002

    peer_ranges: bool = True
    peer_range_weight: float = 0.5
    peer_range_gate_m: float = 3.0
    peer_range_samples: int = 4
    peer_range_budget_hz: float = 3.0

    reorder_window_s: float = 0.25

    team_fusion: bool = True
    team_fusion_max_age_s: float = 5.0
    team_fusion_floor_m2: float = 0.3
    team_fusion_min_teammates: int = 2

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            expected = f.type if isinstance(f.type, str) else f.type.__name__
            if expected == "bool":
                if not isinstance(value, bool):
                    raise ConfigError(f.name, f"must be true or false, got {value!r}")
            elif expected == "int":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ConfigError(f.name, f"must be an integer, got {value!r}")
            elif expected == "float":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ConfigError(f.name, f"must be a number, got {value!r}")
                try:
                    number = float(value)
                except OverflowError:  # an int beyond the float range (TOML integers are unbounded)
                    raise ConfigError(f.name, f"must be finite, got an integer of {len(str(abs(value)))} digits") from None
                if not math.isfinite(number):
                    raise ConfigError(f.name, f"must be finite, got {value!r}")
                object.__setattr__(self, f.name, number)
            elif expected == "str":
                if not isinstance(value, str):
                    raise ConfigError(f.name, f"must be a string, got {value!r}")
        self._check_choice("range_model", RANGE_MODELS)
        self._check_choice("resampling", RESAMPLING_SCHEMES)
        self._check_choice("height_prior", HEIGHT_PRIORS)
        for name in ("display_particles", "target_particles", "target_particles_min", "peer_range_samples",
                     "ensemble_members", "team_fusion_min_teammates"):
            if getattr(self, name) < 1:
                raise ConfigError(name, "must be at least 1")
        for name, (lo, hi) in SIZE_BOUNDS.items():
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise ConfigError(name, f"must be within {lo:g} - {hi:g}, got {value:g} (the filter's arrays or "
                                        "lookup tables grow with it)")
        for name, hi in NOISE_BOUNDS.items():
            if getattr(self, name) > hi:
                raise ConfigError(name, f"must be at most {hi:g}, got {getattr(self, name):g} (a motion noise that "
                                        "large scatters every particle out of any building)")
        if self.ensemble_members > MAX_ENSEMBLE_MEMBERS:
            raise ConfigError("ensemble_members", f"must be at most {MAX_ENSEMBLE_MEMBERS} (each member costs a filter)")
        if self.target_particles_min > self.target_particles:
            raise ConfigError("target_particles_min", "must not exceed target_particles")
        if self.independent_particles < 0:
            raise ConfigError("independent_particles", "must be >= 0 (0 = display_particles * target_particles)")
        positive = (
            "range_sigma_m", "nlos_bias_mean_m", "slab_nlos_mean_m", "outlier_range_m", "range_correlation_s",
            "range_decorrelation_m", "vio_max_speed_mps", "floor_height_m", "height_sigma_m",
            "converged_position_m", "converged_yaw_rad", "range_bias_prior_max_m", "reseed_window_s",
            "team_fusion_max_age_s",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ConfigError(name, f"must be > 0, got {getattr(self, name)}")
        non_negative = (
            "range_band_m", "vio_sigma_per_sqrt_m", "vio_sigma_per_sqrt_s", "vio_vertical_noise_ratio", "display_yaw_sigma_per_sqrt_s", "relative_sigma_per_sqrt_s", "drift_sigma_per_sqrt_s", "vio_yaw_sigma_per_sqrt_s",
            "vio_yaw_sigma_per_sqrt_m", "vio_reset_min_jump_m", "tracking_loss_speed_mps",
            "extrapolation_max_s", "roughening", "roughening_min_m", "roughening_min_rad",
            "height_prior_weight", "single_level_prior_weight", "min_display_baseline_m", "range_bias_sigma_per_sqrt_s",
            "reorder_window_s", "reseed_period_s", "team_reseed_period_s", "reseed_margin_nats", "reseed_ambiguity_nats", "floor_constraint_penalty",
            "team_fusion_floor_m2",
        )
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ConfigError(name, f"must be >= 0, got {getattr(self, name)}")
        for name in ("nlos_prob", "outlier_prob", "slab_nlos_prob"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ConfigError(name, "must be in [0, 1)")
        if self.nlos_prob + self.outlier_prob >= 1.0:
            raise ConfigError("nlos_prob", "nlos_prob + outlier_prob must be < 1")
        if self.slab_nlos_prob + self.outlier_prob >= 1.0:
            raise ConfigError("slab_nlos_prob", "slab_nlos_prob + outlier_prob must be < 1")
        if self.range_model == "paper" and not 0.0 < self.nlos_prob < 0.5:
            raise ConfigError("nlos_prob", "the paper model needs 0 < nlos_prob < 0.5 (P_nlos floor)")
        if not 0.0 < self.tempering_min_exponent <= 1.0:
            raise ConfigError("tempering_min_exponent", "must be in (0, 1]")
        if not 0.0 < self.display_resample_threshold <= 1.0:
            raise ConfigError("display_resample_threshold", "must be in (0, 1]")
        if self.display_noise_scale < 0.0:
            raise ConfigError("display_noise_scale", "must be >= 0")
        if not 0.0 < self.resample_threshold <= 1.0:
            raise ConfigError("resample_threshold", "must be in (0, 1]")
        for name in ("recovery_alpha_slow", "recovery_alpha_fast"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(name, "must be in (0, 1]")
        if self.recovery_alpha_slow >= self.recovery_alpha_fast:
            raise ConfigError("recovery_alpha_slow", "must be smaller than recovery_alpha_fast")
        if not 0.0 < self.recovery_ratio <= 1.0:
            raise ConfigError("recovery_ratio", "must be in (0, 1]")
        if not 0.0 <= self.recovery_max_fraction <= 0.5:
            raise ConfigError("recovery_max_fraction", "must be in [0, 0.5]")
        if self.reseed_interval < 0:
            raise ConfigError("reseed_interval", "must be >= 0 (0 disables re-seeding)")
        if self.reseed_max_ranges < self.reseed_min_ranges:
            raise ConfigError("reseed_max_ranges", "must be >= reseed_min_ranges")
        if self.reseed_min_ranges < 4:
            raise ConfigError("reseed_min_ranges", "must be >= 4")
        if self.team_reseed_max_ranges < self.reseed_min_ranges:
            raise ConfigError("team_reseed_max_ranges", "must be >= reseed_min_ranges")
        if not 0.0 < self.reseed_fraction <= 0.9:
            raise ConfigError("reseed_fraction", "must be in (0, 0.9]")
        if not 0.0 < self.peer_range_weight <= 1.0:
            raise ConfigError("peer_range_weight", "must be in (0, 1]")
        if self.peer_range_budget_hz <= 0.0:
            raise ConfigError("peer_range_budget_hz", f"must be > 0, got {self.peer_range_budget_hz}")
        if self.peer_range_gate_m <= 0.0:
            raise ConfigError("peer_range_gate_m", f"must be > 0, got {self.peer_range_gate_m}")
        if self.floor_levels < 0:
            raise ConfigError("floor_levels", "must be >= 0")

    def _check_choice(self, name: str, choices: tuple[str, ...]) -> None:
        value = getattr(self, name)
        if value not in choices:
            raise ConfigError(name, f"unknown value {value!r}; choose one of {', '.join(choices)}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "FilterConfig":
        """Build from a mapping (a parsed TOML/JSON fragment); unknown keys raise ConfigError."""
        if not isinstance(data, Mapping):
            raise ConfigError("<root>", f"expected a table of settings, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ConfigError(str(key), f"unknown filter setting; known settings: {', '.join(sorted(known))}")
        return cls(**dict(data))

    def replace(self, **changes: Any) -> "FilterConfig":
        """A copy with some fields changed (validated; unknown names raise ConfigError)."""
        known = {f.name for f in fields(self)}
        for key in changes:
            if key not in known:
                raise ConfigError(key, "unknown filter setting")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
