"""Range-model fitting and CSV range tables: synthetic data with known parameters, and the shared tables."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from conftest import CASE1, PROCESSED, need

from locar.datasets.range_fit import evaluate, fit_range_model, logpdf, model_cdf
from locar.datasets.range_tables import RangePairs, read_range_table, write_range_pairs
from locar.errors import DatasetError

TRUE = {"range_bias_m": 0.3, "range_sigma_m": 0.07, "range_band_m": 0.05, "nlos_prob": 0.2,
        "nlos_bias_mean_m": 0.5, "outlier_prob": 0.01, "outlier_range_m": 300.0}


def sample_mixture(rng: np.random.Generator, n: int, p: dict) -> np.ndarray:
    """Draw residuals z - d from the mixture (same generative story as the density)."""
    kind = rng.choice(3, size=n, p=[1 - p["nlos_prob"] - p["outlier_prob"], p["nlos_prob"], p["outlier_prob"]])
    los = rng.uniform(-p["range_band_m"], p["range_band_m"], n)
    # flat-topped Gaussian: flat core w.p. 2b/(2b + sqrt(2 pi) s), else Gaussian shoulder beyond the band
    core = 2 * p["range_band_m"] / (2 * p["range_band_m"] + np.sqrt(2 * np.pi) * p["range_sigma_m"])
    tail = rng.normal(0, p["range_sigma_m"], n)
    los = np.where(rng.random(n) < core, los, np.sign(tail) * (p["range_band_m"] + np.abs(tail)))
    nlos = rng.normal(0, p["range_sigma_m"], n) + rng.exponential(p["nlos_bias_mean_m"], n)
    out = rng.uniform(0, p["outlier_range_m"], n) - 5.0
    e = np.where(kind == 0, los, np.where(kind == 1, nlos, out))
    return e + p["range_bias_m"]


def pairs_from_errors(e: np.ndarray) -> RangePairs:
    n = e.size
    true = np.full(n, 5.0)
    return RangePairs(np.arange(n) * 0.1, np.full(n, "a", dtype=object), np.full(n, "b", dtype=object),
                      true + e, true, "synthetic")


def test_density_integrates_to_one():
    grid = np.linspace(-5, 300, 400001)
    for model in ("mixture", "gaussian"):
        total = np.trapezoid(np.exp(logpdf(model, TRUE, grid)), grid)
        assert abs(total - 1.0) < 2e-3, model
    assert model_cdf("mixture", TRUE, np.array([10.0]))[0] == pytest.approx(1 - TRUE["outlier_prob"] * 290 / 300, abs=3e-3)


@pytest.mark.slow
def test_mixture_fit_recovers_known_parameters():
    e = sample_mixture(np.random.default_rng(1), 20000, TRUE)
    fit = fit_range_model(pairs_from_errors(e), "mixture")
    p = fit.params
    assert p["range_bias_m"] == pytest.approx(0.3, abs=0.03)
    assert p["range_sigma_m"] == pytest.approx(0.07, abs=0.02)
    assert p["nlos_prob"] == pytest.approx(0.2, abs=0.06)
    assert p["nlos_bias_mean_m"] == pytest.approx(0.5, abs=0.12)
    assert p["outlier_prob"] == pytest.approx(0.01, abs=0.004)
    assert fit.ks < 0.015
    gauss = fit_range_model(pairs_from_errors(e), "gaussian")
    assert gauss.loglik_per_sample < fit.loglik_per_sample - 0.05
    assert gauss.ks > 2 * fit.ks
    median = [row for row in fit.quantiles if row[0] == 0.5][0]
    assert median[1] == pytest.approx(median[2], abs=0.02)


def test_paper_fit_is_by_coverage():
    e = sample_mixture(np.random.default_rng(2), 5000, TRUE)
    fit = fit_range_model(pairs_from_errors(e), "paper")
    assert 0.0 < fit.params["nlos_prob"] < 0.5
    assert fit.coverage == pytest.approx(1 - fit.params["nlos_prob"], abs=1e-3)


def test_fragment_loads_into_the_filter_config(tmp_path):
    core = pytest.importorskip("locar.core.config", reason="estimator core (locar.core.config) not in this tree yet")
    e = sample_mixture(np.random.default_rng(3), 3000, TRUE)
    fit = fit_range_model(pairs_from_errors(e), "mixture")
    cfg = core.FilterConfig.from_dict(tomllib.loads(fit.to_toml()))
    assert cfg.range_model == "mixture"
    assert cfg.range_bias_m == pytest.approx(fit.params["range_bias_m"], rel=1e-4)


def test_density_matches_the_estimators_range_likelihood():
    models = pytest.importorskip("locar.core.range_models", reason="estimator core not in this tree yet")
    from locar.core.config import FilterConfig

    cfg = FilterConfig(**{k: v for k, v in TRUE.items()})
    lik = models.build_range_likelihood(cfg)
    e = np.linspace(-1.0, 6.0, 2001)
    np.testing.assert_allclose(lik.logpdf(e - cfg.range_bias_m), logpdf("mixture", TRUE, e), atol=5e-3)


def test_evaluate_given_parameters_and_too_few_samples():
    e = sample_mixture(np.random.default_rng(4), 2000, TRUE)
    good = evaluate("mixture", TRUE, pairs_from_errors(e))
    shifted = evaluate("mixture", dict(TRUE, range_bias_m=0.0), pairs_from_errors(e))
    assert good.loglik_per_sample > shifted.loglik_per_sample + 0.5
    with pytest.raises(DatasetError, match="too few"):
        fit_range_model(pairs_from_errors(e[:5]))
    with pytest.raises(DatasetError, match="unknown range model"):
        fit_range_model(pairs_from_errors(e), "student")


def test_generic_table_round_trip_and_bad_tables(tmp_path):
    e = sample_mixture(np.random.default_rng(5), 50, TRUE)
    pairs = pairs_from_errors(e)
    write_range_pairs(pairs, tmp_path / "pairs.csv")
    back = read_range_table(tmp_path / "pairs.csv")
    np.testing.assert_allclose(back.range_m, pairs.range_m, atol=1e-6)
    assert list(back.initiator[:2]) == ["a", "a"]
    (tmp_path / "bad.csv").write_text("t,initiator,responder,range_m,true_range_m\n0.1,a,b,3.0,x\n")
    with pytest.raises(DatasetError, match=r"bad.csv:2: column 'true_range_m'"):
        read_range_table(tmp_path / "bad.csv")
    (tmp_path / "odd.csv").write_text("time,from,to,dist\n")
    with pytest.raises(DatasetError, match="unknown range table header"):
        read_range_table(tmp_path / "odd.csv")
    (tmp_path / "short.csv").write_text("real;plane;angle;serial;error;opti\n1.0;yaw\n")
    with pytest.raises(DatasetError, match="short.csv:2"):
        read_range_table(tmp_path / "short.csv")


def test_cli_fit_writes_a_fragment(tmp_path, capsys):
    from locar.cli.main import main

    e = sample_mixture(np.random.default_rng(6), 3000, TRUE)
    write_range_pairs(pairs_from_errors(e), tmp_path / "pairs.csv")
    assert main(["fit-range-model", str(tmp_path / "pairs.csv"), "--out", str(tmp_path / "fit.toml"),
                 "--json", str(tmp_path / "fit.json")]) == 0
    out = capsys.readouterr().out
    assert "KS distance" in out and "a|b" in out
    frag = tomllib.loads((tmp_path / "fit.toml").read_text())
    assert frag["range_model"] == "mixture" and frag["range_bias_m"] == pytest.approx(0.3, abs=0.05)
    assert main(["fit-range-model", str(tmp_path / "missing.csv")]) == 1
    assert main(["fit-range-model", str(tmp_path / "pairs.csv"), "--evaluate", "defaults"]) == 0
    assert "evaluated" in capsys.readouterr().out


# ---- the shared tables ----------------------------------------------------------------------------

@pytest.mark.slow
def test_real_processed_table():
    pairs = read_range_table(need(PROCESSED))
    assert len(pairs) == 8712
    assert sorted(set(pairs.pair_keys())) == ["turtlebot1|turtlebot3", "turtlebot1|turtlebot4", "turtlebot1|turtlebot5",
                                              "turtlebot3|turtlebot4", "turtlebot3|turtlebot5", "turtlebot4|turtlebot5"]
    fit = fit_range_model(pairs, "mixture")
    # README: per-pair bias 0.19 to 0.53 m; pooled, the constant lands in between.
    assert 0.25 < fit.params["range_bias_m"] < 0.4
    assert fit.ks < 0.05
    biases = [p.median_m for p in fit.pair_biases]
    assert 0.15 < min(biases) and max(biases) < 0.55


@pytest.mark.slow
def test_real_case1_table():
    pairs = read_range_table(need(CASE1))
    with open(CASE1) as fh:
        rows = sum(1 for line in fh if line.strip()) - 1
    assert len(pairs) == rows
    assert set(np.unique(pairs.extras["plane"])) == {0.0, 1.0, 2.0}
    assert 0.9 < pairs.true_m.min() and pairs.true_m.max() < 51
    fit = fit_range_model(pairs, "gaussian")
    assert 0.2 < fit.params["range_bias_m"] < 0.5


def test_shipped_fragments_load_into_the_filter_config():
    from pathlib import Path

    from locar.core.config import FilterConfig
    import locar.datasets

    fitted = Path(locar.datasets.__file__).parent / "fitted"
    names = sorted(p.name for p in fitted.glob("*.toml"))
    assert names == ["recommended.toml", "tiers-20221011-calibrated.toml", "tiers-20221011-uncalibrated.toml"]
    for path in fitted.glob("*.toml"):
        cfg = FilterConfig.from_dict(tomllib.loads(path.read_text()))
        assert cfg.range_model == "mixture" and 0.05 < cfg.range_sigma_m < 0.2


def test_shipped_fragments_fit_held_out_calibrated_data():
    from pathlib import Path

    import locar.datasets
    from locar.datasets.calibration import calibrate_with_groundtruth
    from locar.datasets.range_fit import subtract_node_biases

    pairs = read_range_table(need(PROCESSED.parent / "test.csv"))  # another session: not used for the fits
    cal = calibrate_with_groundtruth(pairs)
    pairs = subtract_node_biases(pairs, cal.node_bias_m)
    fitted = Path(locar.datasets.__file__).parent / "fitted"
    scores = {}
    for name in ("recommended", "tiers-20221011-calibrated"):
        frag = tomllib.loads((fitted / f"{name}.toml").read_text())
        frag.pop("range_model")
        scores[name] = evaluate("mixture", frag, pairs).loglik_per_sample
    assert scores["tiers-20221011-calibrated"] > 1.1
    assert scores["recommended"] > 0.9  # the heavier NLOS tail costs < 0.3 nats per range on LOS data


def test_cli_import_range_table_and_inspect(tmp_path, capsys):
    from tiers_bag_factory import write_tiers_bag

    from locar.cli.main import main

    e = sample_mixture(np.random.default_rng(9), 40, TRUE)
    write_range_pairs(pairs_from_errors(e), tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text(
        "timestamp,node1,node2,uwb_range,mocap_range,tb_node1_yaw,tb_node2_yaw,error\n"
        "100.5,1.0,3.0,4.44,4.15,3.04,0.02,0.29\n101.0,1.0,4.0,4.46,4.21,3.04,0.0,0.25\n"
    )
    assert main(["import", "range-table", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                 "--out", str(tmp_path / "pairs.csv")]) == 0
    pairs = read_range_table(tmp_path / "pairs.csv")
    assert len(pairs) == 42
    assert list(pairs.initiator[-2:]) == ["turtlebot1", "turtlebot1"] and pairs.responder[-1] == "turtlebot4"
    bag = write_tiers_bag(tmp_path / "bag", odometry=(2,))
    assert main(["import", "inspect", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "/cali/turtle02/odom" in out and "mocap bodies: chair, turtlebot1" in out


def test_absurd_residuals_are_dropped_and_the_cdf_grid_is_bounded():
    import tracemalloc

    e = sample_mixture(np.random.default_rng(5), 2000, TRUE)
    pairs = pairs_from_errors(e)
    bad = RangePairs(np.array([0.0, 0.1]), np.array(["a", "a"], dtype=object), np.array(["b", "b"], dtype=object),
                     np.array([1e5, 1e300]), np.array([5.0, 5.0]), "bad")
    tracemalloc.start()
    fit = fit_range_model(RangePairs.concat([pairs, bad]), "gaussian")
    judged = evaluate("mixture", TRUE, RangePairs.concat([pairs, bad]))
    cdf = model_cdf("mixture", TRUE, np.array([-1e300, 0.0, 1e5, 1e300]))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 200e6  # the unbounded grid took GBs (1e5) or raised ValueError (1e300)
    assert fit.dropped_beyond_bound == 2 and fit.n == 2000 and fit.to_dict()["dropped_beyond_bound"] == 2
    assert judged.dropped_beyond_bound == 2 and judged.n == 2000
    assert np.isfinite(cdf).all() and cdf[0] == 0.0 and 0.0 < cdf[1] < 0.99 < cdf[2] <= cdf[3]
    only_bad = RangePairs.concat([bad] * 6)
    with pytest.raises(DatasetError, match="12 rows beyond 300 m were dropped"):
        fit_range_model(only_bad, "mixture")


@pytest.mark.parametrize("content", [
    "t,initiator,responder,range_m,true_range_m\n1.0,caf\xe9,b,3.0,2.9\n".encode("latin-1"),
    bytes(range(256)) * 8,
], ids=["latin1", "random-bytes"])
def test_non_utf8_range_table_is_a_clear_error(tmp_path, content):
    path = tmp_path / "table.csv"
    path.write_bytes(content)
    with pytest.raises(DatasetError, match=r"table\.csv: not a UTF-8 text file"):
        read_range_table(path)


def test_range_table_with_a_byte_order_mark_reads(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbft,initiator,responder,range_m,true_range_m\n1.0,a,b,3.0,2.9\n")
    assert len(read_range_table(path)) == 1
