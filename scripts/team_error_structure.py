#!/usr/bin/env python3
"""Where the team's remaining error sits: what the displays' filters share, and what team fusion averages.

    python3 scripts/team_error_structure.py scenarios/paper-3floor-5users.toml --seeds 1,2,3 --warmup 180

Team fusion (docs/estimator.md section 10) averages, for each display-target pair, the views of every
filter in the team: the display's own, the target's view of the display inverted, and each other
teammate's two views composed. Averaging removes what the filters disagree about and keeps what they
share. This replays a source as ``locar eval --methods locar --seed S`` does (the same replays, the same
delivery of the published estimates, the same fused estimates, so its fused figures are the eval's) and
measures, on the scored instants from ``--warmup`` on:

- the 3-D error of each kind of view and of the fused estimate (median / p90, m);
- the fused error along the true line of sight and across it (medians, m);
- for each display and instant with every target scored: the share of the fused error's horizontal
  variance that one translation common to all the display's targets explains, and the share one rotation
  about the display plus a translation explains, each beside the share such a fit explains of errors
  that have no common part (the fit's parameter count over the data's, 2/(2n) and 3/(2n) for n targets);
- node errors: each filter's horizontal error of every node (itself included, at zero), gauge-free (the
  mean over the nodes removed, in the world frame), for the filter's own node, for the other nodes, and
  averaged over the filters (medians, m). Where the mean over the filters errs as much as one filter, the
  filters share their error and no fusion of their estimates removes it.

A diagnostic: it prints figures and changes nothing. Seeds as ``locar eval --seed`` (the simulation and
every filter).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from locar.core.frames import quaternion_to_matrix
from locar.core.team_fusion import fuse_estimate, team_candidates
from locar.eval.methods import EvalContext
from locar.eval.plan import build_plan
from locar.eval.replay import replay_displays, views_at_rows
from locar.eval.runner import building_prior, load_source


def view_errors(source: str, seed: int, warmup_s: float, workers: int, duration_s: float | None = None) -> dict:
    """Replay ``source`` with ``seed`` (its first ``duration_s`` seconds, all when None) and gather, per
    scored row from ``warmup_s`` on, every view's and the fused estimate's display-to-target vector
    (display VIO frame), with the truth and the frames."""
    from locar.core.config import FilterConfig

    loaded = load_source(source, seed, duration_s)
    rec = loaded.recording
    plan = build_plan(rec)
    config = FilterConfig.from_dict(building_prior(rec))
    context = EvalContext(seed=loaded.seed, filter_config=config, network=loaded.network, workers=workers)
    results, context, publish = replay_displays(rec, plan, context, "locar")
    if not publish:
        raise SystemExit(f"{source}: team fusion needs at least two displays")
    kinds = {n.id: n.kind for n in rec.nodes}
    rows = []
    for res in results:
        for j, views in views_at_rows(plan, context, results, res):
            own = res.own[j]
            row = res.rows[j]
            t = float(plan.t[row])
            if own is None or own.position_camera is None or t - plan.start_time < warmup_s:
                continue
            static = kinds.get(own.target) == "static"
            rotation = res.display_rotation[j]
            fused = fuse_estimate(own, res.display, res.display_vio[j], rotation, static, views,
                                  config.team_fusion_max_age_s, config.team_fusion_floor_m2,
                                  config.team_fusion_min_teammates)
            entry = {"t": t, "display": res.display, "target": own.target, "truth": rotation @ plan.true_cam[row],
                     "world": quaternion_to_matrix(plan.display_orientation[row]) @ rotation.T,
                     "own": np.asarray(own.position) - res.display_vio[j],
                     "fused": np.asarray(fused.position) - res.display_vio[j], "inverted": [], "composed": []}
            for teammate in views.teammates():
                # A teammate's candidate on its own: its views as fresh as team fusion requires.
                def fresh(node: str):
                    a = views.newest(teammate, node)
                    return {} if a is None or own.t - a.t > config.team_fusion_max_age_s else {teammate: a}

                of_display, of_target = fresh(res.display), fresh(own.target)
                if not of_display:
                    continue
                target_vio = None if static else own.target_vio_position
                for vector, _, _ in team_candidates(res.display_vio[j], target_vio, of_display, of_target, own.target):
                    kind = "inverted" if teammate == own.target else "composed"
                    entry[kind].append(vector)
            rows.append(entry)
    return {"rows": rows, "duration_s": rec.duration_s}


def _median_p90(values: list[float]) -> str:
    return "-" if not values else f"{np.median(values):.3f} / {np.percentile(values, 90):.2f}"


def structure(rows: list[dict]) -> dict[str, str]:
    """The figures of the module docstring for one replay's rows."""
    out: dict[str, str] = {}
    err = {k: [] for k in ("own", "inverted", "composed", "fused")}
    along, across = [], []
    for r in rows:
        err["own"].append(float(np.linalg.norm(r["own"] - r["truth"])))
        err["fused"].append(float(np.linalg.norm(r["fused"] - r["truth"])))
        for kind in ("inverted", "composed"):
            err[kind] += [float(np.linalg.norm(v - r["truth"])) for v in r[kind]]
        e = r["fused"] - r["truth"]
        sight = r["truth"] / max(float(np.linalg.norm(r["truth"])), 1e-9)
        along.append(abs(float(e @ sight)))
        across.append(float(np.linalg.norm(e - (e @ sight) * sight)))
    for kind, values in err.items():
        out[f"{kind} median / p90 m"] = _median_p90(values)
    out["fused along / across the line of sight m"] = f"{np.median(along):.3f} / {np.median(across):.3f}"

    # Common parts per display and instant: horizontal errors in the display's VIO frame.
    by_instant = defaultdict(list)
    for r in rows:
        by_instant[(r["display"], r["t"])].append(r)
    n_targets = max(len(g) for g in by_instant.values())
    total = translation = rigid = 0.0
    for group in by_instant.values():
        if len(group) < n_targets:
            continue
        rel = np.array([r["truth"][[0, 2]] for r in group])
        e = np.array([(r["fused"] - r["truth"])[[0, 2]] for r in group]).reshape(-1)
        # e = omega * (r_z, -r_x) + tau: a small turn about +y and a shift
        design = np.zeros((e.size, 3))
        design[0::2, 0], design[1::2, 0] = rel[:, 1], -rel[:, 0]
        design[0::2, 1], design[1::2, 2] = 1.0, 1.0
        fit, *_ = np.linalg.lstsq(design, e, rcond=None)
        total += float(e @ e)
        shifted = e.reshape(-1, 2) - e.reshape(-1, 2).mean(axis=0)
        translation += float((shifted * shifted).sum())
        residual = e - design @ fit
        rigid += float(residual @ residual)
    if total > 0.0:
        out["display-common translation share (chance)"] = f"{1 - translation / total:.2f} ({1 / n_targets:.2f})"
        out["display-common turn + translation share (chance)"] = f"{1 - rigid / total:.2f} ({1.5 / n_targets:.2f})"

    # Node errors per filter, gauge-free, in the world frame (the display's true orientation).
    by_time = defaultdict(dict)
    for r in rows:
        by_time[r["t"]][(r["display"], r["target"])] = (r["world"] @ (r["own"] - r["truth"]))[[0, 2]]
    nodes = sorted({d for views in by_time.values() for d, _ in views})
    own_node, other_nodes, team_mean = [], [], []
    for views in by_time.values():
        per_filter = {}
        for f in nodes:
            errors = {f: np.zeros(2)}
            errors.update({k: views[(f, k)] for k in nodes if (f, k) in views})
            if len(errors) < len(nodes):
                continue
            centre = np.mean(list(errors.values()), axis=0)
            per_filter[f] = {k: v - centre for k, v in errors.items()}
        if len(per_filter) < len(nodes):
            continue
        for f, errors in per_filter.items():
            for k, v in errors.items():
                (own_node if k == f else other_nodes).append(float(np.linalg.norm(v)))
        for k in nodes:
            team_mean.append(float(np.linalg.norm(np.mean([per_filter[f][k] for f in nodes], axis=0))))
    if team_mean:
        out["node error: own node / other nodes / mean over filters m"] = (
            f"{np.median(own_node):.3f} / {np.median(other_nodes):.3f} / {np.median(team_mean):.3f}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", help="scenario file (*.toml) or recording directory")
    parser.add_argument("--seeds", default="1", help="comma-separated seeds, as locar eval --seed (default: 1)")
    parser.add_argument("--warmup", type=float, default=180.0, help="score from this many seconds on (default 180)")
    parser.add_argument("--workers", type=int, default=2, help="processes for the replays (default 2)")
    parser.add_argument("--duration", type=float, default=None, help="replay only the first S seconds")
    args = parser.parse_args()
    for seed in (int(s) for s in args.seeds.split(",")):
        figures = structure(view_errors(args.source, seed, args.warmup, args.workers, args.duration)["rows"])
        print(f"seed {seed}, from {args.warmup:g} s on:")
        for name, value in figures.items():
            print(f"  {name:55s} {value}")


if __name__ == "__main__":
    main()
