import json

import numpy as np
import pytest

from locar.errors import ConfigError
from locar.groundtruth.tagmap import load_tag_map, parse_tag_map, tag_map_to_dict

SIZE = 0.2


def _square(center, right, up, size=SIZE):
    c, r, u = (np.asarray(v, float) for v in (center, right, up))
    h = size / 2
    return [list(c - r * h + u * h), list(c + r * h + u * h), list(c + r * h - u * h), list(c - r * h - u * h)]


def test_corner_survey_gives_the_tag_pose():
    # A tag on a wall facing -x: seen facing it, right is +z, up is +y.
    tm = parse_tag_map({"tags": [{"id": 4, "corners": _square([1, 2, 3], [0, 0, 1], [0, 1, 0])}]})
    tag = tm.tags[4]
    assert tag.size_m == pytest.approx(SIZE)
    np.testing.assert_allclose(tag.position, [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(tag.normal, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(tag.rotation), 1.0)


def test_pose_form_and_corner_form_agree(tmp_path):
    tm = parse_tag_map({"tags": [{"id": 1, "size_m": SIZE, "position": [0, 1, 0], "orientation": [0, 0.7071068, 0, 0.7071068]}]})
    again = parse_tag_map(tag_map_to_dict(tm))
    np.testing.assert_allclose(again.tags[1].rotation, tm.tags[1].rotation, atol=1e-6)
    np.testing.assert_allclose(again.tags[1].position, tm.tags[1].position, atol=1e-9)
    path = tmp_path / "map.json"
    path.write_text(json.dumps(tag_map_to_dict(tm)))
    assert load_tag_map(path).tags[1].size_m == pytest.approx(SIZE)


def test_survey_noise_of_millimetres_is_accepted():
    rng = np.random.default_rng(3)
    corners = np.asarray(_square([0, 1.5, 0], [1, 0, 0], [0, 1, 0])) + rng.normal(0, 0.002, (4, 3))
    tm = parse_tag_map({"tags": [{"id": 0, "corners": corners.tolist()}]})
    assert np.linalg.norm(tm.tags[0].position - [0, 1.5, 0]) < 0.004


@pytest.mark.parametrize(
    ("tag", "key"),
    [
        ({"id": 1, "corners": [[0, 0, 0]] * 4}, "tags[0].corners"),
        ({"id": 1, "corners": [[0, 0, 0], [0.2, 0, 0], [0.2, 0.5, 0], [0, 0.2, 0]]}, "tags[0].corners"),
        ({"id": 1, "corners": [[0, 0, 0], [0.2, 0, 0], [0.2, 0.2, 0]]}, "tags[0].corners"),
        ({"id": 1, "corners": _square([0, 0, 0], [1, 0, 0], [0, 1, 0]), "size_m": 0.25}, "tags[0].size_m"),
        ({"id": 1, "corners": [[0, 0, float("nan")], [0.2, 0, 0], [0.2, 0.2, 0], [0, 0.2, 0]]}, "tags[0].corners[0]"),
        ({"id": 600, "size_m": 0.2, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].id"),
        ({"id": "7", "size_m": 0.2, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].id"),
        ({"id": 1, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].size_m"),
        ({"id": 1, "size_m": 0.2, "position": [0, 0, 0], "orientation": [0, 0, 0, 2]}, "tags[0].orientation"),
        ({"id": 1, "size_m": 0.2, "position": [0, 0, 0]}, "tags[0]"),
        ({"id": 1, "size_m": -1, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].size_m"),
        ({"id": 1, "size": 0.2, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].size"),
    ],
)
def test_bad_tags_are_rejected_naming_the_key(tag, key):
    with pytest.raises(ConfigError) as err:
        parse_tag_map({"tags": [tag]})
    assert err.value.key == key


def test_duplicate_ids_unknown_family_and_empty_maps_are_rejected():
    tag = {"id": 1, "size_m": 0.2, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}
    with pytest.raises(ConfigError, match="appears twice"):
        parse_tag_map({"tags": [tag, tag]})
    with pytest.raises(ConfigError) as err:
        parse_tag_map({"family": "tag16h5", "tags": [tag]})
    assert err.value.key == "family"
    with pytest.raises(ConfigError):
        parse_tag_map({"tags": []})


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "map.toml"
    bad.write_text("tags = [ {id = 1")
    with pytest.raises(ConfigError, match="map.toml"):
        load_tag_map(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_tag_map(tmp_path / "missing.toml")
    other = tmp_path / "map.yaml"
    other.write_text("")
    with pytest.raises(ConfigError, match=".toml or .json"):
        load_tag_map(other)


def test_nearest_tag():
    tm = parse_tag_map(
        {
            "default_size_m": 0.2,
            "tags": [
                {"id": 1, "position": [0, 1, 0], "orientation": [0, 0, 0, 1]},
                {"id": 2, "position": [10, 1, 0], "orientation": [0, 0, 0, 1]},
            ],
        }
    )
    assert tm.nearest(np.array([8.0, 1.0, 2.0])).id == 2
    assert tm.nearest(np.array([1.0, 5.0, 0.0])).id == 1


def test_the_shipped_example_map_loads():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "server" / "examples" / "tagmap-office.toml"
    tm = load_tag_map(path)
    assert sorted(tm.tags) == [0, 1, 2, 3]
    np.testing.assert_allclose(tm.tags[0].normal, [0, 0, 1], atol=0.01)
    np.testing.assert_allclose(tm.tags[1].normal, [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(tm.tags[2].normal, [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(tm.tags[3].normal, [0, 0, -1], atol=1e-9)


_POSE = {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}


@pytest.mark.parametrize(
    ("tag", "key"),
    [
        # side lengths of 1e308-sized corners overflow to inf before the square check
        ({"id": 1, "corners": [[-1e308, 1e308, 0], [1e308, 1e308, 0], [1e308, -1e308, 0], [-1e308, -1e308, 0]]}, "tags[0].corners[0]"),
        ({"id": 1, "corners": _square([2e5, 0, 0], [1, 0, 0], [0, 1, 0])}, "tags[0].corners[0]"),
        ({"id": 1, "size_m": 0.2, "position": [1e308, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].position"),
        ({"id": 1, "size_m": 0.2, "position": [10**400, 0, 0], "orientation": [0, 0, 0, 1]}, "tags[0].position"),
        ({"id": 1, "corners": [[10**400, 0, 0], [0.2, 0, 0], [0.2, 0.2, 0], [0, 0.2, 0]]}, "tags[0].corners[0]"),
        ({"id": 1, "size_m": 1e308, **_POSE}, "tags[0].size_m"),
        ({"id": 1, "size_m": 1e-300, **_POSE}, "tags[0].size_m"),
        ({"id": 1, "size_m": 11.0, **_POSE}, "tags[0].size_m"),
        ({"id": 1, "corners": _square([0, 0, 0], [1, 0, 0], [0, 1, 0], size=20.0)}, "tags[0].corners"),
        ({"id": 1, "corners": _square([0, 0, 0], [1, 0, 0], [0, 1, 0], size=0.005)}, "tags[0].corners"),
        ({"id": 1, "size_m": 0.2, "description": {"x": [1]}, **_POSE}, "tags[0].description"),
        ({"id": 1, "size_m": 0.2, "description": 5, **_POSE}, "tags[0].description"),
    ],
)
def test_out_of_range_values_are_rejected_naming_the_key(tag, key):
    with pytest.raises(ConfigError) as err:
        parse_tag_map({"tags": [tag]})
    assert err.value.key == key


def test_tag_sizes_at_the_bounds_and_far_tags_are_accepted():
    for size in (0.01, 10.0):
        assert parse_tag_map({"tags": [{"id": 1, "size_m": size, **_POSE}]}).tags[1].size_m == size
    far = parse_tag_map({"tags": [{"id": 1, "corners": _square([9e4, -9e4, 0], [1, 0, 0], [0, 1, 0])}]})
    np.testing.assert_allclose(far.tags[1].position, [9e4, -9e4, 0], atol=1e-6)


def test_non_string_name_and_bad_default_size_are_rejected():
    tag = {"id": 1, "size_m": 0.2, **_POSE}
    with pytest.raises(ConfigError) as err:
        parse_tag_map({"name": {"x": 1}, "tags": [tag]})
    assert err.value.key == "name"
    with pytest.raises(ConfigError) as err:
        parse_tag_map({"default_size_m": 1e-300, "tags": [{"id": 1, **_POSE}]})
    assert err.value.key == "default_size_m"
    assert parse_tag_map({"name": "lab", "tags": [dict(tag, description="door")]}).tags[1].description == "door"


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("latin1.toml", b'name = "caf\xe9"\n[[tags]]\nid = 1\nsize_m = 0.2\nposition = [0, 0, 0]\norientation = [0, 0, 0, 1]\n'),
        ("binary.json", bytes(range(128, 256)) * 3),
        ("deep.json", b"[" * 100_000 + b"]" * 100_000),
        ("deep.toml", b"x = " + b"[" * 100_000 + b"]" * 100_000),
        ("bigint.json", b'{"tags": [{"id": 1, "size_m": 0.2, "position": [' + b"9" * 5000 + b', 0, 0], "orientation": [0, 0, 0, 1]}]}'),
        ("bigint.toml", b"x = " + b"9" * 5000 + b"\n"),
    ],
)
def test_undecodable_files_are_config_errors_naming_the_file(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_tag_map(path)
    assert err.value.key == "tag_map" and name in str(err.value)
