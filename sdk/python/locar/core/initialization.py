"""Shell initialization of target particles and the height prior (design.md 3.3).

With no prior, the first range z to a target puts its particles on a spherical shell of radius
z +- 3 sigma_r around each display particle (plus, for the mixture model, a share of shorter radii for ranges
that read long through walls). Height is the weak axis, so the elevation is not uniform: the vertical
offset to the display is drawn from the height prior:

``single_floor``  y_rel ~ N(0, height_sigma)
``multi_floor``   y_rel ~ l * floor_height + N(0, height_sigma), l uniform over the levels
                  -floor_levels..floor_levels that the radius can reach
``none``          uniform in sin(elevation) on the whole sphere

The same prior, as a log-density table over y_rel, can be applied (with a small exponent) at every range
update, which keeps a long range from being explained by a target metres below the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from locar.core.config import FilterConfig
from locar.core.motion import STATE_DIM


@dataclass(frozen=True)
class HeightPrior:
    """log p(y_rel) tabulated on [lo, lo + (n-1)/inv_step]; outside the table the end values hold.

    ``weight`` is the exponent per range update (0 disables the per-update term).
    """

    name: str
    params: np.ndarray  # [lo, inv_step]
    table: np.ndarray
    weight: float


def build_height_prior(config: FilterConfig) -> HeightPrior:
    name = config.height_prior
    if name == "none":
        return HeightPrior(name, np.array([0.0, 1.0]), np.zeros(2), 0.0)
    h = config.floor_height_m
    s = config.height_sigma_m
    levels = config.floor_levels if name == "multi_floor" else 0
    extent = (levels + 1) * h
    step = min(s / 10.0, 0.02)
    grid = np.arange(-extent, extent + step, step)
    n_levels = 2 * levels + 1
    density = np.zeros_like(grid)
    for level in range(-levels, levels + 1):
        density += np.exp(-0.5 * ((grid - level * h) / s) ** 2) / (math.sqrt(2 * math.pi) * s * n_levels)
    # A floor for people on stairs or tags at odd heights: 2 % of the mass spread over the extent.
    density += 0.02 / (2.0 * extent)
    # With one level the prior has no competing modes (no "a floor up or down" to get wrong), so it can be
    # trusted more per range: it keeps NLOS-long ranges from being explained by a vertical offset.
    weight = config.height_prior_weight if levels > 0 else config.single_level_prior_weight
    return HeightPrior(name, np.array([-extent, 1.0 / step]), np.log(density), weight)


def sample_shell(
    rng: np.random.Generator,
    centers: np.ndarray,
    n: int,
    z: float,
    config: FilterConfig,
    *,
    bias: np.ndarray | None = None,
    static: bool = False,
    radius_offset: np.ndarray | None = None,
) -> np.ndarray:
    """Particles on the range shell around each center.

    centers: (M, 3) display particle positions (internal frame, m); z: the measured range (m) after the
    configured constant bias was subtracted; bias: optional (M, n) per-particle range biases (m) taken off
    the radius; radius_offset: optional (M,) bias of each display particle, also taken off. Returns (M, n, STATE_DIM) float32 (x, y, z, theta, bias, drift rate = 0); theta uniform on
    [-pi, pi) (0 for static targets, which have no frame).
    """
    m_count = centers.shape[0]
    shape = (m_count, n)
    sigma = config.range_sigma_m
    half_band = 3.0 * sigma + config.range_band_m
    radius = z + rng.uniform(-half_band, half_band, size=shape)
    if config.range_model == "mixture" and config.nlos_prob > 0:
        # A share of the shell for ranges that read long (NLOS excess), as the likelihood expects.
        nlos = rng.random(shape) < min(0.5, config.nlos_prob)
        radius = np.where(nlos, z - rng.exponential(config.nlos_bias_mean_m, size=shape), radius)
    if bias is not None:
        radius = radius - bias
    if radius_offset is not None:  # (M,) per display particle (its own antenna-delay share)
        radius = radius - radius_offset[:, None]
    radius = np.maximum(radius, 0.05)

    if config.height_prior == "none":
        y_rel = radius * rng.uniform(-1.0, 1.0, size=shape)
    else:
        s = config.height_sigma_m
        levels = config.floor_levels if config.height_prior == "multi_floor" else 0
        if levels > 0:
            h = config.floor_height_m
            reach = np.floor((radius + 2.0 * s) / h).astype(np.int64)
            reach = np.minimum(reach, levels)
            # uniform integer in [-reach, reach]
            level = np.floor(rng.random(shape) * (2 * reach + 1)).astype(np.int64) - reach
            y_rel = level * h + rng.normal(0.0, s, size=shape)
        else:
            y_rel = rng.normal(0.0, s, size=shape)
        y_rel = np.clip(y_rel, -radius, radius)
    horizontal = np.sqrt(np.maximum(radius**2 - y_rel**2, 0.0))
    azimuth = rng.uniform(-math.pi, math.pi, size=shape)
    out = np.empty((m_count, n, STATE_DIM), dtype=np.float32)
    out[..., 0] = centers[:, None, 0] + horizontal * np.cos(azimuth)
    out[..., 1] = centers[:, None, 1] + y_rel
    out[..., 2] = centers[:, None, 2] + horizontal * np.sin(azimuth)
    out[..., 3] = 0.0 if static else rng.uniform(-math.pi, math.pi, size=shape)
    out[..., 4] = 0.0 if bias is None else bias
    out[..., 5:] = 0.0  # drift rate: none known yet
    return out
