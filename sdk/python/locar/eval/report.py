"""The report folder of ``locar eval --report DIR`` and ``locar demo`` (issue 4 item 6).

Writes PNG plots (matplotlib, Agg backend, so no display is needed): CDF of 3D error and of DPE for every
method, 3D error and DPE vs true distance, error over time; plus ``results.json`` (the stable JSON of
design.md 7 with curves added) and ``summary.md`` (our numbers beside the paper's and the project targets).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from locar.eval.metrics import BinnedErrors
from locar.eval.runner import EvalResult, SeedsResult
from locar.machine import describe_machine

log = logging.getLogger(__name__)

# Paper ("Localization Accuracy"): medians of the 3D error (m) and LoCAR's DPE median / p99.
PAPER = {
    "locar": {"error_median_m": 0.9, "dpe_median": 0.1, "dpe_p99": 0.5},
    "vio-only": {"error_median_m": 2.5},
    "oracle": {"error_median_m": 0.8},
}
# docs/design.md section 9, reference scenario.
TARGETS = {
    "locar": "median <= 0.6 m, p90 <= 1.5 m, DPE median <= 0.07, p99 <= 0.4",
    "vio-only": "median >= 2 m (the scenario is as hard as the paper's)",
}

# What the convergence figure means: a time near the end of a run is not a broken filter.
CONVERGENCE_NOTE = ("A pair's convergence time is the first time from which its error stays under 1 m to the end of the "
                    "run, so one late excursion above 1 m (or a missing estimate) moves it late; the error minute by "
                    "minute is in [error_over_time.png](error_over_time.png).")

COLORS = {"locar": "#1f77b4", "independent": "#ff7f0e", "vio-only": "#d62728", "oracle": "#2ca02c"}

PLOTS = ("cdf_error_3d.png", "cdf_dpe.png", "error_vs_distance.png", "error_over_time.png")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _color(name: str) -> str | None:
    return COLORS.get(name)


def _binned_json(b: BinnedErrors) -> dict[str, Any]:
    def clean(a):
        return [None if not np.isfinite(x) else round(float(x), 6) for x in np.asarray(a, dtype=float)]

    return {"edges": clean(b.edges), "count": [int(c) for c in b.count], "median": clean(b.median),
            "mean": clean(b.mean), "p90": clean(b.p90)}


def _jsonable(x):
    """Method extras (per-display filter stats...) as strict JSON: numbers, strings, lists, dicts."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, str)) or x is None:
        return x
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return str(x)


def results_json(result: EvalResult) -> dict[str, Any]:
    """The stable JSON plus per-method curves (error vs distance/time) and convergence per pair."""
    out = result.to_json()
    for name, res in result.methods.items():
        m = res.metrics
        out["methods"][name]["curves"] = {
            "error_3d_vs_distance": _binned_json(m.by_distance_error),
            "dpe_vs_distance": _binned_json(m.by_distance_dpe),
            "error_3d_vs_time": _binned_json(m.by_time_error),
        }
        out["methods"][name]["run"] = _jsonable(res.run.extras)
        out["methods"][name]["convergence"] = [
            {"display": c.display, "target": c.target, "time_s": c.time_s} for c in m.convergence
        ]
    return out


def _cdf(ax, values: np.ndarray, label: str, color: str | None) -> None:
    v = np.sort(values[np.isfinite(values)])
    if v.size == 0:
        return
    ax.plot(v, np.arange(1, v.size + 1) / v.size, label=f"{label} (median {np.median(v):.2f})", color=color)


def plot_cdfs(result: EvalResult, out: Path) -> list[Path]:
    plt = _pyplot()
    paths = []
    for key, fname, xlabel, title, xmax in (
        ("error_3d", "cdf_error_3d.png", "3D relative error (m)", "CDF of 3D relative error", 8.0),
        ("dpe", "cdf_dpe.png", "display-proportional error (fraction of screen width)", "CDF of DPE", 1.0),
    ):
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for name, res in result.methods.items():
            _cdf(ax, getattr(res.metrics, key), name, _color(name))
        ax.set_xlim(0.0, xmax)
        ax.set_ylim(0.0, 1.0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of samples")
        ax.set_title(f"{title} - {result.recording.name}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")
        fig.tight_layout()
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _binned_line(ax, b: BinnedErrors, label: str, color: str | None, x=None) -> None:
    ok = b.count > 0
    if not ok.any():
        return
    x = b.centers if x is None else x
    ax.plot(x[ok], b.median[ok], marker="o", label=label, color=color)
    ax.fill_between(x[ok], b.median[ok], b.p90[ok], alpha=0.12, color=color)


def _cap_ylim(ax, binned_list, floor: float) -> None:
    """Keep the medians readable: the axis stops at twice the largest median (p90 bands are clipped)."""
    medians = [np.nanmax(b.median[b.count > 0]) for b in binned_list if (b.count > 0).any()]
    top = max([floor] + [2.0 * m for m in medians if np.isfinite(m)])
    ax.set_ylim(0.0, top)


def plot_vs_distance(result: EvalResult, out: Path) -> Path:
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.4))
    for name, res in result.methods.items():
        _binned_line(ax1, res.metrics.by_distance_error, name, _color(name))
        _binned_line(ax2, res.metrics.by_distance_dpe, name, _color(name))
    ax1.set_xlabel("true display-target distance (m)")
    ax1.set_ylabel("3D relative error (m)")
    ax1.set_title("3D error vs distance (line: median, band: to p90)")
    ax2.set_xlabel("true display-target distance (m)")
    ax2.set_ylabel("DPE (fraction of screen width)")
    ax2.set_title("DPE vs distance (line: median, band: to p90)")
    _cap_ylim(ax1, [r.metrics.by_distance_error for r in result.methods.values()], 1.0)
    _cap_ylim(ax2, [r.metrics.by_distance_dpe for r in result.methods.values()], 0.2)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(result.recording.name)
    fig.tight_layout()
    path = out / "error_vs_distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_over_time(result: EvalResult, out: Path) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    for name, res in result.methods.items():
        b = res.metrics.by_time_error
        _binned_line(ax, b, name, _color(name), x=b.centers / 60.0)
    ax.set_xlabel("time since session start (min)")
    ax.set_ylabel("3D relative error (m)")
    ax.set_title(f"3D error over time (median, band to p90, per minute) - {result.recording.name}")
    _cap_ylim(ax, [r.metrics.by_time_error for r in result.methods.values()], 1.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    path = out / "error_over_time.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt(x: float | None, digits: int = 2) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.{digits}f}"


# The paper's numbers are for its own building, which the reference scenario simulates; beside any other
# source they would mislead.
REFERENCE_SCENARIO = "paper-3floor-5users"


def is_reference(result: EvalResult) -> bool:
    return result.recording.name == REFERENCE_SCENARIO


def comparison_rows(result: EvalResult) -> list[list[str]]:
    """Table rows: method, median, mean, p90, p99 (m), DPE median, p99, floor-off share (%), samples, CPU %,
    and on the reference scenario the paper's median."""
    rows = []
    for name, res in result.methods.items():
        e, d = res.metrics.error_stats, res.metrics.dpe_stats
        row = [
            name, _fmt(e.median), _fmt(e.mean), _fmt(e.p90), _fmt(e.p99), _fmt(d.median, 3), _fmt(d.p99, 3),
            _fmt(100.0 * res.metrics.floor_off_share, 1), f"{res.metrics.samples}/{res.metrics.expected}",
            _fmt(100.0 * res.run.cpu_s_per_s, 2),
        ]
        if is_reference(result):
            paper = PAPER.get(name, {}).get("error_median_m")
            row.append(_fmt(paper) if paper is not None else "-")
        rows.append(row)
    return rows


HEADER = ["method", "median m", "mean m", "p90 m", "p99 m", "DPE med", "DPE p99", "floor off %", "samples",
          "CPU %/display"]


def header(result: EvalResult) -> list[str]:
    return HEADER + (["paper median m"] if is_reference(result) else [])


def format_table(result: EvalResult) -> str:
    """Plain-text comparison table for a terminal."""
    lines = _aligned([header(result)] + comparison_rows(result))
    for name, reason in result.skipped.items():
        lines.append(f"{name}: skipped ({reason})")
    return "\n".join(lines)


def _aligned(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return lines


def format_seeds_table(result: SeedsResult) -> str:
    """Plain-text table of a multi-seed evaluation: statistics over every seed's samples, then each seed's
    median with their mean and spread."""
    js = result.to_json()
    rows = [["method", "median m", "p90 m", "p99 m", "DPE med", "DPE p99", "floor off %", "samples", "median per seed m",
             "mean", "spread"]]
    for name, m in js["methods"].items():
        e, d = m["error_3d_m"], m["dpe"]
        rows.append([
            name, _fmt(e["median"]), _fmt(e["p90"]), _fmt(e["p99"]), _fmt(d["median"], 3), _fmt(d["p99"], 3),
            _fmt(None if m.get("floor_off_share") is None else 100.0 * m["floor_off_share"], 1),
            f"{m['samples']}/{m['expected_samples']}", " ".join(_fmt(v) for v in m["per_seed"]["median"]),
            _fmt(m["median_mean"], 3), _fmt(m["median_spread"], 3),
        ])
    scored = f", scored from {js['warmup_s']:g} s on" if js["warmup_s"] else ""
    on = "one recording" if js["simulation_seed"] is None else f"one simulation (seed {js['simulation_seed']})"
    lines = [f"{result.source}: filter seeds {','.join(map(str, result.filter_seeds))} on {on}{scored}; "
             "statistics pool every seed's samples", ""]
    lines += _aligned(rows)
    for name, reason in js["skipped"].items():
        lines.append(f"{name}: skipped ({reason})")
    return "\n".join(lines)


def summary_markdown(result: EvalResult, command: str | None = None) -> str:
    rec = result.recording
    js = result.to_json()
    lines = [
        f"# LocAR evaluation: {rec.name}",
        "",
        f"Source `{result.source}`, {js['duration_s']:.0f} s, {js['mobile']} mobile, {js['static']} static, "
        f"{js['beacons']} beacons, seed {result.seed}; {js['pairs']} scored (display, target) pairs, "
        f"ground truth every 5 s (dense) or at check-ins (sparse)"
        + (f", scored from {result.warmup_s:g} s after the start on (a warm-up)." if result.warmup_s else "."),
        "",
    ]
    if command:
        lines += [f"Command: `{command}`", ""]
    head = header(result)
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in comparison_rows(result):
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    for name, reason in result.skipped.items():
        lines.append(f"- `{name}` skipped: {reason}.")
    lines.append("")
    if is_reference(result):
        lines += [
            "Paper (reference building, 5 users, 3 floors, 15 min): `locar` median 0.9 m, `vio-only` 2.5 m,"
            " `oracle` 0.8 m; `locar` DPE median 0.1, p99 0.5.",
            "Project targets (docs/design.md section 9): "
            + "; ".join(f"`{k}` {v}" for k, v in TARGETS.items())
            + ". They are defined on the full 15-minute run; shorter runs are indicative only.",
        ]
    else:
        lines.append(f"The paper's numbers and the project targets refer to its reference building (the "
                     f"`{REFERENCE_SCENARIO}` scenario); see docs/evaluation.md for every scenario.")
    lines += [
        "",
        "Convergence (first time the error stays under 1 m, median over the converged pairs; fraction of pairs converged):",
        "",
    ]
    for name, res in result.methods.items():
        m = res.metrics
        lines.append(f"- `{name}`: {_fmt(m.median_convergence_s, 1)} s, {_fmt(100 * m.converged_fraction, 0)} % of pairs")
    lines += ["", CONVERGENCE_NOTE]
    notes = [(n, note) for n, res in result.methods.items() for note in res.run.notes]
    if notes:
        lines += ["", "Notes:", ""] + [f"- `{n}`: {note}" for n, note in notes]
    lines += ["", "Plots: " + ", ".join(f"[{p}]({p})" for p in PLOTS), ""]
    lines += [f"Computed on {describe_machine(js['machine'])}. A run is deterministic on one machine; another "
              "CPU changes the last bit of some results and so gives another draw of the same statistics "
              "(docs/evaluation.md, \"Which machine\").", ""]
    return "\n".join(lines)


def write_report(result: EvalResult, out_dir: str | Path, command: str | None = None) -> list[Path]:
    """Write plots, ``results.json`` and ``summary.md`` into ``out_dir`` (created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = plot_cdfs(result, out)
    paths.append(plot_vs_distance(result, out))
    paths.append(plot_over_time(result, out))
    from locar.eval.overlay_view import OVERLAY_VIEW_FILE, write_overlay_view

    # what a user would see, drawn with locar's estimates (or the first method's when locar did not run)
    view_method = "locar" if "locar" in result.methods else next(iter(result.methods), None)
    view = None if view_method is None else write_overlay_view(result, out, method=view_method)
    if view is not None:
        paths.append(view)
    else:  # no estimate to draw: an earlier run's view in this folder would pass for this one's
        (out / OVERLAY_VIEW_FILE).unlink(missing_ok=True)
    js = out / "results.json"
    js.write_text(json.dumps(results_json(result), indent=2) + "\n")
    md = out / "summary.md"
    text = summary_markdown(result, command)
    if view is not None:
        text += f"\nWhat a user sees ({view_method}'s estimates drawn on a display's camera view): [{view.name}]({view.name})\n"
    md.write_text(text)
    log.info("report written to %s", out)
    return paths + [js, md]
