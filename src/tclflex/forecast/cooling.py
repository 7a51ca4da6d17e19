"""The model's cooling load corrected by gradient-boosted trees (the ``+cooling`` option, beyond the paper).

The cooling load follows the weather, which the data's published predictions give nearly exactly, yet the seq2seq
models forecast it low where it is highest: on zone 1's even months, at the 5 % of hours with the district's highest
cooling electricity, the model's lead-1 forecast of it is 10.7 kWh off on average and 9.3 kWh low. Tree models see
the load's turn at high temperatures that a forecast from each building's own past smooths over.

One LightGBM regression per lead k = 1..12, over every building of the district, on the rows of the training months
(an origin t counts when t and t + k lie in them and t is at least a week into the data); each row's features
(``FEATURES``) are the published weather of hour t + k (and the temperature of the two hours before it, the
actual one at t for hours at or before t), the
building's cooling load at t, t - 1 and at t + k - 24 and t + k - 168 (metered: every lag is at or before t), the
model's own cooling forecast made at t for t + k, the hour of day and day type of t + k, the building's index and
the lead. The target is the cooling load at t + k; forecasts below zero are zero. With ``+schedule`` the corrected
cooling is the schedule forecast's (``forecast.schedule``); the model's half keeps its own.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData, schema
from tclflex.forecast.weather import weather_forecast

log = logging.getLogger(__name__)

LEADS = 12  #: the leads corrected, 1..12 (the learned models' horizon)
FEATURES: tuple[str, ...] = (
    "forecast temperature at t+k [C]", "forecast humidity at t+k [%]", "forecast diffuse solar at t+k [W/m2]",
    "forecast direct solar at t+k [W/m2]", "forecast temperature at t+k-1 [C]", "forecast temperature at t+k-2 [C]",
    "cooling load at t", "cooling load at t+k-24", "cooling load at t+k-168", "cooling load at t-1",
    "the model's cooling forecast for t+k", "hour of day of t+k", "day type of t+k", "building", "lead k [h]",
)  # fmt: skip
#: LightGBM's settings: squared error, 400 trees of 63 leaves, one seed and one thread (the same trees on
#: every run, and no threads fighting those of another pass on the same cores), column-wise histograms (no automatic
#: choice that could differ between runs)
PARAMS: dict[str, object] = {
    "objective": "l2", "learning_rate": 0.05, "num_leaves": 63, "min_data_in_leaf": 20, "verbose": -1,
    "num_threads": 1, "seed": 0, "deterministic": True, "force_col_wise": True,
}  # fmt: skip
ROUNDS = 400
FORMAT = 1  #: the cached forecasts' version: raised when the features or the fit change (``learned``'s cache key)
MIN_FIT_ROWS = 24 * 14  #: the fewest training-month origins a lead's fit accepts (two weeks)
_WEEK_H = 168


def cooling_features(data: DistrictData, model_cooling_kwh: FloatArray, origins: IntArray, lead: int) -> FloatArray:
    """(len(origins), B, len(FEATURES)) the inputs at each origin t for hour t + ``lead``: ``model_cooling_kwh``
    (H, B, LEADS) the model's cooling forecasts made at every hour of ``data`` (lead k in column k - 1). Hours past
    the data's end are its last hour (the calendar and the weather of t + k; no load after t is read)."""
    n, n_b = data.n_hours, data.n_buildings
    t = np.asarray(origins)
    s = np.minimum(t + lead, n - 1)
    weather = weather_forecast(data, t, lead)  # (N, lead, 4), leads 1..lead, from rows <= t
    temperature_now = np.asarray(data.weather_series(schema.OUTDOOR_TEMPERATURE))[t]

    def temperature_at(k: int) -> FloatArray:  # the forecast temperature of hour t + k; k <= 0: the actual one at t
        return np.asarray(weather[:, k - 1, 0] if k >= 1 else temperature_now)

    cooling = data.building_series(schema.COOLING_LOAD)
    per_hour = [
        *(weather[:, lead - 1, i] for i in range(4)),
        temperature_at(lead - 1),
        temperature_at(lead - 2),
    ]
    per_building = [
        cooling[t],
        cooling[np.maximum(t + lead - 24, 0)],
        cooling[np.maximum(t + lead - _WEEK_H, 0)],
        cooling[np.maximum(t - 1, 0)],
        model_cooling_kwh[t, :, lead - 1],
    ]
    calendar = [(np.asarray(data.hour)[t] + lead) % 24, np.asarray(data.day_type)[s]]
    columns = [np.repeat(np.asarray(c, dtype=np.float64)[:, None], n_b, axis=1) for c in per_hour]
    columns += [np.asarray(c, dtype=np.float64) for c in per_building]
    columns += [np.repeat(np.asarray(c, dtype=np.float64)[:, None], n_b, axis=1) for c in calendar]
    columns += [np.broadcast_to(np.arange(n_b, dtype=np.float64), (t.size, n_b)), np.full((t.size, n_b), lead, float)]
    return np.stack(columns, axis=-1)


def corrected_cooling_kwh(
    data: DistrictData, model_cooling_kwh: FloatArray, train_months: Sequence[int], rounds: int = ROUNDS
) -> FloatArray | None:
    """(H, B, LEADS) the trees' cooling forecasts made at every hour of ``data`` (the full data a district is taken
    from), fitted on ``train_months`` with ``rounds`` trees a lead; None (with a warning) where a lead has fewer
    than ``MIN_FIT_ROWS`` origins, and where the training months have no cooling load at all."""
    import lightgbm as lgb

    n = data.n_hours
    in_training = np.isin(data.month, np.asarray(train_months))
    every = np.arange(n)
    out = np.zeros((n, data.n_buildings, LEADS))
    for lead in range(1, LEADS + 1):
        t = every[: max(n - lead, 0)]
        fit = t[in_training[t] & in_training[t + lead] & (t >= _WEEK_H)]
        if fit.size < MIN_FIT_ROWS:
            log.warning(f"{data.name}: the cooling trees need at least {MIN_FIT_ROWS} hours t with t and t + {lead} "
                        f"in the training months {list(train_months)} and a week before t; the data has {fit.size}: "
                        "forecasting with the model's cooling")  # fmt: skip
            return None
        x = cooling_features(data, model_cooling_kwh, fit, lead)
        y = data.building_series(schema.COOLING_LOAD)[fit + lead]
        if not y.any():
            log.info(f"{data.name}: no cooling load in the training months; forecasting with the model's cooling")
            return None
        dataset = lgb.Dataset(x.reshape(-1, len(FEATURES)), y.reshape(-1), free_raw_data=True)
        booster = lgb.train(PARAMS, dataset, num_boost_round=rounds)
        x_all = cooling_features(data, model_cooling_kwh, every, lead)
        out[:, :, lead - 1] = np.asarray(booster.predict(x_all.reshape(-1, len(FEATURES)))).reshape(n, -1)
    if not np.isfinite(out).all():
        raise ConfigError(f"{data.name}: the cooling trees forecast a value that is not finite")
    return np.maximum(out, 0.0)
