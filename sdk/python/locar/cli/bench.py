"""``locar bench``: compute cost of one display's filter at the reference rates (design.md 7)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from locar.cli._types import MAX_DURATION_S, seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--users", default="2,3,4,5,10,20,50", help="comma-separated user counts (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=60.0, help="session seconds per row (default: %(default)s)")
    parser.add_argument("--method", default="locar", choices=("locar", "independent"),
                        help="estimator whose filter is measured (default: %(default)s)")
    parser.add_argument("--seed", type=seed, default=0, help="filter seed, >= 0 (default: %(default)s)")
    parser.add_argument("--config", type=Path, help="TOML/JSON file of FilterConfig overrides (default: none, the built-in defaults)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="one FilterConfig override on top of --config, TOML value syntax (repeatable), "
                             "as in locar eval, e.g. --set ensemble_members=3")
    parser.add_argument("--no-heap", action="store_true", help="skip the tracemalloc pass (default: run it, for the heap MB column)")
    parser.add_argument("--scenario", type=Path, metavar="TOML",
                        help="replay display u1 of this simulated scenario (its user count set per row) instead of "
                             "the synthetic worst-case stream (every node polling every 100 ms, all in range)")
    parser.add_argument("--json", type=Path, help="write {\"rows\": [...]} here")


def run(args: argparse.Namespace) -> int:
    # Single-threaded, as the targets are stated for one core; set before numba is imported.
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from locar.bench import run_bench
    from locar.cli.eval import filter_overrides
    from locar.core.config import FilterConfig
    from locar.errors import ConfigError
    from locar.machine import machine_info

    try:
        users = [int(u) for u in args.users.split(",") if u.strip()]
    except ValueError:
        raise ConfigError("--users", f"expected comma-separated integers, got {args.users!r}") from None
    if not users or min(users) < 2:
        raise ConfigError("--users", "every user count must be >= 2 (a display and at least one peer)")
    if not 1.0 < args.duration <= MAX_DURATION_S:  # NaN fails it too
        raise ConfigError("--duration", f"must be > 1 s and at most {MAX_DURATION_S:g} s, got {args.duration}")
    settings = _load_fragment(args.config) if args.config is not None else {}
    settings = {**settings, **(filter_overrides(None, args.overrides) or {})}
    config = FilterConfig.from_dict(settings)
    if args.scenario is not None and not args.scenario.is_file():
        raise ConfigError("--scenario", f"{args.scenario}: no such scenario file")
    rows = run_bench(users, args.duration, config=config, method=args.method, seed=args.seed,
                     measure_heap=not args.no_heap, scenario=args.scenario)
    print(f"{'users':>5} {'cpu %':>7} {'memory MB':>10} {'realtime x':>11} {'particle upd/s':>15} {'ranges/s':>9} {'heap MB':>8}")
    for r in rows:
        print(f"{r.users:>5} {r.cpu_percent:>7.2f} {r.memory_mb:>10.2f} {r.realtime_factor:>11.1f} "
              f"{r.particle_updates_per_s:>15.3g} {r.ranges_per_s:>9.1f} {r.tracemalloc_peak_mb:>8.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": [r.to_dict() for r in rows], "machine": machine_info()}, indent=2)
                             + "\n")
    return 0


def _load_fragment(path: Path) -> dict:
    import tomllib

    from locar.errors import ConfigError

    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError("--config", f"cannot read {path}: {err}") from err
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError("--config", f"{path} is not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {err}") from err
    fragment = data.get("filter", data) if isinstance(data, dict) else data
    if not isinstance(fragment, dict):
        raise ConfigError("--config", f"{path}: expected a table of FilterConfig settings, got {type(fragment).__name__}")
    return fragment
