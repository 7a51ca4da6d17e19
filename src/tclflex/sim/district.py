"""The simulator's view of a district: every quantity of the 2020 dynamics as arrays over hours and buildings.

Tanks are indexed on a last axis of size 2: ``COOLING`` (chilled-water tank fed by the heat pump) and
``DHW`` (hot-water tank fed by the electric heater). Devices and tanks are autosized on every hour of the
data given (the release's rule): build the district from the protocol's data, never from a shorter simulated period.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from tclflex.core.types import BoolArray, FloatArray
from tclflex.data import DistrictData, schema
from tclflex.sim import devices

COOLING = 0
DHW = 1
TANK_NAMES = ("cooling", "dhw")


@dataclass(frozen=True)
class District:
    """A district ready to simulate, H hours and B buildings (all arrays read-only).

    Attributes:
        data: the hourly data it was built from (autosizing used all of its hours).
        thermal_load_kwh: (H, B, 2) cooling and hot-water demand each hour; always met.
        efficiency: (H, B, 2) cooling COP(t) of the heat pump and the heater's efficiency [kWh_th / kWh_el].
        max_supply_kwh: (H, B, 2) thermal energy the device can deliver in the hour, P_nom * efficiency(t).
        nominal_power_kw: (B, 2) heat pump and heater electric power (autosized unless given).
        capacity_kwh: (B, 2) tank capacities.
        loss_per_h: (B, 2) fraction of the stored energy lost each hour, before the action.
        has_tank: (B, 2) whether the tank exists for a controller (capacity ratio > 0 and some demand).
        non_shiftable_kwh: (H, B) equipment electricity.
        pv_kwh: (H, B) PV generation, installed kW * profile [W/kW] / 1000.
        action_bound: (B, 2) the release's declared action bound (float32), for RL action spaces only.
    """

    data: DistrictData
    thermal_load_kwh: FloatArray
    efficiency: FloatArray
    max_supply_kwh: FloatArray
    nominal_power_kw: FloatArray
    capacity_kwh: FloatArray
    loss_per_h: FloatArray
    has_tank: BoolArray
    non_shiftable_kwh: FloatArray
    pv_kwh: FloatArray
    action_bound: NDArray[np.float32]

    @property
    def n_hours(self) -> int:
        return int(self.thermal_load_kwh.shape[0])

    @property
    def n_buildings(self) -> int:
        return int(self.thermal_load_kwh.shape[1])

    @property
    def name(self) -> str:
        return self.data.name

    @functools.cached_property
    def headroom_kwh(self) -> FloatArray:
        """(H, B, 2) what each device can deliver beyond the hour's load: the most a tank can be charged (computed
        once, read-only)."""
        return _frozen(self.max_supply_kwh - self.thermal_load_kwh)

    @property
    def n_tanks(self) -> NDArray[np.int64]:
        """(B,) number of tanks each building has."""
        return np.asarray(self.has_tank.sum(axis=1), dtype=np.int64)

    def no_storage_electricity_kwh(self) -> FloatArray:
        """(H, B, 2) device electricity with the tanks idle: load / efficiency."""
        return np.asarray(self.thermal_load_kwh / self.efficiency)


_T = TypeVar("_T", bound=np.generic)


def _frozen(arr: NDArray[_T]) -> NDArray[_T]:
    out = np.ascontiguousarray(arr)
    out.flags.writeable = False
    return out


def build_district(data: DistrictData) -> District:
    """Apply the 2020 device models and autosizing to a district's data (the 2020 CityLearn release's)."""
    b = data.buildings
    t_out = data.weather_series(schema.OUTDOOR_TEMPERATURE)
    cop = devices.cooling_cop(
        t_out,
        np.array([x.heat_pump_technical_efficiency for x in b]),
        np.array([x.heat_pump_t_target_cooling_c for x in b]),
    )
    heater_eff = np.array([x.heater_efficiency for x in b])
    cooling = data.building_series(schema.COOLING_LOAD)
    dhw = data.building_series(schema.DHW_LOAD)
    auto_hp = devices.autosize_nominal_power_kw(cooling, cop)
    auto_heater = devices.autosize_nominal_power_kw(dhw, np.broadcast_to(heater_eff, dhw.shape))
    hp_kw = np.array(
        [a if x.heat_pump_nominal_kw is None else x.heat_pump_nominal_kw for a, x in zip(auto_hp, b, strict=True)]
    )
    heater_kw = np.array(
        [a if x.heater_nominal_kw is None else x.heater_nominal_kw for a, x in zip(auto_heater, b, strict=True)]
    )
    cool_ratio = np.array([x.cooling_tank_capacity_ratio for x in b])
    dhw_ratio = np.array([x.dhw_tank_capacity_ratio for x in b])
    efficiency = np.stack([cop, np.broadcast_to(heater_eff, dhw.shape)], axis=-1)
    load = np.stack([cooling, dhw], axis=-1)
    nominal = np.stack([hp_kw, heater_kw], axis=-1)
    ratio = np.stack([cool_ratio, dhw_ratio], axis=-1)
    return District(
        data=data,
        thermal_load_kwh=_frozen(load),
        efficiency=_frozen(efficiency),
        max_supply_kwh=_frozen(nominal[None, :, :] * efficiency),
        nominal_power_kw=_frozen(nominal),
        capacity_kwh=_frozen(
            np.stack(
                [devices.tank_capacity_kwh(cooling, cool_ratio), devices.tank_capacity_kwh(dhw, dhw_ratio)], axis=-1
            )
        ),
        loss_per_h=_frozen(np.array([[x.cooling_tank_loss_per_h, x.dhw_tank_loss_per_h] for x in b])),
        has_tank=_frozen((ratio > 0) & (load.max(axis=0) > 0)),
        non_shiftable_kwh=_frozen(np.array(data.building_series(schema.NON_SHIFTABLE))),
        pv_kwh=_frozen(
            np.array([x.pv_installed_kw for x in b])[None, :] * data.building_series(schema.SOLAR_PER_KW) / 1000.0
        ),
        action_bound=_frozen(devices.declared_action_bound(ratio)),
    )
