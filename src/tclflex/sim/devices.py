"""Device physics of the 2020 CityLearn buildings: heat-pump COP, electric heater, autosizing, tank sizes.

Everything here is a pure function of arrays (the 2020 CityLearn release's device models).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tclflex.core.physics import carnot_cop
from tclflex.core.types import FloatArray

#: Smallest tank capacity [kWh] (the release's guard against dividing by zero).
MIN_CAPACITY_KWH = 1e-5


def cooling_cop(
    outdoor_temperature_c: FloatArray, technical_efficiency: FloatArray, t_target_cooling_c: FloatArray
) -> FloatArray:
    """Hourly cooling COP of air-to-water heat pumps, (H,) x (B,) -> (H, B) (see ``physics.carnot_cop``)."""
    t_out = np.asarray(outdoor_temperature_c, dtype=np.float64)[:, None]
    eta = np.asarray(technical_efficiency, dtype=np.float64)[None, :]
    target = np.asarray(t_target_cooling_c, dtype=np.float64)[None, :]
    return np.ascontiguousarray(carnot_cop(t_out, eta, target))


def autosize_nominal_power_kw(thermal_load_kwh: FloatArray, efficiency: FloatArray) -> FloatArray:
    """Nominal electric power that meets the peak hour: max_t load(t) / efficiency(t), (H, B) -> (B,)."""
    return np.asarray((thermal_load_kwh / efficiency).max(axis=0), dtype=np.float64)


def tank_capacity_kwh(thermal_load_kwh: FloatArray, capacity_ratio: FloatArray) -> FloatArray:
    """Tank capacity = ratio * the peak hourly load over the data, at least 1e-5 kWh, (H, B) x (B,) -> (B,)."""
    cap = thermal_load_kwh.max(axis=0) * np.asarray(capacity_ratio, dtype=np.float64)
    return np.where(cap <= MIN_CAPACITY_KWH, MIN_CAPACITY_KWH, cap)


def declared_action_bound(capacity_ratio: FloatArray) -> NDArray[np.float32]:
    """The release's declared action bound min(1, 1/ratio) (1 for a ratio of 0), as float32 values.

    These bounds are for RL agents' action spaces; the simulator never clips to them.
    """
    ratio = np.asarray(capacity_ratio, dtype=np.float64)
    with np.errstate(divide="ignore"):
        bound = np.where(ratio > 1e-9, np.minimum(1.0 / ratio, 1.0), 1.0)
    return bound.astype(np.float32)
