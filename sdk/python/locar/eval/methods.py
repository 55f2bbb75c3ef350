"""The registry of evaluated methods (design.md 3.4 stable names) and what a method run returns.

A method is a function ``run(recording, plan, context) -> MethodRun`` producing, for every row of the
:class:`~locar.eval.plan.EvalPlan`, the estimated target position in the display's camera frame (NaN where
it has no estimate). Unknown names are refused with :class:`~locar.errors.ConfigError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from locar.errors import ConfigError

DEFAULT_METHODS: tuple[str, ...] = ("locar", "independent", "vio-only", "oracle")


@dataclass(frozen=True)
class EvalContext:
    """Shared settings of one evaluation.

    ``seed``: root of every random stream (filters, network); ``filter_config``: a
    :class:`locar.core.config.FilterConfig` (None = defaults); ``network``: the network model for shared
    VIO (None = the default for recordings); ``workers``: processes for per-display replays;
    ``progress``: called with the fraction done (0..1) of the current method, or None;
    ``oracle_particles``: particles per node of the oracle baseline.
    """

    seed: int = 0
    filter_config: Any = None
    network: Any = None
    workers: int = 1
    progress: Callable[[str, float], None] | None = None
    oracle_particles: int = 2000


@dataclass(frozen=True)
class MethodRun:
    """Output of one method: ``est_cam`` (N, 3) m in the display camera frame aligned with the plan rows
    (NaN rows = no estimate), ``cpu_s`` filter CPU seconds summed over displays, ``display_session_s``
    session seconds summed over displays (so ``cpu_s / display_session_s`` is CPU per second per display),
    ``notes`` human-readable remarks, ``extras`` method-specific numbers (JSON-able)."""

    est_cam: np.ndarray
    cpu_s: float
    display_session_s: float
    notes: tuple[str, ...] = ()
    extras: dict = field(default_factory=dict)

    @property
    def cpu_s_per_s(self) -> float:
        return self.cpu_s / self.display_session_s if self.display_session_s > 0 else float("nan")


@dataclass(frozen=True)
class MethodSpec:
    name: str
    run: Callable[..., MethodRun]
    needs_beacons: bool
    description: str


def _registry() -> dict[str, MethodSpec]:
    # Imported here so that importing the registry stays cheap and free of cycles.
    from locar.eval import baselines, replay

    return {
        "locar": MethodSpec(
            "locar", replay.run_locar, False, "collaborative RBPF (display drift estimated with the targets)"
        ),
        "independent": MethodSpec(
            "independent", replay.run_independent, False, "one independent PF per target, display = its VIO"
        ),
        "vio-only": MethodSpec(
            "vio-only", baselines.run_vio_only, False, "dead reckoning from ground-truth start poses, no UWB"
        ),
        "oracle": MethodSpec(
            "oracle", baselines.run_oracle, True, "UWB-VIO PF per node with fixed beacons at known positions"
        ),
    }


def method_names() -> tuple[str, ...]:
    return tuple(_registry())


def get_method(name: str) -> MethodSpec:
    registry = _registry()
    if name not in registry:
        raise ConfigError("methods", f"unknown method {name!r}; known methods: {', '.join(registry)}")
    return registry[name]


def parse_methods(text: str | list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    """``"locar,vio-only"`` or a list -> validated, de-duplicated tuple in the given order."""
    if text is None:
        return DEFAULT_METHODS
    items = text.split(",") if isinstance(text, str) else list(text)
    names = [s.strip() for s in items if s.strip()]
    if not names:
        raise ConfigError("methods", "no method given; pass e.g. --methods locar,vio-only")
    out: list[str] = []
    for name in names:
        get_method(name)
        if name not in out:
            out.append(name)
    return tuple(out)
