"""Scenario sweeps of the paper's "Impact of Collaborative Localization" and "Sensitivity Analysis".

- ``collab``: 1 mobile user + N static tags, ``locar`` vs ``independent``: median 3D error vs N (paper:
  independent stays near 0.9 m, the RBPF falls to 0.22 m at 9 tags). As in the paper, one run is
  recorded with every tag (the ``collab-*`` scenario with the most tags, simulated once) and each N is
  evaluated on random subsets of N of its tags (the other tags' data removed), so the walk, the VIO and
  the MAC's ranging rates are the same for every N and only the number of tags changes. The N are the tag
  counts of the ``collab-*`` files.
- ``mobility``: walking in pairs / random / fast (``mobility-*`` scenarios).
- ``nlos``: mostly-LOS single floor / mixed / 3 floors heavy NLOS (``nlos-*`` scenarios).

Run with ``locar eval --sweep collab|mobility|nlos|all --report DIR [--duration S]``: each family writes a
plot, a JSON table and a Markdown table into DIR.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from locar.errors import ConfigError
from locar.eval.plan import DEFAULT_INTERVAL_S
from locar.machine import describe_machine, machine_info

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Family:
    """A scenario family: files matching ``pattern``, the ``plotted`` methods (the paper's figure) and the
    default ``methods`` evaluated (every method, so each row of the JSON table is a full evaluation)."""

    name: str
    pattern: str
    plotted: tuple[str, ...]
    title: str
    methods: tuple[str, ...] = ("locar", "independent", "vio-only", "oracle")


FAMILIES: dict[str, Family] = {
    "collab": Family("collab", "collab-*.toml", ("locar", "independent"),
                     "Collaborative impact: 1 mobile user + N static tags"),
    "mobility": Family("mobility", "mobility-*.toml", ("locar", "independent", "vio-only", "oracle"),
                       "Sensitivity to the mobility pattern"),
    "nlos": Family("nlos", "nlos-*.toml", ("locar", "independent", "vio-only", "oracle"),
                   "Sensitivity to NLOS conditions"),
}


# Random tag subsets per tag count in the collab sweep (one when N is every tag): enough that the curve
# is not one lucky or unlucky placement, few enough that the sweep stays a few minutes per method.
SUBSETS_PER_COUNT = 4


def tag_subsets(tags: list[str], counts: list[int], per_count: int, rng: np.random.Generator) -> dict[int, list[tuple[str, ...]]]:
    """For each N in ``counts``, up to ``per_count`` distinct random subsets of N of ``tags`` (sorted ids);
    all of them when fewer exist, the single full set when N is every tag. Counts above len(tags) are
    refused."""
    out: dict[int, list[tuple[str, ...]]] = {}
    for n in counts:
        if not 1 <= n <= len(tags):
            raise ConfigError("static_tags.count", f"a subset of {n} tags needs 1 to {len(tags)} tags in the recorded run")
        possible = math.comb(len(tags), n)
        chosen: list[tuple[str, ...]] = []
        if possible <= per_count:
            chosen = [tuple(c) for c in itertools.combinations(sorted(tags), n)]
        else:
            while len(chosen) < per_count:
                pick = tuple(sorted(rng.choice(tags, size=n, replace=False).tolist()))
                if pick not in chosen:
                    chosen.append(pick)
        out[n] = chosen
    return out


def family_scenarios(family: Family, scenarios_dir: Path) -> list[Path]:
    files = sorted(Path(scenarios_dir).glob(family.pattern))
    if not files:
        raise ConfigError(
            "--scenarios", f"no {family.pattern} scenario files in {scenarios_dir}; pass --scenarios DIR"
        )
    return files


def _static_tag_count(path: Path) -> int:
    import tomllib

    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    return int(data.get("static_tags", {}).get("count", 0))


def _row(path: Path, result) -> dict[str, Any]:
    js = result.to_json()
    return {"scenario": path.stem, "source": str(path), "duration_s": js["duration_s"],
            "static_tags": js["static"], "methods": js["methods"], "skipped": js["skipped"]}


def run_family(family: Family, scenarios_dir: Path, out_dir: Path, *, seed=None, duration_s=None,
               filter_config=None, workers: int = 1, progress=None, methods=None, sim_seeds=None,
               interval_s: float = DEFAULT_INTERVAL_S) -> list[Path]:
    """Evaluate every scenario of ``family`` (``methods`` default: the family's); write ``<family>.json``,
    ``<family>.md`` and ``<family>.png``.

    ``sim_seeds``: simulate every scenario once per seed (instead of once, with ``seed`` or its own) and
    pool each row's samples over them, so a row is not one particular walk."""
    from dataclasses import replace as dc_replace

    from locar.eval.methods import parse_methods
    from locar.eval.runner import evaluate

    seeds = None if sim_seeds is None else [int(x) for x in sim_seeds]
    if seeds is not None and (not seeds or len(set(seeds)) != len(seeds)):
        raise ConfigError("--sim-seeds", f"give distinct seeds, got {sim_seeds!r}")
    if methods is not None:
        chosen = parse_methods(methods)
        family = dc_replace(family, methods=chosen, plotted=tuple(m for m in family.plotted if m in chosen) or chosen)
    files = family_scenarios(family, scenarios_dir)
    if family.name == "collab":
        rows = _collab_rows(family, files, seeds=seeds or [seed], duration_s=duration_s, interval_s=interval_s,
                            filter_config=filter_config, workers=workers, progress=progress)
    elif seeds is None:
        rows = []
        for path in files:
            log.info("sweep %s: %s", family.name, path)
            result = evaluate(path, family.methods, seed, duration_s, filter_config=filter_config, workers=workers,
                              interval_s=interval_s,
                              progress=(lambda m, f, p=path.stem: progress(f"{p}:{m}", f)) if progress else None)
            rows.append(_row(path, result))
    else:
        rows = [_pooled_scenario_row(family, path, seeds, duration_s=duration_s, interval_s=interval_s,
                                     filter_config=filter_config, workers=workers, progress=progress) for path in files]
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / f"{family.name}.json"
    machine = machine_info()
    js.write_text(json.dumps({"family": family.name, "rows": rows, "machine": machine}, indent=2) + "\n")
    md = out_dir / f"{family.name}.md"
    md.write_text(_markdown(family, rows, duration_s, seeds, interval_s, machine))
    png = out_dir / f"{family.name}.png"
    _plot(family, rows, png)
    return [js, md, png]


def _pooled_with_medians(metrics: list, key: str) -> dict[str, Any]:
    """A row's entry for one method: the statistics pooled over its runs, and each run's median as ``key``."""
    from locar.eval.runner import json_number, pooled_json

    return {**pooled_json(metrics), key: [json_number(m.error_stats.median) for m in metrics]}


def _pooled_scenario_row(family: Family, path: Path, seeds: list[int], *, duration_s, interval_s, filter_config,
                         workers, progress) -> dict[str, Any]:
    """One scenario simulated once per seed, every method's samples pooled over the runs."""
    from locar.eval.runner import evaluate

    pooled: dict[str, list] = {}
    skipped: dict[str, str] = {}
    duration = 0.0
    for s in seeds:
        log.info("sweep %s: %s, simulation seed %d", family.name, path, s)
        result = evaluate(path, family.methods, s, duration_s, filter_config=filter_config, workers=workers,
                          interval_s=interval_s,
                          progress=(lambda m, f, p=f"{path.stem}@{s}": progress(f"{p}:{m}", f)) if progress else None)
        skipped.update(result.skipped)
        duration = result.duration_s
        for name, res in result.methods.items():
            pooled.setdefault(name, []).append(res.metrics)
    methods = {name: _pooled_with_medians(metrics, "seed_medians") for name, metrics in pooled.items()}
    return {"scenario": path.stem, "source": str(path), "duration_s": round(float(duration), 3),
            "static_tags": _static_tag_count(path), "simulation_seeds": list(seeds), "methods": methods,
            "skipped": skipped}


def _collab_rows(family: Family, files: list[Path], *, seeds, duration_s, interval_s, filter_config, workers,
                 progress) -> list[dict[str, Any]]:
    """The paper's protocol (module docstring): one run with every tag, each tag count on subsets of it;
    with several simulation ``seeds`` (None = the scenario's own), one such run per seed. A row pools the
    scored samples of all its subsets (so each subset weighs by its samples)."""
    from locar.eval.runner import evaluate, load_source

    counts = sorted({_static_tag_count(f) for f in files})
    base = max(files, key=_static_tag_count)
    pooled: dict[int, dict[str, list]] = {n: {} for n in counts}
    chosen: dict[int, list[list[str]]] = {n: [] for n in counts}
    skipped: dict[str, str] = {}
    tag_total = duration = 0
    for seed in seeds:
        loaded = load_source(base, seed, duration_s)
        tags = loaded.recording.ids_of_kind("static")
        tag_total, duration = len(tags), loaded.recording.duration_s
        subsets = tag_subsets(tags, counts, SUBSETS_PER_COUNT, np.random.default_rng(loaded.seed))
        for n in counts:
            for k, subset in enumerate(subsets[n]):
                log.info("sweep collab: seed %d, %d tags, subset %s", loaded.seed, n, ",".join(subset))
                recording = loaded.recording.without_nodes([t for t in tags if t not in subset])
                label = f"{n} tags ({k + 1}/{len(subsets[n])})"
                result = evaluate(recording, family.methods, loaded.seed, filter_config=filter_config, workers=workers,
                                  network=loaded.network, interval_s=interval_s,
                                  progress=(lambda m, f, p=label: progress(f"{p}:{m}", f)) if progress else None)
                skipped.update(result.skipped)
                chosen[n].append(list(subset))
                for name, res in result.methods.items():
                    pooled[n].setdefault(name, []).append(res.metrics)
    rows = []
    for n in counts:
        methods = {name: _pooled_with_medians(metrics, "subset_medians") for name, metrics in pooled[n].items()}
        row = {"scenario": f"{base.stem}, {n} of {tag_total} tags", "source": str(base),
               "duration_s": round(float(duration), 3), "static_tags": n, "subsets": chosen[n], "methods": methods,
               "skipped": skipped}
        if seeds != [None]:
            row["simulation_seeds"] = list(seeds)
        rows.append(row)
    return rows


def _median(row: dict, method: str) -> float:
    m = row["methods"].get(method)
    v = None if m is None else m["error_3d_m"]["median"]
    return float("nan") if v is None else float(v)


def _p90(row: dict, method: str) -> float:
    m = row["methods"].get(method)
    v = None if m is None else m["error_3d_m"]["p90"]
    return float("nan") if v is None else float(v)


def _f(x, digits: int = 2) -> str:
    return "-" if x is None else f"{float(x):.{digits}f}"


def _markdown(family: Family, rows: list[dict], duration_s, sim_seeds=None, interval_s: float = DEFAULT_INTERVAL_S,
              machine: dict | None = None) -> str:
    """The family's table; ``machine``: the reading written to the JSON beside it (None: read it now)."""
    head = ["scenario", "duration s"] + [f"{m} median m (p90)" for m in family.methods]
    head.append("locar DPE median (p99)")
    lines = [f"# {family.title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["scenario"], f"{r['duration_s']:.0f}"]
        for m in family.methods:
            if m not in r["methods"]:
                cells.append("skipped" if m in r.get("skipped", {}) else "-")
                continue
            cells.append(f"{_f(r['methods'][m]['error_3d_m']['median'])} ({_f(r['methods'][m]['error_3d_m']['p90'])})")
        dpe = r["methods"].get("locar", {}).get("dpe", {})
        cells.append(f"{_f(dpe.get('median'), 3)} ({_f(dpe.get('p99'), 3)})")
        lines.append("| " + " | ".join(cells) + " |")
    cmd = (f"locar eval --sweep {family.name} --methods {','.join(family.methods)} --report DIR"
           + (f" --duration {duration_s:g}" if duration_s else "")
           + (f" --sim-seeds {','.join(map(str, sim_seeds))}" if sim_seeds else "")
           + (f" --interval {interval_s:g}" if interval_s != DEFAULT_INTERVAL_S else ""))
    lines += ["", f"Command: `{cmd}`", "", f"Computed on {describe_machine(machine)}.", ""]
    if sim_seeds:
        lines += [f"Each row pools the samples of simulation seeds {', '.join(map(str, sim_seeds))} (`seed_medians` or "
                  "`subset_medians` in the JSON).", ""]
    if family.name == "collab":
        lines.append("Each row pools random subsets of the tags of one run (`subsets` in the JSON), as the paper did.")
        lines.append("")
        lines.append("Paper (section \"Impact of Collaborative Localization\"): with 1 tag both near 0.9 m; with 9 tags `locar` 0.22 m, `independent` ~0.9 m.")
    return "\n".join(lines) + "\n"


def _plot(family: Family, rows: list[dict], path: Path) -> None:
    from locar.eval.report import COLORS, _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    if family.name == "collab":
        x = np.array([r["static_tags"] for r in rows], dtype=float)
        for m in family.plotted:
            med = np.array([_median(r, m) for r in rows])
            p90 = np.array([_p90(r, m) for r in rows])
            ax.plot(x, med, marker="o", color=COLORS.get(m), label=f"{m} median")
            ax.fill_between(x, med, p90, color=COLORS.get(m), alpha=0.15, label=f"{m} median-p90")
        ax.set_xlabel("number of static tags")
        ax.set_xticks(x)
    else:
        width = 0.8 / len(family.plotted)
        x = np.arange(len(rows))
        for k, m in enumerate(family.plotted):
            med = np.array([_median(r, m) for r in rows])
            ax.bar(x + (k - (len(family.plotted) - 1) / 2) * width, med, width, color=COLORS.get(m), label=m)
        ax.set_xticks(x)
        ax.set_xticklabels([r["scenario"] for r in rows], rotation=15)
        ax.set_xlabel("scenario")
    ax.set_ylabel("median 3D relative error (m)")
    ax.set_ylim(bottom=0.0)
    ax.set_title(family.title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_sweeps(which: str, scenarios_dir: Path, out_dir: Path, **kwargs) -> list[Path]:
    """``which`` = a family name or ``"all"``; returns every file written."""
    names = list(FAMILIES) if which == "all" else [which]
    paths: list[Path] = []
    for name in names:
        if name not in FAMILIES:
            raise ConfigError("--sweep", f"unknown sweep {name!r}; choose one of {', '.join(FAMILIES)}, all")
        paths += run_family(FAMILIES[name], Path(scenarios_dir), Path(out_dir), **kwargs)
    return paths
