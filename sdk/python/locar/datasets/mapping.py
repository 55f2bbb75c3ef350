"""Which UWB node rides on which mocap body? Decided from the data, not from the names.

For a candidate injective assignment ``body -> node``, every pair of bodies (a, b) gives a residual series
``e_ab(t) = range_{node(a),node(b)}(t) - ||p_a(t) - p_b(t)||`` (mocap interpolated at the range times).
With the right assignment these residuals are (i) nearly constant in time (a moving robot's ranges follow
its mocap distance) and (ii) explained by per-node antenna-delay biases ``e_ab ~ b_a + b_b``. The score is

    score = RMS over pairs of (median e_ab - fitted b_a - b_b)  +  median over pairs of MAD_t(e_ab)

(metres; lower is better). Every injective assignment is scored (vectorized), so the evidence report gives
the chosen mapping, the name-based one and the best alternatives with their scores.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from locar.errors import DatasetError

MAX_ASSIGNMENTS = 2_000_000


@dataclass(frozen=True)
class Trajectory:
    """Positions of one body: ``t`` (N,) s sorted, ``position`` (N,3) m (any common world frame)."""

    t: np.ndarray
    position: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """Linearly interpolated positions (M,3) at times ``t`` (M,), clamped at both ends."""
        return np.stack([np.interp(t, self.t, self.position[:, k]) for k in range(3)], axis=1)


@dataclass(frozen=True)
class MappingEvidence:
    """Outcome of :func:`verify_mapping`.

    ``mapping`` body -> node chosen; ``score`` its score (m); ``ranking`` the best assignments as
    ``(score, {body: node})``; ``named_score`` the score of the name-based hypothesis if one was given;
    ``pair_residuals`` per body pair of the chosen mapping: ``{"a|b": {"median_m", "mad_m", "n"}}``;
    ``margin`` = second-best score / best score (>1; how clearly the data prefer the chosen one);
    ``body_margins`` per body: the best assignment that puts this body on another node (its node, ratio).
    """

    mapping: dict[str, str]
    score: float
    ranking: list[tuple[float, dict[str, str]]]
    named_score: float | None
    pair_residuals: dict[str, dict[str, float]]
    margin: float
    assignments_scored: int = 0
    body_margins: dict[str, dict] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "mapping": dict(self.mapping),
            "score_m": round(self.score, 4),
            "named_score_m": None if self.named_score is None else round(self.named_score, 4),
            "margin": round(self.margin, 3),
            "assignments_scored": self.assignments_scored,
            "body_margins": self.body_margins,
            "runners_up": [{"score_m": round(s, 4), "mapping": m} for s, m in self.ranking[1:6]],
            "pair_residuals": self.pair_residuals,
        }


def _pair_key(i: str, j: str) -> tuple[str, str]:
    return (i, j) if i <= j else (j, i)


def verify_mapping(
    bodies: dict[str, Trajectory],
    ranges: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]],
    *,
    named: dict[str, str] | None = None,
    keep: int = 10,
) -> MappingEvidence:
    """Score every injective body -> node assignment and return the best with its evidence.

    ``bodies``: body name -> trajectory. ``ranges``: unordered node pair (i <= j) -> (t (N,) s, range (N,) m).
    ``named``: an optional hypothesis from the names (e.g. ``n_K`` on ``turtlebotK``), scored for the report.
    Raises DatasetError when no assignment covers every body pair with ranges.
    """
    body_names = sorted(bodies)
    nodes = sorted({n for pair in ranges for n in pair})
    nb, nn = len(body_names), len(nodes)
    if nb < 2:
        raise DatasetError(f"need at least two mocap bodies to verify a node mapping, got {nb}")
    if nn < nb:
        raise DatasetError(f"{nb} mocap bodies but only {nn} UWB nodes in the ranges")
    count = math.perm(nn, nb)
    if count > MAX_ASSIGNMENTS:
        raise DatasetError(f"{count} candidate node mappings is too many to check; pass --node-map")
    body_pairs = list(itertools.combinations(range(nb), 2))
    node_index = {n: k for k, n in enumerate(nodes)}
    # Residual summaries for every (body pair, node pair): median and MAD over time.
    med = np.full((len(body_pairs), nn, nn), np.nan)
    mad = np.full((len(body_pairs), nn, nn), np.nan)
    for (i, j), (t, z) in ranges.items():
        if len(t) == 0:
            continue
        for p, (a, b) in enumerate(body_pairs):
            d = np.linalg.norm(bodies[body_names[a]].at(t) - bodies[body_names[b]].at(t), axis=1)
            e = z - d
            m = float(np.median(e))
            s = float(np.median(np.abs(e - m)))
            for u, v in ((i, j), (j, i)):
                med[p, node_index[u], node_index[v]] = m
                mad[p, node_index[u], node_index[v]] = s
    # Projection removing per-body biases from the vector of pair medians.
    design = np.zeros((len(body_pairs), nb))
    for p, (a, b) in enumerate(body_pairs):
        design[p, a] = design[p, b] = 1.0
    residual_projector = np.eye(len(body_pairs)) - design @ np.linalg.pinv(design)

    perms = np.array(list(itertools.permutations(range(nn), nb)), dtype=np.int64)
    pa = np.array([a for a, _ in body_pairs])
    pb = np.array([b for _, b in body_pairs])
    rows = np.arange(len(body_pairs))
    m_all = med[rows[None, :], perms[:, pa], perms[:, pb]]  # (P, pairs)
    s_all = mad[rows[None, :], perms[:, pa], perms[:, pb]]
    valid = ~np.isnan(m_all).any(axis=1)
    if not valid.any():
        raise DatasetError("no node assignment has ranges for every pair of mocap bodies")
    resid = np.where(valid[:, None], np.nan_to_num(m_all) @ residual_projector.T, np.inf)
    scores = np.sqrt(np.mean(resid**2, axis=1)) + np.median(np.nan_to_num(s_all, nan=np.inf), axis=1)
    scores = np.where(valid, scores, np.inf)
    order = np.argsort(scores, kind="stable")[:keep]

    def as_map(perm: np.ndarray) -> dict[str, str]:
        return {body_names[a]: nodes[int(perm[a])] for a in range(nb)}

    ranking = [(float(scores[k]), as_map(perms[k])) for k in order if np.isfinite(scores[k])]
    if not ranking:
        raise DatasetError(
            "no node assignment has a finite score (the mocap positions or ranges are not finite or absurdly "
            "large); drop or fix the bad samples, or pass --node-map"
        )
    best_score, best = ranking[0]
    named_score = None
    if named is not None:
        idx = np.array([node_index.get(named.get(b, ""), -1) for b in body_names])
        if (idx >= 0).all():
            hit = np.nonzero((perms == idx[None, :]).all(axis=1))[0]
            named_score = float(scores[hit[0]]) if hit.size else None
    best_perm = perms[order[0]]
    pair_residuals = {}
    for p, (a, b) in enumerate(body_pairs):
        u, v = best_perm[a], best_perm[b]
        i, j = _pair_key(nodes[int(u)], nodes[int(v)])
        pair_residuals[f"{body_names[a]}|{body_names[b]}"] = {
            "nodes": f"{i}|{j}",
            "median_m": round(float(med[p, u, v]), 4),
            "mad_m": round(float(mad[p, u, v]), 4),
            "n": int(len(ranges[(i, j)][0])),
        }
    # Per body: the best assignment that moves this body to another node, relative to the chosen one.
    body_margins = {}
    for a in range(nb):
        other = perms[:, a] != best_perm[a]
        if other.any():
            k = int(np.argmin(np.where(other, scores, np.inf)))
            body_margins[body_names[a]] = {
                "next_node": nodes[int(perms[k, a])],
                "ratio": round(float(scores[k] / best_score), 3) if best_score > 0 else math.inf,
            }
    second = ranking[1][0] if len(ranking) > 1 else math.inf
    margin = second / best_score if best_score > 0 else math.inf
    return MappingEvidence(
        mapping=best,
        score=best_score,
        ranking=ranking,
        named_score=named_score,
        pair_residuals=pair_residuals,
        margin=float(margin),
        assignments_scored=int(valid.sum()),
        body_margins=body_margins,
    )
