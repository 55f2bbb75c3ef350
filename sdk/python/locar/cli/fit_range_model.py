"""``locar fit-range-model``: fit the filter's range likelihood to ranges with true distances.

    locar fit-range-model SOURCE [SOURCE...] [--model mixture|gaussian|paper] [--calibrated]
                          [--out FRAGMENT.toml] [--json FILE] [--evaluate FRAGMENT.toml]

SOURCE: a CSV range table, a recording directory with ground truth, or a TIERS-layout ROS 2 bag.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sources", type=Path, nargs="+", help="CSV range tables, recordings or bags (pooled)")
    parser.add_argument("--model", choices=("mixture", "gaussian", "paper"), default="mixture",
                        help="range likelihood to fit: the filter's mixture (LOS core + NLOS tail), a plain "
                             "Gaussian, or the paper's model (by coverage, no density) (default: %(default)s)")
    parser.add_argument(
        "--calibrated", action="store_true",
        help="first remove per-node biases (least squares on the same data): the model a calibrated board sees",
    )
    parser.add_argument("--evaluate", type=Path, default=None, metavar="FRAGMENT.toml",
                        help="do not fit: judge the range model in this config fragment (or 'defaults': the "
                             "filter's built-in defaults) on the sources")
    parser.add_argument("--out", type=Path, default=None, help="write the fitted model as a TOML config fragment")
    parser.add_argument("--json", type=Path, default=None, help="write the fit and goodness of fit as JSON")


def run(args: argparse.Namespace) -> int:
    import tomllib

    from locar.datasets.calibration import calibrate_with_groundtruth
    from locar.datasets.range_fit import evaluate, fit_range_model, subtract_node_biases
    from locar.datasets.range_tables import RangePairs
    from locar.datasets.sources import load_pairs
    from locar.cli._files import check_output_file, writing
    from locar.errors import ConfigError

    for option, path in (("--out", args.out if args.evaluate is None else None), ("--json", args.json)):
        if path is not None:
            check_output_file(path, option)
    pairs = RangePairs.concat([load_pairs(p) for p in args.sources])
    node_biases = None
    if args.calibrated:
        cal = calibrate_with_groundtruth(pairs)
        node_biases = {k: round(v, 4) for k, v in cal.node_bias_m.items()}
        pairs = subtract_node_biases(pairs, cal.node_bias_m)
    if args.evaluate is not None:
        from locar.core.config import FilterConfig

        if str(args.evaluate) == "defaults":
            fragment = {}
            model = FilterConfig().range_model
        else:
            try:
                fragment = tomllib.loads(args.evaluate.read_text())
            except (OSError, tomllib.TOMLDecodeError) as err:
                raise ConfigError("<file>", f"cannot read the fragment: {err}", source=args.evaluate) from err
            model = fragment.pop("range_model", "mixture")
        config = FilterConfig.from_dict(fragment)  # validates the keys
        keys = ("range_bias_m", "range_sigma_m", "range_band_m", "nlos_prob", "nlos_bias_mean_m",
                "outlier_prob", "outlier_range_m")
        fit = evaluate(model, {k: getattr(config, k) for k in keys}, pairs)
    else:
        fit = fit_range_model(pairs, args.model)
    if node_biases:
        from dataclasses import replace

        fit = replace(fit, node_biases=node_biases)
    print(f"{'evaluated' if args.evaluate else 'fitted'} {fit.model} on {fit.n} ranges from {fit.source}")
    if fit.dropped_beyond_bound:
        print(f"dropped {fit.dropped_beyond_bound} rows whose range, true distance or residual is beyond "
              "300 m (no UWB measurement)")
    if node_biases:
        print("per-node biases removed first: " + ", ".join(f"{k} {v:+.3f}" for k, v in node_biases.items()))
    for k, v in fit.params.items():
        print(f"  {k:18s} {v:.5g}")
    if fit.model == "paper":
        print(f"  3-sigma band holds {100 * fit.coverage:.1f} % of the residuals (paper model: no density)")
    else:
        print(f"log-likelihood per sample {fit.loglik_per_sample:.4f}   KS distance {fit.ks:.4f}")
        print("quantiles of z - d (m):   q    data   model")
        for q, a, b in fit.quantiles:
            print(f"                      {q:5.2f} {a:+7.3f} {b:+7.3f}")
    print("per-pair median error / robust sigma (m):")
    for p in fit.pair_biases:
        print(f"  {p.pair:28s} n={p.n:6d} {p.median_m:+.3f} {p.sigma_m:.3f}")
    if args.out is not None and args.evaluate is None:
        with writing(args.out, "--out"):
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(fit.to_toml())
        print(f"wrote {args.out}")
    if args.json is not None:
        with writing(args.json, "--json"):
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(fit.to_dict(), indent=2) + "\n")
    return 0
