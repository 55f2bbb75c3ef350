"""``evaluate(source, methods, seed, duration_s) -> EvalResult``: the whole evaluation of design.md 4 and 7.

``source`` is a scenario file (``*.toml``, simulated on the fly), a recording directory, or an in-memory
:class:`~locar.io.model.Recording`. Every method runs on the same recording and is scored on the same
ground-truth samples (:mod:`locar.eval.plan`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from locar.errors import ConfigError
from locar.eval.methods import EvalContext, MethodRun, get_method, parse_methods
from locar.eval.metrics import DEFAULT_FLOOR_HEIGHT_M, CameraModel, ErrorStats, MethodMetrics, floor_off_share, score
from locar.eval.plan import DEFAULT_INTERVAL_S, EvalPlan, build_plan
from locar.io.model import PoseTable, RangeTable, Recording
from locar.machine import machine_info

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MethodResult:
    name: str
    metrics: MethodMetrics
    run: MethodRun


@dataclass(frozen=True)
class EvalResult:
    """One evaluation: ``source`` (path or name), ``recording`` evaluated, ``plan`` scored samples,
    ``methods`` name -> result (in run order), ``skipped`` name -> reason, ``seed``."""

    source: str
    recording: Recording
    plan: EvalPlan
    methods: dict[str, MethodResult]
    skipped: dict[str, str] = field(default_factory=dict)
    seed: int = 0
    warmup_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return self.recording.duration_s

    @property
    def node_count(self) -> int:
        """Nodes that are localized (mobile users and static tags; beacons are infrastructure)."""
        return sum(n.kind != "beacon" for n in self.recording.nodes)

    def to_json(self) -> dict[str, Any]:
        """The stable JSON of design.md 7 (plus extra keys)."""
        kinds = [n.kind for n in self.recording.nodes]
        methods = {}
        for name, res in self.methods.items():
            m = res.metrics
            methods[name] = {
                **stats_json(m.error_stats, m.dpe_stats),
                "samples": m.samples,
                "cpu_s_per_s": json_number(res.run.cpu_s_per_s),
                # extras
                "expected_samples": m.expected,
                **vertical_json(m.vertical_stats, m.floor_off_share),
                "convergence_s_median": m.median_convergence_s,
                "converged_pairs": json_number(m.converged_fraction),
                "notes": list(res.run.notes),
            }
        return {
            "source": self.source,
            "duration_s": round(float(self.duration_s), 3),
            "nodes": self.node_count,
            "methods": methods,
            # extras
            "seed": self.seed,
            "warmup_s": self.warmup_s,
            "mobile": kinds.count("mobile"),
            "static": kinds.count("static"),
            "beacons": kinds.count("beacon"),
            "pairs": len({(d, g) for d, g in zip(self.plan.display.tolist(), self.plan.target.tolist())}),
            "skipped": dict(self.skipped),
            "machine": machine_info(),
        }


def building_prior(recording: Recording) -> dict[str, Any]:
    """Filter settings that follow from the building a recording was made in (``meta["building"]``:
    ``floors``, ``floor_height_m``): with F floors two devices are at most F - 1 floors apart, so
    ``floor_levels = F - 1``. Empty when the recording does not say (the filter's defaults then assume
    the reference building's 3 floors)."""
    building = recording.meta.get("building") if isinstance(recording.meta, dict) else None
    if not isinstance(building, dict):
        return {}
    out: dict[str, Any] = {}
    floors = building.get("floors")
    if isinstance(floors, int) and not isinstance(floors, bool) and floors >= 1:
        out["floor_levels"] = floors - 1
    height = building.get("floor_height_m")
    if isinstance(height, (int, float)) and not isinstance(height, bool) and height > 0:
        out["floor_height_m"] = float(height)
    return out


def json_number(x: float | None) -> float | None:
    """JSON has no NaN: undefined statistics (no samples) are written as null."""
    if x is None:
        return None
    x = float(x)
    return None if not np.isfinite(x) else round(x, 6)


def stats_json(error: ErrorStats, dpe: ErrorStats) -> dict[str, Any]:
    """The stable ``error_3d_m`` and ``dpe`` entries of a method in the JSON of design.md 7."""
    return {
        "error_3d_m": {"median": json_number(error.median), "mean": json_number(error.mean),
                       "p90": json_number(error.p90), "p99": json_number(error.p99)},
        "dpe": {"median": json_number(dpe.median), "p99": json_number(dpe.p99)},
    }


def vertical_json(vertical: ErrorStats, floor_off_share: float) -> dict[str, Any]:
    """The ``error_vertical_m`` (|error along gravity|) and ``floor_off_share`` entries of a method."""
    return {"error_vertical_m": {"median": json_number(vertical.median), "p90": json_number(vertical.p90)},
            "floor_off_share": json_number(floor_off_share)}


def truncate(recording: Recording, duration_s: float) -> Recording:
    """The first ``duration_s`` seconds of a recording (all tables cut at start + duration)."""
    if not duration_s > 0:
        raise ConfigError("duration_s", f"must be positive, got {duration_s}")
    end = recording.start_time + duration_s

    def cut_poses(p: PoseTable) -> PoseTable:
        m = p.t <= end
        return PoseTable(p.t[m], p.node[m], p.position[m], p.orientation[m])

    r = recording.ranges
    m = r.t <= end
    ranges = RangeTable(r.t[m], r.initiator[m], r.responder[m], r.range_m[m], {k: v[m] for k, v in r.extras.items()})
    return replace(recording, vio=cut_poses(recording.vio), ranges=ranges, groundtruth=cut_poses(recording.groundtruth))


@dataclass(frozen=True)
class LoadedSource:
    name: str
    recording: Recording
    network: Any
    seed: int


def load_source(
    source: str | Path | Recording, seed: int | None, duration_s: float | None, network: Any = None
) -> LoadedSource:
    """Resolve ``source`` to a recording (simulating a scenario file) and the network model to replay it
    (``network`` overrides it)."""
    from locar.eval import network as net

    if isinstance(source, Recording):
        rec = source if duration_s is None else truncate(source, duration_s)
        return LoadedSource(source.name, rec, network or net.network_of_recording(rec), 0 if seed is None else int(seed))
    path = Path(source)
    if path.is_file() and path.suffix == ".toml":
        from locar.sim import load_scenario, simulate

        scenario = load_scenario(path)
        sim_seed = int(seed) if seed is not None else int(getattr(scenario, "seed", 0))
        rec = simulate(scenario, seed=sim_seed, duration_s=duration_s)
        return LoadedSource(str(source), rec, network or net.network_of_scenario(scenario), sim_seed)
    if path.is_dir():
        from locar.io.recording import read_recording

        rec = read_recording(path)
        if duration_s is not None:
            rec = truncate(rec, duration_s)
        return LoadedSource(str(source), rec, network or net.network_of_recording(rec), 0 if seed is None else int(seed))
    raise ConfigError(
        "source", f"{source}: not a scenario file (*.toml) nor a recording directory; check the path"
    )


def evaluate(
    source: str | Path | Recording,
    methods: str | list[str] | tuple[str, ...] | None = None,
    seed: int | None = None,
    duration_s: float | None = None,
    *,
    filter_config: Any = None,
    interval_s: float = DEFAULT_INTERVAL_S,
    warmup_s: float = 0.0,
    camera: CameraModel = CameraModel(),
    workers: int = 1,
    oracle_particles: int = 2000,
    network: Any = None,
    progress=None,
) -> EvalResult:
    """Evaluate ``methods`` (default: all four) on ``source``; see the module docstring.

    ``warmup_s`` scores only the instants at least that long after the session start (the methods still
    run from the start: what the error is once the team has converged). ``seed`` seeds the simulation
    (scenario sources; default: the scenario's own seed) and every filter
    and network stream; ``duration_s`` shortens the run; ``filter_config`` a ``FilterConfig`` or a dict
    of overrides for the ``locar``/``independent`` filters (the oracle uses its range and motion
    settings too); ``workers`` processes for per-display replays; ``oracle_particles`` per oracle node;
    ``network`` a :class:`locar.sim.NetworkModel` for shared VIO (default: the scenario's, or the design
    defaults for recordings);
    ``progress(method, fraction)`` is called as methods advance.
    """
    names = parse_methods(methods)
    loaded = load_source(source, seed, duration_s, network)
    rec = loaded.recording
    if isinstance(warmup_s, bool) or not isinstance(warmup_s, (int, float)) or not (np.isfinite(warmup_s) and warmup_s >= 0.0):
        raise ConfigError("warmup_s", f"warm-up must be a finite number of seconds >= 0, got {warmup_s}")
    # Every instant is replayed even with a warm-up: a replay queries (and so flushes) the localizer at
    # each, and fewer queries would change the estimates, not only which of them are scored.
    plan = build_plan(rec, interval_s)
    scored_rows = plan.t_rel >= warmup_s
    scored_plan = plan.select(scored_rows)
    if filter_config is None or isinstance(filter_config, dict):
        from locar.core.config import FilterConfig

        # The building's floor count is the one fact about the site a team gives its devices; overrides
        # given explicitly win. A FilterConfig object is taken as it is.
        filter_config = FilterConfig.from_dict({**building_prior(rec), **(filter_config or {})})
    context = EvalContext(
        seed=loaded.seed, filter_config=filter_config, network=loaded.network, workers=workers, progress=progress,
        oracle_particles=oracle_particles,
    )
    floor_height = building_prior(rec).get("floor_height_m", DEFAULT_FLOOR_HEIGHT_M)
    has_beacons = any(n.kind == "beacon" and n.position is not None for n in rec.nodes)
    results: dict[str, MethodResult] = {}
    skipped: dict[str, str] = {}
    if len(plan) == 0:
        log.warning("%s: no scored samples (no mobile node with ground truth and a target)", loaded.name)
    for name in names:
        spec = get_method(name)
        if spec.needs_beacons and not has_beacons:
            skipped[name] = "the source has no beacons with known positions"
            log.info("skipping %s: %s", name, skipped[name])
            continue
        log.info("running %s on %s (%d samples)", name, loaded.name, len(plan))
        run = spec.run(rec, plan, context)
        run = replace(run, est_cam=run.est_cam[scored_rows])
        metrics = score(scored_plan.t_rel, scored_plan.display, scored_plan.target, scored_plan.true_cam,
                        run.est_cam, camera, display_orientation=scored_plan.display_orientation,
                        floor_height_m=floor_height)
        results[name] = MethodResult(name, metrics, run)
        if progress is not None:
            progress(name, 1.0)
    return EvalResult(loaded.name, rec, scored_plan, results, skipped, loaded.seed, float(warmup_s))


def pooled_json(metrics: list[MethodMetrics]) -> dict[str, Any]:
    """Statistics of several evaluations of one method pooled sample by sample (the stable
    ``error_3d_m`` / ``dpe`` entries), plus the scored and expected sample counts summed."""
    error = ErrorStats.of(np.concatenate([np.asarray(m.error_3d) for m in metrics]))
    dpe = ErrorStats.of(np.concatenate([np.asarray(m.dpe) for m in metrics]))
    out = {**stats_json(error, dpe), "samples": sum(m.samples for m in metrics),
           "expected_samples": sum(m.expected for m in metrics)}
    if all(m.vertical_error is not None for m in metrics):  # evaluations of one source: one floor height
        vertical = np.concatenate([np.asarray(m.vertical_error) for m in metrics])
        out.update(vertical_json(ErrorStats.of(vertical), floor_off_share(vertical, metrics[0].floor_height_m)))
    return out


@dataclass(frozen=True)
class SeedsResult:
    """The same source evaluated with several filter seeds: ``results`` (one :class:`EvalResult` per seed,
    all on one simulation or recording), ``filter_seeds`` in that order, ``simulation_seed`` the seed the
    scenario was simulated with (None for a recording)."""

    filter_seeds: tuple[int, ...]
    results: tuple[EvalResult, ...]
    simulation_seed: int | None = None

    @property
    def source(self) -> str:
        return self.results[0].source

    def per_seed(self, method: str) -> dict[str, list[float | None]]:
        """Per-seed ``median`` and ``p90`` (m) and ``dpe_p99`` of one method, in seed order."""
        out: dict[str, list[float | None]] = {"median": [], "p90": [], "dpe_p99": []}
        for res in self.results:
            m = res.methods[method].metrics
            out["median"].append(json_number(m.error_stats.median))
            out["p90"].append(json_number(m.error_stats.p90))
            out["dpe_p99"].append(json_number(m.dpe_stats.p99))
        return out

    def to_json(self) -> dict[str, Any]:
        """Pooled statistics per method (the stable keys of design.md 7, over every seed's samples), each
        seed's median / p90 / DPE p99 and the mean and spread (max - min) of the medians."""
        first = self.results[0].to_json()
        methods: dict[str, Any] = {}
        for name in self.results[0].methods:
            seeds = self.per_seed(name)
            medians = np.array([v for v in seeds["median"] if v is not None])
            methods[name] = {
                **pooled_json([r.methods[name].metrics for r in self.results]),
                "per_seed": seeds,
                "median_mean": json_number(float(medians.mean())) if medians.size else None,
                "median_spread": json_number(float(medians.max() - medians.min())) if medians.size else None,
            }
        return {"source": first["source"], "duration_s": first["duration_s"], "nodes": first["nodes"],
                "methods": methods, "simulation_seed": self.simulation_seed, "filter_seeds": list(self.filter_seeds),
                "warmup_s": first["warmup_s"], "skipped": first["skipped"], "machine": first["machine"]}


def evaluate_seeds(
    source: str | Path | Recording,
    methods: str | list[str] | tuple[str, ...] | None,
    filter_seeds: list[int] | tuple[int, ...],
    seed: int | None = None,
    duration_s: float | None = None,
    *,
    progress=None,
    **kwargs: Any,
) -> SeedsResult:
    """Evaluate ``methods`` on one simulation (or recording) once per filter seed.

    A single run's median moves by a few centimetres with the filters' seed, so comparing two settings on
    one run can mislead; this runs every method with each of ``filter_seeds`` on the same data (``seed``
    seeds the simulation only) and keeps every run. Other keyword arguments go to :func:`evaluate`."""
    seeds = tuple(int(s) for s in filter_seeds)
    if not seeds:
        raise ConfigError("--filter-seeds", "give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError("--filter-seeds", f"seeds repeat: {','.join(map(str, seeds))}")
    loaded = load_source(source, seed, duration_s, kwargs.pop("network", None))
    results = []
    for k, s in enumerate(seeds):
        step = None
        if progress is not None:
            step = (lambda m, f, k=k: progress(m, (k + f) / len(seeds)))
        res = evaluate(loaded.recording, methods, s, network=loaded.network, progress=step, **kwargs)
        results.append(replace(res, source=loaded.name))
    simulated = not isinstance(source, Recording) and Path(source).suffix == ".toml"
    return SeedsResult(seeds, tuple(results), loaded.seed if simulated else None)
