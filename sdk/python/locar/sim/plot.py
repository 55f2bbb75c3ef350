"""Top-down picture of a simulated run: every floor's walls, the walkers' tracks, tags and beacons.

``python -m locar.sim.plot scenarios/paper-3floor-5users.toml --out plan.png [--seed N] [--duration S]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from locar.sim.building import CONCRETE
from locar.sim.simulator import SimulationDetail


def plot_plan(detail: SimulationDetail, path: str | Path, *, dpi: int = 90) -> Path:
    """Write a PNG with one panel per floor (x right, z down the page as seen from above, metres)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = detail.building
    fig, axes = plt.subplots(1, b.floors, figsize=(5.2 * b.floors, 5.6), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for f, ax in enumerate(axes[0]):
        sel = b.wall_floor == f
        for a, c, m in zip(b.wall_a[sel], b.wall_b[sel], b.wall_material[sel]):
            concrete = m == CONCRETE
            ax.plot([a[0], c[0]], [a[1], c[1]], color="0.15" if concrete else "tab:blue", lw=2.6 if concrete else 1.0)
        for r in b.regions:
            if r.floor == f and r.kind == "stair":
                ax.fill([r.x0, r.x1, r.x1, r.x0], [r.z0, r.z0, r.z1, r.z1], color="0.85", zorder=0)
        for k, (node, kind) in enumerate(zip(detail.node_ids, detail.node_kinds)):
            p = detail.world_position[k]
            on_floor = b.floor_of(p[:, 1]) == f
            if kind == "mobile":
                track = np.where(on_floor[:, None], p, np.nan)
                ax.plot(track[:, 0], track[:, 2], lw=0.7, color=colours[k % len(colours)], label=node)
            elif on_floor[0]:
                marker, colour = ("^", "tab:red") if kind == "beacon" else ("s", "tab:green")
                ax.plot(p[0, 0], p[0, 2], marker, color=colour, ms=7)
                ax.annotate(node, (p[0, 0], p[0, 2]), textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.set_xlim(-0.5, b.width + 0.5)
        ax.set_ylim(b.depth + 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_title(f"floor {f} (y = {f * b.floor_height:g} m)")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 10), fontsize=8, frameon=False)
    fig.suptitle(f"{detail.recording.name}: walls (blue drywall, black concrete), stairwells (grey), "
                 f"tracks, static tags (green), beacons (red)", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    from locar.sim import load_scenario, simulate_detailed

    parser = argparse.ArgumentParser(prog="python -m locar.sim.plot", description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--out", required=True, help="PNG file to write")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None)
    args = parser.parse_args(argv)
    detail = simulate_detailed(load_scenario(args.scenario), seed=args.seed, duration_s=args.duration)
    print(plot_plan(detail, args.out))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
