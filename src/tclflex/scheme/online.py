"""The paper's distributed control scheme in closed loop, online over one pass (Algorithm 1).

Every hour t: each building forecasts its no-storage net demand (2T hours) and its thermal loads (T hours);
the aggregator turns the forecasts and the past hours' no-storage demand into the commands DeltaP^(i)
(Eqs. (1a)-(1c)); each building solves its QP (Eq. (9)) and acts; the simulator steps. Once a day the buildings
update kappa (Eq. (10)) and the aggregator is told the day's return F_d; every N days the evolution strategy
moves theta (Eq. (2)). The loop (this module) owns the simulator and computes F_d against the RBC over the
same day (the RBC's trajectory over the pass is simulated beforehand: it does not depend on the scheme); the
aggregator and the buildings see only what the paper gives them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator import es
from tclflex.aggregator.policy import PolicyLayout, initial_theta, plan_requests
from tclflex.control.building import ControllerConfig
from tclflex.control.parameters import AdagradConfig, ModelParameters
from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.forecast.registry import make_forecaster
from tclflex.scheme.config import RunConfig
from tclflex.scheme.offline_es import SameDayRollouts, training_district
from tclflex.scheme.tracking import controllers_for, true_parameters
from tclflex.sim import District, simulate, step
from tclflex.sim.evaluate import Evaluation, rbc_raw_costs, score_district_net
from tclflex.sim.policies import rbc_actions

Progress = Callable[[int, int, float], None]
"""(days done, days in all, score so far) -> None."""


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
class SchemeRun:
    """The outcome of one online pass.

    Attributes:
        evaluation: the pass's score against the RBC over the same hours (``tclflex evaluate``'s code).
        district_net_kwh: (N,) district net electricity.
        daily_relative_cost: (D,) each day's cost relative to the RBC on that day (the return is its negative).
        score_so_far: (D,) the pass's score (x 100) over the hours up to the end of each day.
        theta: the aggregator's final policy (unperturbed).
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


def training_net_demand(full_data_net_kwh: FloatArray, month: NDArray[np.int64]) -> FloatArray:
    """(H_odd, B) the no-storage net demand of the odd (training) months."""
    return np.asarray(full_data_net_kwh[month % 2 == 1])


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

    ``training_data`` (the zone's full data) is needed for ``config.es_same_day_offline``: its odd months make
    the offline district.
    """
    split = TimeSplit()
    t_h = config.horizon_h
    n_build = district.n_buildings
    start, stop = hours.start, hours.stop
    n = stop - start
    seeds = np.random.SeedSequence(seed).spawn(2)
    kappa_rng, es_rng = (np.random.default_rng(s) for s in seeds)
    truth = true_parameters(district)
    spread = config.buildings.parameter_spread
    initial = ModelParameters.perturbed(truth.values, kappa_rng, spread) if spread > 0 else truth
    controllers = controllers_for(
        district,
        initial,
        horizon_h=t_h,
        eps=config.buildings.qp_eps,
        solver=config.buildings.qp_solver,
        learn=config.buildings.learn_parameters,
        adagrad=AdagradConfig(learning_rate=config.buildings.pem_learning_rate),
    )
    assert isinstance(controllers.config, ControllerConfig)
    layout = PolicyLayout(t_h, n_build, hourly_gain=config.hourly_gain)
    state = es.init(initial_theta(layout, training_net_kwh))
    offline: SameDayRollouts | None = None
    if config.es_same_day_offline and config.apportion != "fixed":
        raise ConfigError("es_same_day_offline rollouts use the paper's fixed apportioning only")
    if config.es_enabled and config.es_same_day_offline:
        if training_data is None:
            raise ConfigError("es_same_day_offline needs the zone's full data (training_data)")
        offline = SameDayRollouts(
            training_district(training_data), config.forecaster, training_data, layout, controllers.config, config.es
        )
    forecaster = make_forecaster(config.forecaster, district.data, training_data)
    planner = None
    if config.aggregator == "mpc":
        from tclflex.aggregator.mpc import CostReference, RecedingHorizonPlanner

        if training_data is None:
            raise ConfigError("the mpc aggregator needs the zone's full data (training_data) for its cost reference")
        train = training_district(training_data)
        rbc_train = simulate(train, rbc_actions(train.data.hour, n_build)).district_net_kwh[0]
        planner = RecedingHorizonPlanner(n, CostReference.from_rbc_load(rbc_train), config.mpc_warm_start)
    idle_net = no_storage_net_kwh(district.data)  # (H, B): what each building knows its past no-storage load was
    t_out = district.data.weather[:, 0]
    rbc_net = simulate(district, rbc_actions(district.data.hour[hours], n_build), start=start).district_net_kwh[0]
    cap = district.capacity_kwh
    keep = 1 - district.loss_per_h
    soc = np.zeros((1, n_build, 2))
    net = np.zeros(n)
    applied = np.zeros((n, n_build, 2))
    delivered = np.zeros((n, n_build, 2))
    clipped = np.zeros((n, n_build, 2), dtype=np.bool_)
    n_days = -(-n // 24)
    daily = np.zeros(n_days)
    score_so_far = np.full(n_days, np.nan)
    record_scores = True
    theta_day, eps_day = state.theta, np.zeros_like(state.theta)
    for i in range(n):
        t = start + i
        day, hour_of_day = divmod(i, 24)
        c0 = time.perf_counter()
        if hour_of_day == 0:
            online_noise = config.es_enabled and offline is None
            theta_day, eps_day = es.ask(state, config.es, es_rng) if online_noise else (state.theta, eps_day)
        past_idx = np.arange(t - t_h, t)
        past = np.where((past_idx >= start)[None, :], idle_net[np.clip(past_idx, 0, None)].T, np.nan)
        c1 = time.perf_counter()
        forecast_net = forecaster.net_demand_kwh(t, 2 * t_h)
        loads = forecaster.thermal_loads_kwh(t, t_h)
        t_out_fc = np.broadcast_to(forecaster.outdoor_temperature_c(t, t_h), (n_build, t_h))
        c2 = time.perf_counter()
        flexibility = None
        if config.apportion == "flexibility" or planner is not None:  # the mpc's fallback is flexibility-weighted
            stored = soc[0] * keep  # what each tank holds after this hour's loss, kWh_th
            cop_now = district.efficiency[t]  # the building's own device model (known to it)
            room = np.minimum(cap - stored, np.maximum(district.headroom_kwh[t], 0.0))
            flexibility = np.where(
                district.has_tank[:, :, None],
                np.stack([room, np.minimum(stored, district.thermal_load_kwh[t])], -1) / cop_now[:, :, None],
                0.0,
            ).sum(axis=1)  # (B, 2): electricity it can add now by charging, shed now by discharging
        soc_before = soc[0] / cap
        u_plan = None
        if planner is not None:
            h_mpc = config.mpc_horizon_h
            batteries = controllers.problem(
                soc_before,
                np.zeros((n_build, h_mpc)),
                forecaster.thermal_loads_kwh(t, h_mpc),
                np.broadcast_to(forecaster.outdoor_temperature_c(t, h_mpc), (n_build, h_mpc)),
            )
            idle_forecast = forecaster.net_demand_kwh(t, h_mpc).sum(axis=0)
            if not np.isfinite(idle_forecast).all():
                raise ConfigError(f"the mpc aggregator needs {h_mpc} h of net-demand forecasts; {config.forecaster} "
                                  "has fewer (use seq2seq+yesterday or seq2seq+weekly)")  # fmt: skip
            u_plan = planner.plan(i, batteries, idle_forecast)
        if u_plan is not None:  # the LP planned this hour (else the filter, also the fallback)
            requests = (u_plan[:, :t_h] / batteries.efficiency[:, :t_h]).sum(axis=2)
        else:
            hour_now = int(district.data.hour[t] - 1) % 24  # the data's hours are 1..24
            requests = plan_requests(layout, theta_day, past, forecast_net, flexibility, hour_of_day=hour_now)
        c3 = time.perf_counter()
        plan = controllers.plan(soc_before, requests, loads, t_out_fc)
        c4 = time.perf_counter()
        result = step(district, soc, plan.actions[None], t)
        applied[i] = plan.actions
        soc = result.soc_kwh
        net[i] = result.district_net_kwh[0]
        if planner is not None:
            planner.record(net[i])
        delivered[i] = np.where(district.has_tank, soc[0] - keep * soc_before * cap, 0.0)
        clipped[i] = result.clipped[0]
        c5 = time.perf_counter()
        controllers.record(
            t, result.device_electricity_kwh[0], district.thermal_load_kwh[t], np.full(n_build, t_out[t]),
            soc_before, soc[0] / cap,
        )  # fmt: skip
        c6 = time.perf_counter()
        if hour_of_day == 23 or i == n - 1:
            first = day * 24
            prev, prev_rbc = (net[first - 1], rbc_net[first - 1]) if day > 0 else (None, None)
            daily[day] = cost.day_relative_cost(net[first : i + 1], rbc_net[first : i + 1], prev, prev_rbc)
            if offline is not None:
                state, _ = offline.evaluate_day(state, es_rng, controllers.parameters)
            elif config.es_enabled:
                state = es.tell(state, config.es, eps_day, -daily[day])
            if progress is not None or record_scores:
                so_far = cost.relative_costs(cost.raw_costs(net[: i + 1]), cost.raw_costs(rbc_net[: i + 1]))
                score_so_far[day] = 100 * float(cost.score(so_far))
                if progress is not None:
                    progress(day + 1, n_days, score_so_far[day])
        c7 = time.perf_counter()
        split.aggregator += (c1 - c0) + (c3 - c2) + (c7 - c6)
        split.forecasts += c2 - c1
        split.qp += c4 - c3
        split.simulator += c5 - c4
        split.learning += c6 - c5
    evaluation = score_district_net(net, rbc_raw_costs(district, hours), zone=district.name, protocol=protocol)
    has = np.column_stack([np.ones((n_build, 4), dtype=bool), np.repeat(district.has_tank[:, 1:], 3, axis=1)])
    errors = np.array(
        [
            [np.abs(e.parameters[:, j] / truth.values[:, j] - 1)[has[:, j]].mean() for j in range(7)]
            for e in controllers.log
        ]
    ).reshape(-1, 7)
    asked = np.where(district.has_tank, applied * cap, 0.0)  # the tank energy asked for, kWh
    asked_total = np.abs(asked).sum()
    return SchemeRun(
        evaluation=evaluation,
        district_net_kwh=net,
        daily_relative_cost=daily,
        score_so_far=score_so_far,
        theta=state.theta,
        omega=layout.omega(state.theta),
        phi=layout.phi(state.theta),
        parameter_error=errors,
        clipped_energy_share=float(np.abs(asked - delivered).sum() / asked_total) if asked_total > 0 else 0.0,
        clipped_tank_hours=float(clipped[:, district.has_tank].mean()),
        time_split=split.as_dict(),
        actions=applied,
        lp_failures=planner.failures if planner is not None else 0,
        lp_simplex_iterations=planner.simplex_iterations if planner is not None else 0,
    )
