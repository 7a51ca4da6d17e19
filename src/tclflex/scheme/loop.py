"""The closed loop (Algorithm 1), once, for every path that runs buildings under an aggregator on the simulator.

Every hour t of the run: the buildings forecast their no-storage net demand (2T hours) and their thermal loads
(T hours); the aggregator turns the forecasts and the past hours' no-storage demand into the requests DeltaP^(i)
(``Aggregator.plan``); each building solves its QP (Eq. (9)) and acts; the simulator steps; the buildings meter
the hour (kappa's data, Eq. (10)) and the aggregator is told the district load. After each day the loop computes
the day's cost relative to a reference (the RBC over the same hours) and tells the aggregator (its learning).

The loop owns the simulator; the aggregator and the buildings see only what the paper gives them. S scenarios of
the same district run at once (the evolution strategy's rollouts): the buildings' controllers are then S x B
batched QPs, the aggregator plans (S, B, T) requests, and the simulator steps (S, B, 2) tanks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tclflex.aggregator.base import Aggregator, DayOutcome, HourObservation
from tclflex.control.building import BuildingControllers
from tclflex.control.problem import TrackingProblem
from tclflex.core import cost
from tclflex.core.types import BoolArray, FloatArray, IntArray
from tclflex.forecast.base import Forecaster, no_storage_net_kwh
from tclflex.sim import District, step

Progress = Callable[[int, int, float], None]
"""(days done, days in all, the first scenario's score so far) -> None."""


@dataclass
class TimeSplit:
    """Seconds spent in each part of the loop."""

    simulator: float = 0.0
    forecasts: float = 0.0
    aggregator: float = 0.0
    qp: float = 0.0
    learning: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Trace:
    """What happened in a run of S scenarios over N hours of B buildings.

    Attributes:
        district_net_kwh: (S, N) the district's net electricity each hour.
        actions: (S, N, B, 2) the actions applied (fractions of the buildings' believed capacities).
        requested_kwh: (S, N, B) the first hour of each building's request.
        soc_kwh: (S, N, B, 2) the tanks' energy after each hour.
        delivered_kwh: (S, N, B, 2) the energy that went into each tank in the hour (negative: out of it).
        device_electricity_kwh: (S, N, B, 2) the heat pump's and the heater's electricity.
        clipped: (S, N, B, 2) tank-hours in which the simulator clipped the action.
        qp_status: (S, N, B) the QPs' statuses (``control.problem.Status``).
        daily_relative_cost: (S, D) each day's cost relative to the reference on that day (NaN without one).
        score_so_far: (S, D) the run's score x 100 over the hours up to the end of each day (NaN where not kept).
        time_split: seconds per part of the loop.
    """

    district_net_kwh: FloatArray
    actions: FloatArray
    requested_kwh: FloatArray
    soc_kwh: FloatArray
    delivered_kwh: FloatArray
    device_electricity_kwh: FloatArray
    clipped: BoolArray
    qp_status: IntArray
    daily_relative_cost: FloatArray
    score_so_far: FloatArray
    time_split: dict[str, float] = field(default_factory=dict)


def _per_scenario(per_building: FloatArray, n_scenarios: int) -> FloatArray:
    """(B, ...) -> (S x B, ...): the buildings' array repeated for each scenario (itself for one scenario)."""
    if n_scenarios == 1:
        return per_building
    return np.tile(per_building, (n_scenarios,) + (1,) * (per_building.ndim - 1))


def run_closed_loop(
    district: District,
    hours: slice,
    aggregator: Aggregator,
    controllers: BuildingControllers,
    forecaster: Forecaster,
    *,
    n_scenarios: int = 1,
    initial_soc_kwh: FloatArray | None = None,
    known_from_hour: int | None = None,
    reference_net_kwh: FloatArray | None = None,
    before: tuple[float, float] | None = None,
    meter: bool = True,
    score_days: bool = False,
    progress: Progress | None = None,
) -> Trace:
    """Run the closed loop over ``hours`` of the district (see the module docstring).

    Args:
        controllers: the buildings' controllers, S x B of them (scenario-major).
        initial_soc_kwh: (S, B, 2) the tanks' energy at the start (default: empty).
        known_from_hour: the past no-storage demand before this hour is unknown to the aggregator (NaN); default
            the run's first hour.
        reference_net_kwh: (N,) the reference's (the RBC's) district net load over the same hours: the daily
            relative costs (the aggregator's returns) are computed against it.
        before: (district net, reference net) of the hour before the run, for the first day's ramp.
        meter: the buildings meter each hour (their parameter learning and its log).
        score_days: keep the score so far at the end of each day (needs ``reference_net_kwh``).
        progress: called after each day with the first scenario's score so far.
    """
    split = TimeSplit()
    s_count, n_build = n_scenarios, district.n_buildings
    if controllers.n_buildings != s_count * n_build:
        raise ValueError(f"{controllers.n_buildings} controllers for {s_count} scenarios of {n_build} buildings")
    t_h = controllers.config.horizon_h
    start, stop = hours.start, hours.stop
    n = stop - start
    known = start if known_from_hour is None else known_from_hour
    idle_net = no_storage_net_kwh(district.data)  # (H, B): what each building knows its past no-storage load was
    t_out = district.data.weather[:, 0]
    cap = district.capacity_kwh
    keep = 1 - district.loss_per_h
    soc = np.zeros((s_count, n_build, 2)) if initial_soc_kwh is None else np.array(initial_soc_kwh, dtype=np.float64)
    net = np.zeros((s_count, n))
    applied = np.zeros((s_count, n, n_build, 2))
    requested = np.zeros((s_count, n, n_build))
    soc_trace = np.zeros((s_count, n, n_build, 2))
    delivered = np.zeros((s_count, n, n_build, 2))
    electricity = np.zeros((s_count, n, n_build, 2))
    clipped = np.zeros((s_count, n, n_build, 2), dtype=np.bool_)
    status = np.zeros((s_count, n, n_build), dtype=np.int64)
    n_days = -(-n // 24)
    daily = np.full((s_count, n_days), np.nan)
    score_so_far = np.full((s_count, n_days), np.nan)
    for i in range(n):
        t = start + i
        day, hour_of_day = divmod(i, 24)
        c0 = time.perf_counter()
        past_idx = np.arange(t - t_h, t)
        past = np.where((past_idx >= known)[None, :], idle_net[np.clip(past_idx, 0, None)].T, np.nan)
        c1 = time.perf_counter()
        forecast_net = forecaster.net_demand_kwh(t, 2 * t_h)
        loads = forecaster.thermal_loads_kwh(t, t_h)
        t_out_fc = forecaster.outdoor_temperature_c(t, t_h)
        c2 = time.perf_counter()
        soc_before = soc / cap  # (S, B, 2)
        soc_flat = soc_before.reshape(-1, 2)  # (S x B, 2), the controllers' batch
        flexibility = None
        if aggregator.needs_flexibility:
            stored = soc * keep  # what each tank holds after this hour's loss, kWh_th
            cop_now = district.efficiency[t]  # the building's own device model (known to it)
            room = np.minimum(cap - stored, np.maximum(district.headroom_kwh[t], 0.0))
            flexibility = np.where(
                district.has_tank[:, :, None],
                np.stack([room, np.minimum(stored, district.thermal_load_kwh[t])], -1) / cop_now[:, :, None],
                0.0,
            ).sum(axis=-2)  # (S, B, 2): electricity it can add now by charging, shed now by discharging

        def batteries(h: int, t: int = t, soc_flat: FloatArray = soc_flat) -> TrackingProblem:
            return controllers.problem(
                soc_flat,
                np.zeros((controllers.n_buildings, h)),
                _per_scenario(forecaster.thermal_loads_kwh(t, h), s_count),
                np.broadcast_to(forecaster.outdoor_temperature_c(t, h), (controllers.n_buildings, h)),
            )

        def net_forecast(h: int, t: int = t) -> FloatArray:
            return forecaster.net_demand_kwh(t, h)

        observation = HourObservation(
            run_hour=i,
            hour=t,
            clock_hour=int(district.data.hour[t] - 1) % 24,  # the data's hours are 1..24
            past_net_kwh=past,
            forecast_net_kwh=forecast_net,
            soc_fraction=soc_before,
            flexibility_kwh=flexibility,
            virtual_batteries=batteries,
            net_forecast_kwh=net_forecast,
        )
        requests = np.asarray(aggregator.plan(observation)).reshape(s_count * n_build, t_h)
        c3 = time.perf_counter()
        plan = controllers.plan(
            soc_flat,
            requests,
            _per_scenario(loads, s_count),
            np.broadcast_to(t_out_fc, (s_count * n_build, t_h)),
        )
        c4 = time.perf_counter()
        actions = plan.actions.reshape(s_count, n_build, 2)
        result = step(district, soc, actions, t)
        soc = result.soc_kwh
        net[:, i] = result.district_net_kwh
        aggregator.record(result.district_net_kwh)
        applied[:, i] = actions
        requested[:, i] = requests[:, 0].reshape(s_count, n_build)
        soc_trace[:, i] = soc
        delivered[:, i] = np.where(district.has_tank, soc - keep * soc_before * cap, 0.0)
        electricity[:, i] = result.device_electricity_kwh
        clipped[:, i] = result.clipped
        status[:, i] = plan.status.reshape(s_count, n_build)
        c5 = time.perf_counter()
        if meter:
            controllers.record(
                t,
                result.device_electricity_kwh.reshape(-1, 2),
                _per_scenario(district.thermal_load_kwh[t], s_count),
                np.full(s_count * n_build, t_out[t]),
                soc_flat,
                (soc / cap).reshape(-1, 2),
            )
        c6 = time.perf_counter()
        if hour_of_day == 23 or i == n - 1:
            first = day * 24
            if reference_net_kwh is not None:
                ref = reference_net_kwh
                for s in range(s_count):
                    prev: float | None = None
                    prev_ref: float | None = None
                    if day > 0:
                        prev, prev_ref = float(net[s, first - 1]), float(ref[first - 1])
                    elif before is not None:
                        prev, prev_ref = before
                    daily[s, day] = cost.day_relative_cost(net[s, first : i + 1], ref[first : i + 1], prev, prev_ref)
                if score_days or progress is not None:
                    reference_raw = cost.raw_costs(ref[: i + 1])
                    for s in range(s_count):
                        so_far = cost.relative_costs(cost.raw_costs(net[s, : i + 1]), reference_raw)
                        score_so_far[s, day] = 100 * float(cost.score(so_far))
            aggregator.end_of_day(DayOutcome(day, daily[:, day], controllers.parameters))
            if progress is not None:
                progress(day + 1, n_days, float(score_so_far[0, day]))
        c7 = time.perf_counter()
        split.aggregator += (c1 - c0) + (c3 - c2) + (c7 - c6)
        split.forecasts += c2 - c1
        split.qp += c4 - c3
        split.simulator += c5 - c4
        split.learning += c6 - c5
    return Trace(
        district_net_kwh=net,
        actions=applied,
        requested_kwh=requested,
        soc_kwh=soc_trace,
        delivered_kwh=delivered,
        device_electricity_kwh=electricity,
        clipped=clipped,
        qp_status=status,
        daily_relative_cost=daily,
        score_so_far=score_so_far,
        time_split=split.as_dict(),
    )
