"""The cooling trees (forecast/cooling.py, the ``+cooling`` option): their inputs by hand, what they read, an error
they must learn, too few training hours, and the registry's names (torch-free: the model's forecasts are made up)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from helpers import changed_after
from tclflex.core.errors import ConfigError
from tclflex.data import load_zone, schema
from tclflex.forecast import registry
from tclflex.forecast.cooling import FEATURES, LEADS, cooling_features, corrected_cooling_kwh
from tclflex.forecast.registry import ForecasterSpec
from tclflex.forecast.weather import weather_forecast


def _district(first_day: int, days: int, n_buildings: int = 3):  # type: ignore[no-untyped-def]
    full = load_zone(1)
    hours = np.arange(24 * first_day, 24 * (first_day + days))
    data = full.take_hours(hours)
    keep = list(range(n_buildings))
    from tclflex.data.district_data import make_district_data

    return make_district_data(
        name="cooling test",
        buildings=tuple(data.buildings[i] for i in keep),
        month=data.month,
        hour=data.hour,
        day_type=data.day_type,
        daylight_savings=data.daylight_savings,
        series=data.series[:, :, keep],
        weather=data.weather,
    )


def test_the_inputs_by_hand() -> None:
    data = load_zone(2)
    rng = np.random.default_rng(0)
    model = rng.uniform(0, 50, (data.n_hours, data.n_buildings, LEADS))
    t, lead = 3000, 5
    got = cooling_features(data, model, np.array([t]), lead)
    assert got.shape == (1, data.n_buildings, len(FEATURES))
    weather = weather_forecast(data, np.array([t]), lead)[0]  # (lead, 4)
    cooling = data.building_series(schema.COOLING_LOAD)
    for b in (0, 4, 8):
        hand = [*weather[lead - 1], weather[lead - 2, 0], weather[lead - 3, 0]]
        hand += [cooling[t, b], cooling[t + lead - 24, b], cooling[t + lead - 168, b], cooling[t - 1, b]]
        hand += [model[t, b, lead - 1], (data.hour[t] + lead) % 24, data.day_type[t + lead], b, lead]
        np.testing.assert_array_equal(got[0, b], hand)
    # lead 1: the temperatures one and two hours before the forecast hour are the actual one at t
    now = data.weather_series(schema.OUTDOOR_TEMPERATURE)[t]
    first = cooling_features(data, model, np.array([t]), 1)[0, 0]
    assert first[4] == first[5] == now
    assert cooling_features(data, model, np.array([t]), 2)[0, 0, 5] == now
    # the first hours: lags before the start are hour 0; the last: the calendar of the data's last hour
    early = cooling_features(data, model, np.array([0]), 12)[0, 1]
    np.testing.assert_array_equal(early[[6, 7, 8, 9]], [cooling[0, 1]] * 4)
    late = cooling_features(data, model, np.array([data.n_hours - 2]), 12)[0, 1]
    assert late[12] == data.day_type[-1]


def test_the_inputs_read_nothing_after_the_origin() -> None:
    data = load_zone(3)
    t = 4000
    changed = changed_after(data, t, np.random.default_rng(2))
    model = np.ones((data.n_hours, data.n_buildings, LEADS))
    for lead in (1, 6, 12):
        a = cooling_features(data, model, np.array([t - 1, t]), lead)
        b = cooling_features(changed, model, np.array([t - 1, t]), lead)
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(
        cooling_features(data, model, np.array([t + 1]), 1), cooling_features(changed, model, np.array([t + 1]), 1)
    )


def test_the_trees_learn_a_forecast_low_where_the_load_is_high() -> None:
    """A stand-in model that forecasts the cooling at t + k as 5 + 0.6 x its actual value plus noise (low where the
    load is high): fitted on May and July, the trees take most of its error out of June."""
    data = _district(120, 92)  # 1 May to 31 July
    rng = np.random.default_rng(1)
    cooling = data.building_series(schema.COOLING_LOAD)
    n = data.n_hours
    lead_hours = np.minimum(np.arange(n)[:, None] + np.arange(1, LEADS + 1)[None, :], n - 1)  # (H, LEADS)
    truth = np.moveaxis(cooling[lead_hours], 2, 1)  # (H, B, LEADS)
    model = 5.0 + 0.6 * truth + rng.normal(0, 1.0, truth.shape)
    out = corrected_cooling_kwh(data, model, (5, 7), rounds=60)
    assert out is not None and out.shape == (n, data.n_buildings, LEADS) and (out >= 0).all()
    june = np.flatnonzero(data.month == 6)[:-LEADS]
    for lead in (1, 12):
        raw = np.abs(model[june, :, lead - 1] - truth[june, :, lead - 1]).mean()
        fixed = np.abs(out[june, :, lead - 1] - truth[june, :, lead - 1]).mean()
        assert fixed < 0.3 * raw, (lead, raw, fixed)
    again = corrected_cooling_kwh(data, model, (5, 7), rounds=60)
    assert again is not None
    np.testing.assert_array_equal(again, out)  # one seed, a fixed thread count: the same trees


def test_too_few_training_hours_fall_back_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    data = _district(120, 30)  # May alone: its first week has no week before it
    model = np.ones((data.n_hours, data.n_buildings, LEADS))
    with caplog.at_level(logging.WARNING, logger="tclflex.forecast.cooling"):
        assert corrected_cooling_kwh(data, model, (6,)) is None
    assert "the cooling trees need at least 336 hours t with t and t + 1 in the training months [6]" in caplog.text


def test_a_district_without_cooling_keeps_the_models(caplog: pytest.LogCaptureFixture) -> None:
    from tclflex.data.district_data import make_district_data

    data = _district(0, 60)
    series = np.array(data.series)
    series[schema.BUILDING_SERIES.index(schema.COOLING_LOAD)] = 0.0
    none = make_district_data(name="no cooling", buildings=data.buildings, month=data.month, hour=data.hour,
                              day_type=data.day_type, daylight_savings=data.daylight_savings, series=series,
                              weather=data.weather)  # fmt: skip
    model = np.ones((none.n_hours, none.n_buildings, LEADS))
    with caplog.at_level(logging.INFO, logger="tclflex.forecast.cooling"):
        assert corrected_cooling_kwh(none, model, (1,)) is None
    assert "no cooling load in the training months" in caplog.text


def test_the_cooling_forecasters_of_the_registry() -> None:
    spec = ForecasterSpec.parse("seq2seq+district+schedule+cooling+weekly")
    assert spec.cooling == "cooling" and spec.schedule == "schedule" and spec.name.endswith("schedule+cooling+weekly")
    names = set(registry.FORECASTER_NAMES)
    assert {"seq2seq+schedule+cooling", "seq2seq-mape+gbm+district+schedule+cooling+yesterday"} <= names
    assert not any("cooling" in n and "schedule" not in n for n in names)
    assert "[+schedule[+cooling]]" in registry.forecaster_grammar()
    for bad in ("seq2seq+cooling", "seq2seq+cooling+schedule", "seq2seq+schedule+weekly+cooling", "oracle+cooling"):
        with pytest.raises(ConfigError, match="forecaster must be"):
            ForecasterSpec.parse(bad)
    with pytest.raises(ConfigError, match=r"\+cooling corrects the schedule forecast's cooling: it needs \+schedule"):
        ForecasterSpec("seq2seq", cooling="cooling")
