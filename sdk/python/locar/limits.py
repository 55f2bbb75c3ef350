"""Bounds on what any input path accepts, shared by the embeddable API, the transports and the readers.

A value inside them is finite and far beyond anything a session produces; a value outside is garbage,
and letting it in would overflow later arithmetic (a 1e50 m position is finite as a float64 and infinite
as the float32 the particles hold).
"""

from __future__ import annotations

#: Largest |time| accepted, s: far beyond any session clock (Unix time is ~1.8e9), small enough that
#: float64 keeps sub-microsecond resolution.
MAX_ABS_TIME_S = 1.0e10
#: Largest |coordinate| accepted, m. VIO frames drift, but not by 100 km.
MAX_ABS_POSITION_M = 1.0e5
#: Largest |entry| of a position covariance accepted, m^2.
MAX_ABS_COVARIANCE_M2 = MAX_ABS_POSITION_M**2
