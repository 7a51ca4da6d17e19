"""Features and targets of the seq2seq forecasters (the paper's Table I), with no leakage by construction.

A forecast made at hour t (the origin) uses only rows <= t of the data: the look-back window t-L+1..t of the
building state and of the actual weather, and the weather "prediction" columns published by hour t: hour t+k's
weather is the shortest-lead prediction of it in rows <= t (the 6 h column of row t+k-6 for k <= 6, the 12 h
column of row t+k-12 up to 12 h, the 24 h column of row t+k-24 up to 24 h; ``weather_forecast``). Targets are
hours t+1..t+H.

Per building-hour the building state is [P_total, indoor temperature, indoor humidity, unmet setpoint,
non-shiftable load, solar per kW, cooling load, hot-water load], where P_total is the total electrical load
without storage (non-shiftable + cooling / COP + hot water / heater efficiency, Eq. (3)). Static attributes
(building type, PV kW, annual hot-water, cooling and electrical demand, climate zone) are estimated from the
training (odd) months only and appended to every step; so are the time features (hour of day and day of year as
sine and cosine, day type, daylight saving).

Those statistics (and the per-building scaling of the loads) are :class:`BuildingStats`, historical knowledge
computed once from the training months and passed in: a forecast made at t depends on the evaluated data only
through rows <= t (a test changes every later row and checks it).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData, schema
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.forecast.weather import (
    WEATHER_BASE,
    weather_forecast,
)

#: Targets of the load model, per building: total load without storage, cooling load, hot-water load [kWh].
LOAD_TARGETS: tuple[str, ...] = ("total_load_kwh", "cooling_load_kwh", "dhw_load_kwh")
#: Target of the solar model, per zone: generation per kW installed [W/kW].
SOLAR_TARGET = "solar_w_per_kw"


def total_load_kwh(data: DistrictData) -> FloatArray:
    """(H, B) P_total: the building's electrical load with idle tanks, PV not subtracted."""
    pv = np.array([x.pv_installed_kw for x in data.buildings])[None, :] * data.building_series(schema.SOLAR_PER_KW)
    return np.asarray(no_storage_net_kwh(data) + pv / 1000.0)


def time_features(data: DistrictData) -> FloatArray:
    """(H, 6) hour of day (sin, cos), day of year (sin, cos), day type / 8, daylight saving."""
    h = data.n_hours
    hour = (data.hour - 1) / 24.0
    day_of_year = np.arange(h) // 24 / 365.0
    return np.column_stack(
        [
            np.sin(2 * np.pi * hour),
            np.cos(2 * np.pi * hour),
            np.sin(2 * np.pi * day_of_year),
            np.cos(2 * np.pi * day_of_year),
            data.day_type / 8.0,
            data.daylight_savings,
        ]
    )


@dataclass(frozen=True)
class ZoneSeries:
    """Every hourly series one zone's windows are cut from (the whole data; windows respect the origin).

    Attributes:
        zone: the zone's index (0-based) for the one-hot climate zone feature.
        train_mask: (H,) the hours of the training period (the paper's: the odd months); the other hours are
            held out (Table II scores them).
        building: (H, B, 8) building state; stats and static: the historical statistics and (B, S) attributes;
        weather: (H, 4) actual weather; time: (H, 6) time features; month: (H,).
        targets: (H, B, 3) the load targets; solar: (H,) the zone's generation per kW.
        has_dhw: (B,) whether the building has a hot-water load.
    """

    zone: int
    train_mask: NDArray[np.bool_]
    building: FloatArray
    stats: BuildingStats
    static: FloatArray
    weather: FloatArray
    time: FloatArray
    month: IntArray
    targets: FloatArray
    solar: FloatArray
    has_dhw: NDArray[np.bool_]
    data: DistrictData


N_ZONES = 4
#: The paper's training months (its test split is the even ones).
ODD_MONTHS: tuple[int, ...] = (1, 3, 5, 7, 9, 11)


def training_mask(data: DistrictData, train_months: tuple[int, ...] = ODD_MONTHS) -> NDArray[np.bool_]:
    """(H,) whether each hour of the data lies in one of ``train_months`` (1..12)."""
    return np.isin(data.month, np.asarray(train_months, dtype=np.int64))


@dataclass(frozen=True)
class BuildingStats:
    """Historical statistics of each building, from the training (odd) months.

    Attributes:
        static: (B, 9) building type, PV kW, annual hot-water, cooling and total demand (kWh, estimated from the
            training months), one-hot climate zone.
        state_mean, state_std: (B, 8) of each building-state column (scales the loads per building).
    """

    static: FloatArray
    state_mean: FloatArray
    state_std: FloatArray


def _building_state(data: DistrictData) -> FloatArray:
    return np.stack(
        [
            total_load_kwh(data),
            data.building_series(schema.INDOOR_TEMPERATURE),
            data.building_series(schema.INDOOR_HUMIDITY),
            data.building_series(schema.UNMET_SETPOINT),
            data.building_series(schema.NON_SHIFTABLE),
            data.building_series(schema.SOLAR_PER_KW),
            data.building_series(schema.COOLING_LOAD),
            data.building_series(schema.DHW_LOAD),
        ],
        axis=-1,
    )


def climate(data: DistrictData, train_months: tuple[int, ...] = ODD_MONTHS) -> FloatArray:
    """(4,) the district's climate over its training months: the mean and the standard deviation of the outdoor
    temperature [degC], the mean humidity [%] and the mean global (diffuse + direct) radiation [W/m2]."""
    mask = training_mask(data, train_months)
    rows = data.weather[mask if mask.any() else slice(None)]
    columns = [schema.WEATHER_COLUMNS.index(c) for c in WEATHER_BASE]
    t, rh, diffuse, direct = (rows[:, c] for c in columns)
    return np.array([t.mean(), t.std(), rh.mean(), (diffuse + direct).mean()])


@functools.cache
def _zone_climates() -> FloatArray:
    """(4, 4) the bundled zones' :func:`climate`, computed once."""
    from tclflex.data import load_zone

    return np.array([climate(load_zone(z)) for z in (1, 2, 3, 4)])


def nearest_climate_zone(data: DistrictData, candidates: tuple[int, ...] = (1, 2, 3, 4)) -> int:
    """The bundled zone (1..4, among ``candidates``) whose climate is nearest the district's, each quantity of
    :func:`climate` scaled by its spread over the four zones: what the one-hot climate-zone feature of the
    learned models says about a district that is not one of the zones."""
    zones = _zone_climates()
    scale = np.maximum(zones.std(axis=0), 1e-9)
    own = climate(data)
    distance = {z: float(np.sum(((own - zones[z - 1]) / scale) ** 2)) for z in candidates}
    return min(distance, key=lambda z: distance[z])


def building_stats(data: DistrictData, zone_index: int, train_months: tuple[int, ...] = ODD_MONTHS) -> BuildingStats:
    """The statistics of the district's training months (its history, in the paper's protocol)."""
    state = _building_state(data)
    train = training_mask(data, train_months)
    hist = state[train]
    scale = data.n_hours / max(int(train.sum()), 1)  # annual figures estimated from the training months
    b = data.buildings
    static = np.column_stack(
        [
            np.array([x.building_type for x in b], dtype=np.float64),
            np.array([x.pv_installed_kw for x in b]),
            hist[:, :, 7].sum(axis=0) * scale,
            hist[:, :, 6].sum(axis=0) * scale,
            hist[:, :, 0].sum(axis=0) * scale,
            np.tile(np.eye(N_ZONES)[zone_index % N_ZONES], (len(b), 1)),
        ]
    )
    return BuildingStats(static, hist.mean(axis=0), np.maximum(hist.std(axis=0), 1e-6))


def zone_series(
    data: DistrictData,
    zone_index: int,
    stats: BuildingStats | None = None,
    train_months: tuple[int, ...] = ODD_MONTHS,
) -> ZoneSeries:
    """Assemble the series of one district (zone_index in 0..3 for the one-hot climate zone); ``stats``
    defaults to the district's own training months (``train_months``, the paper's odd months by default)."""
    building = _building_state(data)
    stats = stats if stats is not None else building_stats(data, zone_index, train_months)
    total, cooling, dhw = building[..., 0], building[..., 6], building[..., 7]
    solar = data.building_series(schema.SOLAR_PER_KW)
    return ZoneSeries(
        zone=zone_index,
        train_mask=training_mask(data, train_months),
        building=building,
        stats=stats,
        static=stats.static,
        weather=data.weather[:, [schema.WEATHER_COLUMNS.index(c) for c in WEATHER_BASE]],
        time=time_features(data),
        month=data.month,
        targets=np.stack([total, cooling, dhw], axis=-1),
        solar=np.asarray(solar[:, 0]),
        has_dhw=stats.static[:, 2] > 0,
        data=data,
    )


def origins(series: ZoneSeries, lookback: int, horizon: int, split: str) -> IntArray:
    """Forecast origins t with a full look-back and horizon inside the data.

    ``train``: every hour of the look-back and the targets in the training period (the odd months by default);
    ``test``: the targets outside it (the look-back may reach into it: the past is allowed); ``all``: any.
    """
    h = len(series.month)
    t = np.arange(lookback - 1, h - horizon)
    if split == "all":
        return t
    windows = np.lib.stride_tricks.sliding_window_view(series.train_mask, lookback + horizon)  # row j covers j..j+L+H-1
    span = windows[t - lookback + 1]
    if split == "train":
        return t[span.all(axis=1)]
    if split == "test":
        return t[(~span[:, lookback:]).all(axis=1)]
    raise ValueError(f"split must be train, test or all, got {split!r}")


@dataclass(frozen=True)
class Batch:
    """Model inputs for N windows (numpy, float32 when converted).

    weather_past: (N, L, 4 + 6); weather_future: (N, H, 4 + 6); building: (N, L, 8 + S + 6);
    targets: (N, H, K); last: (N, K) the targets at the origin (the decoder's first input);
    lags: (N, H, 4 + 2K) for each target hour t+k, the weather and the targets of the same hour a day before
    (t+k-24) and the targets a week before (t+k-168): rows <= t for every lead up to 24 h.
    """

    weather_past: FloatArray
    weather_future: FloatArray
    building: FloatArray
    targets: FloatArray
    last: FloatArray
    lags: FloatArray


def _lags(weather: FloatArray, values: Callable[[IntArray], FloatArray], future: IntArray) -> FloatArray:
    """(N, H, 4 + 2K): the weather and ``values(hours)`` at future-24, and ``values`` at future-168 (>= 0)."""
    day = np.maximum(future - 24, 0)
    week = np.maximum(future - 168, 0)
    return np.concatenate([weather[day], values(day), values(week)], axis=-1)


def load_batch(series: ZoneSeries, t: IntArray, b: IntArray, lookback: int, horizon: int) -> Batch:
    """Windows for (origin t, building b) pairs: only rows <= t, and the weather forecasts published by then (a
    look-back reaching before the data's first hour repeats that hour)."""
    past = np.maximum(t[:, None] + np.arange(-lookback + 1, 1)[None, :], 0)  # (N, L)
    future = t[:, None] + np.arange(1, horizon + 1)[None, :]  # (N, H): targets and calendar only
    wf = weather_forecast(series.data, t, horizon)
    time_future = series.time[np.minimum(future, len(series.month) - 1)]  # the calendar is known in advance
    weather_past = np.concatenate([series.weather[past], series.time[past]], axis=-1)
    weather_future = np.concatenate([wf, time_future], axis=-1)
    static = np.repeat(series.static[b][:, None, :], lookback, axis=1)
    building = np.concatenate([series.building[past, b[:, None]], static, series.time[past]], axis=-1)
    targets = series.targets[np.minimum(future, len(series.month) - 1), b[:, None]]
    lags = _lags(series.weather, lambda hours: series.targets[hours, b[:, None]], future)
    return Batch(weather_past, weather_future, building, targets, series.targets[t, b], lags)


def solar_batch(series: ZoneSeries, t: IntArray, lookback: int, horizon: int) -> Batch:
    """Windows of the solar model (weather only): the building fields hold the past solar per kW."""
    past = np.maximum(t[:, None] + np.arange(-lookback + 1, 1)[None, :], 0)
    future = t[:, None] + np.arange(1, horizon + 1)[None, :]
    wf = weather_forecast(series.data, t, horizon)
    time_future = series.time[np.minimum(future, len(series.month) - 1)]
    weather_past = np.concatenate([series.weather[past], series.time[past]], axis=-1)
    weather_future = np.concatenate([wf, time_future], axis=-1)
    solar = series.solar
    targets = solar[np.minimum(future, len(solar) - 1)][..., None]
    lags = _lags(series.weather, lambda hours: solar[hours][..., None], future)
    return Batch(weather_past, weather_future, solar[past][..., None], targets, solar[t][:, None], lags)
