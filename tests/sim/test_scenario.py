import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from locar.errors import ScenarioError
from locar.sim import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
REFERENCE = SCENARIOS / "paper-3floor-5users.toml"

EXPECTED = {
    "paper-3floor-5users", "mobility-pairs", "mobility-random", "mobility-fast", "nlos-los-1floor", "nlos-mixed",
    "nlos-heavy-3floor", "collab-1user-1tags", "collab-1user-3tags", "collab-1user-5tags", "collab-1user-7tags",
    "collab-1user-9tags", "scale-20users",
}


def test_every_shipped_scenario_loads_and_is_named_after_its_file():
    files = sorted(SCENARIOS.glob("*.toml"))
    assert {f.stem for f in files} >= EXPECTED
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem
        assert s.duration_s > 0


def test_reference_scenario_matches_the_design():
    s = load_scenario(REFERENCE)
    assert (s.building.floors, s.building.floor_height_m, s.building.width_m, s.building.depth_m) == (3, 4.0, 30.0, 31.0)
    assert (s.users.count, s.users.pattern, s.beacons.count, s.static_tags.count) == (5, "random", 9, 0)
    assert s.duration_s == 900.0 and s.seed == 1
    assert s.network.latency_ms == 100.0 and s.uwb.max_range_m == 30.0


def test_variants_differ_where_they_should():
    assert load_scenario(SCENARIOS / "mobility-pairs.toml").users.pattern == "pairs"
    assert load_scenario(SCENARIOS / "mobility-fast.toml").users.pattern == "fast"
    los = load_scenario(SCENARIOS / "nlos-los-1floor.toml")
    assert los.building.floors == 1 and los.building.layout == "open"
    for n in (1, 3, 5, 7, 9):
        c = load_scenario(SCENARIOS / f"collab-1user-{n}tags.toml")
        assert (c.users.count, c.static_tags.count, c.beacons.count) == (1, n, 0)
    assert load_scenario(SCENARIOS / "scale-20users.toml").users.count == 20


def _reference_dict() -> dict:
    return tomllib.loads(REFERENCE.read_text())


def _write(tmp_path: Path, data: dict) -> Path:
    def fmt(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {fmt(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {fmt(vv)}" for kk, vv in v.items()]
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    "mutate, key, words",
    [
        (lambda d: d["uwb"].__setitem__("sigma_mm", 0.1), "uwb.sigma_mm", "unknown key"),
        (lambda d: d.__setitem__("colour", "red"), "colour", "unknown key"),
        (lambda d: d.__setitem__("wifi", {"on": True}), "wifi", "unknown key"),
        (lambda d: d["building"].__setitem__("floors", "three"), "building.floors", "integer"),
        (lambda d: d["building"].__setitem__("floors", 2.5), "building.floors", "integer"),
        (lambda d: d["users"].__setitem__("count", True), "users.count", "integer"),
        (lambda d: d["uwb"].__setitem__("sigma_m", "0.1"), "uwb.sigma_m", "number"),
        (lambda d: d.__setitem__("name", 3), "name", "string"),
        (lambda d: d.__setitem__("building", 3), "building", "table"),
        (lambda d: d["uwb"].__setitem__("sigma_m", -0.1), "uwb.sigma_m", "out of range"),
        (lambda d: d["uwb"].__setitem__("sigma_m", 10**400), "uwb.sigma_m", "too large for a float"),
        (lambda d: d["uwb"].__setitem__("outlier_rate", 1.5), "uwb.outlier_rate", "out of range"),
        (lambda d: d.__setitem__("duration_s", 0.0), "duration_s", "out of range"),
        (lambda d: d["building"].__setitem__("floors", 0), "building.floors", "out of range"),
        (lambda d: d["users"].__setitem__("pattern", "zigzag"), "users.pattern", "one of"),
        (lambda d: d["users"].__setitem__("speed_min_mps", 2.0), "users.speed_min_mps", "speed_max_mps"),
        (lambda d: d["users"].__setitem__("floors_used", 4), "users.floors_used", "out of range"),
        (lambda d: d["network"].pop("latency_ms"), "network.latency_ms", "missing"),
        (lambda d: d.pop("uwb"), "uwb", "missing"),
        (lambda d: d.pop("seed"), "seed", "missing"),
    ],
)
def test_defective_scenario_files_are_refused_naming_the_key(tmp_path, mutate, key, words):
    data = _reference_dict()
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.key == key
    assert words in str(err.value)
    assert str(path) in str(err.value)


def test_unknown_key_suggests_the_close_one():
    data = _reference_dict()
    data["uwb"]["sigma"] = 0.1
    with pytest.raises(ScenarioError, match="did you mean 'sigma_m'"):
        Scenario.from_dict(data)


def test_unreadable_and_malformed_files_are_scenario_errors(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


@pytest.mark.parametrize(
    "content, key, words",
    [
        (REFERENCE.read_text().replace('name = "', 'name = "b\u00fcro-').encode("latin-1"), "<file>", "not a UTF-8 text file"),
        (("x = " + "[" * 2000 + "]" * 2000 + "\n" + REFERENCE.read_text()).encode(), "<toml>", "nested too deeply"),
        (("seed = " + "9" * 5000 + "\n").encode(), "<toml>", "not valid TOML"),
    ],
    ids=["latin-1", "deeply-nested", "integer-too-long"],
)
def test_undecodable_files_are_scenario_errors(tmp_path, content, key, words):
    path = tmp_path / "s.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.key == key and words in str(err.value) and str(path) in str(err.value), err.value


def test_rewritten_reference_round_trips(tmp_path):
    s = load_scenario(_write(tmp_path, _reference_dict()))
    assert s == load_scenario(REFERENCE)
    assert Scenario.from_dict(s.to_dict()) == s


def test_from_dict_without_requirements_uses_defaults_and_replace_validates():
    s = Scenario.from_dict({"name": "x", "seed": 3, "duration_s": 10.0}, require=False)
    assert s.building.floors == 3 and s.users.count == 5
    assert s.replace(duration_s=20.0).duration_s == 20.0
    with pytest.raises(ScenarioError):
        s.replace(duration_s=-1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 4  # type: ignore[misc]


def _all_fields():
    from locar.sim.scenario import _SECTIONS

    out = []
    for f in dataclasses.fields(Scenario):
        if f.name in _SECTIONS:
            out += [(f.name, g) for g in dataclasses.fields(_SECTIONS[f.name])]
        else:
            out.append((None, f))
    return out


@pytest.mark.parametrize("section, f", _all_fields(), ids=lambda x: getattr(x, "name", str(x)))
def test_every_key_rejects_wrong_types_and_out_of_range_values(section, f):
    key = f.name if section is None else f"{section}.{f.name}"

    def refused(value) -> ScenarioError:
        data = _reference_dict()
        (data if section is None else data.setdefault(section, {}))[f.name] = value
        with pytest.raises(ScenarioError) as err:
            Scenario.from_dict(data, source="x.toml")
        assert err.value.key == key
        return err.value

    wrong = {"int": "7", "float": "7.0", "str": 7}[f.type]
    refused(wrong)
    refused([1, 2])
    if f.type == "float":
        assert "too large for a float" in str(refused(10**400))  # TOML integers are unbounded
    meta = f.metadata
    if meta.get("lo") is not None:
        assert "out of range" in str(refused(meta["lo"] - 1 if f.type == "int" else meta["lo"] - 0.5))
    if meta.get("hi") is not None:
        assert "out of range" in str(refused(meta["hi"] + 1 if f.type == "int" else meta["hi"] * 1.5 + 1))
    if meta.get("choices"):
        refused("no-such-choice")


ABLATIONS = SCENARIOS / "ablations"


def test_ablation_scenarios_replay_the_reference_without_the_named_errors():
    """The error-budget copies (docs/evaluation.md) are paired with the reference: every random stream is
    drawn the same, so the walks, the ranging schedule and the range noise are identical and only the
    zeroed error sources differ. Removing the NLOS bias can only shorten a range."""
    from locar.sim import simulate

    files = [f for f in sorted(ABLATIONS.glob("*.toml")) if f.stem != "paper-3floor-5users-no-velocity-bias"]
    assert {f.stem for f in files} == {"paper-3floor-5users-no-drift-no-nlos", "paper-3floor-5users-ideal-sensors"}
    reference = simulate(load_scenario(REFERENCE), duration_s=30.0)
    for f in files:
        ablation = load_scenario(f)
        assert ablation.name == f.stem
        assert ablation.uwb.nlos_bias_scale == 0.0 and ablation.vio.velocity_bias_walk_m_per_s_per_sqrt_s == 0.0
        rec = simulate(ablation, duration_s=30.0)
        np.testing.assert_array_equal(rec.groundtruth.position, reference.groundtruth.position)
        np.testing.assert_array_equal(rec.ranges.t, reference.ranges.t)
        np.testing.assert_array_equal(rec.ranges.initiator, reference.ranges.initiator)
        np.testing.assert_array_equal(rec.ranges.responder, reference.ranges.responder)
        shorter = reference.ranges.range_m - rec.ranges.range_m
        assert shorter.min() >= -1e-9
        assert (shorter > 0.05).mean() > 0.3  # most ranges of this building cross walls or slabs


def test_the_velocity_bias_ablation_differs_from_the_reference_in_the_vio_alone():
    """``no-velocity-bias`` (docs/evaluation.md, error budget) zeroes one key: the walks and every range,
    NLOS bias included, are the reference's to the bit, and the VIO differs, more the longer the walk."""
    import dataclasses

    from locar.sim import simulate

    reference_scenario = load_scenario(REFERENCE)
    ablation = load_scenario(ABLATIONS / "paper-3floor-5users-no-velocity-bias.toml")
    assert ablation.name == "paper-3floor-5users-no-velocity-bias"
    assert ablation.vio == dataclasses.replace(reference_scenario.vio, velocity_bias_walk_m_per_s_per_sqrt_s=0.0)
    assert reference_scenario.vio.velocity_bias_walk_m_per_s_per_sqrt_s > 0.0
    assert ablation.uwb == reference_scenario.uwb and ablation.users == reference_scenario.users
    reference = simulate(reference_scenario, duration_s=120.0)
    rec = simulate(ablation, duration_s=120.0)
    np.testing.assert_array_equal(rec.groundtruth.position, reference.groundtruth.position)
    np.testing.assert_array_equal(rec.ranges.t, reference.ranges.t)
    np.testing.assert_array_equal(rec.ranges.range_m, reference.ranges.range_m)
    gap = np.linalg.norm(rec.vio.position - reference.vio.position, axis=1)
    early, late = reference.vio.t < reference.vio.t[0] + 10.0, reference.vio.t > reference.vio.t[0] + 100.0
    assert gap[early].max() < 0.05 < gap[late].max()
