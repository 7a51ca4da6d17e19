"""The forecaster interface and the simple forecasters: oracle, persistence, same-hour-yesterday.

A forecast made at hour t covers hours t .. t+T-1, for every building of the district:

* ``net_demand_kwh``: each building's net electricity with its tanks idle (Eq. (3): non-shiftable load +
  cooling and hot-water electricity at no storage - PV), what the aggregator plans on;
* ``thermal_loads_kwh``: the cooling and hot-water loads Q0, what the building's QP needs;
* ``outdoor_temperature_c``: the outdoor temperature, for the building's COP model.

The simple forecasters read the district's data; hours before the start or past the end of the data are
clamped to its first or last hour. Lead 0, the hour being decided, is the actual hour for all of them (the
convention of the aggregator's calibration figures: the 2020 observation already holds the current
hour's non-shiftable load and generation, and the current hour's thermal loads are taken as metered by then).
For the leads k >= 1, ``persistence`` repeats hour t and ``yesterday`` takes hour t+k-24; the outdoor
temperature they give is the actual one (the data's weather "predictions" are the actual values plus small
noise), so the COP the buildings plan with is nearly exact.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError
from tclflex.core.physics import carnot_cop
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData, schema
from tclflex.forecast.weather import published_temperature_c


def window(series: FloatArray, hour: int, horizon: int) -> FloatArray:
    """Rows hour .. hour+horizon-1 of an (H, ...) series, clamped to its first and last row."""
    idx = np.clip(np.arange(hour, hour + horizon), 0, series.shape[0] - 1)
    return np.asarray(series[idx])


class Forecaster(Protocol):
    """What a forecaster must answer at hour t for a horizon of T hours."""

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        """(B, T) each building's no-storage net electricity."""
        ...

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        """(B, T, 2) cooling and hot-water loads of every building."""
        ...

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        """(T,) outdoor temperature."""
        ...


def no_storage_net_kwh(data: DistrictData) -> FloatArray:
    """(H, B) each building's net electricity with idle tanks, from the data and the 2020 device models."""
    b = data.buildings
    cop = carnot_cop(
        data.weather_series(schema.OUTDOOR_TEMPERATURE)[:, None],
        np.array([x.heat_pump_technical_efficiency for x in b])[None, :],
        np.array([x.heat_pump_t_target_cooling_c for x in b])[None, :],
    )
    heater = np.array([x.heater_efficiency for x in b])[None, :]
    pv = np.array([x.pv_installed_kw for x in b])[None, :] * data.building_series(schema.SOLAR_PER_KW) / 1000.0
    return np.asarray(
        data.building_series(schema.COOLING_LOAD) / cop
        + data.building_series(schema.DHW_LOAD) / heater
        + data.building_series(schema.NON_SHIFTABLE)
        - pv
    )


#: How far ahead the simple forecasters read the data's published temperature predictions (its 24 h column).
PUBLISHED_LEADS_H = 24


class _FromData:
    """The simple forecasters: net demand and loads looked up in the data at ``_source_hours``; the outdoor
    temperature the data's own forecast of it, as published by hour t (past 24 h the 24 h prediction repeated)."""

    def __init__(self, data: DistrictData) -> None:
        self._net = no_storage_net_kwh(data)  # (H, B)
        self._loads = np.stack(
            [data.building_series(schema.COOLING_LOAD), data.building_series(schema.DHW_LOAD)], axis=-1
        )  # (H, B, 2)
        self._t_out = np.asarray(data.weather_series(schema.OUTDOOR_TEMPERATURE))
        self._t_published: FloatArray | None = None  # computed on first use
        self._data = data

    def _source_hours(self, hour: int, horizon: int) -> NDArray[np.int64]:
        raise NotImplementedError

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        idx = np.clip(self._source_hours(hour, horizon), 0, self._net.shape[0] - 1)
        return np.ascontiguousarray(self._net[idx].T)

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        idx = np.clip(self._source_hours(hour, horizon), 0, self._net.shape[0] - 1)
        return np.ascontiguousarray(np.moveaxis(self._loads[idx], 0, 1))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        if self._t_published is None:
            self._t_published = published_temperature_c(self._data, PUBLISHED_LEADS_H)
        row = window(self._t_published, hour, 1)[0]
        return np.asarray(row[np.minimum(np.arange(horizon), len(row) - 1)])


class OracleForecaster(_FromData):
    """Perfect foresight: the actual future values (the outdoor temperature too)."""

    def _source_hours(self, hour: int, horizon: int) -> NDArray[np.int64]:
        return np.arange(hour, hour + horizon)

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return window(self._t_out, hour, horizon)


class PersistenceForecaster(_FromData):
    """Every hour of the horizon equals the current hour t."""

    def _source_hours(self, hour: int, horizon: int) -> NDArray[np.int64]:
        return np.full(horizon, hour)


class YesterdayForecaster(_FromData):
    """Lead 0 is hour t; each later hour t+k the same hour of the day before, t+k-24 (leads past 24 wrap)."""

    def _source_hours(self, hour: int, horizon: int) -> NDArray[np.int64]:
        k = np.arange(horizon)
        return np.where(k == 0, hour, hour + (k - 1) % 24 + 1 - 24)


FORECASTERS: dict[str, type[_FromData]] = {
    "oracle": OracleForecaster,
    "persistence": PersistenceForecaster,
    "yesterday": YesterdayForecaster,
}


class LaggedBeyondHorizon:
    """Beyond the paper: a forecaster whose net-demand forecast stops short of the horizon asked for (NaN leads,
    as the 12-hour seq2seq models leave the aggregator's 24- or 36-hour window), each missing lead t+k filled by
    the mean over ``lags_h`` of the metered hour t+k-L*ceil(k/L) (the same hour L hours before, wrapped into the
    past: a lead past L takes 2L, ...), its thermal loads too (the QPs' 12 hours are the inner forecaster's).
    ``history`` is the data the hours are looked up in: the district's own, or the full data it was taken from
    (a test-split hour then sees its real past, not the previous even month). The outdoor temperature is the
    inner forecaster's."""

    def __init__(self, inner: Forecaster, data: DistrictData, history: DistrictData, lags_h: tuple[int, ...]) -> None:
        if not lags_h or min(lags_h) < 1:
            raise ConfigError(f"lags must be positive hours, got {lags_h}")
        src = data.hours_in_source if history is not data else np.arange(data.n_hours)
        if history.n_hours <= int(src.max()):
            raise ConfigError("the lagged forecaster needs the data the district was taken from")
        self._inner = inner
        self._source = src
        self._lags = lags_h
        self._history = _FromData(history)

    def _lagged(self, table: FloatArray, hour: int, horizon: int) -> FloatArray:
        """(T, B, ...) the mean over the lags of the table's rows behind the leads of hour."""
        origin = int(self._source[min(max(hour, 0), self._source.size - 1)])
        k = np.arange(horizon)
        rows = [np.clip(origin + k - lag * np.maximum(1, -(-k // lag)), 0, table.shape[0] - 1) for lag in self._lags]
        return np.asarray(np.mean([table[r] for r in rows], axis=0))

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        forecast = self._inner.net_demand_kwh(hour, horizon)
        if not np.isnan(forecast).any():
            return forecast
        return np.where(np.isnan(forecast), self._lagged(self._history._net, hour, horizon).T, forecast)

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        """The inner forecaster's loads; the leads it has no net-demand forecast for from the lags."""
        loads = self._inner.thermal_loads_kwh(hour, horizon)
        missing = np.isnan(self._inner.net_demand_kwh(hour, horizon))  # (B, T)
        if not missing.any():
            return loads
        lagged = np.moveaxis(self._lagged(self._history._loads, hour, horizon), 0, 1)
        return np.where(missing[..., None], lagged, loads)

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return self._inner.outdoor_temperature_c(hour, horizon)


def YesterdayBeyondHorizon(inner: Forecaster, data: DistrictData) -> LaggedBeyondHorizon:
    """The missing leads from the same hour of the day before, in the district's own hours (``seq2seq+yesterday``:
    on the test split the day before a month's first day is the previous even month's last)."""
    return LaggedBeyondHorizon(inner, data, data, (24,))


#: The lags of ``seq2seq+weekly``: the same hour a day and a week before.
WEEKLY_LAGS_H: tuple[int, ...] = (24, 168)
