"""The closed loop (Algorithm 1), once, for every path that runs buildings under an aggregator on the simulator.

Every hour t of the run: the buildings forecast their no-storage net demand (2T hours) and their thermal loads
(T hours); the aggregator turns the forecasts and the past hours' no-storage demand into the requests DeltaP^(i)
(``Aggregator.plan``); each building solves its QP (Eq. (9)) and acts; the simulator steps; the buildings meter
the hour (kappa's data, Eq. (10)) and the aggregator is told the district load. After each day the loop computes
the day's cost relative to a reference (the RBC over the same hours) and tells the aggregator (its learning).

The buildings, their controllers and the simulator form the building layer (``BuildingLayer``): the aggregator
sees them only through its observation and its requests. ``LocalBuildings`` holds a district in this process;
``tclflex.scale`` holds a large one split into shards on worker processes or Ray actors, and runs this same loop.
S scenarios of the same district run at once (the evolution strategy's rollouts): the buildings' controllers are
then S x B batched QPs, the aggregator plans (S, B, T) requests (or the district's shift and the buildings' shares,
``Apportioned``), and the simulator steps (S, B, 2) tanks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from tclflex.aggregator.base import Aggregator, Apportioned, DayOutcome, HourObservation, Requests
from tclflex.aggregator.policy import apportion
from tclflex.control.building import BuildingControllers
from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import TrackingProblem
from tclflex.core import cost
from tclflex.core.errors import ConfigError, NumericalError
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
    building_layer: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def _per_scenario(per_building: FloatArray, n_scenarios: int) -> FloatArray:
    """(B, ...) -> (S x B, ...): the buildings' array repeated for each scenario (itself for one scenario)."""
    if n_scenarios == 1:
        return per_building
    return np.tile(per_building, (n_scenarios,) + (1,) * (per_building.ndim - 1))


def _check_finite(values: FloatArray, hour: int, what: str, n_buildings: int) -> None:
    """NumericalError naming the hour, the quantity and the first building where ``values`` (rows scenario-major,
    S x B) are not finite."""
    if not np.isfinite(values).all():
        row = int(np.flatnonzero(~np.isfinite(values).reshape(values.shape[0], -1).all(axis=1))[0])
        raise NumericalError(f"hour {hour}: {what} are not finite (building {row % n_buildings + 1}, first of them); "
                             "the pass is stopped")  # fmt: skip


def expand_requests(requests: Requests, flexibility_kwh: FloatArray | None) -> FloatArray:
    """(S, B, T) requests from what ``Aggregator.plan`` returned (Eq. (1c) multiplied out where factored)."""
    if not isinstance(requests, Apportioned):
        return np.asarray(requests)
    if requests.by_flexibility and flexibility_kwh is None:
        raise ConfigError("requests apportioned by flexibility need an aggregator with needs_flexibility = True")
    flex = flexibility_kwh if requests.by_flexibility else None
    rows = [
        apportion(requests.share[s], requests.shift_kwh[s], flex[s] if flex is not None else None)
        for s in range(requests.shift_kwh.shape[0])
    ]
    return np.stack(rows)


class HourResult(NamedTuple):
    """What the building layer answers after an hour: (S,) the district's metered net electricity, and the
    reference's (the RBC's) over the same hour where the layer simulates one alongside (else None)."""

    district_net_kwh: FloatArray
    reference_net_kwh: float | None = None


class BuildingLayer(Protocol):
    """The buildings of S scenarios of a district and their physics, as the loop drives them: each hour it is
    asked for the aggregator's observation, then given the requests; it plans (the QPs), acts, steps the
    simulator, meters the hour (parameter learning) and answers the district's net load. ``LocalBuildings`` holds
    a district in this process; ``tclflex.scale`` holds one split into shards on worker processes or Ray actors."""

    n_scenarios: int
    n_buildings: int
    horizon_h: int

    def observe(self, run_hour: int, hour: int, flexibility: bool) -> HourObservation: ...

    def act(self, hour: int, requests: Requests) -> HourResult: ...

    @property
    def parameters(self) -> ModelParameters:
        """The buildings' current kappa (S x B rows, scenario-major)."""
        ...


@dataclass(frozen=True)
class BuildingTrace:
    """What happened in each building of a :class:`LocalBuildings` run (S scenarios, N hours, B buildings).

    Attributes:
        actions: (S, N, B, 2) the actions applied (fractions of the buildings' believed capacities).
        requested_kwh: (S, N, B) the first hour of each building's request.
        soc_kwh: (S, N, B, 2) the tanks' energy after each hour.
        delivered_kwh: (S, N, B, 2) the energy that went into each tank in the hour (negative: out of it).
        device_electricity_kwh: (S, N, B, 2) the heat pump's and the heater's electricity.
        clipped: (S, N, B, 2) tank-hours in which the simulator clipped the action.
        qp_status: (S, N, B) the QPs' statuses (``control.problem.Status``).
        parameters_by_day: (D, S x B, 7) the buildings' kappa at the end of each day (their learning).
    """

    actions: FloatArray
    requested_kwh: FloatArray
    soc_kwh: FloatArray
    delivered_kwh: FloatArray
    device_electricity_kwh: FloatArray
    clipped: BoolArray
    qp_status: IntArray
    parameters_by_day: FloatArray


class LocalBuildings:
    """The building layer of a district in this process: S x B controllers (scenario-major), the forecaster, the
    simulator, and a :class:`BuildingTrace` of every hour.

    Args:
        hours: the run's hours (the trace's length).
        initial_soc_kwh: (S, B, 2) the tanks' energy at the start (default: empty).
        known_from_hour: the past no-storage demand before this hour is unknown to the aggregator (NaN); default
            the run's first hour.
        meter: the buildings meter each hour (their parameter learning and its log).
    """

    def __init__(
        self,
        district: District,
        controllers: BuildingControllers,
        forecaster: Forecaster,
        hours: slice,
        *,
        n_scenarios: int = 1,
        initial_soc_kwh: FloatArray | None = None,
        known_from_hour: int | None = None,
        meter: bool = True,
    ) -> None:
        s_count, n_build = n_scenarios, district.n_buildings
        if controllers.n_buildings != s_count * n_build:
            raise ValueError(f"{controllers.n_buildings} controllers for {s_count} scenarios of {n_build} buildings")
        self.district, self.controllers, self.forecaster = district, controllers, forecaster
        self.n_scenarios, self.n_buildings = s_count, n_build
        self.horizon_h = controllers.config.horizon_h
        self.meter = meter
        self.start, self.stop = hours.start, hours.stop
        n = hours.stop - hours.start
        self.known = hours.start if known_from_hour is None else known_from_hour
        self.idle_net = no_storage_net_kwh(district.data)  # (H, B): what each building knows its past load was
        self.t_out = district.data.weather[:, 0]
        self.keep = 1 - district.loss_per_h
        self.soc = (
            np.zeros((s_count, n_build, 2)) if initial_soc_kwh is None else np.array(initial_soc_kwh, dtype=np.float64)
        )
        self.split = TimeSplit()
        shape = (s_count, n, n_build)
        self._trace = BuildingTrace(
            actions=np.zeros((*shape, 2)),
            requested_kwh=np.zeros(shape),
            soc_kwh=np.zeros((*shape, 2)),
            delivered_kwh=np.zeros((*shape, 2)),
            device_electricity_kwh=np.zeros((*shape, 2)),
            clipped=np.zeros((*shape, 2), dtype=np.bool_),
            qp_status=np.zeros(shape, dtype=np.int64),
            parameters_by_day=np.zeros((-(-n // 24), s_count * n_build, 7)),
        )
        self._hour: tuple[FloatArray, FloatArray, FloatArray, FloatArray | None] | None = None

    @property
    def parameters(self) -> ModelParameters:
        return self.controllers.parameters

    @property
    def trace(self) -> BuildingTrace:
        return self._trace

    def observe(self, run_hour: int, hour: int, flexibility: bool) -> HourObservation:
        t, t_h, s_count, district = hour, self.horizon_h, self.n_scenarios, self.district
        c0 = time.perf_counter()
        past_idx = np.arange(t - t_h, t)
        past = np.where((past_idx >= self.known)[None, :], self.idle_net[np.clip(past_idx, 0, None)].T, np.nan)
        c1 = time.perf_counter()
        forecaster = self.forecaster
        forecast_net = forecaster.net_demand_kwh(t, 2 * t_h)
        loads = forecaster.thermal_loads_kwh(t, t_h)
        t_out_fc = forecaster.outdoor_temperature_c(t, t_h)
        c2 = time.perf_counter()
        cap = district.capacity_kwh
        soc_before = self.soc / cap  # (S, B, 2)
        soc_flat = soc_before.reshape(-1, 2)  # (S x B, 2), the controllers' batch
        flex = None
        if flexibility:
            stored = self.soc * self.keep  # what each tank holds after this hour's loss, kWh_th
            cop_now = district.efficiency[t]  # the building's own device model (known to it)
            room = np.minimum(cap - stored, np.maximum(district.headroom_kwh[t], 0.0))
            flex = np.where(
                district.has_tank[:, :, None],
                np.stack([room, np.minimum(stored, district.thermal_load_kwh[t])], -1) / cop_now[:, :, None],
                0.0,
            ).sum(axis=-2)  # (S, B, 2): electricity it can add now by charging, shed now by discharging
        controllers = self.controllers

        def batteries(h: int) -> TrackingProblem:
            return controllers.problem(
                soc_flat,
                np.zeros((controllers.n_buildings, h)),
                _per_scenario(forecaster.thermal_loads_kwh(t, h), s_count),
                np.broadcast_to(forecaster.outdoor_temperature_c(t, h), (controllers.n_buildings, h)),
            )

        def net_forecast(h: int) -> FloatArray:
            return forecaster.net_demand_kwh(t, h)

        self._hour = (soc_flat, loads, t_out_fc, flex)
        self.split.aggregator += c1 - c0
        self.split.forecasts += c2 - c1
        return HourObservation(
            run_hour,
            t,
            int(district.data.hour[t] - 1) % 24,  # the data's hours are 1..24
            past_net_kwh=past,
            forecast_net_kwh=forecast_net,
            soc_fraction=soc_before,
            flexibility_kwh=flex,
            virtual_batteries=batteries,
            net_forecast_kwh=net_forecast,
        )

    def act(self, hour: int, requests: Requests) -> HourResult:
        if self._hour is None:
            raise ValueError(f"act({hour}) must follow observe({hour})")
        soc_flat, loads, t_out_fc, flex = self._hour
        self._hour = None
        t, s_count, n_build, district = hour, self.n_scenarios, self.n_buildings, self.district
        i = t - self.start
        c0 = time.perf_counter()
        request = expand_requests(requests, flex).reshape(s_count * n_build, self.horizon_h)
        _check_finite(request, t, "the aggregator's requests", n_build)
        c1 = time.perf_counter()
        plan = self.controllers.plan(
            soc_flat,
            request,
            _per_scenario(loads, s_count),
            np.broadcast_to(t_out_fc, (s_count * n_build, self.horizon_h)),
        )
        c2 = time.perf_counter()
        actions = plan.actions.reshape(s_count, n_build, 2)
        _check_finite(plan.actions, t, "the buildings' actions (their QPs)", n_build)
        result = step(district, self.soc, actions, t)
        cap = district.capacity_kwh
        self.soc = result.soc_kwh
        tr = self._trace
        tr.actions[:, i] = actions
        tr.requested_kwh[:, i] = request[:, 0].reshape(s_count, n_build)
        tr.soc_kwh[:, i] = self.soc
        tr.delivered_kwh[:, i] = np.where(
            district.has_tank, self.soc - self.keep * soc_flat.reshape(s_count, n_build, 2) * cap, 0.0
        )
        tr.device_electricity_kwh[:, i] = result.device_electricity_kwh
        tr.clipped[:, i] = result.clipped
        tr.qp_status[:, i] = plan.status.reshape(s_count, n_build)
        c3 = time.perf_counter()
        if self.meter:
            self.controllers.record(
                t,
                result.device_electricity_kwh.reshape(-1, 2),
                _per_scenario(district.thermal_load_kwh[t], s_count),
                np.full(s_count * n_build, self.t_out[t]),
                soc_flat,
                (self.soc / cap).reshape(-1, 2),
            )
        if i % 24 == 23 or t == self.stop - 1:
            tr.parameters_by_day[i // 24] = self.controllers.parameters.values
        c4 = time.perf_counter()
        self.split.aggregator += c1 - c0
        self.split.qp += c2 - c1
        self.split.simulator += c3 - c2
        self.split.learning += c4 - c3
        return HourResult(np.asarray(result.district_net_kwh))


@dataclass(frozen=True)
class Trace:
    """What happened in a run of S scenarios over N hours.

    Attributes:
        district_net_kwh: (S, N) the district's net electricity each hour.
        reference_net_kwh: (N,) the reference's (the RBC's) over the same hours, where there is one (else None).
        daily_relative_cost: (S, D) each day's cost relative to the reference on that day (NaN without one).
        score_so_far: (S, D) the run's score x 100 over the hours up to the end of each day (NaN where not kept).
        policy_by_day: (D, P) the aggregator's policy theta after each day's learning, for an aggregator that has
            one (a ``theta`` attribute: the filter with its ES); else None.
        buildings: what happened in each building, where the layer keeps it (``LocalBuildings``, with the
            buildings' kappa after each day); else None.
        time_split: seconds per part of the loop.
    """

    district_net_kwh: FloatArray
    reference_net_kwh: FloatArray | None
    daily_relative_cost: FloatArray
    score_so_far: FloatArray
    policy_by_day: FloatArray | None = None
    buildings: BuildingTrace | None = None
    time_split: dict[str, float] = field(default_factory=dict)

    def _local(self) -> BuildingTrace:
        if self.buildings is None:
            raise ValueError("this run's building layer kept no per-building trace")
        return self.buildings

    @property
    def actions(self) -> FloatArray:
        return self._local().actions

    @property
    def requested_kwh(self) -> FloatArray:
        return self._local().requested_kwh

    @property
    def soc_kwh(self) -> FloatArray:
        return self._local().soc_kwh

    @property
    def delivered_kwh(self) -> FloatArray:
        return self._local().delivered_kwh

    @property
    def device_electricity_kwh(self) -> FloatArray:
        return self._local().device_electricity_kwh

    @property
    def clipped(self) -> BoolArray:
        return self._local().clipped

    @property
    def qp_status(self) -> IntArray:
        return self._local().qp_status


def run_closed_loop(
    buildings: BuildingLayer,
    hours: slice,
    aggregator: Aggregator,
    *,
    reference_net_kwh: FloatArray | None = None,
    before: tuple[float, float] | None = None,
    score_days: bool = False,
    progress: Progress | None = None,
    on_hour: Callable[[int], None] | None = None,
) -> Trace:
    """Run the closed loop over ``hours`` (see the module docstring).

    Args:
        buildings: the building layer (``LocalBuildings``, or a sharded district of ``tclflex.scale``).
        reference_net_kwh: (N,) the reference's (the RBC's) district net load over the same hours: the daily
            relative costs (the aggregator's returns) are computed against it. Where None, the reference is the
            one the building layer simulates alongside (``HourResult.reference_net_kwh``), if any.
        before: (district net, reference net) of the hour before the run, for the first day's ramp.
        score_days: keep the score so far at the end of each day (needs a reference).
        progress: called after each day with the first scenario's score so far.
        on_hour: called with the run hour's index before each hour (a test's hook, e.g. to kill a worker).
    """
    split = TimeSplit()
    s_count = buildings.n_scenarios
    start, stop = hours.start, hours.stop
    n = stop - start
    net = np.zeros((s_count, n))
    ref: FloatArray | None = None if reference_net_kwh is None else np.asarray(reference_net_kwh, dtype=np.float64)
    own_ref = np.full(n, np.nan)
    n_days = -(-n // 24)
    daily = np.full((s_count, n_days), np.nan)
    score_so_far = np.full((s_count, n_days), np.nan)
    policy_by_day: list[FloatArray] = []
    for i in range(n):
        t = start + i
        day, hour_of_day = divmod(i, 24)
        if on_hour is not None:
            on_hour(i)
        observation = buildings.observe(i, t, aggregator.needs_flexibility)
        c0 = time.perf_counter()
        requests = aggregator.plan(observation)
        c1 = time.perf_counter()
        result = buildings.act(t, requests)
        c2 = time.perf_counter()
        net[:, i] = result.district_net_kwh
        if result.reference_net_kwh is not None:
            own_ref[i] = result.reference_net_kwh
        aggregator.record(result.district_net_kwh)
        if hour_of_day == 23 or i == n - 1:
            if ref is None and result.reference_net_kwh is not None:
                ref = own_ref
            first = day * 24
            if ref is not None:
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
            aggregator.end_of_day(DayOutcome(day, daily[:, day], lambda: buildings.parameters))
            theta = getattr(aggregator, "theta", None)
            if theta is not None:  # an aggregator that learns a policy vector: its value after each day
                policy_by_day.append(np.array(theta, dtype=np.float64))
            if progress is not None:
                progress(day + 1, n_days, float(score_so_far[0, day]))
        c3 = time.perf_counter()
        split.aggregator += (c1 - c0) + (c3 - c2)
        split.building_layer += c2 - c1
    local = buildings if isinstance(buildings, LocalBuildings) else None
    times = split.as_dict()
    if local is not None:  # the layer's own parts, in place of its total
        times.pop("building_layer")
        for key, value in local.split.as_dict().items():
            if key != "building_layer":
                times[key] += value
    return Trace(
        district_net_kwh=net,
        reference_net_kwh=ref,
        daily_relative_cost=daily,
        score_so_far=score_so_far,
        policy_by_day=np.stack(policy_by_day) if len(policy_by_day) == n_days else None,
        buildings=local.trace if local is not None else None,
        time_split=times,
    )
