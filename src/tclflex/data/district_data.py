"""The loaded, validated data of one district: attributes and hourly series, no physics yet."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from tclflex.core.types import FloatArray, IntArray
from tclflex.data import schema


@dataclass(frozen=True)
class BuildingAttributes:
    """One building's 2020 attributes (``attributes.json``), in physical units.

    ``None`` for a nominal power means "autosize" (as the 2020 release does).
    """

    name: str
    file_name: str
    building_type: int
    pv_installed_kw: float
    heat_pump_nominal_kw: float | None
    heat_pump_technical_efficiency: float
    heat_pump_t_target_cooling_c: float
    heater_nominal_kw: float | None
    heater_efficiency: float
    cooling_tank_capacity_ratio: float
    """Tank capacity as a multiple of the peak hourly cooling load [h]."""
    cooling_tank_loss_per_h: float
    dhw_tank_capacity_ratio: float
    dhw_tank_loss_per_h: float


@dataclass(frozen=True)
class DistrictData:
    """Hourly data of a district of B buildings over H hours (arrays are read-only).

    Attributes:
        name: the zone number as text ("1".."4") or the data folder's name.
        buildings: the attributes, in the order of ``attributes.json`` (building i is 1-based position i).
        month, hour, day_type, daylight_savings: (H,) calendar columns; ``hour`` is 1..24 as in the CSVs.
        weather: (H, 16) columns ``schema.WEATHER_COLUMNS``.
        series: (7, H, B) columns ``schema.BUILDING_SERIES`` of every building.
        source_hour: (H,) each hour's index in the data it was taken from (``take_hours``), else 0..H-1.
    """

    name: str
    buildings: tuple[BuildingAttributes, ...]
    month: IntArray
    hour: IntArray
    day_type: IntArray
    daylight_savings: IntArray
    weather: FloatArray
    series: FloatArray
    source_hour: IntArray | None = None

    @property
    def hours_in_source(self) -> IntArray:
        """(H,) the absolute hour of each hour in the data this district was taken from."""
        return np.arange(self.n_hours) if self.source_hour is None else self.source_hour

    @property
    def n_hours(self) -> int:
        return int(self.month.shape[0])

    @property
    def n_buildings(self) -> int:
        return len(self.buildings)

    def building_series(self, column: str) -> FloatArray:
        """(H, B) values of one building column, e.g. ``schema.COOLING_LOAD``."""
        out: FloatArray = self.series[schema.BUILDING_SERIES.index(column)]
        return out

    def weather_series(self, column: str) -> FloatArray:
        """(H,) values of one weather column, e.g. ``schema.OUTDOOR_TEMPERATURE``."""
        return self.weather[:, schema.WEATHER_COLUMNS.index(column)]

    def take_hours(self, hours: IntArray, name: str | None = None) -> DistrictData:
        """A district of its own made of the given absolute hours, in that order."""
        return make_district_data(
            name=self.name if name is None else name,
            buildings=self.buildings,
            month=self.month[hours],
            hour=self.hour[hours],
            day_type=self.day_type[hours],
            daylight_savings=self.daylight_savings[hours],
            weather=self.weather[hours],
            series=self.series[:, hours],
            source_hour=self.hours_in_source[hours],
        )


def make_district_data(
    *,
    name: str,
    buildings: tuple[BuildingAttributes, ...],
    month: IntArray,
    hour: IntArray,
    day_type: IntArray,
    daylight_savings: IntArray,
    weather: FloatArray,
    series: FloatArray,
    source_hour: IntArray | None = None,
) -> DistrictData:
    """Build a DistrictData whose arrays are private, contiguous and read-only."""
    return DistrictData(
        name,
        buildings,
        _own(month, np.int64),
        _own(hour, np.int64),
        _own(day_type, np.int64),
        _own(daylight_savings, np.int64),
        _own(weather, np.float64),
        _own(series, np.float64),
        None if source_hour is None else _own(source_hour, np.int64),
    )


_T = TypeVar("_T", bound=np.generic)


def _own(arr: NDArray[np.generic], dtype: type[_T]) -> NDArray[_T]:
    out: NDArray[_T] = np.array(arr, dtype=dtype, order="C", copy=True)
    out.flags.writeable = False
    return out


def data_fingerprint(data: DistrictData) -> str:
    """A short hash of the district's content (calendar, weather, every building's series and attributes): two
    districts with the same fingerprint give the same results whatever their folders are called."""
    digest = hashlib.sha256()
    for arr in (data.month, data.hour, data.day_type, data.daylight_savings, data.weather, data.series,
                data.hours_in_source):  # fmt: skip
        digest.update(str(arr.dtype).encode() + str(arr.shape).encode() + np.ascontiguousarray(arr).tobytes())
    digest.update(repr(data.buildings).encode())
    return digest.hexdigest()[:24]
