"""Closed loops that tie the building controllers to the simulator, hour by hour.

The simulator side (this module) owns the district and hands each building only its own observation; the
controllers never touch the simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator.base import DayOutcome, HourObservation
from tclflex.control.building import BuildingControllers, ControllerConfig, LearningLogEntry
from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import TrackingProblem, TrackingSolution
from tclflex.control.qp import Solver, get_solver
from tclflex.core.types import FloatArray
from tclflex.forecast.base import Forecaster, OracleForecaster, window
from tclflex.scheme.loop import LocalBuildings, run_closed_loop
from tclflex.sim import District

RequestSource = Callable[[int, int], FloatArray]
"""(hour, horizon) -> (B, T) the electricity shift asked of each building over the horizon."""


def true_parameters(district: District) -> ModelParameters:
    """kappa as the simulator knows it (for initialising the controllers around the truth)."""
    b = district.data.buildings
    return ModelParameters(
        np.array(
            [
                [
                    x.heat_pump_technical_efficiency,
                    x.heat_pump_t_target_cooling_c,
                    district.capacity_kwh[i, 0],
                    x.cooling_tank_loss_per_h,
                    x.heater_efficiency,
                    district.capacity_kwh[i, 1],
                    x.dhw_tank_loss_per_h,
                ]
                for i, x in enumerate(b)
            ]
        )
    )


def controllers_for(
    district: District, parameters: ModelParameters | None = None, *, solve: Solver | None = None, **config: object
) -> BuildingControllers:
    """Controllers for every building of the district: rated powers and tank layout as the buildings know them
    (``solve``: a QP solver in place of the configured one)."""
    return BuildingControllers(
        rated_power_kw=np.array(district.nominal_power_kw),
        has_tank=np.array(district.has_tank),
        initial_parameters=parameters if parameters is not None else true_parameters(district),
        config=ControllerConfig(**config),  # type: ignore[arg-type]
        solve=solve,
    )


@dataclass(frozen=True)
class TrackingRun:
    """What happened when the buildings followed given requests.

    Attributes:
        district_net_kwh: (N,) district net electricity.
        requested_kwh: (N, B) the first hour of each request.
        shifted_kwh: (N, B) the electricity each building's storage actually shifted (device electricity
            with storage minus without).
        clipped: (N, B, 2) tank-hours in which the simulator clipped the action sent.
        asked_kwh: (N, B, 2) the energy each action asked of its tank (action x the true capacity).
        delivered_kwh: (N, B, 2) the energy that went into the tank (negative: out of it).
        status: (N, B) the QP statuses.
        soc_kwh: (N, B, 2) tank energy after each hour.
        learning_log: the controllers' parameter updates.
    """

    district_net_kwh: FloatArray
    requested_kwh: FloatArray
    shifted_kwh: FloatArray
    clipped: NDArray[np.bool_]
    asked_kwh: FloatArray
    delivered_kwh: FloatArray
    status: NDArray[np.int64]
    soc_kwh: FloatArray
    learning_log: list[LearningLogEntry]

    @property
    def tracking_error_kwh(self) -> FloatArray:
        """(N, B) realised minus requested shift."""
        return self.shifted_kwh - self.requested_kwh

    def clipped_action_share(self, hours: slice = slice(None), rel: float = 0.01, abs_kwh: float = 0.01) -> float:
        """Share of the tank-hours over ``hours`` whose delivered energy missed the asked one by more than
        ``rel`` of it and ``abs_kwh`` (tanks that exist; the asked energy nonzero)."""
        asked = self.asked_kwh[hours]
        miss = np.abs(asked - self.delivered_kwh[hours])
        counted = np.abs(asked) > 0
        n = int(counted.sum())
        return float(((miss > rel * np.abs(asked)) & (miss > abs_kwh) & counted).sum() / n) if n else 0.0

    def clipped_energy_share(self, hours: slice = slice(None)) -> float:
        """Of the tank energy the actions asked for, the share the physics did not deliver, over ``hours``."""
        asked = np.abs(self.asked_kwh[hours]).sum()
        return float(np.abs(self.asked_kwh[hours] - self.delivered_kwh[hours]).sum() / asked) if asked > 0 else 0.0


class RequestSourceAggregator:
    """A fixed request source as an aggregator (it does not learn)."""

    needs_flexibility = False

    def __init__(self, requests: RequestSource, horizon_h: int) -> None:
        self.requests = requests
        self.horizon_h = horizon_h

    def plan(self, observation: HourObservation) -> FloatArray:
        return np.asarray(self.requests(observation.hour, self.horizon_h))[None]

    def record(self, district_net_kwh: FloatArray) -> None:
        pass

    def end_of_day(self, outcome: DayOutcome) -> None:
        pass


def track_requests(
    district: District,
    controllers: BuildingControllers,
    requests: RequestSource,
    forecaster: Forecaster,
    hours: slice,
) -> TrackingRun:
    """Run the building controllers over ``hours``, each following its request, re-planning every hour."""
    source = RequestSourceAggregator(requests, controllers.config.horizon_h)
    trace = run_closed_loop(LocalBuildings(district, controllers, forecaster, hours), hours, source)
    idle = district.no_storage_electricity_kwh()[hours]
    asked = np.where(district.has_tank, trace.actions[0] * district.capacity_kwh, 0.0)
    return TrackingRun(
        district_net_kwh=trace.district_net_kwh[0],
        requested_kwh=trace.requested_kwh[0],
        shifted_kwh=(trace.device_electricity_kwh[0] - idle).sum(axis=-1),
        clipped=trace.clipped[0] & district.has_tank,
        asked_kwh=asked,
        delivered_kwh=trace.delivered_kwh[0],
        status=trace.qp_status[0],
        soc_kwh=trace.soc_kwh[0],
        learning_log=list(controllers.log),
    )


def moving_average_requests(district: District, taps: int = 25) -> RequestSource:
    """The paper's initial aggregator policy with oracle forecasts (Eqs. (1a)-(1c)), as a request source.

    DeltaP_t = (the mean of the no-storage aggregate over t-12 .. t+12, truncated at the data's ends) minus
    the aggregate at t, apportioned in proportion to each building's positive no-storage net demand. The
    learnable aggregator with its evolution strategy is :mod:`tclflex.aggregator`; this fixed version serves
    to record realistic QP instances and to test the building layer on its own.
    """
    idle = district.no_storage_electricity_kwh().sum(axis=-1) + district.non_shiftable_kwh - district.pv_kwh
    total = idle.sum(axis=1)
    half = taps // 2
    phi = np.clip(idle, 0, None).sum(axis=0)
    phi = phi / phi.sum()
    csum = np.concatenate([[0.0], np.cumsum(total)])

    def requests(hour: int, horizon: int) -> FloatArray:
        t = np.arange(hour, hour + horizon)
        lo = np.clip(t - half, 0, len(total))
        hi = np.clip(t + half + 1, 0, len(total))
        delta = (csum[hi] - csum[lo]) / np.maximum(hi - lo, 1) - window(total, hour, horizon)
        return np.asarray(phi[:, None] * delta[None, :])

    return requests


def record_qp_instances(district: District, hours: slice, requests: RequestSource | None = None) -> TrackingProblem:
    """Every (building, hour) QP the controllers solve over ``hours`` (oracle forecasts, true parameters),
    following ``requests`` (default: the moving-average aggregator), as one batch."""
    recorded: list[TrackingProblem] = []
    solve_fast = get_solver(ControllerConfig().solver)

    def recording(problem: TrackingProblem) -> TrackingSolution:
        recorded.append(problem)
        return solve_fast(problem)

    controllers = controllers_for(district, learn=False, solve=recording)
    source = requests if requests is not None else moving_average_requests(district)
    track_requests(district, controllers, source, OracleForecaster(district.data), hours)
    names = ("request_kwh", "efficiency", "u_low_kwh", "u_high_kwh", "x0_kwh", "capacity_kwh", "decay", "has_tank")
    fields = {name: np.concatenate([getattr(p, name) for p in recorded]) for name in names}
    return TrackingProblem(**fields, eps=recorded[0].eps)
