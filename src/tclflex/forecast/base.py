"""The forecaster interface, and the oracle (perfect forecasts read from the data).

A forecast made at hour t covers hours t .. t+T-1. Hours past the end of the data repeat its last hour.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from tclflex.data import DistrictData, schema

FloatArray = NDArray[np.float64]


def window(series: FloatArray, hour: int, horizon: int) -> FloatArray:
    """Rows hour .. hour+horizon-1 of an (H, ...) series, the last row repeated past its end."""
    idx = np.minimum(np.arange(hour, hour + horizon), series.shape[0] - 1)
    return np.asarray(series[idx])


class Forecaster(Protocol):
    """What a forecaster must answer at hour t for a horizon of T hours."""

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        """(B, T, 2) cooling and hot-water loads of every building."""
        ...

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        """(T,) outdoor temperature."""
        ...


class OracleForecaster:
    """Perfect foresight: the actual future values of the district's data."""

    def __init__(self, data: DistrictData) -> None:
        self._loads = np.stack(
            [data.building_series(schema.COOLING_LOAD), data.building_series(schema.DHW_LOAD)], axis=-1
        )  # (H, B, 2)
        self._t_out = np.asarray(data.weather_series(schema.OUTDOOR_TEMPERATURE))

    def thermal_loads_kwh(self, hour: int, horizon: int) -> FloatArray:
        return np.ascontiguousarray(np.moveaxis(window(self._loads, hour, horizon), 0, 1))

    def outdoor_temperature_c(self, hour: int, horizon: int) -> FloatArray:
        return window(self._t_out, hour, horizon)
