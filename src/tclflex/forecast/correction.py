"""A correction of a model's district total at leads 1..12 (the ``+district`` option, beyond the paper).

The receding-horizon LP plans on the district's no-storage net demand, the sum of the buildings' forecasts, and
what it loses to learned forecasts it loses mostly at leads 1..12. The seq2seq models forecast each building from
its own past; their district total at lead 1 is nearly as far off as at lead 12, and its errors persist from hour
to hour (on zone 1 the lead-1 error's autocorrelation is 0.34 at a lag of one hour). The correction is one linear
model per lead k, fitted by ridge least squares on the training months of the full data (an origin t counts when
the hours t and t + k both lie in them):

    y_(t+k) ~ w_k . [F_t(k), F_t(max(k-1, 1)), F_t(min(k+1, 12)), e_t, e_(t-1), e_(t-2), y_t, y_(t-1),
                     y_(t+k-24), y_(t+k-48), y_(t+k-168), one-hot hour of day of t+k]

where F_t(k) is the model's district forecast made at t for lead k, y the district's actual no-storage net demand
and e_t = F_(t-1)(1) - y_t the last lead-1 error, known at t once hour t is metered. Every input is known at hour t
(hours before the data's start are its first hour); the inputs of a training origin may reach back into the month
before it. On the full-year protocol the correction, like the learned models, was fitted on the odd months it is
then run on. The corrected total less the
model's is shared equally among the buildings (the aggregators read the district's sum); the thermal loads and the
temperature are the model's.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData
from tclflex.forecast.base import Forecaster, no_storage_net_kwh, window

log = logging.getLogger(__name__)

NEAR_LEADS = 12  #: the leads corrected, 1..12 (the learned models' horizon)
RIDGE = 1.0  #: the ridge penalty on the weights (the features are in kWh, so it barely shrinks them)
_LAGS_H = (24, 48, 168)  # the same hour a day, two days and a week before the forecast hour
N_FEATURES = 8 + len(_LAGS_H) + 24
MIN_FIT_ORIGINS = 10 * N_FEATURES  #: the fewest origins a lead's fit accepts (350, about 15 days)


def district_features(
    forecast_kwh: FloatArray, actual_kwh: FloatArray, hour_of_day: IntArray, origins: IntArray, lead: int
) -> FloatArray:
    """(len(origins), N_FEATURES) the inputs of lead ``lead``'s model at each origin t (the module docstring):
    ``forecast_kwh`` (H, 13) the district forecasts made at every hour (lead 0 the metered hour), ``actual_kwh``
    (H,) the district's actual no-storage net demand, ``hour_of_day`` (H,) the clock hour (modulo 24: 0..23 or
    1..24)."""
    n = actual_kwh.shape[0]

    def at(series: np.ndarray, idx: IntArray) -> np.ndarray:
        return np.asarray(series[np.maximum(idx, 0)])  # hours before the start: the first (origins are <= H-1)

    last_error = np.zeros(n)
    last_error[1:] = forecast_kwh[:-1, 1] - actual_kwh[1:]  # e_t: the lead-1 forecast of hour t, less hour t
    t = origins
    columns = [
        forecast_kwh[t, lead],
        forecast_kwh[t, max(lead - 1, 1)],
        forecast_kwh[t, min(lead + 1, NEAR_LEADS)],
        at(last_error, t),
        at(last_error, t - 1),
        at(last_error, t - 2),
        at(actual_kwh, t),
        at(actual_kwh, t - 1),
        *(at(actual_kwh, t + lead - lag) for lag in _LAGS_H),
    ]
    hour_one_hot = np.eye(24)[(at(hour_of_day, t) + lead) % 24]  # the hour of day of t + lead, also past the end
    return np.column_stack([*columns, hour_one_hot])


@dataclass(frozen=True)
class DistrictCorrection:
    """The fitted models: ``weights_by_lead`` (NEAR_LEADS, N_FEATURES), row k-1 for lead k."""

    weights_by_lead: FloatArray

    @classmethod
    def fit(
        cls,
        forecast_kwh: FloatArray,
        actual_kwh: FloatArray,
        hour_of_day: IntArray,
        month: IntArray,
        train_months: Sequence[int],
    ) -> DistrictCorrection:
        """Ridge least squares per lead over the origins t where t and t + k are training-month hours."""
        n = actual_kwh.shape[0]
        in_training = np.isin(month, np.asarray(train_months))
        weights = np.zeros((NEAR_LEADS, N_FEATURES))
        for lead in range(1, NEAR_LEADS + 1):
            t = np.arange(n - lead)
            origins = t[in_training[t] & in_training[t + lead]]
            if origins.size < MIN_FIT_ORIGINS:
                raise ConfigError(f"the district correction needs at least {MIN_FIT_ORIGINS} hours t with t and "
                                  f"t + {lead} in the training months {list(train_months)}; the data has "
                                  f"{origins.size}")  # fmt: skip
            x = district_features(forecast_kwh, actual_kwh, hour_of_day, origins, lead)
            gram = x.T @ x + RIDGE * np.eye(N_FEATURES)
            weights[lead - 1] = np.linalg.solve(gram, x.T @ actual_kwh[origins + lead])
        return cls(weights)

    def corrected(self, forecast_kwh: FloatArray, actual_kwh: FloatArray, hour_of_day: IntArray) -> FloatArray:
        """(H, 13) the corrected district forecasts made at every hour (lead 0 as given)."""
        out = np.array(forecast_kwh)
        origins = np.arange(actual_kwh.shape[0])
        for lead in range(1, NEAR_LEADS + 1):
            x = district_features(forecast_kwh, actual_kwh, hour_of_day, origins, lead)
            out[:, lead] = x @ self.weights_by_lead[lead - 1]
        return out


def district_forecasts_kwh(forecaster: Forecaster, n_hours: int) -> FloatArray:
    """(H, 13) a forecaster's district total at leads 0..12 made at each of the data's hours."""
    return np.stack([forecaster.net_demand_kwh(t, NEAR_LEADS + 1).sum(axis=0) for t in range(n_hours)])


class DistrictCorrected:
    """``inner``'s forecasts with the district total at leads 1..12 corrected (the module docstring).

    ``on_full`` is the same model over ``full`` (the data the district was taken from), where the correction is
    fitted on ``train_months`` and computed at every hour; the district's hours read it at their source hours. Where
    the full data has too few training-month hours for the fit, a warning says so and the forecasts are ``inner``'s."""

    def __init__(
        self,
        inner: Forecaster,
        data: DistrictData,
        full: DistrictData,
        on_full: Forecaster,
        train_months: Sequence[int],
    ) -> None:
        self.inner = inner
        forecast = district_forecasts_kwh(on_full, full.n_hours)
        actual = no_storage_net_kwh(full).sum(axis=1)
        hour_of_day = full.hour  # taken modulo 24 by district_features
        self._share_kwh = np.zeros((data.n_hours, NEAR_LEADS + 1))  # (H, 13), lead 0 stays 0
        try:
            self.correction: DistrictCorrection | None = DistrictCorrection.fit(
                forecast, actual, hour_of_day, full.month, train_months
            )
        except ConfigError as error:
            log.warning(f"{full.name}: {error}; forecasting without the district correction")
            self.correction = None
            return
        change = self.correction.corrected(forecast, actual, hour_of_day) - forecast  # (H_full, 13)
        source = np.arange(data.n_hours) if full is data else data.hours_in_source
        self._share_kwh = change[source] / data.n_buildings

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        out = np.array(self.inner.net_demand_kwh(hour, horizon))
        m = min(horizon, NEAR_LEADS + 1)
        out[:, :m] += window(self._share_kwh, hour, 1)[0, :m][None, :]
        return out

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        return self.inner.thermal_loads_kwh(hour, horizon)

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return self.inner.outdoor_temperature_c(hour, horizon)
