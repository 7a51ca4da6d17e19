"""The boosted total-load model (beyond the paper): features without leakage, by hand; training, round trip,
determinism, the reported validation MAPE; the blend of Table II's seq2seq-mape+lin+gbm row; bad files."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helpers import changed_after
from tclflex.core.errors import ConfigError
from tclflex.data import load_zone
from tclflex.forecast.features import building_stats, zone_series

pytest.importorskip("lightgbm")  # a dev install has it; a skip fails the run (conftest)

from tclflex.forecast import boosted
from tclflex.forecast.boosted import FEATURES, BoostConfig, BoostedTotalLoad, design, train_boosted

TINY = BoostConfig(num_leaves=7, min_data_in_leaf=20, max_rounds=40, early_stopping_rounds=40, origin_stride=97,
                   zones=(1,), threads=1)  # fmt: skip


def _feature(name: str) -> int:
    return FEATURES.index(name)


@pytest.fixture(scope="module")
def zone1() -> object:
    return zone_series(load_zone(1), 0)


@pytest.fixture(scope="module")
def tiny(zone1: object) -> BoostedTotalLoad:
    return train_boosted([zone1], TINY)  # type: ignore[list-item]


def test_features_by_hand(zone1: object) -> None:
    s = zone1
    t, b, lead = np.array([3000, 5000]), np.array([0, 6]), 5
    x = design(s, t, b, lead)  # type: ignore[arg-type]
    assert x.shape == (2, len(FEATURES))
    total = s.targets[:, :, 0]  # type: ignore[attr-defined]
    scale = s.stats.state_mean[b, 0]  # type: ignore[attr-defined]
    target = t + lead
    np.testing.assert_allclose(x[:, _feature("total load at t-0")], total[t, b] / scale, rtol=1e-6)
    np.testing.assert_allclose(x[:, _feature("total load at t+k-24")], total[target - 24, b] / scale, rtol=1e-6)
    np.testing.assert_allclose(x[:, _feature("total load at t+k-336")], total[target - 336, b] / scale, rtol=1e-6)
    week_median = np.median([total[target - 168 * j, b] for j in range(1, 5)], axis=0) / scale
    np.testing.assert_allclose(x[:, _feature("total load, median of t+k-168j, j=1..4")], week_median, rtol=1e-6)
    data = s.data  # type: ignore[attr-defined]
    assert (x[:, _feature("hour of t+k")] == (data.hour[target] - 1) % 24).all()
    assert (x[:, _feature("lead k [h]")] == lead).all() and (x[:, _feature("building")] == b).all()
    assert (x[:, _feature("day type of t+k")] == data.day_type[target]).all()
    # the temperature forecast is the data's 6 h prediction of t+5 published at t-1, not the actual
    from tclflex.data import schema

    column = schema.WEATHER_COLUMNS.index("6h Prediction Outdoor Drybulb Temperature [C]")
    np.testing.assert_allclose(x[:, _feature("forecast temperature at t+k [C]")], data.weather[t - 1, column],
                               rtol=1e-6)  # fmt: skip


def test_features_and_forecasts_use_nothing_after_the_origin(tiny: BoostedTotalLoad) -> None:
    data = load_zone(1)
    stats = building_stats(data, 0)
    a = zone_series(data, 0, stats)
    b_series = zone_series(changed_after(data, 5000, np.random.default_rng(3)), 0, stats)
    t, b = np.array([3000, 4990, 5000]), np.array([1, 5, 8])
    for lead in range(1, 13):
        np.testing.assert_array_equal(design(a, t, b, lead), design(b_series, t, b, lead))
    np.testing.assert_array_equal(tiny.predict(a, t, b), tiny.predict(b_series, t, b))
    later = np.array([5001])
    assert not np.array_equal(design(a, later, b[:1], 1), design(b_series, later, b[:1], 1))


def test_tiny_training_learns_round_trips_and_is_deterministic(
    tiny: BoostedTotalLoad, zone1: object, tmp_path: Path
) -> None:
    history = tiny.about["validation_history"]
    assert history[-1][1] < 0.8 * history[0][1]  # the validation MAPE falls
    assert tiny.about["best_iteration"] == min(history, key=lambda h: h[1])[0]
    t = np.arange(2000, 2100, 7)
    b = np.arange(len(t)) % 9
    pred = tiny.predict(zone1, t, b)  # type: ignore[arg-type]
    assert pred.shape == (len(t), 12) and (pred >= 0).all()
    tiny.save(tmp_path / "m")
    loaded = BoostedTotalLoad.load(tmp_path / "m")
    np.testing.assert_array_equal(loaded.predict(zone1, t, b), pred)  # type: ignore[arg-type]
    again = train_boosted([zone1], TINY)  # type: ignore[list-item]
    np.testing.assert_array_equal(again.predict(zone1, t, b), pred)  # type: ignore[arg-type]
    other = train_boosted([zone1], replace(TINY, seed=1))  # type: ignore[list-item]
    assert not np.array_equal(other.predict(zone1, t, b), pred)  # type: ignore[arg-type]


def test_reported_validation_mape_is_the_mape_by_hand(tiny: BoostedTotalLoad, zone1: object) -> None:
    """The MAPE training reports (LightGBM's weighted L1 times the mean weight) equals |error| / actual averaged
    by hand over the validation rows, with the trees kept."""
    rows = boosted._training_rows([zone1], TINY)  # type: ignore[list-item]
    val = rows["val"]
    p = tiny.booster.predict(rows["x"][val], num_iteration=tiny.about["best_iteration"])
    by_hand = float(np.mean(np.abs(p - rows["y"][val]) / rows["y"][val]))
    assert tiny.about["validation_mape"] == pytest.approx(by_hand, rel=1e-5)
    assert 0.02 < by_hand < 0.5


def test_total_load_blend(tiny: BoostedTotalLoad, zone1: object) -> None:
    from tclflex.forecast.evaluation import TOTAL_LOAD, total_load_blend

    def base(s: object, tt: np.ndarray, bb: np.ndarray) -> np.ndarray:
        return np.full((len(tt), 12, 4), 2.0)

    t, b = np.array([3000, 6000]), np.array([0, 4])
    blended = total_load_blend(base, tiny.predict)(zone1, t, b)  # type: ignore[arg-type]
    np.testing.assert_allclose(blended[..., TOTAL_LOAD], 1.0 + 0.5 * tiny.predict(zone1, t, b))  # type: ignore[arg-type]
    assert (np.delete(blended, TOTAL_LOAD, axis=-1) == 2.0).all()


def test_missing_or_other_format_models_are_refused(tiny: BoostedTotalLoad, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="tclflex forecast boost"):
        BoostedTotalLoad.load(tmp_path / "none")
    tiny.save(tmp_path / "m")
    about = json.loads((tmp_path / "m" / boosted.ABOUT_FILE).read_text())
    (tmp_path / "m" / boosted.ABOUT_FILE).write_text(json.dumps({**about, "features": about["features"][:-1]}))
    with pytest.raises(ConfigError, match="tclflex forecast boost"):
        BoostedTotalLoad.load(tmp_path / "m")
    with pytest.raises(ConfigError, match="num_leaves"):
        BoostConfig(num_leaves=1)


def test_shipped_boosted_model_loads_within_the_size_limit() -> None:
    folder = boosted.shipped_boosted_dir()
    model = BoostedTotalLoad.load(folder)
    assert model.about["config"]["zones"] == [1, 2, 3, 4] and model.about["config"]["origin_stride"] == 1
    size = sum(p.stat().st_size for p in folder.parent.rglob("*") if p.is_file())
    assert size <= 10 * 2**20  # every shipped weight file together: at most 10 MB


def test_forecast_boost_options_reach_the_training(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tclflex.app import cli

    seen: list[BoostConfig] = []

    def fake_train(series: object, config: BoostConfig) -> object:
        seen.append(config)
        raise ConfigError("stop here")

    monkeypatch.setattr(boosted, "train_boosted", fake_train)
    monkeypatch.setattr("tclflex.forecast.workflow.all_series", lambda zones: [])
    argv = ["forecast", "boost", "--out", str(tmp_path), "--learning-rate", "0.05", "--leaves", "15", "--max-rounds",
            "9", "--max-minutes", "3", "--origin-stride", "4", "--threads", "1", "--seed", "2"]  # fmt: skip
    assert cli.main(argv) == 2
    (config,) = seen
    assert (config.learning_rate, config.num_leaves, config.max_rounds, config.max_minutes) == (0.05, 15, 9, 3.0)
    assert (config.origin_stride, config.threads, config.seed) == (4, 1, 2)
    assert cli.main(["forecast", "boost", "--leaves", "1"]) == 2


def test_closed_loop_gbm_forecaster_averages_the_total_load(
    tiny: BoostedTotalLoad, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``+gbm`` in the closed loop: the net demand of lead k is the mean of the learned model's total load and the
    trees', less the PV forecast (Eq. (3)); the thermal loads are the learned model's."""
    import tclflex.forecast.evaluation as evaluation
    from tclflex.forecast.learned import Seq2SeqForecaster
    from tclflex.forecast.registry import FORECASTER_NAMES

    assert {"seq2seq+gbm", "seq2seq-mape+gbm+weekly", "seq2seq+gbm+yesterday"} <= set(FORECASTER_NAMES)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))

    def constant(weights_dir: Path) -> object:
        def run(s: object, t: np.ndarray, b: np.ndarray) -> np.ndarray:
            out = np.empty((len(t), 12, 4))
            out[..., 0], out[..., 1], out[..., 2], out[..., 3] = 40.0, 30.0, 5.0, 100.0
            return out

        return run

    monkeypatch.setattr(evaluation, "seq2seq_predictor", constant)
    weights = tmp_path / "weights"
    weights.mkdir()
    for name in ("load.pt", "solar.pt"):
        (weights / name).write_bytes(name.encode())  # read for the cache key only (the predictor is replaced)
    tiny.save(tmp_path / "trees")
    data = load_zone(1)
    stats = building_stats(data, 0)
    plain = Seq2SeqForecaster(data, data, weights, stats)
    blended = Seq2SeqForecaster(data, data, weights, stats, boosted_dir=tmp_path / "trees")
    hour = 3000
    trees = tiny.predict(zone_series(data, 0, stats), np.full(9, hour), np.arange(9))  # (B, 12)
    pv_kwh = np.array([x.pv_installed_kw for x in data.buildings]) * 100.0 / 1000.0
    np.testing.assert_allclose(plain.net_demand_kwh(hour, 13)[:, 1:], np.repeat(40.0 - pv_kwh[:, None], 12, axis=1))
    np.testing.assert_allclose(blended.net_demand_kwh(hour, 13)[:, 1:], 0.5 * (40.0 + trees) - pv_kwh[:, None])
    np.testing.assert_array_equal(blended.thermal_loads_kwh(hour, 13), plain.thermal_loads_kwh(hour, 13))
    with pytest.raises(ConfigError, match="tclflex forecast boost"):
        Seq2SeqForecaster(data, data, weights, stats, boosted_dir=tmp_path / "none")


def test_the_time_budget_stops_the_fit_and_keeps_the_best_trees(zone1: object) -> None:
    config = replace(TINY, max_minutes=1e-9)
    model = train_boosted([zone1], config)  # type: ignore[list-item]
    assert model.about["stopped_by"] == "max_minutes"
    assert model.about["best_iteration"] == 1 and len(model.about["validation_history"]) == 1
    assert model.booster.current_iteration() == 1


def test_memoised_predictor_runs_once_per_call_of_new_arguments(zone1: object) -> None:
    from tclflex.forecast.evaluation import memoised

    calls: list[int] = []

    def predictor(s: object, t: np.ndarray, b: np.ndarray) -> np.ndarray:
        calls.append(len(t))
        return np.full((len(t), 12, 4), float(t.sum()))

    run = memoised(predictor)
    t, b = np.array([10, 20]), np.array([0, 1])
    first = run(zone1, t, b)  # type: ignore[arg-type]
    np.testing.assert_array_equal(run(zone1, t.copy(), b.copy()), first)  # type: ignore[arg-type]
    assert calls == [2]
    assert run(zone1, t + 1, b)[0, 0, 0] == 32.0 and calls == [2, 2]  # type: ignore[arg-type]
    other = zone_series(load_zone(2), 1)
    run(other, t + 1, b)
    assert calls == [2, 2, 2]  # another series is another call
