from locar.groundtruth.bench import main, rendered_accuracy


def test_rendered_accuracy_is_seeded_and_accepted_poses_are_centimetre_good(tmp_path, capsys):
    a = rendered_accuracy(views=8, seed=3, distance_range_m=(0.5, 1.5))
    assert sum(a["outcomes"].values()) == 8
    assert a == rendered_accuracy(views=8, seed=3, distance_range_m=(0.5, 1.5))
    assert a["accepted"] >= 5
    assert a["position_error_m"]["max"] < 0.05
    assert main(["--views", "2", "--seed", "1", "--json", str(tmp_path / "r.json")]) == 0
    assert (tmp_path / "r.json").read_text().startswith("{")
    assert '"views": 2' in capsys.readouterr().out
