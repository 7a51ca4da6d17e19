"""The schedule-driven loads from the last two weeks (the ``+schedule`` option, beyond the paper).

A building's no-storage net demand (Eq. (3)) has two kinds of parts. The cooling load and the PV follow the
weather, which the data's published predictions give nearly exactly; the non-shiftable load and the hot-water
load follow the occupants' week. The seq2seq models forecast the total at once, and out of their training
months the weekly parts are where they are worst: on zone 1's even months, the district's non-shiftable load at
lead 1 is 7.9 kWh off (mean absolute error) as the model implies it, against 6.1 kWh for the mean of the same hour
one and two weeks before, and its hot water 6.6 against 5.5.

``schedule_forecast`` is a second forecast from the same model: at each lead k = 1..12 the model's cooling load
over the COP of the forecast temperature and its PV, with the non-shiftable and hot-water loads taken as the mean
of the same hour ``SCHEDULE_LAGS_H`` before (metered hours, read in the data the district was taken from: a
test-split hour sees its real past). ``+schedule`` averages it with the model's own forecast (``MeanOf``): an
equal-weight combination of two forecasts whose errors differ. On the model's validation days (the last five
days of each training month, which it was not fitted on) the weight that minimises the district's error over
leads 1..12 is 0.5 to 0.6 on zones 1 and 4, and about 0.7 on the even months; the mean is kept for its
robustness (the odd months, where the model is in-sample, would ask for less).
"""

from __future__ import annotations

import numpy as np

from tclflex.core.physics import carnot_cop
from tclflex.core.types import FloatArray, IntArray
from tclflex.data import DistrictData, schema
from tclflex.forecast.base import Forecaster

#: The lags of the schedule-driven loads: the same hour one and two weeks before.
SCHEDULE_LAGS_H: tuple[int, ...] = (168, 336)


def lagged_mean(series: FloatArray, source_hours: IntArray, leads: int, lags_h: tuple[int, ...]) -> FloatArray:
    """(H, B, leads) the mean over ``lags_h`` of ``series`` (H_full, B) at hour s - L, for each forecast hour
    s = source_hours[t] + k, k = 1..leads; lags reaching before the series' first hour are left out, and where
    none is left the value is NaN."""
    s = np.asarray(source_hours)[:, None] + np.arange(1, leads + 1)[None, :]  # (H, leads)
    total = np.zeros((*s.shape, series.shape[1]))
    count = np.zeros((*s.shape, 1))
    for lag in lags_h:
        past = s - lag
        ok = past >= 0
        total += np.where(ok[..., None], series[np.maximum(past, 0)], 0.0)
        count += ok[..., None]
    with np.errstate(invalid="ignore"):
        mean = total / count  # 0 / 0: NaN where no lag is metered
    return np.ascontiguousarray(np.moveaxis(mean, 2, 1))


def schedule_forecast(
    data: DistrictData,
    full: DistrictData,
    model_net_kwh: FloatArray,
    model_loads_kwh: FloatArray,
    solar_w_per_kw: FloatArray,
    temperature_c: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The schedule forecast of a district at every hour, leads 0..K (lead 0 and where no lag is metered: the
    model's): ``model_net_kwh`` (H, B, K+1) and ``model_loads_kwh`` (H, B, K+1, 2) the model's net demand and its
    cooling and hot-water loads, ``solar_w_per_kw`` (H, B, K) its PV per kW installed at leads 1..K,
    ``temperature_c`` (H, K+1) the forecast outdoor temperature. Returns the net demand and the loads, shaped as
    given."""
    leads = model_net_kwh.shape[2] - 1
    src = data.hours_in_source
    b = data.buildings
    heater = np.array([x.heater_efficiency for x in b])[None, :, None]
    pv_kw = np.array([x.pv_installed_kw for x in b])[None, :, None]
    cop = carnot_cop(
        temperature_c[:, None, 1:],
        np.array([x.heat_pump_technical_efficiency for x in b])[None, :, None],
        np.array([x.heat_pump_t_target_cooling_c for x in b])[None, :, None],
    )  # (H, B, K)
    non_shiftable = lagged_mean(full.building_series(schema.NON_SHIFTABLE), src, leads, SCHEDULE_LAGS_H)
    hot_water = lagged_mean(full.building_series(schema.DHW_LOAD), src, leads, SCHEDULE_LAGS_H)
    cooling = model_loads_kwh[:, :, 1:, 0]
    net = cooling / cop + hot_water / heater + non_shiftable - pv_kw * solar_w_per_kw / 1000.0  # Eq. (3)
    net_out = np.array(model_net_kwh)
    net_out[:, :, 1:] = np.where(np.isnan(net), model_net_kwh[:, :, 1:], net)
    loads_out = np.array(model_loads_kwh)
    loads_out[:, :, 1:, 1] = np.where(np.isnan(hot_water), model_loads_kwh[:, :, 1:, 1], hot_water)
    return net_out, loads_out


class MeanOf:
    """The mean of two forecasters' net demand and thermal loads (``+schedule``: the model's forecast and its
    schedule forecast); the outdoor temperature is the first's."""

    def __init__(self, first: Forecaster, second: Forecaster) -> None:
        self.first, self.second = first, second

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        a, b = self.first.net_demand_kwh(hour, horizon), self.second.net_demand_kwh(hour, horizon)
        return np.ascontiguousarray(0.5 * (a + b))

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        a, b = self.first.thermal_loads_kwh(hour, horizon), self.second.thermal_loads_kwh(hour, horizon)
        return np.ascontiguousarray(0.5 * (a + b))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return self.first.outdoor_temperature_c(hour, horizon)
