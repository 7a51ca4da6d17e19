"""Beyond the paper: per-building linear forecasters fitted for the MAPE, to combine with the seq2seq models.

For building b and lead k (1..12), a linear model of the target at t+k on: the day type x hour of day of t+k
(one-hot, 8 x 24), the values at t, t-1, t-2 and at t+k-24, -48, -168, -336 (all at or before t, as k <= 12),
the outdoor temperature forecast for t+k published by hour t (``features.weather_forecast``), the season of t+k
(sin and cos of the day of the year) and a constant. Fitted on the origins whose targets lie in the odd months,
on the hours Table II scores (actual above ``MAPE_FLOOR`` of the training months' maximum), by iteratively
reweighted least squares for the MAPE (weights 1 / (y |residual|)), with a small ridge.

The residential buildings' hot-water series are close to white noise around a day type x hour profile, which a
per-building linear model fitted for the MAPE follows better than the shared seq2seq model: Table II's
``seq2seq-mape+lin`` row averages the two on the hot-water target (equal weights, fixed a priori).
"""

from __future__ import annotations

import numpy as np

from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData
from tclflex.forecast.features import ZoneSeries
from tclflex.forecast.targets import MAPE_FLOOR
from tclflex.forecast.weather import weather_forecast

HORIZON_H = 12
LAGS_BEFORE_ORIGIN_H = (0, 1, 2)  # x[t - l]
LAGS_BEFORE_TARGET_H = (24, 48, 168, 336)  # x[t + k - l]; all > HORIZON_H, so in the past of the origin
FIRST_ORIGIN = max(LAGS_BEFORE_TARGET_H)
CALENDAR_COLUMNS = 8 * 24  # design's one-hot day type x hour of the target


def fit_mape(a: FloatArray, y: FloatArray, ridge: float = 1.0, iterations: int = 30, n_onehot: int = 0) -> FloatArray:
    """Coefficients w minimising sum |a w - y| / y (y > 0) by iteratively reweighted ridge regression, from the
    least-squares fit (``iterations=0``: least squares).

    ``n_onehot``: the first columns of ``a`` are a one-hot block (one 1 in each row: the calendar of ``design``);
    each weighted normal equation is then solved through that block's diagonal Gram and its Schur complement,
    O(N d^2) for the d other columns instead of O(N F^2): the same solution, far faster.
    """
    a = np.asarray(a, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n1 = n_onehot
    group = np.argmax(a[:, :n1], axis=1) if n1 else np.zeros(0, dtype=np.int64)
    dense = a[:, n1:]

    def solve(weight: FloatArray) -> FloatArray:
        wy = weight * y
        if n1 == 0:
            return np.asarray(np.linalg.solve(a.T @ (a * weight[:, None]) + ridge * np.eye(a.shape[1]), a.T @ wy))
        diag = np.bincount(group, weights=weight, minlength=n1) + ridge  # the one-hot block's Gram, diagonal
        cross = np.zeros((n1, dense.shape[1]))
        np.add.at(cross, group, dense * weight[:, None])  # one-hot x dense
        inner = dense.T @ (dense * weight[:, None]) + ridge * np.eye(dense.shape[1])
        rhs_c = np.bincount(group, weights=wy, minlength=n1)
        rhs_d = dense.T @ wy
        scaled = cross / diag[:, None]
        w_d = np.linalg.solve(inner - cross.T @ scaled, rhs_d - scaled.T @ rhs_c)  # the Schur complement
        w_c = (rhs_c - cross @ w_d) / diag
        return np.concatenate([w_c, w_d])

    w = solve(np.ones_like(y))
    for _ in range(iterations):
        fitted = (w[:n1][group] if n1 else 0.0) + dense @ w[n1:]
        residual = np.abs(fitted - y)
        w = solve(1.0 / (y * np.maximum(residual, 1e-3 * y.mean())))
    return np.asarray(w)


def design(x: FloatArray, data: DistrictData, t: IntArray, k: int, temperature_c: FloatArray) -> FloatArray:
    """(N, F) features of the series x at t+k for origins t (``temperature_c``: (N,) the outdoor temperature at t+k,
    forecast published by hour t in the package's models)."""
    target = t + k
    hour = (data.hour[target] - 1) % 24
    day_type = data.day_type[target] - 1
    season = 2 * np.pi * target / 8760.0
    calendar = np.eye(CALENDAR_COLUMNS)[day_type * 24 + hour]
    past = [x[np.maximum(t - lag, 0)] for lag in LAGS_BEFORE_ORIGIN_H]
    past += [x[np.maximum(target - lag, 0)] for lag in LAGS_BEFORE_TARGET_H]
    other = [temperature_c, np.sin(season), np.cos(season), np.ones(t.size)]
    return np.hstack([calendar, np.column_stack(past + other)])


class LinearLeadModels:
    """One zone's per-building, per-lead linear models of one load target (``target``: its index in
    ``ZoneSeries.targets``), fitted for the MAPE on the zone's training months."""

    def __init__(self, series: ZoneSeries, target: int, ridge: float = 1.0) -> None:
        data = series.data
        last = data.n_hours - 1 - HORIZON_H
        t = np.arange(FIRST_ORIGIN, last + 1)
        t = t[series.train_mask[t] & series.train_mask[t + HORIZON_H]]
        temperature = weather_forecast(data, t, HORIZON_H)[..., 0]
        train = series.train_mask
        self._series = series
        self._target = target
        self.coefficients: dict[tuple[int, int], FloatArray] = {}  # (building, lead) -> w; absent: no load
        for b in range(data.n_buildings):
            x = series.targets[:, b, target]
            peak = float(x[train].max())
            if peak <= 0:
                continue
            for k in range(1, HORIZON_H + 1):
                y = x[t + k]
                scored = y > MAPE_FLOOR * peak
                a = design(x, data, t[scored], k, temperature[scored, k - 1])
                self.coefficients[(b, k)] = fit_mape(a, y[scored], ridge, n_onehot=CALENDAR_COLUMNS)

    def predict(self, t: IntArray, b: IntArray, series: ZoneSeries | None = None) -> FloatArray:
        """(N, 12) forecasts made at origins t for buildings b (0 where the building has no such load), from the
        rows <= t of ``series`` (default: the series the models were fitted on)."""
        src = series if series is not None else self._series
        out = np.zeros((len(t), HORIZON_H))
        temperature = weather_forecast(src.data, t, HORIZON_H)[..., 0]
        for building in np.unique(b):
            rows = np.flatnonzero(b == building)
            x = src.targets[:, building, self._target]
            for k in range(1, HORIZON_H + 1):
                w = self.coefficients.get((int(building), k))
                if w is not None:
                    a = design(x, src.data, t[rows], k, temperature[rows, k - 1])
                    out[rows, k - 1] = np.maximum(a @ w, 0.0)
        return out
