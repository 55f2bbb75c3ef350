#!/usr/bin/env python3
"""Time the estimator's hot numba kernels one by one, on the inputs a real session gives them.

    python3 scripts/kernel_timings.py                 # 5 users, 30 s of the bench's synthetic stream
    python3 scripts/kernel_timings.py --users 20 --calls 100

``locar bench`` reads the whole filter's CPU share, which moves by +-25 % with the load on a shared
machine; a kernel change needs a steadier reading. This replays the bench's stream once
(``locar.bench.synthetic_stream``), records copies of the arguments of the first ``--calls`` calls of each
kernel below, then times each kernel on fresh copies of its recorded arguments (each call on its own,
warm in cache as in the filter, in process CPU time as ``locar bench``; the best of ``--repeats``
passes) and prints microseconds per call and a
digest of everything the calls wrote. Two checkouts whose digests agree compute the same bits, e.g.

    git worktree add /tmp/base HEAD~1
    PYTHONPATH=/tmp/base/sdk/python python3 scripts/kernel_timings.py
    python3 scripts/kernel_timings.py
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from collections.abc import Callable

import numpy as np

import locar.core.rbpf as rbpf
import locar.core.reseed as reseed
from locar.bench import _replay, synthetic_stream, warm_up
from locar.core.config import FilterConfig

# (module, name) of each kernel, as the filter looks it up at call time.
KERNELS = [
    (rbpf, "range_update_kernel"),
    (rbpf, "peer_range_kernel"),
    (rbpf, "move_target_particles"),
    (rbpf, "drift_particles"),
    (rbpf, "perturb_sets"),
    (rbpf, "set_moments_kernel"),
    (rbpf, "resample_rows"),
    (reseed, "search_window"),
    (reseed, "team_cost"),
]


def _copied(args: tuple) -> tuple:
    return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)


def capture(users: int, duration_s: float, calls: int, seed: int = 0) -> dict[str, list[tuple]]:
    """Arguments (copied before the call, as the kernels write in place) of the first ``calls`` calls of
    each kernel in a replay of the bench's synthetic ``users``-node stream."""
    recorded: dict[str, list[tuple]] = {name: [] for _, name in KERNELS}
    originals = {(module, name): getattr(module, name) for module, name in KERNELS}

    def recording(name: str, kernel: Callable) -> Callable:
        def call(*args):
            if len(recorded[name]) < calls:
                recorded[name].append(_copied(args))
            return kernel(*args)
        return call

    for (module, name), kernel in originals.items():
        setattr(module, name, recording(name, kernel))
    try:
        _replay(synthetic_stream(users, duration_s, seed), FilterConfig(), "locar", seed)
    finally:
        for (module, name), kernel in originals.items():
            setattr(module, name, kernel)
    return recorded


def time_kernels(recorded: dict[str, list[tuple]], repeats: int = 5) -> list[tuple[str, int, float, str]]:
    """Rows (kernel, calls, microseconds per call, digest of the outputs) for each recorded kernel."""
    rows = []
    for module, name in KERNELS:
        calls = recorded[name]
        if not calls:
            continue
        kernel = getattr(module, name)
        best = float("inf")
        written: list[tuple] = []
        for _ in range(repeats):
            total = 0.0
            written = []
            for args in calls:
                fresh = _copied(args)
                started = time.process_time()
                kernel(*fresh)
                total += time.process_time() - started
                written.append(fresh)
            best = min(best, total)
        digest = hashlib.sha256()
        for args in written:
            for a in args:
                if isinstance(a, np.ndarray):
                    digest.update(a.tobytes())
        rows.append((name, len(calls), 1e6 * best / len(calls), digest.hexdigest()[:16]))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--users", type=int, default=5)
    parser.add_argument("--duration", type=float, default=30.0, help="session seconds replayed (default 30)")
    parser.add_argument("--calls", type=int, default=300, help="calls recorded per kernel (default 300)")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes; the best counts (default 5)")
    args = parser.parse_args(argv)
    warm_up()  # compile or load every kernel first
    recorded = capture(args.users, args.duration, args.calls)
    print(f"{'kernel':<24} {'calls':>5} {'us/call':>9}  digest")
    for name, n, us, digest in time_kernels(recorded, args.repeats):
        print(f"{name:<24} {n:>5} {us:>9.1f}  {digest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
