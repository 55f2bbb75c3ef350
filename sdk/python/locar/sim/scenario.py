"""Scenario files (design.md 6.1): TOML -> frozen, validated :class:`Scenario`.

Every section is a frozen dataclass whose fields carry their own constraints (type, range, choices) in
``field(metadata=...)``; one generic walker validates a TOML table against them, so a new key is one
line with its default and its bounds. The keys listed in design.md 6.1 are required; every other key has
a default. Unknown keys, wrong types and out-of-range values raise :class:`~locar.errors.ScenarioError`
naming the dotted key (``"uwb.sigma_m"``) and the file.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from locar.errors import ScenarioError


def _spec(
    default: Any = dataclasses.MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: tuple[str, ...] | None = None,
    required: bool = False,
    doc: str = "",
) -> Any:
    """A dataclass field with validation metadata (bounds inclusive unless ``lo_open``)."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "required": required, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class BuildingSpec:
    """The simulated office building (world frame: x across ``width_m``, z across ``depth_m``, +y up)."""

    floors: int = _spec(3, lo=1, hi=20, required=True, doc="number of floors, concrete slabs between them")
    floor_height_m: float = _spec(4.0, lo=2.5, hi=10.0, required=True, doc="slab to slab")
    width_m: float = _spec(30.0, lo=12.0, hi=200.0, required=True, doc="extent along x")
    depth_m: float = _spec(31.0, lo=12.0, hi=200.0, required=True, doc="extent along z")
    layout: str = _spec("office", choices=("office", "open"), doc="office: corridor + rooms; open: open plan")
    corridor_width_m: float = _spec(2.4, lo=1.5, hi=6.0, doc="the corridor along x through the middle")
    room_width_m: float = _spec(6.0, lo=3.0, hi=20.0, doc="nominal width of a room column (+-15 %)")
    concrete_wall_fraction: float = _spec(0.15, lo=0.0, hi=1.0, doc="share of interior walls in concrete")
    layout_seed: int = _spec(7, lo=0, doc="seed of the floor plan (the plan stays fixed across run seeds)")


@dataclass(frozen=True)
class UsersSpec:
    """Mobile users carrying a phone (VIO) and a UWB board."""

    count: int = _spec(5, lo=0, hi=200, required=True, doc="mobile users (VIO + UWB), ids u1..")
    pattern: str = _spec("random", choices=("random", "pairs", "fast"), required=True, doc="mobility pattern (see Walkers)")
    floors_used: int = _spec(0, lo=0, hi=20, doc="users stay on the lowest N floors; 0 = all floors")
    floor_change_probability: float = _spec(0.3, lo=0.0, hi=1.0, doc="chance a new destination is on another floor")
    speed_min_mps: float = _spec(1.0, lo=0.1, hi=5.0, doc="walking speed, drawn per leg")
    speed_max_mps: float = _spec(1.5, lo=0.1, hi=5.0, doc="(fast pattern: times 1.6)")
    pause_probability: float = _spec(0.35, lo=0.0, hi=1.0, doc="chance of a long pause at a destination")
    pause_min_s: float = _spec(5.0, lo=0.0, hi=600.0, doc="long pause length, uniform")
    pause_max_s: float = _spec(30.0, lo=0.0, hi=600.0, doc="(otherwise a 0-2 s stop)")
    device_height_m: float = _spec(1.3, lo=0.3, hi=2.5, doc="hand-held device above the floor")
    pair_gap_m: float = _spec(1.5, lo=0.3, hi=5.0, doc="'pairs': distance along the path behind the leader")


@dataclass(frozen=True)
class StaticTagsSpec:
    """UWB tags left at unknown positions (targets with zero motion, no VIO)."""

    count: int = _spec(0, lo=0, hi=200, required=True, doc="static tags at unknown positions, ids t1..")
    height_min_m: float = _spec(0.7, lo=0.0, hi=3.0, doc="tag height above its floor, uniform")
    height_max_m: float = _spec(1.8, lo=0.0, hi=3.0, doc="")
    floors_used: int = _spec(0, lo=0, hi=20, doc="tags on the lowest N floors; 0 = same floors as the users")
    placement: str = _spec("any", choices=("any", "rooms", "corridor"), doc="where tags go (uniform, area-weighted)")


@dataclass(frozen=True)
class BeaconsSpec:
    """Fixed beacons at known positions, used by the oracle baseline only."""

    count: int = _spec(9, lo=0, hi=200, required=True, doc="beacons at known positions, ids b1.., spread over the used floors")
    height_m: float = _spec(2.4, lo=0.0, hi=5.0, doc="beacon height above its floor")


@dataclass(frozen=True)
class VioSpec:
    """VIO error model (see docs/simulator.md for what each term does and how it was calibrated)."""

    scale_error_std: float = _spec(0.01, lo=0.0, hi=0.2, required=True, doc="per-user scale error, std")
    yaw_drift_deg_per_min: float = _spec(0.5, lo=0.0, hi=30.0, required=True, doc="per-user heading drift rate (x U(0.5, 1.5), random sign)")
    jump_interval_s: float = _spec(300.0, lo=0.0, required=True, doc="mean time between relocalization jumps; 0 = none")
    rate_hz: float = _spec(60.0, lo=1.0, hi=200.0, doc="VIO output rate (also the simulation grid)")
    yaw_random_walk_deg_per_sqrt_min: float = _spec(0.3, lo=0.0, hi=30.0, doc="heading random walk")
    position_random_walk_m_per_sqrt_s: float = _spec(0.004, lo=0.0, hi=1.0, doc="white velocity error")
    velocity_bias_walk_m_per_s_per_sqrt_s: float = _spec(0.0003, lo=0.0, hi=0.1, doc="slowly varying velocity bias")
    distance_noise_fraction: float = _spec(0.01, lo=0.0, hi=0.5, doc="random walk per sqrt metre walked (m/sqrt(m))")
    vertical_error_factor: float = _spec(0.3, lo=0.0, hi=1.0, doc="vertical drift relative to horizontal")
    jump_min_m: float = _spec(0.2, lo=0.0, hi=20.0, doc="relocalization jump size, uniform")
    jump_max_m: float = _spec(1.0, lo=0.0, hi=20.0, doc="")
    tracking_loss_interval_s: float = _spec(240.0, lo=0.0, doc="mean time between tracking losses; 0 = none")
    tracking_loss_min_s: float = _spec(0.5, lo=0.0, hi=60.0, doc="tracking loss length, uniform")
    tracking_loss_max_s: float = _spec(3.0, lo=0.0, hi=60.0, doc="")
    tracking_loss_error_m_per_s: float = _spec(0.15, lo=0.0, hi=5.0, doc="position error per second of loss")
    frame_offset_m: float = _spec(20.0, lo=0.0, hi=1e4, doc="extent of the random VIO origin")
    fast_motion_threshold_mps: float = _spec(1.6, lo=0.0, hi=10.0, doc="VIO degrades above this horizontal speed")
    fast_motion_gain_per_mps: float = _spec(1.0, lo=0.0, hi=20.0, doc="extra noise and event rate per m/s above it")


@dataclass(frozen=True)
class UwbSpec:
    """UWB ranging error model (DS-TWR)."""

    sigma_m: float = _spec(0.10, lo=0.0, hi=5.0, required=True, doc="LOS noise at short range")
    nlos_bias_scale: float = _spec(1.0, lo=0.0, hi=10.0, required=True, doc="multiplies every NLOS bias")
    max_range_m: float = _spec(30.0, lo=1.0, hi=500.0, lo_open=True, required=True, doc="LOS range limit (link budget edge); NLOS links reach less")
    outlier_rate: float = _spec(0.005, lo=0.0, hi=1.0, required=True, doc="share of gross outliers")
    sigma_growth_per_10m: float = _spec(0.7, lo=0.0, hi=10.0, doc="LOS sigma grows by this fraction per 10 m")
    noise_correlation: float = _spec(0.6, lo=0.0, hi=1.0, doc="share of noise variance that is slowly varying")
    noise_correlation_time_s: float = _spec(2.5, lo=0.01, hi=600.0)
    nlos_sigma_factor: float = _spec(1.5, lo=1.0, hi=20.0, doc="noise multiplier when the path is obstructed")
    drywall_bias_m: float = _spec(0.25, lo=0.0, hi=10.0, doc="mean positive bias per drywall wall")
    concrete_bias_m: float = _spec(1.0, lo=0.0, hi=10.0, doc="mean positive bias per concrete wall")
    slab_bias_m: float = _spec(1.2, lo=0.0, hi=10.0, doc="mean positive bias per floor slab")
    drywall_loss_db: float = _spec(2.0, lo=0.0, hi=60.0, doc="attenuation per wall / slab (UWB link budget and BLE RSSI)")
    concrete_loss_db: float = _spec(7.0, lo=0.0, hi=60.0, doc="")
    slab_loss_db: float = _spec(9.0, lo=0.0, hi=60.0, doc="")
    drop_base: float = _spec(0.03, lo=0.0, hi=1.0, doc="failure probability of an unobstructed exchange")
    drop_width_db: float = _spec(1.5, lo=0.1, hi=30.0, doc="softness of the link-budget edge")
    outlier_min_m: float = _spec(10.0, lo=0.0, hi=1000.0, doc="an outlier reads true + U(min, max)")
    outlier_max_m: float = _spec(80.0, lo=0.0, hi=1000.0, doc="")
    antenna_delay_mean_m: float = _spec(0.0, lo=-2.0, hi=2.0, doc="per-node antenna-delay bias, mean")
    antenna_delay_std_m: float = _spec(0.0, lo=0.0, hi=2.0, doc="per-node antenna-delay bias, spread")


@dataclass(frozen=True)
class MacSpec:
    """Firmware-like medium access: BLE discovery + round-robin DS-TWR polling."""

    period_ms: float = _spec(100.0, lo=5.0, hi=10000.0, doc="T_UWB: one exchange started per period")
    exchange_ms: float = _spec(4.0, lo=0.5, hi=50.0, doc="air time of poll/response/final")
    backoff_mean_ms: float = _spec(20.0, lo=0.0, hi=10000.0, doc="exponential part of the backoff (T_UWB/5)")
    backoff_offset_ms: float = _spec(10.0, lo=0.0, hi=10000.0, doc="constant part of the backoff")
    clock_ppm: float = _spec(20.0, lo=0.0, hi=1000.0, doc="spread of the boards' period error")
    ble_rssi_threshold_dbm: float = _spec(-86.0, lo=-130.0, hi=0.0, doc="advertisements weaker than this are ignored")
    ble_rssi_at_1m_dbm: float = _spec(-59.0, lo=-100.0, hi=0.0, doc="BLE path-loss model")
    ble_path_loss_exponent: float = _spec(2.0, lo=1.0, hi=6.0, doc="")
    ble_shadowing_db: float = _spec(4.0, lo=0.0, hi=30.0, doc="per-advertisement Gaussian shadowing")
    ble_advertising_ms: float = _spec(200.0, lo=10.0, hi=10000.0, doc="T_BLE")
    ble_eviction_s: float = _spec(9.0, lo=0.1, hi=600.0, doc="a neighbour not heard this long is dropped")
    ble_check_s: float = _spec(1.0, lo=0.05, hi=60.0, doc="how often the list is updated")
    max_neighbours: int = _spec(12, lo=1, hi=1000, doc="list size (strongest RSSI kept)")


@dataclass(frozen=True)
class NetworkSpec:
    """Network between devices, applied by the evaluation's replay (see :class:`locar.sim.NetworkModel`)."""

    latency_ms: float = _spec(100.0, lo=0.0, hi=60000.0, required=True, doc="mean one-way delay (gamma distributed)")
    jitter_ms: float = _spec(30.0, lo=0.0, hi=60000.0, required=True, doc="std of the delay")
    drop_rate: float = _spec(0.02, lo=0.0, hi=1.0, required=True, doc="share of messages lost")
    vio_rate_hz: float = _spec(10.0, lo=0.1, hi=200.0, doc="rate of shared VIO poses")


@dataclass(frozen=True)
class Scenario:
    """A whole simulated experiment (design.md 6.1). Build with :func:`load_scenario` or :meth:`from_dict`."""

    name: str = _spec(required=True, doc="scenario name (recordings are named after it)")
    seed: int = _spec(required=True, lo=0, doc="default random seed (`--seed` overrides)")
    duration_s: float = _spec(required=True, lo=0.0, lo_open=True, hi=86400.0, doc="simulated seconds")
    building: BuildingSpec = field(default_factory=BuildingSpec)
    users: UsersSpec = field(default_factory=UsersSpec)
    static_tags: StaticTagsSpec = field(default_factory=StaticTagsSpec)
    beacons: BeaconsSpec = field(default_factory=BeaconsSpec)
    vio: VioSpec = field(default_factory=VioSpec)
    uwb: UwbSpec = field(default_factory=UwbSpec)
    mac: MacSpec = field(default_factory=MacSpec)
    network: NetworkSpec = field(default_factory=NetworkSpec)
    description: str = _spec("", doc="free text")

    @staticmethod
    def from_dict(data: dict, *, source: str | Path | None = None, require: bool = True) -> "Scenario":
        """Validate a parsed TOML document. ``require=False`` lets the required keys take their defaults
        (handy in code and tests; files on disk are always loaded with ``require=True``)."""
        if not isinstance(data, dict):
            raise ScenarioError("<root>", "a scenario must be a TOML table", source=source)
        return _build(Scenario, data, "", source, require)

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with top-level fields changed (e.g. ``duration_s``), validated again."""
        new = dataclasses.replace(self, **changes)
        return Scenario.from_dict(to_dict(new), require=True)

    def to_dict(self) -> dict:
        return to_dict(self)

    @property
    def used_floors(self) -> int:
        """Number of floors the users walk on (``users.floors_used``, 0 meaning all)."""
        n = self.users.floors_used or self.building.floors
        return min(n, self.building.floors)


_SECTIONS: dict[str, type] = {
    "building": BuildingSpec,
    "users": UsersSpec,
    "static_tags": StaticTagsSpec,
    "beacons": BeaconsSpec,
    "vio": VioSpec,
    "uwb": UwbSpec,
    "mac": MacSpec,
    "network": NetworkSpec,
}


def _check_value(key: str, value: Any, ftype: Any, meta: dict, source: Any) -> Any:
    type_name = ftype if isinstance(ftype, str) else getattr(ftype, "__name__", str(ftype))
    if type_name == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, f"expected an integer, got {type(value).__name__} {value!r}", source=source)
    elif type_name == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(key, f"expected a number, got {type(value).__name__} {value!r}", source=source)
        try:
            value = float(value)
        except OverflowError:  # TOML integers are unbounded
            raise ScenarioError(key, "expected a finite number, got an integer too large for a float", source=source) from None
        if not math.isfinite(value):
            raise ScenarioError(key, f"expected a finite number, got {value!r}", source=source)
    elif type_name == "str":
        if not isinstance(value, str):
            raise ScenarioError(key, f"expected a string, got {type(value).__name__} {value!r}", source=source)
        if meta.get("choices") and value not in meta["choices"]:
            raise ScenarioError(key, f"must be one of {', '.join(map(repr, meta['choices']))}, got {value!r}", source=source)
        return value
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        rel = ">" if meta.get("lo_open") else ">="
        raise ScenarioError(key, f"out of range: must be {rel} {lo:g}, got {value!r}", source=source)
    if hi is not None and value > hi:
        raise ScenarioError(key, f"out of range: must be <= {hi:g}, got {value!r}", source=source)
    return value


def _build(cls: type, data: dict, prefix: str, source: Any, require: bool) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            dotted = f"{prefix}{key}"
            known = ", ".join(sorted(fields))
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ScenarioError(dotted, f"unknown key; {hint}(known keys here: {known})", source=source)
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        dotted = f"{prefix}{name}"
        if name in _SECTIONS and cls is Scenario:
            sub = data.get(name, {})
            if not isinstance(sub, dict):
                raise ScenarioError(dotted, f"expected a table [{name}], got {type(sub).__name__}", source=source)
            if require and name not in data and any(g.metadata.get("required") for g in dataclasses.fields(_SECTIONS[name])):
                raise ScenarioError(dotted, f"missing required table [{name}]", source=source)
            kwargs[name] = _build(_SECTIONS[name], sub, f"{dotted}.", source, require)
            continue
        if name in data:
            kwargs[name] = _check_value(dotted, data[name], f.type, f.metadata, source)
        elif f.default is dataclasses.MISSING or (require and f.metadata.get("required")):
            raise ScenarioError(dotted, "missing required key", source=source)
    obj = cls(**kwargs)
    _check_cross_fields(obj, prefix, source)
    return obj


def _check_cross_fields(obj: Any, prefix: str, source: Any) -> None:
    """Constraints between keys of one section (min <= max, floors used <= floors)."""
    pairs = {
        UsersSpec: [("speed_min_mps", "speed_max_mps"), ("pause_min_s", "pause_max_s")],
        StaticTagsSpec: [("height_min_m", "height_max_m")],
        VioSpec: [("jump_min_m", "jump_max_m"), ("tracking_loss_min_s", "tracking_loss_max_s")],
        UwbSpec: [("outlier_min_m", "outlier_max_m")],
    }.get(type(obj), [])
    for lo_key, hi_key in pairs:
        if getattr(obj, lo_key) > getattr(obj, hi_key):
            raise ScenarioError(
                f"{prefix}{lo_key}", f"must be <= {hi_key} ({getattr(obj, hi_key)!r}), got {getattr(obj, lo_key)!r}", source=source
            )
    if isinstance(obj, Scenario):
        if not obj.name.strip():
            raise ScenarioError("name", "must not be empty", source=source)
        if obj.users.floors_used > obj.building.floors:
            raise ScenarioError(
                "users.floors_used", f"out of range: the building has {obj.building.floors} floor(s), got {obj.users.floors_used}", source=source
            )
        if obj.static_tags.floors_used > obj.building.floors:
            raise ScenarioError(
                "static_tags.floors_used", f"out of range: the building has {obj.building.floors} floor(s)", source=source
            )
        if obj.building.corridor_width_m > 0.5 * obj.building.depth_m:
            raise ScenarioError("building.corridor_width_m", "must be at most half of depth_m", source=source)
        if obj.users.count + obj.static_tags.count + obj.beacons.count < 1:
            raise ScenarioError("users.count", "a scenario needs at least one node", source=source)


def to_dict(obj: Any) -> dict:
    """Plain nested dict (TOML-serializable) of a Scenario or section."""
    return dataclasses.asdict(obj)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file. Raises ScenarioError naming the key and the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError("<file>", f"not a UTF-8 text file ({err}); save it as UTF-8", source=path) from err
    except OSError as err:
        raise ScenarioError("<file>", f"cannot read scenario: {err.strerror or err}", source=path) from err
    try:
        data = tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer of more digits than int() converts
        raise ScenarioError("<toml>", f"not valid TOML: {err}", source=path) from err
    except RecursionError:  # tomllib recurses per nesting level; its traceback would be 1000 frames
        raise ScenarioError("<toml>", "arrays or tables nested too deeply; a scenario is one level of "
                            "[section] tables holding numbers and strings", source=path) from None
    return Scenario.from_dict(data, source=path, require=True)


def scenario_keys_markdown() -> str:
    """A Markdown table of every scenario key: dotted name, type, default, bounds, required, meaning.
    docs/simulator.md embeds it (a test keeps the two in step)."""
    rows = ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]

    def describe(cls: type, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            if f.name in _SECTIONS and cls is Scenario:
                describe(_SECTIONS[f.name], f"{f.name}.")
                continue
            meta = f.metadata
            default = "" if f.default is dataclasses.MISSING else repr(f.default).replace("'", '"')
            allowed = []
            if meta.get("choices"):
                allowed.append(" / ".join(f'"{c}"' for c in meta["choices"]))
            if meta.get("lo") is not None:
                allowed.append(f"{'>' if meta.get('lo_open') else '>='} {meta['lo']:g}")
            if meta.get("hi") is not None:
                allowed.append(f"<= {meta['hi']:g}")
            req = " **(required)**" if meta.get("required") else ""
            rows.append(f"| `{prefix}{f.name}`{req} | {f.type} | {default} | {', '.join(allowed)} | {meta.get('doc', '')} |")

    describe(Scenario, "")
    return "\n".join(rows)
