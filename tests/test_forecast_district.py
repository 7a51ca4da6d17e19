"""The forecasters on a district of one's own: trained on its training months (fine-tuned from the shipped
weights by default), the weights recording the district's fingerprint and months, scored on its held-out
months, used by ``tclflex run --weights``, and warned about on another district."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import changed_after, tiny_folder
from tclflex.app import cli
from tclflex.data import data_fingerprint, load_folder, load_zone
from tclflex.forecast.learned import Seq2SeqForecaster, check_trained_on
from tclflex.forecast.seq2seq import ModelConfig
from tclflex.forecast.train import Normaliser, TrainConfig, fit_model, load_weights
from tclflex.forecast.weights import shipped_weights_dir


@pytest.fixture(scope="module")
def district(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 buildings of zone 2, 40 days from 1 July: 31 training days (July) and 9 held out (August)."""
    return tiny_folder(tmp_path_factory.mktemp("d") / "tiny", zone=2, n_buildings=3, days=40, start_day=181)


@pytest.fixture(scope="module")
def weights(district: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("w") / "weights"
    argv = ["forecast", "train", "--data", str(district), "--out", str(out), "--max-epochs", "1",
            "--max-windows", "200", "-q"]  # fmt: skip
    assert cli.main(argv) == 0
    return out


def test_weights_record_the_district_and_start_from_the_shipped_ones(district: Path, weights: Path) -> None:
    metrics = json.loads((weights / "metrics.json").read_text())
    (record,) = metrics["districts"]
    data = load_folder(district)
    assert record == {"name": "tiny", "fingerprint": data_fingerprint(data), "buildings": 3, "hours": 960,
                      "train_months": [1, 3, 5, 7, 9, 11], "zone_index": 1, "bundled": False}  # fmt: skip
    assert metrics["config"]["init_from"] == str(shipped_weights_dir("seq2seq"))
    assert metrics["config"]["load"]["learning_rate"] == 3e-4 and metrics["config"]["max_minutes"] == 20
    tuned, _, norm, blob = load_weights(weights / "load.pt")
    shipped, _, shipped_norm, _ = load_weights(shipped_weights_dir("seq2seq") / "load.pt")
    assert norm == shipped_norm  # fine-tuning keeps the inputs' scaling
    assert blob["info"]["districts"] == metrics["districts"]
    moved = [
        not torch.equal(a, b) for a, b in zip(tuned.state_dict().values(), shipped.state_dict().values(), strict=True)
    ]
    assert any(moved)  # it trained


def test_another_district_is_warned_about(district: Path, weights: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="tclflex"):
        assert check_trained_on(weights, load_folder(district)) == (1, 3, 5, 7, 9, 11)
        assert not caplog.records
        check_trained_on(weights, load_zone(1))
    assert "trained on tiny, not on district 1" in caplog.text
    assert check_trained_on(shipped_weights_dir(), load_zone(1)) == (1, 3, 5, 7, 9, 11)  # records none


def test_scored_on_its_held_out_months_and_no_leakage(
    district: Path, weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("TCLFLEX_CACHE_DIR", str(tmp_path / "cache"))
    assert cli.main(["forecast", "evaluate", "--data", str(district), "--weights", str(weights), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {"seq2seq", "persistence", "yesterday"} <= set(rows)
    assert rows["seq2seq"]["total_load_kwh"]["rmse"]["n"] == 3
    data = load_folder(district)
    t = 800  # in August, the held-out days
    a = Seq2SeqForecaster(data, data, weights)
    b = Seq2SeqForecaster(
        changed_after(data, t, np.random.default_rng(4)), changed_after(data, t, np.random.default_rng(4)), weights
    )
    np.testing.assert_array_equal(a.net_demand_kwh(t, 12), b.net_demand_kwh(t, 12))
    assert not np.array_equal(a.net_demand_kwh(t + 1, 12), b.net_demand_kwh(t + 1, 12))


def test_training_months_can_be_set(district: Path, tmp_path: Path) -> None:
    out = tmp_path / "july-only"
    argv = ["forecast", "train", "--data", str(district), "--out", str(out), "--init", "scratch", "--train-months",
            "7", "--max-epochs", "1", "--max-windows", "100", "-q"]  # fmt: skip
    assert cli.main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["districts"][0]["train_months"] == [7] and metrics["config"]["init_from"] == ""
    assert check_trained_on(out, load_folder(district)) == (7,)
    bad = ["forecast", "train", "--data", str(district), "--out", str(tmp_path / "x"), "--train-months"]
    assert cli.main([*bad, "13"]) == 2 and cli.main([*bad, "1,2,3,4,5,6,7,8,9,10,11,12"]) == 2
    assert cli.main([*bad, "2"]) == 2  # no hours in February: nothing to train on
    assert not (tmp_path / "x").exists()


def test_run_uses_the_district_weights(district: Path, weights: Path, tmp_path: Path) -> None:
    runs = {}
    for name, extra in (("own", ["--weights", str(weights)]), ("shipped", [])):
        out = tmp_path / name
        argv = ["run", "--data", str(district), "--config", "paper", "--hours", "0:120", "--seeds", "1",
                "--out", str(out), "-q", *extra]  # fmt: skip
        assert cli.main(argv) == 0
        runs[name] = json.loads(next(out.rglob("result.json")).read_text())["score"]
        config = json.loads((out / "config.json").read_text())["config"]
        assert config["forecast_weights"] == (str(weights.resolve()) if extra else "")
    assert runs["own"] != runs["shipped"]
    assert cli.main(["run", "--data", str(district), "--config", "paper", "--weights", str(tmp_path / "no"),
                     "--hours", "0:48", "--seeds", "1", "-q"]) == 2  # fmt: skip


def test_the_budget_stops_training_after_the_epoch_that_would_pass_it() -> None:
    series_data = load_zone(1)
    from tclflex.forecast.features import zone_series

    series = [zone_series(series_data, 0)]
    tiny = ModelConfig(hidden=8, attention=8, max_epochs=5, patience=10, batch_size=64)
    _, info = fit_model("solar", series, Normaliser.fit(series), tiny, TrainConfig(max_train_windows=100),
                        deadline_s=time.perf_counter())  # fmt: skip
    assert len(info["history"]) == 1
    _, info = fit_model("solar", series, Normaliser.fit(series), replace(tiny, max_epochs=3),
                        TrainConfig(max_train_windows=100))  # fmt: skip
    assert len(info["history"]) == 3


def test_the_climate_zone_feature_of_a_new_district(tmp_path: Path) -> None:
    """A bundled zone keeps its own one-hot; a folder gets the zone of the nearest climate (a copy of zone 3 is
    zone 3); weights that never saw a zone (trained on zones 1-3) give it the nearest of the zones they saw."""
    from helpers import extract_zone
    from tclflex.forecast.features import climate
    from tclflex.forecast.learned import zone_index

    assert [zone_index(load_zone(z)) for z in (1, 2, 3, 4)] == [0, 1, 2, 3]
    assert zone_index(load_folder(extract_zone(3, tmp_path / "copy"))) == 2
    climates = {z: climate(load_zone(z)) for z in (1, 2, 3, 4)}
    scale = np.std(list(climates.values()), axis=0)
    by_hand = min((1, 2, 3), key=lambda z: float(np.sum(((climates[4] - climates[z]) / scale) ** 2)))
    weights = tmp_path / "three"
    weights.mkdir()
    (weights / "load.pt").write_bytes(b"")
    (weights / "solar.pt").write_bytes(b"")
    record = [{"name": str(z), "fingerprint": data_fingerprint(load_zone(z)), "zone_index": z - 1, "bundled": True,
               "train_months": [1, 3, 5, 7, 9, 11]} for z in (1, 2, 3)]  # fmt: skip
    (weights / "metrics.json").write_text(json.dumps({"districts": record}))
    assert zone_index(load_zone(4), weights) == by_hand - 1 and zone_index(load_zone(2), weights) == 1


def test_reproduce_on_the_district_with_its_weights(district: Path, weights: Path, tmp_path: Path) -> None:
    """``tclflex reproduce --quick --data DIR --weights W``: every method on the folder's first two weeks, named
    by the folder, the learned rows reading W, Table II on the folder, no published rows beside it."""
    out = tmp_path / "report"
    argv = ["reproduce", "--quick", "--data", str(district), "--weights", str(weights), "--out", str(out), "-q"]
    assert cli.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["zone_labels"] == ["tiny"] and results["table_ii"]["zones"] == ["tiny"]
    assert {r["zone"] for r in results["table_iii"]} == {"tiny"} and all(
        r["hours"] == 336 for r in results["table_iii"]
    )
    learned = [m for m in results["methods"] if m["config"] and m["config"].get("forecaster", "").startswith("seq2seq")]
    assert learned and all(m["config"]["forecast_weights"] == str(weights.resolve()) for m in learned)
    stored = json.loads((out / "runs" / "mpc_seq2seq_weekly" / "config.json").read_text())
    assert stored["config"]["forecast_weights"] == str(weights.resolve())
    report = (out / "report.md").read_text()
    assert "| method | tiny | mean |" in report and "paper: Ours" not in report
    assert (out / "runs" / "ours_oracle" / "zonetiny_full-year" / "seed0" / "complete.json").is_file()
