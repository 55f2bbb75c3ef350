"""Checks of option values shared by the subcommands, before any work starts: argparse ``type=``
callables (bad values end as usage errors, exit 2, naming the option) and :func:`check_duration`.
Standard library only (``locar --help`` stays instant)."""

from __future__ import annotations

import argparse
import math

#: Longest simulated / evaluated run the CLI accepts, seconds (one day).
MAX_DURATION_S = 86_400.0


def _int_at_least(text: str, lo: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}") from None
    if value < lo:
        raise argparse.ArgumentTypeError(f"{what} an integer >= {lo}, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (what numpy's generators accept)."""
    return _int_at_least(text, 0, "a seed must be")


def positive_int(text: str) -> int:
    """A count of workers, threads...: an integer >= 1."""
    return _int_at_least(text, 1, "must be")


def check_duration(value: float | None, option: str = "--duration") -> float | None:
    """A run length in seconds (None = the default): finite, > 0 and at most :data:`MAX_DURATION_S`
    (one day); a ConfigError naming ``option`` otherwise (exit 1, like the scenario's own check)."""
    if value is None:
        return None
    if not (math.isfinite(value) and 0.0 < value <= MAX_DURATION_S):
        from locar.errors import ConfigError

        raise ConfigError(option, f"must be a finite number of seconds > 0 and at most {MAX_DURATION_S:g} "
                                  f"(one day), got {value!r}")
    return value
