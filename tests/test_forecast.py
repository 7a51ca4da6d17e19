"""The forecasters: no leakage, the MAPE definition, tiny seq2seq models trained in seconds, shipped weights."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helpers import changed_after
from tclflex.core.errors import ConfigError
from tclflex.data import load_zone, schema
from tclflex.forecast.evaluation import baseline, score
from tclflex.forecast.features import (
    WEATHER_BASE,
    building_stats,
    load_batch,
    solar_batch,
    weather_forecast,
    zone_series,
)
from tclflex.forecast.registry import make_forecaster
from tclflex.forecast.train import Normaliser, TrainConfig, _windows, fit_model, load_weights, predict, save_weights

torch = pytest.importorskip("torch")  # a dev install has it; a skip fails the run (conftest)

from tclflex.forecast.learned import Seq2SeqForecaster  # noqa: E402
from tclflex.forecast.seq2seq import ModelConfig  # noqa: E402

TINY = ModelConfig(hidden=8, attention=8, recurrent_dropout=0.3, batch_size=32, max_epochs=3, patience=5)


def test_features_use_nothing_after_the_origin() -> None:
    data = load_zone(1)
    t = np.array([3000, 5000])
    changed = changed_after(data, 5000, np.random.default_rng(0))
    stats = building_stats(data, 0)  # the history is fixed knowledge, computed once
    a, b = zone_series(data, 0, stats), zone_series(changed, 0, stats)
    bb = np.array([2, 7])
    for name in ("weather_past", "weather_future", "building", "last", "lags"):
        np.testing.assert_array_equal(
            getattr(load_batch(a, t, bb, 24, 12), name), getattr(load_batch(b, t, bb, 24, 12), name)
        )
        np.testing.assert_array_equal(
            getattr(solar_batch(a, t, 24, 12), name), getattr(solar_batch(b, t, 24, 12), name)
        )


def test_weather_forecast_reads_the_latest_published_prediction() -> None:
    data = load_zone(2)
    col = {c: schema.WEATHER_COLUMNS.index(c) for c in schema.WEATHER_COLUMNS}
    t = np.array([0, 3, 30, 4000])
    wf = weather_forecast(data, t, 30)
    for v, base in enumerate(WEATHER_BASE):

        def w(row: int, lead: int, base: str = base) -> float:
            return float(data.weather[row, col[f"{lead}h Prediction {base}"]])

        # t = 4000: lead 1 from row 3995's 6 h column, lead 6 from row 4000's, lead 7 from row 3995's 12 h column,
        # lead 13 from row 3989's 24 h column, lead 24 from row 4000's; past 24 h, row 4000's 24 h repeated
        for lead, row, column in ((1, 3995, 6), (6, 4000, 6), (7, 3995, 12), (12, 4000, 12), (13, 3989, 24),
                                  (24, 4000, 24), (30, 4000, 24)):  # fmt: skip
            assert wf[3, lead - 1, v] == w(row, column)
        # t = 3: lead 3 from row 0's 6 h column; lead 1 has no earlier row: interpolated between row 3's actual
        # and its 6 h prediction
        assert wf[1, 2, v] == w(0, 6)
        np.testing.assert_allclose(wf[1, 0, v], data.weather[3, col[base]] * 5 / 6 + w(3, 6) / 6)
        assert wf[0, 5, v] == w(0, 6) and wf[0, 11, v] == w(0, 12)  # t = 0: its own columns at 6 and 12 h
        assert wf[2, 0, v] == w(25, 6) and wf[2, 12, v] == w(19, 24)
    # the published predictions are close to the actual weather (SPEC.md: 0.15 C at 6 h in zone 1)
    actual = data.weather[4001:4007, col[WEATHER_BASE[0]]]
    assert np.abs(wf[3, :6, 0] - actual).max() < 2.0


def test_mape_definition_reproduces_spec_baselines() -> None:
    from tclflex.forecast.workflow import all_series

    scores = score(all_series((1, 2, 3, 4)), {"yesterday": baseline("yesterday")})["yesterday"]
    # SPEC.md: same-hour-yesterday over the even months, 12 h: 26 % total, 37 % cooling, 59 % hot water, 55 % solar
    assert 100 * scores["total_load_kwh"]["mape"]["mean"] == pytest.approx(26, abs=0.5)
    assert 100 * scores["cooling_load_kwh"]["mape"]["mean"] == pytest.approx(37, abs=0.5)
    assert 100 * scores["dhw_load_kwh"]["mape"]["mean"] == pytest.approx(59, abs=0.5)
    assert 100 * scores["solar_w_per_kw"]["mape"]["mean"] == pytest.approx(55, abs=0.5)
    assert scores["dhw_load_kwh"]["mape"]["n"] == 28 and scores["solar_w_per_kw"]["mape"]["n"] == 4


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny load and solar models trained for a few epochs on a few hundred windows of zone 1."""
    out = tmp_path_factory.mktemp("weights")
    series = [zone_series(load_zone(1), 0)]
    norm = Normaliser.fit(series)
    config = TrainConfig(zones=(1,), max_train_windows=400, seed=0)
    for kind in ("load", "solar"):
        model, info = fit_model(kind, series, norm, TINY, config)
        save_weights(out / f"{kind}.pt", kind, model, TINY, norm, info)
    return out


def test_tiny_training_loss_falls_and_round_trips(tiny_weights: Path) -> None:
    model, _, norm, blob = load_weights(tiny_weights / "load.pt")
    history = blob["info"]["history"]
    assert history[-1]["train_mse"] < history[0]["train_mse"]
    series = [zone_series(load_zone(1), 0)]
    w = _windows(series, "load", "test", 24, 12, norm)
    w = {k: v[:50] for k, v in w.items()}
    pred = predict(model, w)
    assert pred.shape == (50, 12, 3) and np.isfinite(pred).all()
    again, *_ = load_weights(tiny_weights / "load.pt")
    np.testing.assert_array_equal(predict(again, w), pred)


def test_training_is_deterministic_under_a_seed() -> None:
    series = [zone_series(load_zone(1), 0)]
    norm = Normaliser.fit(series)
    config = TrainConfig(zones=(1,), max_train_windows=150, seed=3)
    tiny = replace(TINY, max_epochs=1)
    a, _ = fit_model("solar", series, norm, tiny, config)
    b, _ = fit_model("solar", series, norm, tiny, config)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)


def test_learned_forecaster_has_no_leakage(tiny_weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from helpers import tiny_folder
    from tclflex.data import load_folder

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    data = load_folder(tiny_folder(tmp_path / "district", 1, 3, 40, 150))  # 40 days of summer, 3 buildings
    t = 24 * 20 + 5
    changed = changed_after(data, t, np.random.default_rng(1))
    stats = building_stats(data, 0)
    a = Seq2SeqForecaster(data, data, tiny_weights, stats)
    b = Seq2SeqForecaster(changed, changed, tiny_weights, stats)
    np.testing.assert_array_equal(a.net_demand_kwh(t, 24), b.net_demand_kwh(t, 24))
    np.testing.assert_array_equal(a.thermal_loads_kwh(t, 12), b.thermal_loads_kwh(t, 12))
    np.testing.assert_array_equal(a.outdoor_temperature_c(t, 12), b.outdoor_temperature_c(t, 12))
    assert not np.array_equal(a.net_demand_kwh(t + 1, 24), b.net_demand_kwh(t + 1, 24))
    net = a.net_demand_kwh(t, 24)
    assert np.isfinite(net[:, :13]).all() and np.isnan(net[:, 13:]).all()  # 12 model leads, then truncation


def test_the_schedule_forecast_is_made_of_the_models_own_and_averaged_after_the_correction(
    tiny_weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``Seq2SeqForecaster(schedule=True)`` is ``schedule_forecast`` of the plain model's tables and its solar
    forecast; ``+district+schedule`` is the mean of the corrected model and that, both halves on the weights asked
    for."""
    from helpers import tiny_folder
    from tclflex.data import load_folder
    from tclflex.forecast.learned import predict_all_hours
    from tclflex.forecast.schedule import schedule_forecast

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    data = load_folder(tiny_folder(tmp_path / "district", 1, 3, 70, 0))  # January (fits the correction) to 11 March
    hours = range(data.n_hours)
    plain = Seq2SeqForecaster(data, data, tiny_weights)
    scheduled = Seq2SeqForecaster(data, data, tiny_weights, schedule=True)
    net = np.stack([plain.net_demand_kwh(t, 13) for t in hours])
    loads = np.stack([plain.thermal_loads_kwh(t, 13) for t in hours])
    temperature = np.stack([plain.outdoor_temperature_c(t, 13) for t in hours])
    solar = predict_all_hours(data, tiny_weights)[..., 3]
    want_net, want_loads = schedule_forecast(data, data, net, loads, solar, temperature)
    np.testing.assert_array_equal(np.stack([scheduled.net_demand_kwh(t, 13) for t in hours]), want_net)
    np.testing.assert_array_equal(np.stack([scheduled.thermal_loads_kwh(t, 13) for t in hours]), want_loads)
    assert not np.allclose(want_net[400:, :, 1:], net[400:, :, 1:])
    combined = make_forecaster("seq2seq+district+schedule+weekly", data, data, weights=str(tiny_weights))
    corrected = make_forecaster("seq2seq+district", data, data, weights=str(tiny_weights))
    for t in (300, 1000, data.n_hours - 5):
        assert not np.allclose(corrected.net_demand_kwh(t, 13), plain.net_demand_kwh(t, 13))  # the correction acts
        mean = 0.5 * (corrected.net_demand_kwh(t, 36) + scheduled.net_demand_kwh(t, 36))
        np.testing.assert_allclose(combined.net_demand_kwh(t, 36)[:, :13], mean[:, :13], rtol=1e-12)
        assert np.isfinite(combined.net_demand_kwh(t, 36)).all()  # the weekly filler past lead 12
        thermal = 0.5 * (plain.thermal_loads_kwh(t, 12) + scheduled.thermal_loads_kwh(t, 12))
        np.testing.assert_allclose(combined.thermal_loads_kwh(t, 12), thermal, rtol=1e-12)


def test_the_cooling_trees_replace_the_schedule_forecasts_cooling(
    tiny_weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``cooling_trees``: the schedule forecast made of the trees' cooling (fitted on the weights' training months,
    cached: the second forecaster reads the first one's trees), the model's half left as it is."""
    from helpers import tiny_folder
    from tclflex.data import load_folder
    from tclflex.forecast.learned import cooling_trees_all_hours, predict_all_hours, training_months
    from tclflex.forecast.schedule import schedule_forecast

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    data = load_folder(tiny_folder(tmp_path / "district", 1, 3, 70, 0))
    hours = range(data.n_hours)
    plain = Seq2SeqForecaster(data, data, tiny_weights)
    trees = Seq2SeqForecaster(data, data, tiny_weights, schedule=True, cooling_trees=True)
    pred = predict_all_hours(data, tiny_weights)
    cooling = cooling_trees_all_hours(data, pred, training_months(tiny_weights))
    assert cooling is not None
    assert len(list((tmp_path / "tclflex" / "cooling-trees").glob("*.npy"))) == 1  # kept for the next forecaster
    from tclflex.forecast.cooling import corrected_cooling_kwh

    refit = corrected_cooling_kwh(data, np.maximum(pred[..., 1], 0.0), training_months(tiny_weights))
    np.testing.assert_array_equal(cooling, refit)  # the model's cooling channel, clipped at zero
    loads = np.stack([plain.thermal_loads_kwh(t, 13) for t in hours])
    loads[:, :, 1:, 0] = cooling
    net = np.stack([plain.net_demand_kwh(t, 13) for t in hours])
    temperature = np.stack([plain.outdoor_temperature_c(t, 13) for t in hours])
    want_net, want_loads = schedule_forecast(data, data, net, loads, pred[..., 3], temperature)
    np.testing.assert_array_equal(np.stack([trees.net_demand_kwh(t, 13) for t in hours]), want_net)
    np.testing.assert_array_equal(np.stack([trees.thermal_loads_kwh(t, 13) for t in hours]), want_loads)
    assert not np.allclose(cooling, np.maximum(pred[..., 1], 0.0))
    combined = make_forecaster("seq2seq+schedule+cooling", data, data, weights=str(tiny_weights))
    for t in (500, 1500):
        mean = 0.5 * (plain.net_demand_kwh(t, 13) + trees.net_demand_kwh(t, 13))
        np.testing.assert_allclose(combined.net_demand_kwh(t, 13), mean, rtol=1e-12)
        thermal = 0.5 * (plain.thermal_loads_kwh(t, 12) + trees.thermal_loads_kwh(t, 12))  # the model's half its own
        np.testing.assert_allclose(combined.thermal_loads_kwh(t, 12), thermal, rtol=1e-12)


def test_forecasts_do_not_depend_on_the_process_thread_count(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """torch's float32 sums depend on its thread count (3 threads against 1 move this district's forecasts by about
    3e-5 kWh): the learned forecasts are made on a fixed count, and the caller's count is restored after."""
    from helpers import tiny_folder
    from tclflex.data import load_folder
    from tclflex.forecast.learned import predict_all_hours

    data = load_folder(tiny_folder(tmp_path / "district", 1, 3, 60, 181))  # 4,320 windows: two batches
    before = torch.get_num_threads()
    forecasts = []
    try:
        for threads in (1, 3):
            monkeypatch.setenv("TCLFLEX_CACHE_DIR", str(tmp_path / f"cache{threads}"))
            torch.set_num_threads(threads)
            forecasts.append(predict_all_hours(data))
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(before)
    np.testing.assert_array_equal(forecasts[0], forecasts[1])


def test_weights_of_an_older_format_are_refused(tiny_weights: Path, tmp_path: Path) -> None:
    """Weights trained on format 2's interpolated weather features are not fed format 3's."""
    from tclflex.forecast.train import WEIGHTS_FORMAT

    blob = torch.load(tiny_weights / "solar.pt", weights_only=True)
    blob["format"] = WEIGHTS_FORMAT - 1
    torch.save(blob, tmp_path / "solar.pt")
    with pytest.raises(ConfigError, match=f"format {WEIGHTS_FORMAT - 1}.*rerun `tclflex forecast train`"):
        load_weights(tmp_path / "solar.pt")
    load_weights(tiny_weights / "solar.pt")  # the current format loads


def test_missing_or_mismatched_weights(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="tclflex forecast train"):
        load_weights(tmp_path / "load.pt")
    (tmp_path / "load.pt").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match="rerun `tclflex forecast train`"):
        load_weights(tmp_path / "load.pt")
    with pytest.raises(ConfigError, match="tclflex forecast train"):
        Seq2SeqForecaster(load_zone(1), load_zone(1), tmp_path / "nowhere")


def test_seq2seq_needs_the_full_data() -> None:
    from tclflex.data.protocol import protocol_data

    test_split = protocol_data(load_zone(1), "test-split")
    with pytest.raises(ConfigError, match="full data"):
        make_forecaster("seq2seq", test_split, test_split)


def test_mape_loss_is_table_ii_mape_in_physical_units() -> None:
    """The MAPE loss on standardised targets equals the MAPE computed by hand in kWh over the scored hours (actual
    above 5 % of the building's training-month maximum), and its weights are std / actual there, 0 elsewhere."""
    from tclflex.forecast.train import _loss, mape_weights

    series = [zone_series(load_zone(2), 1)]
    norm = Normaliser.fit(series)
    w = _windows(series, "load", "val", 24, 12, norm)
    w = {k: v[:400] for k, v in w.items()}
    s = series[0]
    actual = w["targets"] * w["target_std"][:, None, :] + w["target_mean"][:, None, :]
    n_b = s.data.n_buildings
    b = np.arange(400) % n_b  # _windows orders a zone's windows origin-major, building-minor
    peak = s.targets[s.month % 2 == 1].max(axis=0)[b]  # (N, 3) training months' maximum
    scored = actual > 0.05 * peak[:, None, :]
    assert 0 < scored.mean() < 1  # some hours (hot water at night) are not scored
    rng = np.random.default_rng(0)
    z_hat = w["targets"] + rng.normal(0, 0.3, w["targets"].shape).astype(np.float32)
    kwh_hat = z_hat * w["target_std"][:, None, :] + w["target_mean"][:, None, :]
    by_hand = np.mean(np.abs(kwh_hat - actual)[scored] / actual[scored])
    loss = _loss("mape", torch.from_numpy(z_hat), torch.from_numpy(w["targets"]), torch.from_numpy(w["mape_weight"]))
    assert float(loss) == pytest.approx(by_hand, rel=1e-4)
    np.testing.assert_allclose(w["mape_weight"], mape_weights(w, peak), rtol=1e-6)
    assert (w["mape_weight"][~scored] == 0).all()
    with pytest.raises(ConfigError, match="loss"):
        ModelConfig(loss="l1")


def test_target_weights_train_and_stop_on_the_chosen_targets(tiny_weights: Path, tmp_path: Path) -> None:
    """``target_weights = (1, 0, 0)``: the MAPE the training early-stops on is the total load's alone, by hand in
    kWh on the validation windows (the restored best model's); the MSE's weighting by hand; bad weights refused
    before any training; the weights survive a save and load."""
    from tclflex.forecast.train import _evaluate_loss, _loss
    from tclflex.forecast.workflow import train_forecasters

    series = [zone_series(load_zone(1), 0)]
    norm = Normaliser.fit(series)
    start, *_ = load_weights(tiny_weights / "load.pt")
    config = TrainConfig(zones=(1,), max_train_windows=300, seed=0)
    total_only = replace(TINY, loss="mape", target_weights=(1, 0, 0), max_epochs=2)
    model, info = fit_model("load", series, norm, total_only, config, start.state_dict())
    val = _windows(series, "load", "val", 24, 12, norm)
    actual = val["targets"] * val["target_std"][:, None, :] + val["target_mean"][:, None, :]
    b = np.arange(len(actual)) % series[0].data.n_buildings
    scored = actual[..., 0] > 0.05 * series[0].targets[series[0].month % 2 == 1, :, 0].max(axis=0)[b][:, None]
    error = np.abs(predict(model, val)[..., 0] - actual[..., 0])[scored] / actual[..., 0][scored]
    assert info["best_val_mape"] == pytest.approx(float(np.mean(error)), rel=1e-4)
    assert _evaluate_loss(model, val, "mape") != pytest.approx(info["best_val_mape"], rel=1e-3)  # all three differ
    rng = np.random.default_rng(1)
    pred, target = (torch.from_numpy(rng.normal(size=(5, 12, 3)).astype(np.float32)) for _ in range(2))
    weighted = _loss("mse", pred, target, None, torch.tensor([2.0, 1.0, 0.0]))
    by_hand = (2 * ((pred - target)[..., 0] ** 2).mean() + ((pred - target)[..., 1] ** 2).mean()) / 3
    assert float(weighted) == pytest.approx(float(by_hand), rel=1e-5)
    assert float(_loss("mse", pred, target, None, torch.ones(3))) == pytest.approx(float(((pred - target) ** 2).mean()))
    save_weights(tmp_path / "w" / "load.pt", "load", model, total_only, norm, info)
    assert load_weights(tmp_path / "w" / "load.pt")[1].target_weights == (1.0, 0.0, 0.0)
    for bad in ((0, 0, 0), (1, -1, 0)):
        with pytest.raises(ConfigError, match="target_weights"):
            ModelConfig(target_weights=bad)
    wrong = TrainConfig(zones=(1,), load={"target_weights": (1, 0)})
    with pytest.raises(ConfigError, match="2 entries, the model 3"):
        train_forecasters(tmp_path / "out", wrong)
    assert not (tmp_path / "out" / "solar.pt").exists()


def test_mape_training_from_shipped_start(tiny_weights: Path, tmp_path: Path) -> None:
    """Fine-tuning: training with the MAPE loss from saved weights starts where they are (with a learning rate of 0
    the model is unchanged) and lowers the MAPE with a positive one; a start of another architecture, an ensemble
    or a folder without weights is refused before any training."""
    from tclflex.forecast.workflow import train_forecasters

    series = [zone_series(load_zone(1), 0)]
    norm = Normaliser.fit(series)
    start, *_ = load_weights(tiny_weights / "solar.pt")
    config = TrainConfig(zones=(1,), max_train_windows=300, seed=0)
    frozen, info = fit_model("solar", series, norm, replace(TINY, loss="mape", learning_rate=0.0, max_epochs=1),
                             config, start.state_dict())  # fmt: skip
    assert "train_mape" in info["history"][0] and "best_val_mape" in info
    for (ka, va), (kb, vb) in zip(start.state_dict().items(), frozen.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)
    _, info = fit_model("solar", series, norm, replace(TINY, loss="mape", max_epochs=4, patience=10),
                            config, start.state_dict())  # fmt: skip
    history = info["history"]
    assert history[-1]["train_mape"] < history[0]["train_mape"]
    wide = TrainConfig(zones=(1,), init_from=str(tiny_weights), load={"hidden": 16}, solar={"hidden": 8})
    with pytest.raises(ConfigError, match="architecture"):
        train_forecasters(tmp_path / "out", wide)
    ensemble = tmp_path / "ensemble"
    for member in ("member-0", "member-1"):
        shutil.copytree(tiny_weights, ensemble / member)
    with pytest.raises(ConfigError, match=r"is an ensemble \(member-0, member-1\).*pass one of them"):
        train_forecasters(tmp_path / "out", TrainConfig(zones=(1,), init_from=str(ensemble)))
    with pytest.raises(ConfigError, match="run `tclflex forecast train`"):
        train_forecasters(tmp_path / "out", TrainConfig(zones=(1,), init_from=str(tmp_path / "none")))
    assert not (tmp_path / "out" / "solar.pt").exists()


def test_shipped_models_load_with_their_loss() -> None:
    from tclflex.forecast.evaluation import shipped_models

    models = shipped_models()
    assert set(models) == {"seq2seq", "seq2seq-mape"}
    for name, loss in (("seq2seq", "mse"), ("seq2seq-mape", "mape")):
        for kind in ("load", "solar"):
            _, config, _, blob = load_weights(models[name] / f"{kind}.pt")
            assert config.loss == loss and blob["kind"] == kind
    with pytest.raises(ConfigError, match="seq2seq-mape"):
        make_forecaster("seq2seq-l1", load_zone(1))


def test_forecast_train_options_reach_the_training(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`tclflex forecast train`'s options (those of scripts/train_mape_forecasters.sh) reach TrainConfig."""
    import tclflex.forecast.workflow as train_module
    from tclflex.app import cli

    seen: list[TrainConfig] = []

    def fake_train(out: Path, config: TrainConfig) -> dict[str, object]:
        seen.append(config)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table_ii.txt").write_text("table\n")
        return {"ok": True}

    monkeypatch.setattr(train_module, "train_forecasters", fake_train)
    argv = ["forecast", "train", "--out", str(tmp_path), "--loss", "mape", "--init-from", "w",
            "--learning-rate", "3e-4", "--load-dropout", "0.25", "--max-minutes", "12",
            "--load-target-weights", "1,0,0.5"]  # fmt: skip
    assert cli.main(argv) == 0
    (config,) = seen
    assert config.init_from == "w" and config.max_minutes == 12
    assert config.load == {"loss": "mape", "learning_rate": 3e-4, "recurrent_dropout": 0.25,
                           "target_weights": (1.0, 0.0, 0.5)}  # fmt: skip
    assert cli.main(["forecast", "train", "--out", str(tmp_path), "--load-target-weights", "1,x"]) == 2
    assert config.solar == {"hidden": 32, "recurrent_dropout": 0.5, "patience": 10, "learning_rate": 3e-4,
                            "loss": "mape"}  # fmt: skip
    assert ModelConfig(**config.load).loss == "mape"


def test_fit_mape_is_the_weighted_median_and_recovers_exact_fits() -> None:
    """An intercept-only model fitted for the MAPE is the median of y weighted by 1 / y (the MAPE's minimiser,
    found here by brute force); a target that is exactly linear in the features is fitted exactly."""
    from tclflex.forecast.linear import fit_mape

    rng = np.random.default_rng(0)
    y = rng.lognormal(1.0, 0.6, 301)
    (c,) = fit_mape(np.ones((y.size, 1)), y, ridge=0.0, iterations=200)
    candidates = np.sort(y)
    brute = candidates[np.argmin([np.sum(np.abs(v - y) / y) for v in candidates])]
    assert c == pytest.approx(brute, rel=2e-3)
    assert c < np.median(y)  # the MAPE's forecast leans low
    a = np.column_stack([np.ones(200), rng.uniform(1, 2, 200), rng.uniform(0, 1, 200)])
    w_true = np.array([1.0, 2.0, -0.5])
    np.testing.assert_allclose(fit_mape(a, a @ w_true, ridge=0.0), w_true, atol=1e-6)


def test_the_one_hot_fit_is_the_dense_fit() -> None:
    """The MAPE fit through the one-hot block's Schur complement solves the same normal equations as the dense
    one (random design with a one-hot block of 7 groups and 4 dense columns)."""
    from tclflex.forecast.linear import fit_mape

    rng = np.random.default_rng(3)
    group = rng.integers(0, 7, 500)
    a = np.hstack([np.eye(7)[group], rng.normal(size=(500, 4))])
    y = rng.uniform(0.5, 3.0, 500)
    for iterations in (0, 5):
        np.testing.assert_allclose(
            fit_mape(a, y, 0.5, iterations, n_onehot=7), fit_mape(a, y, 0.5, iterations), rtol=1e-10, atol=1e-12
        )


def test_linear_hot_water_models_have_no_leakage_and_blend() -> None:
    from tclflex.forecast.evaluation import HOT_WATER, hot_water_blend
    from tclflex.forecast.linear import LinearLeadModels

    data = load_zone(1)
    stats = building_stats(data, 0)
    series = zone_series(data, 0, stats)
    models = LinearLeadModels(series, HOT_WATER)
    has = [b for b in range(data.n_buildings) if series.has_dhw[b]]
    assert {b for b, _ in models.coefficients} == set(has) and len(models.coefficients) == 12 * len(has)
    t = np.array([3000, 5000, 5000, 7000])
    b = np.array([has[0], has[1], 0 if not series.has_dhw[0] else has[0], has[-1]])
    pred = models.predict(t, b)
    assert pred.shape == (4, 12) and (pred >= 0).all() and pred[0].any()
    assert series.has_dhw[0] or not pred[2].any()  # a building without hot water gets 0
    changed = zone_series(changed_after(data, 5000, np.random.default_rng(2)), 0, stats)
    np.testing.assert_array_equal(models.predict(t[:3], b[:3], changed), pred[:3])  # rows after t unseen
    assert not np.array_equal(models.predict(t[3:], b[3:], changed), pred[3:])

    def base(s: object, tt: np.ndarray, bb: np.ndarray) -> np.ndarray:
        return np.full((len(tt), 12, 4), 2.0)

    blended = hot_water_blend(base)(series, t, b)
    np.testing.assert_allclose(blended[..., HOT_WATER], 0.5 * 2.0 + 0.5 * pred)
    assert (np.delete(blended, HOT_WATER, axis=-1) == 2.0).all()


def test_an_ensemble_forecasts_its_members_mean(
    tiny_weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import tclflex.forecast.workflow as train_module
    from tclflex.app import cli
    from tclflex.forecast.evaluation import seq2seq_predictor
    from tclflex.forecast.learned import _fingerprint
    from tclflex.forecast.train import assemble_ensemble
    from tclflex.forecast.weights import weight_sets

    other = tmp_path / "other"  # a second member: the tiny models with every weight perturbed
    other.mkdir()
    gen = torch.Generator().manual_seed(1)
    for kind in ("load", "solar"):
        blob = torch.load(tiny_weights / f"{kind}.pt", weights_only=True)
        blob["state_dict"] = {k: v + 0.05 * torch.randn(v.shape, generator=gen) for k, v in blob["state_dict"].items()}
        torch.save(blob, other / f"{kind}.pt")
    ens = tmp_path / "ensemble"
    scored: list[tuple[Path, str]] = []

    def fake_table(out: Path, name: str, series: object, about: dict[str, object]) -> dict[str, object]:
        scored.append((out, name))  # scoring is Table II's own code, tested above; here only what reaches it
        (out / "table_ii.txt").write_text("table\n")
        return {}

    monkeypatch.setattr(train_module, "write_table_ii", fake_table)
    assert cli.main(["forecast", "ensemble", str(tiny_weights), str(other), "--out", str(ens)]) == 0
    assert scored == [(ens, "seq2seq")]
    assert weight_sets(ens) == [ens / "member-0", ens / "member-1"] and weight_sets(other) == [other]
    s, t, b = zone_series(load_zone(1), 0), np.array([3000, 3000, 5000]), np.array([0, 4, 8])
    first, second = seq2seq_predictor(tiny_weights)(s, t, b), seq2seq_predictor(other)(s, t, b)
    assert not np.allclose(first, second)
    np.testing.assert_allclose(seq2seq_predictor(ens)(s, t, b), (first + second) / 2, rtol=1e-12)

    # in the closed loop, its forecasts are cached under their own key
    data = load_zone(1)
    stats = building_stats(data, 0)
    key = _fingerprint(ens, data, stats)
    assert key != _fingerprint(tiny_weights, data, stats)
    (ens / "member-1" / "solar.pt").write_bytes((tiny_weights / "solar.pt").read_bytes())  # a member changed
    assert _fingerprint(ens, data, stats) not in (key, _fingerprint(tiny_weights, data, stats))

    with pytest.raises(ConfigError, match="at least two"):
        assemble_ensemble([other], tmp_path / "one")
    with pytest.raises(ConfigError, match="not empty"):
        assemble_ensemble([tiny_weights, other], ens)
    mixed = tmp_path / "mixed"  # the same models said to be trained on the MAPE: not one model with the others
    mixed.mkdir()
    for kind in ("load", "solar"):
        blob = torch.load(other / f"{kind}.pt", weights_only=True)
        blob["model_config"]["loss"] = "mape"
        torch.save(blob, mixed / f"{kind}.pt")
    with pytest.raises(ConfigError, match="mix losses"):
        assemble_ensemble([tiny_weights, mixed], tmp_path / "mix")
    with pytest.raises(ConfigError, match="tclflex forecast train"):
        weight_sets(tmp_path)


def test_forecast_evaluate_scores_a_district_folder(
    tiny_weights: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``tclflex forecast evaluate --data DIR --weights W --json``: Table II rows on the folder's even months; its
    persistence and yesterday rows are those of the bundled zone the folder copies, computed here directly."""
    import json

    from helpers import extract_zone
    from tclflex.app.cli import main
    from tclflex.forecast.workflow import all_series

    folder = extract_zone(3, tmp_path / "district")
    argv = ["forecast", "evaluate", "--data", str(folder), "--weights", str(tiny_weights), "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {"seq2seq", "persistence", "yesterday"} <= set(rows)
    direct = score(all_series((3,)), {"persistence": baseline("persistence"), "yesterday": baseline("yesterday")})
    for method in ("persistence", "yesterday"):
        assert rows[method] == direct[method]
    assert rows["seq2seq"]["total_load_kwh"]["rmse"]["n"] == 9
