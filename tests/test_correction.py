"""The district correction of a model's near leads (forecast/correction.py): its inputs written out by hand, an error
it must learn, what it reads, and the ``+district`` forecasters of the registry (torch-free: a stand-in model)."""

from __future__ import annotations

import numpy as np
import pytest

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData, load_zone
from tclflex.forecast import registry
from tclflex.forecast.base import OracleForecaster, no_storage_net_kwh
from tclflex.forecast.correction import (
    MIN_FIT_ORIGINS,
    N_FEATURES,
    NEAR_LEADS,
    DistrictCorrected,
    DistrictCorrection,
    district_features,
    district_forecasts_kwh,
)
from tclflex.forecast.registry import ForecasterSpec, make_forecaster, register_model

ODD = (1, 3, 5, 7, 9, 11)


def _series(n_hours: int = 24 * 120, seed: int = 0) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """A district's actual demand y (a daily shape and noise), forecasts F_t(k) = y_(t+k) + 4 + 0.5 (y_t -
    y_(t-1)) (an error the correction's inputs explain exactly), the hour of day and a month of 30 days."""
    rng = np.random.default_rng(seed)
    hours = np.arange(n_hours)
    y = 150 + 40 * np.sin(2 * np.pi * hours / 24) + rng.normal(0, 10, n_hours)
    drift = 4 + 0.5 * (y - np.concatenate([y[:1], y[:-1]]))
    lead_hours = np.clip(hours[:, None] + np.arange(NEAR_LEADS + 1)[None, :], 0, n_hours - 1)
    forecast = y[lead_hours] + drift[:, None]
    forecast[:, 0] = y  # lead 0 is the metered hour
    return forecast, y, hours % 24, 1 + (hours // (24 * 30)) % 12


def test_the_inputs_as_written_by_hand() -> None:
    forecast, y, hour, _ = _series()
    t, lead = 500, 5
    error = [forecast[s - 1, 1] - y[s] for s in (t, t - 1, t - 2)]  # e_t, e_(t-1), e_(t-2)
    hand = [forecast[t, 5], forecast[t, 4], forecast[t, 6], *error, y[t], y[t - 1], y[t + 5 - 24], y[t + 5 - 48]]
    hand += [y[t + 5 - 168], *np.eye(24)[(t + 5) % 24]]
    got = district_features(forecast, y, hour, np.array([t]), lead)
    assert got.shape == (1, N_FEATURES)
    np.testing.assert_array_equal(got[0], hand)
    lead_one = district_features(forecast, y, hour, np.array([t]), 1)[0]
    np.testing.assert_array_equal(lead_one[:3], [forecast[t, 1], forecast[t, 1], forecast[t, 2]])  # no lead 0
    last = y.size - 1  # the last origin reads its own hour; its one-hot is the hour of day 3 hours later
    end = district_features(forecast, y, hour, np.array([last]), 3)[0]
    np.testing.assert_array_equal(end[[3, 6, 7]], [forecast[last - 1, 1] - y[last], y[last], y[last - 1]])
    np.testing.assert_array_equal(end[11:], np.eye(24)[(hour[last] + 3) % 24])
    first = district_features(forecast, y, hour, np.array([0, 1]), NEAR_LEADS)  # hours before the start: hour 0
    np.testing.assert_array_equal(first[:, 1:3], forecast[[0, 1]][:, [11, 12]])
    np.testing.assert_array_equal(first[:, 3], [0.0, forecast[0, 1] - y[1]])
    np.testing.assert_array_equal(first[:, 7:11], [[y[0]] * 4, [y[0]] * 4])


def test_the_correction_learns_an_error_its_inputs_explain() -> None:
    forecast, y, hour, month = _series()
    correction = DistrictCorrection.fit(forecast, y, hour, month, ODD)
    corrected = correction.corrected(forecast, y, hour)
    np.testing.assert_array_equal(corrected[:, 0], y)  # lead 0 untouched
    t = np.arange(200, 24 * 90)
    for lead in range(1, NEAR_LEADS + 1):
        raw = np.abs(forecast[t, lead] - y[t + lead]).mean()
        fixed = np.abs(corrected[t, lead] - y[t + lead]).mean()
        # the ridge penalty shrinks each hour's intercept of 4 kWh, fitted on 60 days, by 1/61: 0.066 kWh left
        assert raw > 4 and fixed < 0.08, (lead, raw, fixed)


def test_the_correction_reads_nothing_after_its_origin_and_fits_on_training_hours() -> None:
    """Nothing after an origin moves its corrected forecasts; lead 1's weights are the ridge solution over the
    origins t where t and t + 1 are training-month hours, solved here on its own."""
    forecast, y, hour, month = _series()
    correction = DistrictCorrection.fit(forecast, y, hour, month, ODD)
    s = 1000
    later_y, later_f = y.copy(), forecast.copy()
    later_y[s + 1 :] += 50.0
    later_f[s + 1 :] -= 30.0
    a = correction.corrected(forecast, y, hour)
    b = correction.corrected(later_f, later_y, hour)
    np.testing.assert_array_equal(a[: s + 1], b[: s + 1])
    assert not np.array_equal(a[s + 1 :], b[s + 1 :])
    only_training = np.isin(month, ODD)
    origins = np.flatnonzero(only_training[:-1] & only_training[1:])
    x = district_features(forecast, y, hour, origins, 1)
    expected = np.linalg.solve(x.T @ x + np.eye(N_FEATURES), x.T @ y[origins + 1])
    np.testing.assert_allclose(correction.weights_by_lead[0], expected, rtol=1e-12, atol=1e-12)


def test_too_few_training_hours_are_refused() -> None:
    forecast, y, hour, _ = _series(n_hours=24 * 30)
    short = np.where(np.arange(y.size) < MIN_FIT_ORIGINS + NEAR_LEADS - 1, 1, 2)  # lead 12: one origin too few
    with pytest.raises(
        ConfigError,
        match=rf"^the district correction needs at least {MIN_FIT_ORIGINS} hours t with t and t \+ 12 in the",
    ):
        DistrictCorrection.fit(forecast, y, hour, short, (1,))
    enough = np.where(np.arange(y.size) < MIN_FIT_ORIGINS + NEAR_LEADS, 1, 2)  # lead 12: just enough
    assert DistrictCorrection.fit(forecast, y, hour, enough, (1,)).weights_by_lead.shape == (NEAR_LEADS, N_FEATURES)


class _Biased(OracleForecaster):
    """The truth plus a bias a building at leads 1..12 that drifts over the year (5 to 15 kWh, 5 + 10 x the year's
    fraction gone at the district's source hour), NaN after (a learned model's horizon)."""

    def __init__(self, data: DistrictData) -> None:
        super().__init__(data)
        self.bias_kwh = 5.0 + 10.0 * data.hours_in_source / 8760.0

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        out = super().net_demand_kwh(hour, horizon)
        out[:, 1:13] += self.bias_kwh[min(hour, self.bias_kwh.size - 1)]
        out[:, 13:] = np.nan
        return out


def test_the_district_forecasters_of_the_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    assert ForecasterSpec.parse("seq2seq+gbm+district+weekly") == ForecasterSpec(
        "seq2seq", "gbm", "weekly", correction="district"
    )
    assert "seq2seq+district+weekly" in registry.FORECASTER_NAMES
    for bad in ("seq2seq+weekly+district", "seq2seq+district+district", "persistence+district", "oracle+district"):
        with pytest.raises(ConfigError, match="forecaster"):
            ForecasterSpec.parse(bad)
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))  # the registration ends with the test
    register_model("biased", lambda data, full, spec: _Biased(data), composable=True)
    full = load_zone(3)
    district = full.take_hours(np.flatnonzero(full.month % 2 == 0))  # the test split's even months
    plain = make_forecaster("biased+weekly", district, full)
    fixed = make_forecaster("biased+district+weekly", district, full)
    truth = no_storage_net_kwh(district).sum(axis=1)
    t = np.arange(200, district.n_hours - 40)
    raw_f = district_forecasts_kwh(plain, district.n_hours)
    new_f = district_forecasts_kwh(fixed, district.n_hours)
    assert raw_f.shape == new_f.shape == (district.n_hours, NEAR_LEADS + 1)  # leads 0..12
    for lead in (1, 6, 12):
        raw = np.abs(raw_f[t, lead] - truth[t + lead]).mean()
        new = np.abs(new_f[t, lead] - truth[t + lead]).mean()
        assert raw > 5.0 * district.n_buildings and new < 0.1 * raw, (lead, raw, new)
    hour = 700
    a, b = plain.net_demand_kwh(hour, 36), fixed.net_demand_kwh(hour, 36)
    np.testing.assert_array_equal(a[:, 0], b[:, 0])  # lead 0, the metered hour
    np.testing.assert_array_equal(a[:, 13:], b[:, 13:])  # the filler's leads
    share = b[:, 1:13] - a[:, 1:13]
    np.testing.assert_allclose(share, np.broadcast_to(share[:1], share.shape), rtol=0, atol=1e-9)  # equal shares
    np.testing.assert_array_equal(plain.thermal_loads_kwh(hour, 12), fixed.thermal_loads_kwh(hour, 12))
    np.testing.assert_array_equal(plain.outdoor_temperature_c(hour, 12), fixed.outdoor_temperature_c(hour, 12))


def test_a_district_too_short_for_the_fit_is_forecast_without_it(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Four days of a training month: a warning, and the model's forecasts as they are."""
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))
    register_model("biased", lambda data, full, spec: _Biased(data), composable=True)
    full = load_zone(1)
    short = full.take_hours(np.arange(24 * 9, 24 * 13))  # 10-13 January
    with caplog.at_level("WARNING", logger="tclflex.forecast.correction"):
        fixed = make_forecaster("biased+district", short)
    assert f"needs at least {MIN_FIT_ORIGINS} hours t with t and t + 1 in the training months" in caplog.text
    assert "forecasting without the district correction" in caplog.text
    assert isinstance(fixed, DistrictCorrected) and fixed.correction is None
    plain = make_forecaster("biased", short)
    np.testing.assert_array_equal(fixed.net_demand_kwh(10, 13), plain.net_demand_kwh(10, 13))


def test_hours_taken_from_a_year_are_their_own_full_data_without_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """February to April of zone 1 with no full data given: the correction is fitted on its March and read at its
    own hours (not at the hours of the year they came from)."""
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))
    register_model("biased", lambda data, full, spec: _Biased(data), composable=True)
    spring = load_zone(1).take_hours(np.arange(24 * 31, 24 * 120))
    fixed = make_forecaster("biased+district", spring)
    truth = no_storage_net_kwh(spring).sum(axis=1)
    t = np.arange(200, spring.n_hours - 20)
    lead_one = district_forecasts_kwh(fixed, spring.n_hours)[t, 1]
    assert np.abs(lead_one - truth[t + 1]).mean() < 0.2 * 5.0 * spring.n_buildings
