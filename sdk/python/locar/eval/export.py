"""TUM export of an evaluation (``locar eval --tum DIR``): per (display, target) pair, the true and every
method's estimated position of the target in the display's camera frame at the scored instants, written
with :func:`locar.io.tum.write_tum` so that results can be checked with evo, without alignment::

    evo_ape tum DIR/true_u1_u2.tum DIR/locar/est_u1_u2.tum      # APE on the translation, no -a

Only positions are estimated for every method (the baselines have no target orientation), so both files
carry the identity orientation; compare translations (evo_ape's default ``trans_part``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from locar.eval.runner import EvalResult


def _safe(node: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in node)


def export_tum(result: EvalResult, out_dir: str | Path) -> list[Path]:
    """Write ``true_<display>_<target>.tum`` and ``<method>/est_<display>_<target>.tum``; returns paths.
    Rows where a method had no estimate are left out of its file."""
    from locar.io.tum import Trajectory, write_tum

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = result.plan
    paths: list[Path] = []
    pairs = sorted({(d, g) for d, g in zip(plan.display.tolist(), plan.target.tolist())})
    for d, g in pairs:
        rows = np.flatnonzero((plan.display == d) & (plan.target == g))
        ident = np.tile([0.0, 0.0, 0.0, 1.0], (rows.size, 1))
        name = f"{_safe(d)}_{_safe(g)}.tum"
        paths.append(write_tum(out / f"true_{name}", Trajectory(plan.t[rows], plan.true_cam[rows], ident)))
        for method, res in result.methods.items():
            est = res.run.est_cam[rows]
            ok = np.all(np.isfinite(est), axis=1)
            if not ok.any():
                continue
            (out / method).mkdir(exist_ok=True)
            paths.append(write_tum(out / method / f"est_{name}", Trajectory(plan.t[rows][ok], est[ok], ident[ok])))
    return paths
