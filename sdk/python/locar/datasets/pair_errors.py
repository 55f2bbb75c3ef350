"""Per-pair error breakdown of an evaluation: which (display, target) pairs a median hides.

    python -m locar.datasets.pair_errors REC_DIR [--methods locar,independent] [--seeds 0,1,2]
                                         [--interval 1] [--pairs turtlebot1:turtlebot3,...]

For every scored (display, target) pair and method: the median 3D error over the whole run and over its
second half (is the pair converging?), as the median over the given filter seeds. With ``--pairs`` only
those pairs (both directions), plus their pooled median. Used for docs/evaluation.md ("Real data").
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def pair_errors(source: str, methods: str, seeds: list[int], interval_s: float,
                pairs: list[tuple[str, str]] | None = None) -> dict:
    """``{method: {(display, target): (median_all, median_second_half) per seed, ...}, "pooled": [...]}``
    (errors in metres). ``pairs`` restricts to those unordered pairs."""
    from locar.eval.runner import evaluate

    out: dict = {}
    for seed in seeds:
        res = evaluate(source, methods, seed=seed, interval_s=interval_s)
        plan = res.plan
        for name, result in res.methods.items():
            err = np.linalg.norm(result.run.est_cam - plan.true_cam, axis=1)
            per = out.setdefault(name, {})
            pooled = np.zeros(len(plan), dtype=bool)
            for d in plan.displays:
                for g in sorted(set(plan.target[plan.display == d].tolist())):
                    if pairs is not None and (d, g) not in pairs and (g, d) not in pairs:
                        continue
                    sel = (plan.display == d) & (plan.target == g)
                    e = err[sel]
                    pooled |= sel
                    per.setdefault((d, g), []).append((float(np.nanmedian(e)), float(np.nanmedian(e[len(e) // 2:]))))
            per.setdefault("pooled", []).append(float(np.nanmedian(err[pooled])) if pooled.any() else float("nan"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m locar.datasets.pair_errors", description=__doc__.split("\n")[0])
    parser.add_argument("source")
    parser.add_argument("--methods", default="locar,independent")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--interval", type=float, default=1.0)
    parser.add_argument("--pairs", default=None, help="a:b,c:d (unordered)")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    pairs = [tuple(p.split(":")) for p in args.pairs.split(",")] if args.pairs else None
    out = pair_errors(args.source, args.methods, seeds, args.interval, pairs)
    for method, per in out.items():
        print(f"{method}  (median over seeds {args.seeds} of: whole run / second half, m)")
        for key, vals in per.items():
            if key == "pooled":
                continue
            a = np.median([v[0] for v in vals])
            b = np.median([v[1] for v in vals])
            print(f"  {key[0]:>14s} -> {key[1]:<14s} {a:6.2f} / {b:6.2f}")
        print(f"  pooled median over the listed pairs: {np.median(per['pooled']):.2f} "
              f"(per seed {' '.join(f'{x:.2f}' for x in per['pooled'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
