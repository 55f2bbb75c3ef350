"""``locar eval (SCENARIO.toml | RECORDING_DIR)``: evaluate methods on a simulated scenario or a recording
(design.md 7), or ``locar eval --sweep collab|mobility|nlos`` over the shipped scenario families."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from locar.cli._types import check_duration, positive_int, seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", nargs="?", help="scenario file (*.toml, simulated on the fly) or recording directory")
    parser.add_argument("--methods", default=None,
                        help="comma-separated methods (default: locar,independent,vio-only,oracle)")
    parser.add_argument("--json", metavar="FILE", help="write the stable results JSON here ('-' = stdout)")
    parser.add_argument("--report", metavar="DIR", help="write plots, results.json and summary.md here")
    parser.add_argument("--tum", metavar="DIR", help="export estimated and true per-pair relative trajectories (TUM)")
    parser.add_argument("--seed", type=seed, default=None,
                        help="seed (>= 0) of the simulation and every filter (default: the scenario's seed, 0 for recordings)")
    parser.add_argument("--filter-seeds", metavar="S1,S2,...", default=None,
                        help="run the filters once per seed on one simulation (seeded by --seed) and pool the "
                             "statistics; prints each seed's median (a single run moves by a few cm with the seed)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="evaluate only the first S seconds (at most 86400)")
    parser.add_argument("--warmup", type=float, default=0.0, metavar="S",
                        help="score only instants at least S seconds after the session start (the methods still "
                             "run from the start; default: %(default)s, every instant)")
    parser.add_argument("--interval", type=float, default=5.0, metavar="S",
                        help="ground-truth sampling interval for dense ground truth (default: %(default)s s)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="processes (>= 1) for per-display replays (default: 1)")
    parser.add_argument("--filter-config", metavar="FILE", help="TOML file of FilterConfig overrides")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="one FilterConfig override, TOML value syntax (repeatable), e.g. --set target_particles=64")
    parser.add_argument("--sweep", choices=("collab", "mobility", "nlos", "all"),
                        help="run a scenario family instead of one source and plot it into --report DIR")
    parser.add_argument("--sim-seeds", metavar="S1,S2,...", default=None,
                        help="with --sweep: simulate every scenario once per seed and pool each row over them "
                             "(default: once, with --seed or the scenario's own)")
    parser.add_argument("--scenarios", default="scenarios", metavar="DIR",
                        help="where the scenario files of --sweep live (default: %(default)s)")


def filter_overrides(config_file: str | None, overrides: list[str]) -> dict | None:
    """Merge a TOML file and ``KEY=VALUE`` pairs into one dict of FilterConfig overrides (None if empty)."""
    import tomllib

    from locar.errors import ConfigError

    merged: dict = {}
    if config_file:
        try:
            with open(config_file, "rb") as fh:
                merged.update(tomllib.load(fh))
        except OSError as err:
            raise ConfigError("--filter-config", f"cannot read {config_file}: {err.strerror}") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError("--filter-config", f"{config_file} is not valid TOML: {err}") from err
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        try:
            merged.update(tomllib.loads(f"{key.strip()} = {value.strip()}"))
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(key.strip(), f"value {value!r} is not a TOML value (quote strings)") from err
    return merged or None


def command_line(args: argparse.Namespace) -> str:
    """The ``locar eval`` command that reproduces this run (written into summary.md)."""
    parts = ["locar eval", str(args.source)]
    if args.methods:
        parts.append(f"--methods {args.methods}")
    if args.seed is not None:
        parts.append(f"--seed {args.seed}")
    if args.filter_seeds:
        parts.append(f"--filter-seeds {args.filter_seeds}")
    if args.duration is not None:
        parts.append(f"--duration {args.duration:g}")
    if args.warmup:
        parts.append(f"--warmup {args.warmup:g}")
    if args.interval != 5.0:
        parts.append(f"--interval {args.interval:g}")
    if args.filter_config:
        parts.append(f"--filter-config {args.filter_config}")
    parts += [f"--set {o}" for o in args.overrides]
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    from locar.cli._files import check_output_dir
    from locar.errors import ConfigError
    from locar.eval.progress import ProgressBar

    config = filter_overrides(args.filter_config, args.overrides)
    check_duration(args.duration)
    if args.sweep and args.filter_seeds is not None:
        raise ConfigError("--filter-seeds", "a sweep runs each scenario once; drop --filter-seeds or --sweep")
    if args.sweep and args.warmup:
        raise ConfigError("--warmup", "sweeps score full runs; drop --warmup or --sweep")
    if args.sim_seeds is not None and not args.sweep:
        raise ConfigError("--sim-seeds", "only with --sweep; for one scenario use --seed, or --filter-seeds")
    if args.sweep:
        from locar.eval.sweeps import run_sweeps

        if not args.report:
            raise ConfigError("--report", "--sweep needs --report DIR for its plots and tables")
        check_output_dir(args.report, "--report")
        bar = ProgressBar()
        try:
            paths = run_sweeps(args.sweep, Path(args.scenarios), Path(args.report), seed=args.seed,
                               duration_s=args.duration, filter_config=config, workers=args.workers,
                               progress=bar, methods=args.methods, interval_s=args.interval,
                               sim_seeds=None if args.sim_seeds is None else parse_seeds(args.sim_seeds, "--sim-seeds"))
        finally:
            bar.close()
        print(f"sweep written to {args.report} ({len(paths)} files)")
        return 0
    if not args.source:
        raise ConfigError("source", "give a scenario file or a recording directory (or --sweep NAME)")

    if args.filter_seeds is not None:
        return _run_seeds(args, config)

    from locar.cli._files import writing
    from locar.eval.report import format_table, write_report
    from locar.eval.runner import evaluate

    _check_outputs(args)
    bar = ProgressBar()
    try:
        result = evaluate(args.source, args.methods, args.seed, args.duration, filter_config=config,
                          interval_s=args.interval, warmup_s=args.warmup, workers=args.workers, progress=bar)
    finally:
        bar.close()
    _print_results(result.to_json(), format_table(result), args.json)
    if args.report:
        with writing(args.report, "--report"):
            write_report(result, args.report, command=command_line(args))
        print(f"report written to {args.report}", file=sys.stderr if args.json == "-" else sys.stdout)
    if args.tum:
        from locar.eval.export import export_tum

        with writing(args.tum, "--tum"):
            files = export_tum(result, args.tum)
        print(f"{len(files)} TUM trajectories written to {args.tum}", file=sys.stderr if args.json == "-" else sys.stdout)
    return 0


def parse_seeds(text: str, flag: str = "--filter-seeds") -> list[int]:
    """``"1,2,3"`` -> [1, 2, 3]; a clear ConfigError naming ``flag`` otherwise."""
    from locar.errors import ConfigError

    try:
        seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(flag, f"expected comma-separated integers, got {text!r}") from None
    if not seeds:
        raise ConfigError(flag, f"give at least one seed, e.g. {flag} 1,2,3")
    negative = [s for s in seeds if s < 0]
    if negative:
        raise ConfigError(flag, f"seeds must be integers >= 0, got {negative[0]}")
    return seeds


def _check_outputs(args: argparse.Namespace) -> None:
    """Fail before the (long) evaluation when an output path cannot be written."""
    from locar.cli._files import check_output_dir, check_output_file

    if args.json and args.json != "-":
        check_output_file(args.json, "--json")
    for option, value in (("--report", args.report), ("--tum", args.tum)):
        if value:
            check_output_dir(value, option)


def _run_seeds(args: argparse.Namespace, config: dict | None) -> int:
    from locar.errors import ConfigError
    from locar.eval.progress import ProgressBar
    from locar.eval.report import format_seeds_table
    from locar.eval.runner import evaluate_seeds

    for flag, value in (("--report", args.report), ("--tum", args.tum)):
        if value:
            raise ConfigError(flag, f"{flag} writes one run; drop it, or run without --filter-seeds")
    seeds = parse_seeds(args.filter_seeds)
    _check_outputs(args)
    bar = ProgressBar()
    try:
        result = evaluate_seeds(args.source, args.methods, seeds, args.seed, args.duration, filter_config=config,
                                interval_s=args.interval, warmup_s=args.warmup, workers=args.workers, progress=bar)
    finally:
        bar.close()
    _print_results(result.to_json(), format_seeds_table(result), args.json)
    return 0


def _print_results(js: dict, table: str, json_arg: str | None) -> None:
    """``--json -``: the JSON alone on stdout (so it can be piped); otherwise the table, and the JSON
    written to the ``--json`` file when one is given."""
    if json_arg == "-":
        json.dump(js, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return
    print(table)
    if json_arg:
        from locar.cli._files import writing

        with writing(json_arg, "--json"):
            Path(json_arg).parent.mkdir(parents=True, exist_ok=True)
            Path(json_arg).write_text(json.dumps(js, indent=2) + "\n")
        print(f"results written to {json_arg}")
