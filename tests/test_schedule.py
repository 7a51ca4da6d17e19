"""The schedule forecast (forecast/schedule.py, the ``+schedule`` option): the lagged loads by hand, Eq. (3) composed
building by building and hour by hour in plain Python, the test split's past read in the full data, the mean of two
forecasters, and the registry's names (torch-free: the model's arrays are made up)."""

from __future__ import annotations

import numpy as np
import pytest

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import load_zone, schema
from tclflex.forecast import registry
from tclflex.forecast.base import OracleForecaster
from tclflex.forecast.registry import ForecasterSpec
from tclflex.forecast.schedule import SCHEDULE_LAGS_H, MeanOf, lagged_mean, schedule_forecast


def test_the_lagged_mean_by_hand() -> None:
    series = np.arange(40.0)[:, None] * np.array([1.0, 10.0])[None, :]  # (40, 2): hour h of building b is h x (1, 10)
    source = np.array([2, 7, 30])
    got = lagged_mean(series, source, 3, (5, 10))  # (3 origins, 2 buildings, 3 leads)
    assert got.shape == (3, 2, 3)
    # origin 30, lead 2: hour 32, lags 5 and 10 -> hours 27 and 22
    np.testing.assert_array_equal(got[2, :, 1], [(27 + 22) / 2, (270 + 220) / 2])
    # origin 7, lead 1: hour 8: hour 3 (lag 5) only, hour -2 is before the start
    np.testing.assert_array_equal(got[1, :, 0], [3.0, 30.0])
    # origin 7, lead 3: hour 10: hours 5 and 0
    np.testing.assert_array_equal(got[1, :, 2], [2.5, 25.0])
    # origin 2: hours 3..5, every lag before the start except lag 5 of hour 5 (hour 0)
    assert np.isnan(got[0, :, :2]).all()
    np.testing.assert_array_equal(got[0, :, 2], [0.0, 0.0])


def _model_arrays(n_hours: int, n_buildings: int, seed: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    rng = np.random.default_rng(seed)
    net = rng.uniform(5, 50, (n_hours, n_buildings, 13))
    loads = rng.uniform(0, 30, (n_hours, n_buildings, 13, 2))
    solar = rng.uniform(0, 800, (n_hours, n_buildings, 12))
    temperature = rng.uniform(15, 38, (n_hours, 13))
    return net, loads, solar, temperature


def test_eq_3_composed_hour_by_hour_and_the_test_splits_past() -> None:
    full = load_zone(2)
    district = full.take_hours(np.flatnonzero(full.month % 2 == 0))  # the test split: February, March, ...
    net, loads, solar, temperature = _model_arrays(district.n_hours, district.n_buildings, 3)
    got_net, got_loads = schedule_forecast(district, full, net, loads, solar, temperature)
    ns = full.building_series(schema.NON_SHIFTABLE)
    dhw = full.building_series(schema.DHW_LOAD)
    np.testing.assert_array_equal(got_net[:, :, 0], net[:, :, 0])  # lead 0: the metered hour, as given
    np.testing.assert_array_equal(got_loads[..., 0], loads[..., 0])  # the cooling load is the model's
    for t, b, k in [(0, 0, 1), (5, 3, 12), (2000, 8, 7), (district.n_hours - 1, 4, 12)]:
        building = district.buildings[b]
        s = int(district.hours_in_source[t]) + k  # the forecast hour in the full year
        ns_kwh = (ns[s - 168, b] + ns[s - 336, b]) / 2
        dhw_kwh = (dhw[s - 168, b] + dhw[s - 336, b]) / 2
        tt = building.heat_pump_t_target_cooling_c
        cop = building.heat_pump_technical_efficiency * (tt + 273.15) / (temperature[t, k] - tt)
        cop = 20.0 if cop < 0 or cop > 20 else cop
        expected = loads[t, b, k, 0] / cop + dhw_kwh / building.heater_efficiency + ns_kwh
        expected -= building.pv_installed_kw * solar[t, b, k - 1] / 1000
        assert got_net[t, b, k] == pytest.approx(expected, rel=1e-12), (t, b, k)
        assert got_loads[t, b, k, 1] == pytest.approx(dhw_kwh, rel=1e-12)
    assert district.hours_in_source[0] == 744  # (0, 0, 1) read January, which the district does not hold


def test_the_first_hours_of_a_year_keep_the_models_values() -> None:
    data = load_zone(1).take_hours(np.arange(24 * 20))
    net, loads, solar, temperature = _model_arrays(data.n_hours, data.n_buildings, 4)
    got_net, got_loads = schedule_forecast(data, data, net, loads, solar, temperature)
    t = 200  # hour 201: a week before metered (hour 33), two weeks not: that lag alone
    b = 1
    building = data.buildings[b]
    tt = building.heat_pump_t_target_cooling_c
    cop = building.heat_pump_technical_efficiency * (tt + 273.15) / (temperature[t, 1] - tt)
    cop = 20.0 if cop < 0 or cop > 20 else cop
    expected = loads[t, b, 1, 0] / cop + data.building_series(schema.DHW_LOAD)[33, b] / building.heater_efficiency
    expected += data.building_series(schema.NON_SHIFTABLE)[33, b] - building.pv_installed_kw * solar[t, b, 0] / 1000
    assert got_net[t, b, 1] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(got_loads[t, :, 1, 1], data.building_series(schema.DHW_LOAD)[t + 1 - 168])
    last_blind = 168 - 12 - 1  # origin 155: its lead 12 is hour 167, a week after hour -1: no lag at any lead
    np.testing.assert_array_equal(got_net[: last_blind + 1], net[: last_blind + 1])
    np.testing.assert_array_equal(got_loads[: last_blind + 1], loads[: last_blind + 1])
    assert not np.array_equal(got_net[last_blind + 1, :, 12], net[last_blind + 1, :, 12])  # hour 168 reads hour 0
    assert SCHEDULE_LAGS_H == (168, 336)


class _Shifted(OracleForecaster):
    def __init__(self, data, shift: float) -> None:  # type: ignore[no-untyped-def]
        super().__init__(data)
        self.shift = shift

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        return super().net_demand_kwh(hour, horizon) + self.shift

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        return super().thermal_loads_kwh(hour, horizon) * self.shift

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return super().outdoor_temperature_c(hour, horizon) + self.shift


def test_the_mean_of_two_forecasters() -> None:
    data = load_zone(1).take_hours(np.arange(24 * 10))
    a, b = _Shifted(data, 1.0), _Shifted(data, 3.0)
    mean = MeanOf(a, b)
    truth = OracleForecaster(data)
    np.testing.assert_allclose(mean.net_demand_kwh(50, 36), truth.net_demand_kwh(50, 36) + 2.0, rtol=1e-12)
    np.testing.assert_allclose(mean.thermal_loads_kwh(50, 12), truth.thermal_loads_kwh(50, 12) * 2.0, rtol=1e-12)
    np.testing.assert_array_equal(mean.outdoor_temperature_c(50, 5), a.outdoor_temperature_c(50, 5))


def test_the_schedule_forecasters_of_the_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = ForecasterSpec.parse("seq2seq-mape+gbm+district+schedule+weekly")
    assert spec == ForecasterSpec("seq2seq-mape", "gbm", "weekly", correction="district", schedule="schedule")
    assert spec.name == "seq2seq-mape+gbm+district+schedule+weekly"
    assert {"seq2seq+schedule", "seq2seq+district+schedule+weekly"} <= set(registry.FORECASTER_NAMES)
    assert "[+schedule[+cooling]]" in registry.forecaster_grammar()
    for bad in ("seq2seq+schedule+district", "seq2seq+weekly+schedule", "seq2seq+schedule+schedule", "oracle+schedule"):
        with pytest.raises(ConfigError, match="forecaster must be"):
            ForecasterSpec.parse(bad)
    with pytest.raises(ConfigError, match="oracle takes no blend, correction, schedule"):
        ForecasterSpec("oracle", schedule="schedule")
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))  # the registration ends with the test
    registry.register_model("mine", lambda data, full, spec: OracleForecaster(data), composable=True)
    assert "mine+district+weekly" in registry.forecaster_names()
    assert not any("schedule" in name for name in registry.forecaster_names() if name.startswith("mine"))
    with pytest.raises(ConfigError, match=r"only the seq2seq models \(seq2seq, seq2seq-mape\) take a schedule"):
        ForecasterSpec("mine", schedule="schedule")
    with pytest.raises(ConfigError, match="forecaster must be"):
        ForecasterSpec.parse("mine+schedule")
