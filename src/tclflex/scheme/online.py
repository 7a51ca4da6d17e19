"""The paper's distributed control scheme in closed loop, online over one pass (Algorithm 1).

Every hour t: each building forecasts its no-storage net demand (2T hours) and its thermal loads (T hours);
the aggregator turns the forecasts and the past hours' no-storage demand into the commands DeltaP^(i)
(Eqs. (1a)-(1c)); each building solves its QP (Eq. (9)) and acts; the simulator steps. Once a day the buildings
update kappa (Eq. (10)) and the aggregator is told the day's return F_d; every N days the evolution strategy
moves theta (Eq. (2)). The parts are resolved from the configuration once (``scheme.parts``) and run by the one
closed loop (``scheme.loop.run_closed_loop``), which computes F_d against the RBC over the same day (the RBC's
trajectory over the pass is simulated beforehand: it does not depend on the scheme).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator.base import AggregatorContext
from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.mpc import MpcAggregator
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData
from tclflex.forecast.registry import make_forecaster
from tclflex.scheme.config import RunConfig
from tclflex.scheme.loop import LocalBuildings, Progress, TimeSplit, run_closed_loop
from tclflex.scheme.parts import building_controllers, make_aggregator
from tclflex.scheme.tracking import true_parameters
from tclflex.sim import District, simulate
from tclflex.sim.evaluate import Evaluation, rbc_raw_costs, score_district_net
from tclflex.sim.policies import rbc_actions

__all__ = ["Progress", "SchemeRun", "TimeSplit", "run_scheme", "training_net_demand"]


@dataclass(frozen=True)
class SchemeRun:
    """The outcome of one online pass.

    Attributes:
        evaluation: the pass's score against the RBC over the same hours (``tclflex evaluate``'s code).
        district_net_kwh: (N,) district net electricity.
        daily_relative_cost: (D,) each day's cost relative to the RBC on that day (the return is its negative).
        score_so_far: (D,) the pass's score (x 100) over the hours up to the end of each day.
        theta: the aggregator's final policy (unperturbed).
        policy_by_day: (D, P) its policy after each day's learning (the filter's; None for the other aggregators).
        omega: the final filter taps; phi: the final apportioning (on the simplex).
        parameter_error: (D', 7) mean relative error of kappa at each daily update (buildings that have it).
        clipped_energy_share: share of the tank energy asked for that the physics did not deliver.
        clipped_tank_hours: share of tank-hours with any clipping.
        time_split: seconds per part of the loop.
        lp_failures: with the ``mpc`` aggregator, the hours whose LP did not solve (their requests were the
            flexibility filter's); lp_simplex_iterations: its LPs' simplex iterations over the pass (0 without it).
        actions: (N, B, 2) the actions applied (fractions of capacity; replayed through ``simulate`` they give
            ``district_net_kwh`` again).
    """

    evaluation: Evaluation
    district_net_kwh: FloatArray
    daily_relative_cost: FloatArray
    score_so_far: FloatArray
    theta: FloatArray
    omega: FloatArray
    phi: FloatArray
    parameter_error: FloatArray
    clipped_energy_share: float
    clipped_tank_hours: float
    actions: FloatArray
    time_split: dict[str, float] = field(default_factory=dict)
    lp_failures: int = 0
    lp_simplex_iterations: int = 0
    policy_by_day: FloatArray | None = None


def training_net_demand(full_data_net_kwh: FloatArray, month: NDArray[np.int64]) -> FloatArray:
    """(H_odd, B) the no-storage net demand of the odd (training) months."""
    return np.asarray(full_data_net_kwh[month % 2 == 1])


def _mean(values: FloatArray) -> float:
    """The mean, NaN for no values (a district without tanks), without numpy's warning."""
    return float(np.mean(values)) if np.size(values) else float("nan")


def run_scheme(
    district: District,
    hours: slice,
    config: RunConfig,
    seed: int,
    training_net_kwh: FloatArray,
    *,
    protocol: str = "full-year",
    progress: Progress | None = None,
    training_data: DistrictData | None = None,
) -> SchemeRun:
    """One online pass of the scheme over ``hours`` of the district (see the module docstring).

    ``training_data`` (the zone's full data) is needed for ``config.es_same_day_offline`` (its odd months make the
    offline district) and for the ``mpc`` aggregator (its cost reference is the RBC on the training months).
    """
    n_build = district.n_buildings
    n = hours.stop - hours.start
    seeds = np.random.SeedSequence(seed).spawn(2)
    kappa_rng, es_rng = (np.random.default_rng(s) for s in seeds)
    truth = true_parameters(district)
    controllers = building_controllers(district, config.buildings, config.horizon_h, truth, kappa_rng)
    context = AggregatorContext(n_build, config.horizon_h, n, 1, training_net_kwh)
    forecaster = make_forecaster(config.forecaster, district.data, training_data, weights=config.forecast_weights)
    rbc_net = simulate(district, rbc_actions(district.data.hour[hours], n_build), start=hours.start).district_net_kwh[0]
    aggregator = make_aggregator(
        config, context, es_rng, controllers.config, training_data, district=district, hours=hours,
        forecaster=forecaster, reference_net_kwh=rbc_net, initial_parameters=controllers.parameters,
    )  # fmt: skip
    buildings = LocalBuildings(district, controllers, forecaster, hours)
    trace = run_closed_loop(buildings, hours, aggregator, reference_net_kwh=rbc_net, score_days=True, progress=progress)
    net = trace.district_net_kwh[0]
    evaluation = score_district_net(net, rbc_raw_costs(district, hours), zone=district.name, protocol=protocol)
    has = np.column_stack([np.ones((n_build, 4), dtype=bool), np.repeat(district.has_tank[:, 1:], 3, axis=1)])
    errors = np.array(
        [
            [_mean(np.abs(e.parameters[:, j] / truth.values[:, j] - 1)[has[:, j]]) for j in range(7)]
            for e in controllers.log
        ]
    ).reshape(-1, 7)
    applied = trace.actions[0]
    cap = district.capacity_kwh
    asked = np.where(district.has_tank, applied * cap, 0.0)  # the tank energy asked for, kWh
    asked_total = np.abs(asked).sum()
    missed = float(np.abs(asked - trace.delivered_kwh[0]).sum() / asked_total) if asked_total > 0 else 0.0
    policy = aggregator.fallback if isinstance(aggregator, MpcAggregator) else aggregator
    planner = aggregator.planner if isinstance(aggregator, MpcAggregator) else None
    layout = policy.layout if isinstance(policy, FilterAggregator) else None
    theta = policy.theta if isinstance(policy, FilterAggregator) else np.zeros(0)
    return SchemeRun(
        evaluation=evaluation,
        district_net_kwh=net,
        daily_relative_cost=trace.daily_relative_cost[0],
        score_so_far=trace.score_so_far[0],
        theta=theta,
        omega=layout.omega(theta) if layout is not None else np.zeros(0),
        phi=layout.phi(theta) if layout is not None else np.zeros(0),
        parameter_error=errors,
        clipped_energy_share=missed,
        clipped_tank_hours=_mean(trace.clipped[0][:, district.has_tank]) if district.has_tank.any() else 0.0,
        time_split=trace.time_split,
        actions=applied,
        lp_failures=planner.failures if planner is not None else 0,
        lp_simplex_iterations=planner.simplex_iterations if planner is not None else 0,
        policy_by_day=trace.policy_by_day,
    )
