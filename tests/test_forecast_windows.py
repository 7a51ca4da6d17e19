"""The forecasters' windows and fillers (``tclflex.forecast.base``): the simple forecasters' source hours, the
clamping at the data's ends, the no-storage net demand by hand, the published temperature they plan with, and the
lagged filler beyond a learned model's horizon. No torch here: these are the hours every forecaster reads."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tclflex.core.errors import ConfigError
from tclflex.data import load_zone, schema
from tclflex.forecast.base import (
    FORECASTERS,
    LaggedBeyondHorizon,
    OracleForecaster,
    PersistenceForecaster,
    YesterdayBeyondHorizon,
    YesterdayForecaster,
    no_storage_net_kwh,
    window,
)


@pytest.fixture(scope="module")
def zone1():  # type: ignore[no-untyped-def]
    return load_zone(1)


def test_window_clamps_to_the_first_and_last_row() -> None:
    series = np.arange(10.0)[:, None] * np.array([[1.0, -1.0]])
    np.testing.assert_array_equal(window(series, 3, 3)[:, 0], [3, 4, 5])
    np.testing.assert_array_equal(window(series, -2, 5)[:, 0], [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(window(series, 8, 4)[:, 1], [-8, -9, -9, -9])
    assert window(series, 0, 0).shape == (0, 2)


def test_no_storage_net_demand_by_hand(zone1) -> None:  # type: ignore[no-untyped-def]
    """Eq. (3) with idle tanks, building by building, from the raw columns and the Carnot COP written out."""
    data = zone1
    idle = no_storage_net_kwh(data)
    assert idle.shape == (data.n_hours, data.n_buildings)
    col = {c: i for i, c in enumerate(schema.WEATHER_COLUMNS)}
    for hour in (0, 3000, 5000, data.n_hours - 1):
        t_out = float(data.weather[hour, col[schema.OUTDOOR_TEMPERATURE]])
        for b, attrs in enumerate(data.buildings):
            target = attrs.heat_pump_t_target_cooling_c
            cop = attrs.heat_pump_technical_efficiency * (target + 273.15) / (t_out - target)
            cop = 20.0 if not 0.0 <= cop <= 20.0 else cop
            series = {c: float(data.building_series(c)[hour, b]) for c in
                      (schema.COOLING_LOAD, schema.DHW_LOAD, schema.NON_SHIFTABLE, schema.SOLAR_PER_KW)}  # fmt: skip
            expected = (
                series[schema.COOLING_LOAD] / cop
                + series[schema.DHW_LOAD] / attrs.heater_efficiency
                + series[schema.NON_SHIFTABLE]
                - attrs.pv_installed_kw * series[schema.SOLAR_PER_KW] / 1000.0
            )
            assert idle[hour, b] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert (idle < 0).any() and (idle > 0).any()  # PV exceeds the load at some hours: the sign matters


def test_the_simple_forecasters_read_their_source_hours(zone1) -> None:  # type: ignore[no-untyped-def]
    data = zone1
    idle = no_storage_net_kwh(data)
    loads = np.stack([data.building_series(schema.COOLING_LOAD), data.building_series(schema.DHW_LOAD)], axis=-1)
    hour, horizon = 5000, 30
    k = np.arange(horizon)
    sources = {
        "oracle": hour + k,
        "persistence": np.full(horizon, hour),
        "yesterday": np.r_[hour, hour + k[1:25] - 24, hour + k[25:] - 48],  # leads past 24 wrap to 2 days before
    }
    assert set(FORECASTERS) == set(sources)
    for name, rows in sources.items():
        forecaster = FORECASTERS[name](data)
        net = forecaster.net_demand_kwh(hour, horizon)
        assert net.shape == (data.n_buildings, horizon) and net.flags.c_contiguous, name
        np.testing.assert_array_equal(net, idle[rows].T, err_msg=name)
        thermal = forecaster.thermal_loads_kwh(hour, horizon)
        assert thermal.shape == (data.n_buildings, horizon, 2) and thermal.flags.c_contiguous, name
        np.testing.assert_array_equal(thermal, np.moveaxis(loads[rows], 0, 1), err_msg=name)
    last = data.n_hours - 1
    end = OracleForecaster(data).net_demand_kwh(last - 1, 4)  # past the end: the last hour repeated
    np.testing.assert_array_equal(end, idle[[last - 1, last, last, last]].T)
    end_loads = OracleForecaster(data).thermal_loads_kwh(last - 1, 4)
    np.testing.assert_array_equal(end_loads, np.moveaxis(loads[[last - 1, last, last, last]], 0, 1))
    early = YesterdayForecaster(data).net_demand_kwh(2, 5)  # before the start: the first hour
    np.testing.assert_array_equal(early, idle[[2, 0, 0, 0, 0]].T)
    early_loads = YesterdayForecaster(data).thermal_loads_kwh(2, 5)
    np.testing.assert_array_equal(early_loads, np.moveaxis(loads[[2, 0, 0, 0, 0]], 0, 1))


def test_the_temperature_they_plan_with(zone1) -> None:  # type: ignore[no-untyped-def]
    """The oracle's is the actual temperature; the others' the data's own predictions as published by hour t:
    the actual value at lead 0, the 6 h column of row t+k-6 for k <= 6, the 12 h column of row t+k-12 up to 12,
    the 24 h column of row t+k-24 up to 24, and lead 24's value past that."""
    data = zone1
    col = {c: i for i, c in enumerate(schema.WEATHER_COLUMNS)}
    base = schema.OUTDOOR_TEMPERATURE
    actual = data.weather[:, col[base]]
    hour, horizon = 4000, 30
    oracle = OracleForecaster(data)
    np.testing.assert_array_equal(oracle.outdoor_temperature_c(hour, horizon), actual[hour : hour + horizon])
    np.testing.assert_array_equal(oracle.outdoor_temperature_c(data.n_hours - 2, 3), actual[[-2, -1, -1]])
    expected = [actual[hour]]
    for lead in range(1, 25):
        column = 6 if lead <= 6 else 12 if lead <= 12 else 24
        expected.append(data.weather[hour + lead - column, col[f"{column}h Prediction {base}"]])
    expected += [expected[-1]] * (horizon - 25)
    for forecaster in (PersistenceForecaster(data), YesterdayForecaster(data)):
        got = forecaster.outdoor_temperature_c(hour, horizon)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(forecaster.outdoor_temperature_c(hour, 5), expected[:5])
    assert not np.array_equal(expected, actual[hour : hour + horizon])  # the predictions are not the truth


def test_the_lagged_filler_leaves_a_full_forecast_alone(zone1) -> None:  # type: ignore[no-untyped-def]
    data = zone1
    inner = OracleForecaster(data)
    wrapped = YesterdayBeyondHorizon(inner, data)
    for hour in (0, 5000):
        np.testing.assert_array_equal(wrapped.net_demand_kwh(hour, 24), inner.net_demand_kwh(hour, 24))
        np.testing.assert_array_equal(wrapped.thermal_loads_kwh(hour, 24), inner.thermal_loads_kwh(hour, 24))
        np.testing.assert_array_equal(wrapped.outdoor_temperature_c(hour, 24), inner.outdoor_temperature_c(hour, 24))
    with pytest.raises(ConfigError, match="lags must be positive"):
        LaggedBeyondHorizon(inner, data, data, (24, 0))
    LaggedBeyondHorizon(inner, data, data, (1,))  # a lag of one hour is a lag
    from tclflex.data.protocol import protocol_data

    test_split = protocol_data(data, "test-split")
    with pytest.raises(ConfigError, match=r"^the lagged forecaster needs the data the district was taken from$"):
        LaggedBeyondHorizon(OracleForecaster(test_split), test_split, test_split.take_hours(np.arange(100)), (24,))
    last_source = int(test_split.hours_in_source.max())
    short = data.take_hours(np.arange(last_source))  # one hour short of the test split's last source hour
    with pytest.raises(ConfigError, match="the data the district was taken from"):
        LaggedBeyondHorizon(OracleForecaster(test_split), test_split, short, (24,))
    LaggedBeyondHorizon(OracleForecaster(test_split), test_split, data.take_hours(np.arange(last_source + 1)), (24,))


def test_the_lagged_filler_at_the_run_ends(zone1) -> None:  # type: ignore[no-untyped-def]
    """An hour before the data's first or past its last takes the first or last hour's origin; rows before the
    data's start are its first row."""
    data = zone1
    idle = no_storage_net_kwh(data)

    class LeadZero(OracleForecaster):  # lead 0 only
        def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
            out = super().net_demand_kwh(hour, horizon)
            out[:, 1:] = np.nan
            return out

    wrapped = LaggedBeyondHorizon(LeadZero(data), data, data, (2,))
    first = wrapped.net_demand_kwh(0, 4)  # leads 1, 2 from rows -1, 0 (-> 0), 3 from row -1 (-> 0)
    np.testing.assert_array_equal(first[:, 1:], idle[[0, 0, 0]].T)
    np.testing.assert_array_equal(wrapped.net_demand_kwh(-5, 4), first)  # an hour before the data: its first
    net = wrapped.net_demand_kwh(1, 5)  # leads 1, 2 from 2 h before (rows -1 -> 0 and 1), 3, 4 from 4 h before
    np.testing.assert_array_equal(net[:, 1:], idle[[0, 1, 0, 1]].T)
    last = data.n_hours - 1
    late = wrapped.net_demand_kwh(last + 3, 3)  # the origin is the last hour
    np.testing.assert_array_equal(late[:, 1:], idle[[last - 1, last]].T)


def test_yesterday_beyond_the_horizon() -> None:

    data = load_zone(2)

    class ThreeHours(OracleForecaster):  # a forecaster that only sees leads 0..2
        def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
            out = super().net_demand_kwh(hour, horizon)
            out[:, 3:] = np.nan
            return out

    inner = ThreeHours(data)
    wrapped = YesterdayBeyondHorizon(inner, data)
    hour, horizon = 5000, 24
    net = wrapped.net_demand_kwh(hour, horizon)
    idle = no_storage_net_kwh(data)
    np.testing.assert_array_equal(net[:, :3], idle[hour : hour + 3].T)  # the inner forecaster's own leads
    np.testing.assert_array_equal(net[:, 3:], idle[hour + 3 - 24 : hour].T)  # t+k-24: metered, in the past
    loads = wrapped.thermal_loads_kwh(hour, 12)  # the inner's where it forecasts, the day before past that
    np.testing.assert_array_equal(loads[:, :3], inner.thermal_loads_kwh(hour, 12)[:, :3])
    np.testing.assert_array_equal(loads[:, 3:], YesterdayForecaster(data).thermal_loads_kwh(hour, 12)[:, 3:])
    assert not np.array_equal(loads[:, 3:], inner.thermal_loads_kwh(hour, 12)[:, 3:])


def test_weekly_beyond_the_horizon_on_the_test_split() -> None:
    """seq2seq+weekly's filler: the mean of the same hour 24 h and 168 h before (wrapped into the past for
    leads past 24), looked up in the full data, so a test-split hour sees its real past; later rows of the full
    data, however changed, do not change it."""
    from tclflex.data.protocol import protocol_data

    full = load_zone(3)
    test_split = protocol_data(full, "test-split")

    class TwoHours(OracleForecaster):  # leads 0..1 only
        def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
            out = super().net_demand_kwh(hour, horizon)
            out[:, 2:] = np.nan
            return out

    hour = 28 * 24 + 5  # the test split's 6th hour of April 1st (after February's 28 days): its day before is in March
    origin = int(test_split.hours_in_source[hour])
    assert full.month[origin] == 4 and full.month[origin - 24] == 3
    wrapped = LaggedBeyondHorizon(TwoHours(test_split), test_split, full, (24, 168))
    net = wrapped.net_demand_kwh(hour, 30)
    idle = no_storage_net_kwh(full)
    np.testing.assert_array_equal(net[:, :2], no_storage_net_kwh(test_split)[hour : hour + 2].T)
    for k in (2, 13, 23, 24, 25, 29):
        day_before = origin + k - 24 * (1 if k <= 24 else 2)  # lead 25 takes the hour 48 h before
        np.testing.assert_allclose(net[:, k], (idle[day_before] + idle[origin + k - 168]) / 2, rtol=1e-12)
        assert day_before <= origin
    loads = wrapped.thermal_loads_kwh(hour, 30)
    cooling = full.building_series(schema.COOLING_LOAD)
    np.testing.assert_allclose(loads[:, 13, 0], (cooling[origin - 11] + cooling[origin + 13 - 168]) / 2, rtol=1e-12)
    # no leakage: every row of the full data after the origin changed, the filled leads are the same
    changed = full.series.copy()
    changed[:, origin + 1 :] *= 3.0
    future = replace(full, series=changed)
    again = LaggedBeyondHorizon(TwoHours(test_split), test_split, future, (24, 168))
    np.testing.assert_array_equal(again.net_demand_kwh(hour, 30)[:, 2:], net[:, 2:])
    np.testing.assert_array_equal(again.thermal_loads_kwh(hour, 30)[:, 2:], loads[:, 2:])
    with pytest.raises(ConfigError, match="lags"):
        LaggedBeyondHorizon(TwoHours(test_split), test_split, full, ())


def test_yesterday_beyond_the_horizon_in_a_splits_own_hours() -> None:
    """On the test split with its own data as the history, the filler looks up the split's own hours (the day
    before a month's first day is the previous even month's last day)."""
    from tclflex.data.protocol import protocol_data

    test_split = protocol_data(load_zone(1), "test-split")

    class ThreeHours(OracleForecaster):
        def net_demand_kwh(self, hour: int, horizon: int) -> np.ndarray:
            out = super().net_demand_kwh(hour, horizon)
            out[:, 3:] = np.nan
            return out

    hour = 28 * 24 + 5  # April 1st, 05:00 in the split's hours (after February's 28 days)
    net = YesterdayBeyondHorizon(ThreeHours(test_split), test_split).net_demand_kwh(hour, 24)
    idle = no_storage_net_kwh(test_split)
    np.testing.assert_array_equal(net[:, 3:], idle[hour + 3 - 24 : hour].T)
