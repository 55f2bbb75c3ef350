"""Replay of a recording into one :class:`locar.localizer.RelativeLocalizer` per display.

What a display's filter sees, in arrival order (design.md 5, "network between devices"):

- its own VIO at the recorded rate (60 Hz), local, no delay;
- every teammate's VIO shared at the network's rate (10 Hz) through the simulator's network model
  (latency, jitter, loss: :mod:`locar.eval.network`);
- every range it took part in (as initiator or responder), local, no delay;
- every range between two teammates (or a teammate and a static tag), shared by the teammate through the
  same network model (its own board measured it; the display's filter uses it when ``peer_ranges`` is on);
- static tags (kind ``static``) announced with ``add_static_peer`` at the start. Beacons are
  infrastructure (known positions): only the oracle uses them, so their ranges are not replayed here.

At each ground-truth instant of the plan the replay calls ``flush(t)`` and then ``relative_to_display`` for
every scored target. Filter CPU (``time.process_time`` around the replay loop) is accumulated per display.
Every random stream is derived from the evaluation seed and the display's index, so results are the same
whether displays run in one process or several.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace

import numpy as np

from locar.errors import LocarInputError
from locar.eval.methods import EvalContext, MethodRun
from locar.eval.plan import EvalPlan
from locar.io.model import Recording

log = logging.getLogger(__name__)

def stream_seed(seed: int, *keys: int) -> int:
    """A 32-bit seed for one stream, derived from the evaluation seed and integer keys."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *keys]).generate_state(1)[0])


@dataclass(frozen=True)
class _DisplayStreams:
    """Events of one display, sorted by arrival: ``arrival`` (E,) s, ``kind`` (E,) 0 = vio, 1 = range,
    2 = a range between two peers, ``node`` (E,) peer or own id (the initiator for kind 2), ``other`` (E,)
    the responder for kind 2 (None otherwise), ``t`` (E,) source time, ``a`` (E, 3) position or
    (range, 0, 0), ``q`` (E, 4) orientation (unused for ranges)."""

    arrival: np.ndarray
    kind: np.ndarray
    node: list
    t: np.ndarray
    a: np.ndarray
    q: np.ndarray
    dropped_vio: int
    shared_vio: int
    other: list
    shared_ranges: int = 0


def build_streams(recording: Recording, display: str, network, rng: np.random.Generator) -> _DisplayStreams:
    """Everything display ``display`` receives, in arrival order (see the module docstring)."""
    from locar.eval.network import default_network
    from locar.sim import deliver, share_indices

    if network is None:
        network = default_network()
    kinds = {n.id: n.kind for n in recording.nodes}
    vio = recording.vio
    parts_arrival, parts_kind, parts_node, parts_t, parts_a, parts_q = [], [], [], [], [], []
    dropped = shared = 0
    for node in sorted(set(vio.node.tolist())):
        mask = vio.node == node
        t = vio.t[mask]
        pos = vio.position[mask]
        quat = vio.orientation[mask]
        if node == display:
            arrival = t.copy()
        elif kinds.get(node) == "mobile":
            shared_idx = share_indices(t, network.vio_rate_hz)
            t, pos, quat = t[shared_idx], pos[shared_idx], quat[shared_idx]
            arrival, ok = deliver(network, t, rng)
            shared += int(t.size)
            dropped += int((~ok).sum())
            t, pos, quat, arrival = t[ok], pos[ok], quat[ok], arrival[ok]
        else:
            continue
        parts_arrival.append(arrival)
        parts_kind.append(np.zeros(t.size, dtype=np.int8))
        parts_node.append(np.full(t.size, node, dtype=object))
        parts_t.append(t)
        parts_a.append(pos)
        parts_q.append(quat)
    r = recording.ranges
    involved = (r.initiator == display) | (r.responder == display)
    peer = np.where(r.initiator == display, r.responder, r.initiator)
    useful = involved & np.array([kinds.get(p) in ("mobile", "static") for p in peer.tolist()], dtype=bool)
    useful &= peer != display
    n = int(useful.sum())
    a = np.zeros((n, 3))
    a[:, 0] = r.range_m[useful]
    parts_arrival.append(r.t[useful])
    parts_kind.append(np.ones(n, dtype=np.int8))
    parts_node.append(peer[useful].astype(object))
    parts_t.append(r.t[useful])
    parts_a.append(a)
    parts_q.append(np.zeros((n, 4)))
    parts_other = [np.full(sum(x.size for x in parts_t), None, dtype=object)]
    # Teammates' ranges: published by the teammate's phone, delivered like its VIO.
    localized = np.array([kinds.get(x) in ("mobile", "static") for x in r.initiator.tolist()], dtype=bool)
    localized &= np.array([kinds.get(x) in ("mobile", "static") for x in r.responder.tolist()], dtype=bool)
    between = localized & ~involved & (r.initiator != r.responder)
    # A static tag has no phone: a range between a tag and a teammate is shared by the teammate.
    between &= np.array([kinds.get(a) == "mobile" or kinds.get(b) == "mobile"
                         for a, b in zip(r.initiator.tolist(), r.responder.tolist())], dtype=bool)
    t_between = r.t[between]
    arrival_between, ok = deliver(network, t_between, rng)
    keep = np.flatnonzero(between)[ok]
    n = int(keep.size)
    a = np.zeros((n, 3))
    a[:, 0] = r.range_m[keep]
    parts_arrival.append(arrival_between[ok])
    parts_kind.append(np.full(n, 2, dtype=np.int8))
    parts_node.append(r.initiator[keep].astype(object))
    parts_other.append(r.responder[keep].astype(object))
    parts_t.append(r.t[keep])
    parts_a.append(a)
    parts_q.append(np.zeros((n, 4)))
    arrival = np.concatenate(parts_arrival)
    kind = np.concatenate(parts_kind)
    order = np.lexsort((kind, arrival))
    return _DisplayStreams(
        arrival=arrival[order],
        kind=kind[order],
        node=np.concatenate(parts_node)[order].tolist(),
        t=np.concatenate(parts_t)[order],
        a=np.concatenate(parts_a)[order],
        q=np.concatenate(parts_q)[order],
        dropped_vio=dropped,
        shared_vio=shared,
        other=np.concatenate(parts_other)[order].tolist(),
        shared_ranges=n,
    )


@dataclass(frozen=True)
class DisplayReplay:
    """Result of one display's replay: ``rows`` (M,) plan rows, ``est_cam`` (M, 3) the filter's own
    camera-frame estimates, ``cpu_s``, stats; for team fusion, per row the filter's own estimate
    (``own``, None where it had none), the display's VIO position ``display_vio`` (M, 3) and orientation
    ``display_rotation`` (M, 3, 3) at the row's instant, and ``publications``: what the display published,
    ``(send time, {target: FrameAlignment})`` once per ``PUBLISH_PERIOD_S``."""

    display: str
    rows: np.ndarray
    est_cam: np.ndarray
    cpu_s: float
    stats: dict
    own: tuple = ()
    display_vio: np.ndarray | None = None
    display_rotation: np.ndarray | None = None
    publications: tuple = ()


# How often a display publishes its filter's own estimates to its teammates (team fusion): the
# alignments they carry drift as slowly as VIO does, so once a second is plenty.
PUBLISH_PERIOD_S = 1.0


def replay_display(
    recording: Recording,
    plan: EvalPlan,
    display: str,
    display_index: int,
    method: str,
    context: EvalContext,
    progress=None,
    publish: bool = False,
) -> DisplayReplay:
    """Run one display's localizer over the recording and read its estimates at the plan's instants
    (with ``publish``, also what it publishes to its teammates every ``PUBLISH_PERIOD_S``)."""
    from locar.core.team_fusion import alignment_of
    from locar.localizer import RelativeLocalizer

    net_rng = np.random.default_rng(stream_seed(context.seed, display_index, 1))
    streams = build_streams(recording, display, context.network, net_rng)
    kwargs = {} if context.filter_config is None else {"config": context.filter_config}
    loc = RelativeLocalizer(display, seed=stream_seed(context.seed, display_index, 2), method=method, **kwargs)
    kinds = {n.id: n.kind for n in recording.nodes}
    rows = plan.rows_of(display)
    q_times = plan.t[rows]
    q_targets = plan.target[rows].tolist()
    est = np.full((rows.size, 3), np.nan)
    own: list = [None] * rows.size
    display_vio = np.full((rows.size, 3), np.nan)
    display_rotation = np.full((rows.size, 3, 3), np.nan)
    publications = []
    # Query instants, each with the slice of rows it covers.
    uniq_t, first = np.unique(q_times, return_index=True)
    bounds = list(first) + [rows.size]
    # Checkpoints in time order: (t, 0, query index) flushes and reads the estimates; (t, 1, -1) publishes
    # without a flush (reading estimates changes no state, so the filter runs exactly as without it).
    checkpoints = [(float(tq), 0, qi) for qi, tq in enumerate(uniq_t)]
    if publish and uniq_t.size:
        checkpoints += [(float(tp), 1, -1) for tp in np.arange(plan.start_time + PUBLISH_PERIOD_S, uniq_t[-1], PUBLISH_PERIOD_S)]
        checkpoints.sort()

    arrival, kind, node, ts, a, q = streams.arrival, streams.kind, streams.node, streams.t, streams.a, streams.q
    other = streams.other
    a_list = a.tolist()
    q_list = q.tolist()
    n_events = arrival.size
    started = time.process_time()
    for peer in sorted(n for n, k in kinds.items() if k == "static"):
        loc.add_static_peer(peer)
    # The localizer refuses a range to a peer it has never heard of (no VIO yet, not static); a device
    # would drop it too, so the replay drops and counts it.
    known = {peer for peer, k in kinds.items() if k == "static"}
    early_ranges = 0
    rejected = 0
    i = 0
    for tq, what, qi in checkpoints:
        stop = int(np.searchsorted(arrival, tq, side="right"))
        while i < stop:
            try:
                if kind[i] == 0:
                    loc.add_vio(node[i], float(ts[i]), a_list[i], q_list[i])
                    known.add(node[i])
                elif kind[i] == 2:
                    loc.add_range_between(node[i], other[i], float(ts[i]), a_list[i][0])
                elif node[i] in known:
                    loc.add_range(node[i], float(ts[i]), a_list[i][0])
                else:
                    early_ranges += 1
            except LocarInputError as err:
                # What the localizer refuses (a negative range, a non-unit quaternion) a device would
                # drop too: count it and carry on.
                rejected += 1
                if rejected <= 3:
                    log.info("display %s: rejected input: %s", display, err)
            i += 1
        if what == 1:
            aligned = {}
            for target, e in loc.own_estimates().items():
                alignment = alignment_of(e, static=kinds.get(target) == "static")
                if alignment is not None:
                    aligned[target] = alignment
            if aligned:
                publications.append((tq, aligned))
            continue
        loc.flush(tq)
        # The frame the estimates are drawn in, which team fusion needs besides them (as in the localizer).
        frame = loc.display_frame() if publish else None
        for j in range(bounds[qi], bounds[qi + 1]):
            e = loc.own_estimate(q_targets[j])
            if e is not None and e.position_camera is not None:
                est[j] = e.position_camera
            if frame is not None:
                own[j] = e
                display_vio[j], display_rotation[j] = frame
        if progress is not None:
            progress(i / max(n_events, 1))
    cpu = time.process_time() - started
    stats = {"shared_vio": streams.shared_vio, "dropped_vio": streams.dropped_vio,
             "shared_ranges": streams.shared_ranges,
             "ranges_before_peer_vio": early_ranges, "rejected_inputs": rejected}
    try:
        stats.update({k: v for k, v in dict(loc.stats()).items() if isinstance(v, (int, float, str, bool))})
    except Exception:  # stats() is diagnostic only; never let it break an evaluation
        log.debug("localizer.stats() failed", exc_info=True)
    return DisplayReplay(display, rows, est, cpu, stats, tuple(own), display_vio, display_rotation,
                         tuple(publications))


def teammate_inbox(context: EvalContext, results: list[DisplayReplay], res: DisplayReplay) -> list[tuple]:
    """What display ``res`` receives of its teammates' publications, in arrival order: ``(arrival time,
    teammate, {target: FrameAlignment})``, each publisher-to-receiver stream through the network model
    (latency, jitter, loss) with its own seed, so the delivery does not depend on who else is replayed."""
    from locar.eval.network import default_network
    from locar.sim import deliver

    network = context.network if context.network is not None else default_network()
    index = {r.display: k for k, r in enumerate(results)}
    inbox = []
    for other in results:
        if other is res or not other.publications:
            continue
        sent = np.array([p[0] for p in other.publications])
        rng = np.random.default_rng(stream_seed(context.seed, index[other.display], index[res.display], 3))
        arrival, keep = deliver(network, sent, rng)
        inbox += [(float(arrival[n]), other.display, other.publications[n][1]) for n in np.flatnonzero(keep)]
    inbox.sort(key=lambda m: m[0])
    return inbox


def views_at_rows(plan: EvalPlan, context: EvalContext, results: list[DisplayReplay], res: DisplayReplay):
    """Display ``res``'s rows in time order, each as ``(j, views)``: its index into ``res.rows`` and the
    ``TeamViews`` holding what the teammates' publications delivered by that row's instant (one object,
    updated as the rows advance)."""
    from locar.core.team_fusion import TeamViews

    inbox = teammate_inbox(context, results, res)
    views = TeamViews()
    nxt = 0
    for j in np.argsort(plan.t[res.rows], kind="stable"):
        t = float(plan.t[res.rows[j]])
        while nxt < len(inbox) and inbox[nxt][0] <= t:
            _, teammate, aligned = inbox[nxt]
            for target, alignment in aligned.items():
                if target != teammate:
                    views.offer(teammate, target, alignment)
            nxt += 1
        yield int(j), views


def fuse_team(recording: Recording, plan: EvalPlan, context: EvalContext, results: list[DisplayReplay]
              ) -> dict[str, np.ndarray]:
    """Team fusion of every display's rows (``locar.core.team_fusion``): each display's own estimates
    combined with what its teammates published, as delivered to it by the network model (latency,
    jitter, loss; one stream per publisher and receiver). Returns display -> fused camera-frame estimates
    (M, 3) for its rows. The same ``TeamViews`` rule and ``fuse_estimate`` as ``RelativeLocalizer``."""
    from locar.core.team_fusion import fuse_estimate

    config = context.filter_config
    kinds = {n.id: n.kind for n in recording.nodes}
    out = {}
    for res in results:
        fused = res.est_cam.copy()
        for j, views in views_at_rows(plan, context, results, res):
            e = res.own[j]
            if e is None or e.position_camera is None:
                continue
            f = fuse_estimate(e, res.display, res.display_vio[j], res.display_rotation[j],
                              kinds.get(e.target) == "static", views, config.team_fusion_max_age_s,
                              config.team_fusion_floor_m2, config.team_fusion_min_teammates)
            fused[j] = f.position_camera
        out[res.display] = fused
    return out


# Shared state for forked workers: set right before the pool starts, read by _worker (fork inherits it,
# so the recording is never pickled).
_FORK_STATE: dict = {}


def _worker(job: tuple[str, int, str, bool]) -> DisplayReplay:
    display, index, method, publish = job
    s = _FORK_STATE
    return replay_display(s["recording"], s["plan"], display, index, method, s["context"], publish=publish)


def replay_displays(recording: Recording, plan: EvalPlan, context: EvalContext, method: str
                    ) -> tuple[list[DisplayReplay], EvalContext, bool]:
    """Replay every display of ``plan`` through a RelativeLocalizer(method=...), in ``context.workers``
    processes. Returns the replays in display order, the context they ran with (a default FilterConfig
    filled in when team fusion needs one) and whether they published for team fusion."""
    displays = plan.displays
    config = context.filter_config
    publish = (method == "locar" and len(displays) > 1
               and (config is None or config.team_fusion))
    if publish and config is None:
        from locar.core.config import FilterConfig

        context = replace(context, filter_config=FilterConfig())
    jobs = [(d, i, method, publish) for i, d in enumerate(displays)]
    workers = max(1, min(int(context.workers), len(jobs)))
    results: list[DisplayReplay] = []
    if workers > 1 and "fork" in _start_methods():
        import multiprocessing

        # Compile the numba kernels once in the parent, so the forked children inherit them.
        _warm_up(recording, plan, context, method)
        _FORK_STATE.update(recording=recording, plan=plan, context=context)
        try:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                for k, res in enumerate(pool.imap(_worker, jobs)):
                    results.append(res)
                    if context.progress is not None:
                        context.progress(method, (k + 1) / len(jobs))
        finally:
            _FORK_STATE.clear()
    else:
        for k, (d, i, m, p) in enumerate(jobs):
            def step(frac: float, k: int = k) -> None:
                if context.progress is not None:
                    context.progress(method, (k + frac) / len(jobs))

            results.append(replay_display(recording, plan, d, i, m, context, step, publish=p))
    return results, context, publish


def run_localizer(recording: Recording, plan: EvalPlan, context: EvalContext, method: str) -> MethodRun:
    """Replay every display of ``plan`` through a RelativeLocalizer(method=...) and gather the estimates
    (fused with the teammates' for ``locar``, see :func:`fuse_team`)."""
    est = np.full((len(plan), 3), np.nan)
    results, context, publish = replay_displays(recording, plan, context, method)
    fused = fuse_team(recording, plan, context, results) if publish else {}
    cpu = 0.0
    per_display = {}
    notes = []
    for res in results:
        est[res.rows] = fused.get(res.display, res.est_cam)
        cpu += res.cpu_s
        per_display[res.display] = dict(res.stats, cpu_s=res.cpu_s)
        if res.rows.size and not np.isfinite(est[res.rows]).all(axis=1).any():
            # say why a display scores nothing rather than leave an empty row unexplained
            s = res.stats
            notes.append(f"display {res.display} has no estimate at any scored instant ({s.get('ranges_applied', 0)} "
                         f"ranges and {s.get('peer_ranges_applied', 0)} teammates' ranges applied, "
                         f"{s.get('vio_received', 0)} VIO samples received)")
    session = recording.duration_s * max(len(plan.displays), 1)
    return MethodRun(est, cpu, session, tuple(notes), extras={"per_display": per_display})


def _start_methods() -> list[str]:
    import multiprocessing

    return multiprocessing.get_all_start_methods() if os.name == "posix" else []


def _warm_up(recording: Recording, plan: EvalPlan, context: EvalContext, method: str) -> None:
    """Run a few seconds of the first display so every numba kernel is compiled before forking."""
    from locar.localizer import RelativeLocalizer

    kwargs = {} if context.filter_config is None else {"config": context.filter_config}
    r = recording.ranges
    if len(r) == 0 or len(recording.vio) == 0 or not plan.displays:
        return
    display = plan.displays[0]
    loc = RelativeLocalizer(display, seed=0, method=method, **kwargs)
    t_end = float(r.t[0]) + 5.0
    streams = build_streams(recording, display, context.network, np.random.default_rng(0))
    known = {n.id for n in recording.nodes if n.kind == "static"}
    for peer in sorted(known):
        loc.add_static_peer(peer)
    for i in range(int(np.searchsorted(streams.arrival, t_end))):
        try:
            if streams.kind[i] == 0:
                loc.add_vio(streams.node[i], float(streams.t[i]), streams.a[i].tolist(), streams.q[i].tolist())
                known.add(streams.node[i])
            elif streams.kind[i] == 2:
                loc.add_range_between(streams.node[i], streams.other[i], float(streams.t[i]), float(streams.a[i][0]))
            elif streams.node[i] in known:
                loc.add_range(streams.node[i], float(streams.t[i]), float(streams.a[i][0]))
        except LocarInputError:
            pass
    loc.flush(t_end)
    for peer in loc.estimates():
        loc.relative_to_display(peer)


def run_locar(recording: Recording, plan: EvalPlan, context: EvalContext) -> MethodRun:
    return run_localizer(recording, plan, context, "locar")


def run_independent(recording: Recording, plan: EvalPlan, context: EvalContext) -> MethodRun:
    return run_localizer(recording, plan, context, "independent")
