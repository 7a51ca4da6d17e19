"""The weather a forecast made at hour t may read: the data's own "prediction" columns (6, 12 and 24 h ahead) as
published by hour t, so rows <= t only (``weather_forecast``)."""

from __future__ import annotations

import numpy as np

from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData, schema

WEATHER_BASE = (schema.OUTDOOR_TEMPERATURE, schema.OUTDOOR_HUMIDITY, schema.DIFFUSE_SOLAR, schema.DIRECT_SOLAR)
LEADS_WITH_COLUMNS = (6, 12, 24)


def interpolated_weather_forecast(data: DistrictData, origin: IntArray, horizon: int) -> FloatArray:
    """(N, horizon, 4) the weather of leads 1..horizon from row ``origin``'s columns alone: linear in the lead time
    between the actual weather (lead 0) and the 6, 12 and 24 h predictions, the 24 h one repeated past 24 h.

    What tclflex's forecasters read before weights format 3; ``weather_forecast`` still falls back on it."""
    w = data.weather
    idx = {c: schema.WEATHER_COLUMNS.index(c) for c in schema.WEATHER_COLUMNS}
    knots = np.array([0, *LEADS_WITH_COLUMNS], dtype=np.float64)
    out = np.empty((len(origin), horizon, 4))
    for v, base in enumerate(WEATHER_BASE):
        values = np.stack(
            [w[origin, idx[base]]] + [w[origin, idx[f"{lead}h Prediction {base}"]] for lead in LEADS_WITH_COLUMNS],
            axis=1,
        )  # (N, 4)
        for j in range(horizon):
            lead = j + 1
            k = min(int(np.searchsorted(knots, lead)), len(knots) - 1)
            lo, hi = knots[k - 1], knots[k]
            frac = min((lead - lo) / (hi - lo), 1.0)
            out[:, j, v] = values[:, k - 1] * (1 - frac) + values[:, k] * frac
    return out


def weather_forecast(data: DistrictData, origin: IntArray, horizon: int) -> FloatArray:
    """(N, horizon, 4) the weather of leads 1..horizon as known at row ``origin``: from rows <= origin only.

    Hour t+k is predicted by a column of an earlier row: the 6 h prediction of row t+k-6 for k <= 6, the 12 h
    prediction of row t+k-12 for 6 < k <= 12 and the 24 h prediction of row t+k-24 for 12 < k <= 24 (the
    shortest-lead prediction that was published by hour t; every such row is <= t, so nothing later is read).
    Where that row lies before the data (the first hours) and for k > 24: ``interpolated_weather_forecast``.
    Zone 1, leads 1-12: temperature off by 0.15-0.33 C on average, against 0.15-0.94 C interpolated; direct
    solar by 2-4 W/m2 against 2-97 (``benchmarks/weather_forecast_error.py``).
    """
    w = data.weather
    idx = {c: schema.WEATHER_COLUMNS.index(c) for c in schema.WEATHER_COLUMNS}
    origin = np.asarray(origin, dtype=np.int64)
    out = interpolated_weather_forecast(data, origin, horizon)
    for lead in range(1, min(horizon, LEADS_WITH_COLUMNS[-1]) + 1):
        column = next(c for c in LEADS_WITH_COLUMNS if c >= lead)
        source = origin + lead - column  # <= origin as column >= lead
        known = source >= 0
        for v, base in enumerate(WEATHER_BASE):
            out[known, lead - 1, v] = w[source[known], idx[f"{column}h Prediction {base}"]]
    return out


def published_temperature_c(data: DistrictData, leads_h: int = 24) -> FloatArray:
    """(H, 1 + leads_h) at each hour t: the actual outdoor temperature at t, then the prediction of each hour
    t+1 .. t+leads_h published by hour t (``weather_forecast``: rows <= t only)."""
    now = np.asarray(data.weather_series(schema.OUTDOOR_TEMPERATURE))
    ahead = weather_forecast(data, np.arange(data.n_hours), leads_h)[..., 0]
    return np.concatenate([now[:, None], ahead], axis=1)
