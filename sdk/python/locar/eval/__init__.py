"""Evaluation (design.md 4 and 7): metrics, baselines, replay of recordings into per-display localizers,
``evaluate`` and the report. Heavy parts (numba filters, matplotlib) load only when used."""

from __future__ import annotations

from importlib import import_module
from typing import Any

_LAZY = {
    "evaluate": "locar.eval.runner",
    "EvalResult": "locar.eval.runner",
    "build_plan": "locar.eval.plan",
    "EvalPlan": "locar.eval.plan",
    "CameraModel": "locar.eval.metrics",
    "method_names": "locar.eval.methods",
    "write_report": "locar.eval.report",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'locar.eval' has no attribute {name!r}")
    return getattr(import_module(module), name)
