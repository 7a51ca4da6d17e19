"""Gymnasium environments over the simulator core: decentralised (one agent per building) and central.

Both step the same compiled core (:func:`tclflex.sim.core.step`) hour by hour and differ only in their
spaces:

* :class:`DecentralisedEnv`: actions a ``Tuple`` of float32 ``Box`` es, one per building, as long as that
  building has tanks (cooling first, then hot water), as in the release; observations a ``Tuple`` of the
  release's 27 states per building (``OBSERVATION_NAMES``).
* :class:`CentralEnv`: one flat ``Box`` over all tanks (16 in the 2020 zones); observations one ``Box``:
  the 20 shared calendar and weather states once, then the 7 building states of every building, as the
  release's central agent sees them.

Action bounds are the release's declared ones (min(1, 1/capacity ratio)); actions are passed on unchanged
and only the physical clipping applies. The hour's observation holds that hour's data row and the states of
charge (fractions 0..1) entering it; after the last hour, the data row is the next one (the last row of the
data if the period ends there). A building without a hot-water tank reports a hot-water state of charge of 0.

Reward (the 2020 release's): price = max(0, 0.01 * sum_b e_b), r_b = min(0, -price * e_b). The
reward returned is sum_b r_b; ``info["building_rewards"]`` holds the (B,) r_b for per-building learners.
At the end of the episode ``info["cost"]`` is the :class:`~tclflex.sim.evaluate.Evaluation` of the episode.
``step`` does no file I/O.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from tclflex.core.errors import ActionsError, ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import schema
from tclflex.data.protocol import default_hours
from tclflex.sim.core import step
from tclflex.sim.district import District
from tclflex.sim.evaluate import rbc_raw_costs, score_district_net

_WEATHER_NAMES = ("t_out", "rh_out", "diffuse_solar_rad", "direct_solar_rad")
#: The 20 states shared by all buildings, in the release's order.
SHARED_OBSERVATION_NAMES: tuple[str, ...] = (
    "month",
    "day",
    "hour",
    "daylight_savings_status",
    *(n + s for n in _WEATHER_NAMES for s in ("", "_pred_6h", "_pred_12h", "_pred_24h")),
)
#: The 7 states of each building, in the release's order.
BUILDING_OBSERVATION_NAMES: tuple[str, ...] = (
    "t_in",
    "avg_unmet_setpoint",
    "rh_in",
    "non_shiftable_load",
    "solar_gen",
    "cooling_storage_soc",
    "dhw_storage_soc",
)
#: A building's 27 states in a decentralised observation.
OBSERVATION_NAMES: tuple[str, ...] = SHARED_OBSERVATION_NAMES + BUILDING_OBSERVATION_NAMES
_PRICE_PER_KWH = 0.01


def _weather_column_order() -> list[int]:
    order = []
    for base in (schema.OUTDOOR_TEMPERATURE, schema.OUTDOOR_HUMIDITY, schema.DIFFUSE_SOLAR, schema.DIRECT_SOLAR):
        order.append(schema.WEATHER_COLUMNS.index(base))
        order += [schema.WEATHER_COLUMNS.index(f"{lead}h Prediction {base}") for lead in (6, 12, 24)]
    return order


def reward_2020(building_net_kwh: FloatArray) -> FloatArray:
    """(..., B) building net electricity -> (..., B) the release's rewards r_b = min(0, -price * e_b)."""
    price = np.maximum(0.0, _PRICE_PER_KWH * building_net_kwh.sum(axis=-1, keepdims=True))
    return np.asarray(np.minimum(0.0, -price * building_net_kwh), dtype=np.float64)


class _DistrictEnv(gym.Env[Any, Any]):
    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - the Gymnasium convention

    def __init__(self, district: District, hours: slice | None = None) -> None:
        super().__init__()
        self.district = district
        self.hours = default_hours(district.n_hours) if hours is None else hours
        start, stop, stride = self.hours.indices(district.n_hours)
        if stride != 1 or stop - start < 2 or self.hours.start != start or self.hours.stop != stop:
            raise ConfigError(f"hours must be a contiguous slice of at least 2 of {district.n_hours} hours")
        self.render_mode = None
        data = district.data
        shared = np.column_stack(
            [data.month, data.day_type, data.hour, data.daylight_savings, data.weather[:, _weather_column_order()]]
        ).astype(np.float64)  # (H, 20)
        building = np.stack(
            [
                data.building_series(schema.INDOOR_TEMPERATURE),
                data.building_series(schema.UNMET_SETPOINT),
                data.building_series(schema.INDOOR_HUMIDITY),
                district.non_shiftable_kwh,
                district.pv_kwh,
            ],
            axis=-1,
        )  # (H, B, 5)
        self._shared = shared
        self._building = building
        b = district.n_buildings
        self._shared_low = shared.min(axis=0).astype(np.float32)
        self._shared_high = shared.max(axis=0).astype(np.float32)
        self._building_low = np.concatenate([building.min(axis=0), np.zeros((b, 2))], axis=1).astype(np.float32)
        self._building_high = np.concatenate([building.max(axis=0), np.ones((b, 2))], axis=1).astype(np.float32)
        self._tank_index = [np.flatnonzero(district.has_tank[i]) for i in range(b)]
        self._rbc_raw = rbc_raw_costs(district, self.hours)
        self._t = self.hours.start
        self._soc = np.zeros((1, b, 2))
        self._net: list[float] = []
        self._actions: list[FloatArray] = []

    @property
    def episode_actions(self) -> FloatArray:
        """(n, B, 2) the tank actions of the episode so far, as the simulator received them."""
        return np.array(self._actions).reshape(-1, self.district.n_buildings, 2)

    # -- the part that differs between the two classes -------------------------------------------------
    def _to_tank_actions(self, action: Any) -> FloatArray:
        raise NotImplementedError

    def _observation(self, shared: FloatArray, building: FloatArray) -> Any:
        raise NotImplementedError

    # -- the common loop -------------------------------------------------------------------------------
    def _observe(self) -> Any:
        row = min(self._t, self.district.n_hours - 1)
        soc_fraction = self._soc[0] / self.district.capacity_kwh
        soc_fraction[~self.district.has_tank] = 0.0
        building = np.concatenate([self._building[row], soc_fraction], axis=1)
        return self._observation(self._shared[row].astype(np.float32), building.astype(np.float32))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = self.hours.start
        self._soc = np.zeros((1, self.district.n_buildings, 2))
        self._net = []
        self._actions = []
        return self._observe(), {"hour": self._t}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._t >= self.hours.stop:
            raise ActionsError("the episode is over: call reset()")
        tank_actions = self._to_tank_actions(action)
        self._actions.append(tank_actions)
        result = step(self.district, self._soc, tank_actions[None], self._t)
        self._soc = result.soc_kwh
        rewards = reward_2020(result.building_net_kwh[0])
        self._net.append(float(result.district_net_kwh[0]))
        info: dict[str, Any] = {
            "hour": self._t,
            "district_net_kwh": float(result.district_net_kwh[0]),
            "building_net_kwh": result.building_net_kwh[0],
            "building_rewards": rewards,
            "clipped": result.clipped[0],
        }
        self._t += 1
        terminated = self._t >= self.hours.stop
        if terminated:
            info["cost"] = score_district_net(
                np.array(self._net), self._rbc_raw, zone=self.district.name, protocol="custom"
            )
        return self._observe(), float(rewards.sum()), terminated, False, info


def _action_box(bound: NDArray[np.float32]) -> spaces.Box:
    return spaces.Box(low=-bound, high=bound, dtype=np.float32)


class DecentralisedEnv(_DistrictEnv):
    """One agent per building: Tuple action and observation spaces (see the module docstring)."""

    def __init__(self, district: District, hours: slice | None = None) -> None:
        super().__init__(district, hours)
        self.action_space = spaces.Tuple(
            [_action_box(district.action_bound[i, idx]) for i, idx in enumerate(self._tank_index)]
        )
        self.observation_space = spaces.Tuple(
            [
                spaces.Box(
                    low=np.concatenate([self._shared_low, self._building_low[i]]),
                    high=np.concatenate([self._shared_high, self._building_high[i]]),
                    dtype=np.float32,
                )
                for i in range(district.n_buildings)
            ]
        )

    def _to_tank_actions(self, action: Any) -> FloatArray:
        if len(action) != self.district.n_buildings:
            raise ActionsError(f"expected {self.district.n_buildings} building actions, got {len(action)}")
        out = np.zeros((self.district.n_buildings, 2))
        for i, (a, idx) in enumerate(zip(action, self._tank_index, strict=True)):
            arr = np.asarray(a, dtype=np.float64).reshape(-1)
            if arr.shape != idx.shape or not np.isfinite(arr).all():
                raise ActionsError(f"building {i + 1} needs {idx.size} finite action(s), got {a!r}")
            out[i, idx] = arr
        return out

    def _observation(self, shared: FloatArray, building: FloatArray) -> Any:
        return tuple(np.concatenate([shared, building[i]]) for i in range(building.shape[0]))


class CentralEnv(_DistrictEnv):
    """One agent for the district: flat Box action and observation spaces (see the module docstring)."""

    def __init__(self, district: District, hours: slice | None = None) -> None:
        super().__init__(district, hours)
        mask = district.has_tank
        self._mask = mask
        self.action_space = _action_box(district.action_bound[mask])
        self.observation_space = spaces.Box(
            low=np.concatenate([self._shared_low, self._building_low.reshape(-1)]),
            high=np.concatenate([self._shared_high, self._building_high.reshape(-1)]),
            dtype=np.float32,
        )

    def _to_tank_actions(self, action: Any) -> FloatArray:
        arr = np.asarray(action, dtype=np.float64).reshape(-1)
        if arr.shape != (int(self._mask.sum()),) or not np.isfinite(arr).all():
            raise ActionsError(f"expected {int(self._mask.sum())} finite tank actions, got shape {np.shape(action)}")
        out = np.zeros((self.district.n_buildings, 2))
        out[self._mask] = arr
        return out

    def _observation(self, shared: FloatArray, building: FloatArray) -> Any:
        return np.concatenate([shared, building.reshape(-1)])


def _district_for(zone: int, protocol: str, hours: str | None, data: str | None) -> tuple[District, slice]:
    from tclflex.data import load_folder, load_zone
    from tclflex.sim.evaluate import protocol_period

    return protocol_period(load_folder(data) if data is not None else load_zone(zone), protocol, hours)


def make_decentralised_env(
    zone: int = 1, protocol: str = "full-year", hours: str | None = None, data: str | None = None
) -> DecentralisedEnv:
    """``gymnasium.make("tclflex/CityLearn2020-v0", zone=1, protocol="test-split")``: one agent per building on a
    bundled zone (or the district folder ``data``), the protocol's period or ``hours`` (``START:END``)."""
    return DecentralisedEnv(*_district_for(zone, protocol, hours, data))


def make_central_env(
    zone: int = 1, protocol: str = "full-year", hours: str | None = None, data: str | None = None
) -> CentralEnv:
    """``gymnasium.make("tclflex/CityLearn2020Central-v0", ...)``: one agent for the district (arguments as
    :func:`make_decentralised_env`)."""
    return CentralEnv(*_district_for(zone, protocol, hours, data))
