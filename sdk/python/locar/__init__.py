"""LocAR: infrastructure-free multi-user AR localization.

Heavy submodules (numba kernels, gRPC, OpenCV) are imported lazily, so ``import locar`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from locar.errors import LocarError, LocarInputError

__version__ = "0.1.0"

# name -> module that defines it; resolved on first attribute access.
_LAZY = {
    "RelativeLocalizer": "locar.localizer",
    "FilterConfig": "locar.core.config",
    "PeerEstimate": "locar.core.estimate",
    "Recording": "locar.io.model",
    "read_recording": "locar.io.recording",
    "write_recording": "locar.io.recording",
}

__all__ = ["LocarError", "LocarInputError", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'locar' has no attribute {name!r}")
    return getattr(import_module(module), name)
