"""Backend-neutral input samples (the estimator's view of the contract's VioSample and RangeSample)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VioSample:
    """One VIO pose of ``node`` in its own VIO frame: t (s), position (3,) m, orientation (4,) unit
    quaternion (qx, qy, qz, qw), device -> VIO frame, y up. tracking=False: no usable pose;
    relocalized=True: the VIO frame jumped just before this sample."""

    node: str
    t: float
    position: np.ndarray
    orientation: np.ndarray
    tracking: bool = True
    relocalized: bool = False


@dataclass(frozen=True)
class RangeSample:
    """One UWB two-way-ranging distance (m) between ``initiator`` and ``responder`` at t (s).

    rssi_dbm / quality (0..100) when the board reports them; nlos_hint "los" | "nlos" | None."""

    initiator: str
    responder: str
    t: float
    distance_m: float
    rssi_dbm: float | None = None
    quality: float | None = None
    nlos_hint: str | None = None
