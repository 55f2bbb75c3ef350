"""``machine_info()``: which machine a result was computed on, for the ``machine`` key of result JSON.

On one machine every evaluation is deterministic, but the last bit of some floating-point results
depends on the CPU: numpy dispatches its SIMD kernels by CPU feature (AVX2, AVX-512, ...) and the C
library picks its ``exp`` / ``log`` variant the same way. A particle filter's resampling turns such a bit
into another draw of the same statistics, so two machines print different numbers for one command
(docs/evaluation.md, "Which machine"). Stating the machine beside each result is what lets a reader tell
a machine's draw from a change of the code."""

from __future__ import annotations

import copy
import functools
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name (Linux: ``/proc/cpuinfo``); without one, what :mod:`platform` says (the
    processor, else the architecture)."""
    try:
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() == "model name":
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def numpy_simd_in_use() -> list[str] | None:
    """numpy's dispatched SIMD targets this CPU runs (what ``numpy.show_runtime()`` lists as found), or
    None where this numpy does not say. The attributes are numpy's own, not a public API, so any change
    of them yields None rather than an error."""
    try:
        from numpy._core import _multiarray_umath as umath  # numpy >= 2
    except ImportError:
        try:
            from numpy.core import _multiarray_umath as umath  # numpy 1.x
        except ImportError:
            return None
    features = getattr(umath, "__cpu_features__", None)
    dispatch = getattr(umath, "__cpu_dispatch__", None)
    if not isinstance(features, dict) or dispatch is None:
        return None
    return [str(name) for name in dispatch if features.get(name)]


def machine_info() -> dict[str, Any]:
    """CPU model, logical cores, numpy's SIMD targets in use, the C library and the numeric libraries'
    versions: what can move the last bit of a result without a change of LocAR's code. A fresh dict on
    every call (the reading itself is taken once per process)."""
    return copy.deepcopy(_machine_info())


@functools.cache
def _machine_info() -> dict[str, Any]:
    try:
        import numba

        numba_version: str | None = numba.__version__
    except ImportError:
        numba_version = None
    libc, libc_version = platform.libc_ver()
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "arch": platform.machine(),
        "numpy": np.__version__,
        "numpy_simd": numpy_simd_in_use(),
        "numba": numba_version,
        "libc": f"{libc} {libc_version}".strip() or None,
        "python": platform.python_version(),
    }


def describe_machine(info: dict[str, Any] | None = None) -> str:
    """One line for a report: ``"AMD EPYC (x86_64, 2 cores); numpy 2.4.6 with X86_V3, X86_V4; numba
    0.68.1; glibc 2.36; Python 3.11.7"``."""
    m = machine_info() if info is None else info
    simd = m.get("numpy_simd")
    numpy_part = f"numpy {m.get('numpy')}" + (f" with {', '.join(simd)}" if simd else "")
    parts = [f"{m.get('cpu') or 'unknown CPU'} ({m.get('arch')}, {m.get('cores')} cores)", numpy_part]
    parts += [f"numba {m['numba']}"] if m.get("numba") else []
    parts += [m["libc"]] if m.get("libc") else []
    parts.append(f"Python {m.get('python')}")
    return "; ".join(parts)
