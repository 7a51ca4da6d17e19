"""The receding-horizon LP on many windows against CVXPY (random tank states and metered histories, a first
planned hour below the last metered one, windows across the load-factor blocks of a run longer than 730 hours),
and its fallback to the filter when HiGHS does not solve, through the closed loop."""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import numpy as np
import pytest

from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.lp import quiet_highs
from tclflex.aggregator.mpc import CostReference, MpcAggregator, RecedingHorizonPlanner
from tclflex.aggregator.policy import PolicyLayout, initial_theta
from tclflex.baselines import rbc_actions
from tclflex.core import cost
from tclflex.data import load_zone
from tclflex.forecast.base import OracleForecaster, no_storage_net_kwh
from tclflex.scheme.loop import LocalBuildings, run_closed_loop
from tclflex.scheme.offline_es import training_district
from tclflex.scheme.tracking import controllers_for
from tclflex.sim import build_district, simulate

WINDOW = 36
N_RUN = 1000  # two load-factor blocks: hours 0-729 and 730-999


@pytest.fixture(scope="module")
def zone1() -> tuple[Any, CostReference]:
    data = load_zone(1)
    train = training_district(data)
    rbc = simulate(train, rbc_actions(train.data.hour, train.n_buildings)).district_net_kwh[0]
    return build_district(data), CostReference.from_rbc_load(rbc)


def _batteries(district: Any, soc: np.ndarray, hour: int) -> tuple[Any, np.ndarray]:
    controllers = controllers_for(district, learn=False)
    fc = OracleForecaster(district.data)
    b = district.n_buildings
    vb = controllers.problem(soc, np.zeros((b, WINDOW)), fc.thermal_loads_kwh(hour, WINDOW),
                             np.broadcast_to(fc.outdoor_temperature_c(hour, WINDOW), (b, WINDOW)))  # fmt: skip
    return vb, fc.net_demand_kwh(hour, WINDOW).sum(axis=0)


def _objective(e: Any, xs: Any, vb: Any, tanks: list[tuple[int, int]], idle: np.ndarray, realised: np.ndarray,
               i: int, ref: CostReference, worth_at_end: Any = None) -> Any:  # fmt: skip
    """The module docstring's window cost, written out: ramping from the last metered hour, net consumption, each
    day's and the year's peak over their peaks so far, each load-factor block's linearised term, less the stored
    energy's worth (``worth_at_end``, in kWh of electricity, else each tank's at its mean 1 / eta)."""
    run_hours = i + np.arange(WINDOW)
    days, blocks = run_hours // cost.DAY_HOURS, run_hours // cost.LOAD_FACTOR_BLOCK_HOURS
    n_days, n_blocks = -(-N_RUN // 24), -(-N_RUN // cost.LOAD_FACTOR_BLOCK_HOURS)
    ramps = cp.hstack([e[0] - realised[-1], e[1:] - e[:-1]])
    obj = cp.sum(cp.abs(ramps)) / (ref.ramping_per_h * N_RUN) + cp.sum(cp.pos(e)) / (ref.consumption_per_h * N_RUN)
    for d in np.unique(days):
        seen = realised[d * 24 : i]
        peak = cp.max(e[np.flatnonzero(days == d)])
        obj += (cp.maximum(peak, seen.max()) if seen.size else peak) / (n_days * ref.daily_peak)
    obj += cp.maximum(cp.max(e), realised.max()) / ref.peak
    for blk in np.unique(blocks):
        start = blk * cost.LOAD_FACTOR_BLOCK_HOURS
        length = min(cost.LOAD_FACTOR_BLOCK_HOURS, N_RUN - start)
        seen, ahead = realised[start:i], idle[blocks == blk]
        max0 = max(seen.max() if seen.size else -np.inf, ahead.max())
        mean0 = np.concatenate([seen, ahead]).mean()
        if max0 <= 0:  # a block whose load so far and forecast never exceed 0: no load factor to linearise
            continue
        in_block = np.flatnonzero(blocks == blk)
        peak = cp.max(e[in_block])
        peak = cp.maximum(peak, seen.max()) if seen.size else peak
        obj += (-cp.sum(e[in_block]) / (max0 * length) + max(mean0, 0.0) / max0**2 * peak) / (
            n_blocks * ref.one_minus_load_factor
        )
    if worth_at_end is None:
        worth = np.array([np.mean(1.0 / vb.efficiency[b, :, k]) for b, k in tanks])
        worth_at_end = cp.sum(cp.multiply(worth, xs[:, -1]))
    return obj - worth_at_end / (ref.consumption_per_h * N_RUN)


CASES = [  # (run hour, seed, the last metered hour's excess over the first planned hour's no-storage demand, history)
    (700, 1, 0.0, "walk"), (712, 2, 60.0, "walk"), (729, 3, -40.0, "walk"), (745, 4, 80.0, "walk"),
    (30, 5, 50.0, "walk"), (30, 6, 0.0, "low"), (745, 7, 0.0, "low"), (720, 8, 0.0, "negative"),
    (720, 9, 0.0, "small"), (720, 10, 0.0, "zero"), (745, 11, 0.0, "high"), (719, 12, 30.0, "walk"),
]  # fmt: skip
# (719: a window from a day's last hour, over a load-factor block's end)
# "walk": a random walk around the forecast's mean; "low": far below the forecasts, so that the peaks' terms are the
# plan's own; "negative": the first block's metered hours and its forecast hours below 0 (its load-factor term is
# left out) and the second block's as forecast; "small": the same with the first block's maximum 0.5 kWh (its term
# kept, but not its peak's: the block's mean is negative); "zero": its maximum exactly 0 (left out); "high": above
# every forecast hour, so that the block's maximum so far is the linearisation's.


@pytest.mark.parametrize(("i", "seed", "jump", "history"), CASES)
def test_window_optimum_matches_cvxpy(
    zone1: tuple[Any, CostReference], i: int, seed: int, jump: float, history: str
) -> None:
    """The plan reaches CVXPY's optimum of the module docstring's cost written out, and the LP's optimal value is
    that optimum (every coefficient of the cost counts, not only where the optimum lies)."""
    district, ref = zone1
    rng = np.random.default_rng(seed)
    soc = rng.uniform(0.0, 1.0, (district.n_buildings, 2))
    hour = 4000 + 7 * seed  # the loads and weather of a summer window
    vb, idle = _batteries(district, soc, hour)
    realised = idle.mean() + np.cumsum(4 * rng.standard_normal(i)) * 0.3
    realised[-1] = idle[0] + jump
    if history == "low":
        realised = 0.3 * idle.min() + rng.uniform(0.0, 1.0, i)
    elif history == "high":
        realised = idle.max() + 30.0 + rng.uniform(0.0, 5.0, i)
    elif history in ("negative", "small", "zero"):
        realised = -5.0 - rng.uniform(0.0, 10.0, i)
        first = cost.LOAD_FACTOR_BLOCK_HOURS - i  # the window's hours in the first block
        idle = idle.copy()
        idle[:first] = -5.0 - np.abs(idle[:first])
        if history != "negative":
            idle[first - 1] = 0.5 if history == "small" else 0.0
    planner = RecedingHorizonPlanner(N_RUN, ref, warm_start=False)
    for e in realised:
        planner.record(e)
    u = planner.plan(i, vb, idle)
    assert u is not None
    tanks = [(b, k) for b in range(district.n_buildings) for k in range(2) if vb.has_tank[b, k]]
    xs = cp.Variable((len(tanks), WINDOW))
    constraints, e = [], idle.astype(object)
    for j, (b, k) in enumerate(tanks):
        uj = xs[j] - vb.decay[b, k] * cp.hstack([vb.x0_kwh[b, k], xs[j, :-1]])
        constraints += [xs[j] >= 0, xs[j] <= vb.capacity_kwh[b, k], uj >= vb.u_low_kwh[b, :, k],
                        uj <= np.maximum(vb.u_high_kwh[b, :, k], 0.0)]  # fmt: skip
        e = e + cp.multiply(1.0 / vb.efficiency[b, :, k], uj)
    e = cp.hstack([e[h] for h in range(WINDOW)])
    objective = _objective(e, xs, vb, tanks, idle, realised, i, ref)
    problem = cp.Problem(cp.Minimize(objective * N_RUN), constraints)
    problem.solve(solver=cp.CLARABEL)
    plan = np.zeros((len(tanks), WINDOW))
    for j, (b, k) in enumerate(tanks):
        x_now = vb.x0_kwh[b, k]
        for h in range(WINDOW):
            x_now = vb.decay[b, k] * x_now + u[b, h, k]
            plan[j, h] = x_now
    xs.value = plan
    assert float(objective.value) == pytest.approx(float(problem.value) / N_RUN, rel=1e-5, abs=1e-8)
    assert planner.objective == pytest.approx(float(problem.value) / N_RUN, rel=1e-5, abs=1e-8)


@pytest.mark.parametrize(("i", "seed", "jump"), [(712, 2, 60.0), (745, 4, 80.0)])
def test_window_with_pooled_tanks_matches_cvxpy(zone1: tuple[Any, CostReference], i: int, seed: int,
                                                jump: float) -> None:  # fmt: skip
    """With ``tank_hours`` 12, the LP's optimum is CVXPY's of the window written out tank by tank for 12 hours and
    then one storage per slot (cooling, hot water): the sum of its tanks' capacities and bounds, their
    capacity-weighted decay and inverse efficiency, starting from the sum of their states at hour 11, and worth
    their capacity-weighted worth at the end. The plan's first 12 hours are the tanks' own, the rest the pool's
    shared by capacity."""
    district, ref = zone1
    rng = np.random.default_rng(seed)
    soc = rng.uniform(0.0, 1.0, (district.n_buildings, 2))
    vb, idle = _batteries(district, soc, 4000 + 7 * seed)
    realised = idle.mean() + np.cumsum(4 * rng.standard_normal(i)) * 0.3
    realised[-1] = idle[0] + jump
    planner = RecedingHorizonPlanner(N_RUN, ref, warm_start=False, tank_hours=12)
    for e in realised:
        planner.record(e)
    u = planner.plan(i, vb, idle)
    assert u is not None and u.shape == (district.n_buildings, WINDOW, 2)
    t, n_tail = 12, WINDOW - 12
    tanks = [(b, k) for b in range(district.n_buildings) for k in range(2) if vb.has_tank[b, k]]
    xs, pooled = cp.Variable((len(tanks), t)), cp.Variable((2, n_tail))
    constraints, e = [], idle.astype(object)
    worth_at_end = 0.0
    for slot in (0, 1):
        members = [(j, b) for j, (b, k) in enumerate(tanks) if k == slot]
        cap = np.array([vb.capacity_kwh[b, slot] for _, b in members])
        w = cap / cap.sum()
        a = float(sum(wj * vb.decay[b, slot] for wj, (_, b) in zip(w, members, strict=True)))
        inv_eta = sum(wj / vb.efficiency[b, t:, slot] for wj, (_, b) in zip(w, members, strict=True))
        lo = sum(vb.u_low_kwh[b, t:, slot] for _, b in members)
        hi = sum(np.maximum(vb.u_high_kwh[b, t:, slot], 0.0) for _, b in members)
        start = sum(xs[j, -1] for j, _ in members)
        big_u = pooled[slot] - a * cp.hstack([start, pooled[slot, :-1]])
        constraints += [pooled[slot] >= 0, pooled[slot] <= cap.sum(), big_u >= lo, big_u <= hi]
        e = e + cp.hstack([np.zeros(t), cp.multiply(inv_eta, big_u)])
        worth = sum(wj * np.mean(1.0 / vb.efficiency[b, :, slot]) for wj, (_, b) in zip(w, members, strict=True))
        worth_at_end = worth_at_end + worth * pooled[slot, -1]
    for j, (b, k) in enumerate(tanks):
        uj = xs[j] - vb.decay[b, k] * cp.hstack([vb.x0_kwh[b, k], xs[j, :-1]])
        constraints += [xs[j] >= 0, xs[j] <= vb.capacity_kwh[b, k], uj >= vb.u_low_kwh[b, :t, k],
                        uj <= np.maximum(vb.u_high_kwh[b, :t, k], 0.0)]  # fmt: skip
        e = e + cp.hstack([cp.multiply(1.0 / vb.efficiency[b, :t, k], uj), np.zeros(n_tail)])
    e = cp.hstack([e[h] for h in range(WINDOW)])
    objective = _objective(e, xs, vb, tanks, idle, realised, i, ref, worth_at_end)
    problem = cp.Problem(cp.Minimize(objective * N_RUN), constraints)
    problem.solve(solver=cp.CLARABEL)
    assert planner.objective == pytest.approx(float(problem.value) / N_RUN, rel=1e-5, abs=1e-8)
    plan = np.zeros((len(tanks), t))
    plan_pooled = np.zeros((2, n_tail))
    for j, (b, k) in enumerate(tanks):
        x_now = vb.x0_kwh[b, k]
        for h in range(t):
            x_now = vb.decay[b, k] * x_now + u[b, h, k]
            plan[j, h] = x_now
    for slot in (0, 1):
        members = [(j, b) for j, (b, k) in enumerate(tanks) if k == slot]
        cap = np.array([vb.capacity_kwh[b, slot] for _, b in members])
        a = float(sum(c / cap.sum() * vb.decay[b, slot] for c, (_, b) in zip(cap, members, strict=True)))
        x_now = plan[[j for j, _ in members], -1].sum()
        for h in range(n_tail):
            big_u = sum(u[b, t + h, slot] for _, b in members)
            np.testing.assert_allclose([u[b, t + h, slot] for _, b in members], cap / cap.sum() * big_u, atol=1e-9)
            x_now = a * x_now + big_u
            plan_pooled[slot, h] = x_now
    xs.value, pooled.value = plan, plan_pooled
    assert float(objective.value) == pytest.approx(float(problem.value) / N_RUN, rel=1e-5, abs=1e-8)


@pytest.mark.parametrize("pooled", [False, True])
def test_a_failing_lp_falls_back_to_the_filter(zone1: tuple[Any, CostReference], pooled: bool) -> None:
    """HiGHS stopped at once (an iteration limit of 0) every hour: the loop runs the fallback filter's requests,
    and the district's load is the filter's own run's, hour for hour; the same with the batteries pooled (one
    building a group), whose failed plan is not expanded."""
    district, ref = zone1
    hours = slice(4344, 4392)
    n = hours.stop - hours.start
    layout = PolicyLayout(12, district.n_buildings)
    net = no_storage_net_kwh(district.data)
    theta = initial_theta(layout, net[district.data.month % 2 == 1])
    rbc = simulate(district, rbc_actions(district.data.hour[hours], district.n_buildings), start=hours.start)

    def run(aggregator: Any) -> np.ndarray:
        buildings = LocalBuildings(district, controllers_for(district, learn=False), OracleForecaster(district.data),
                                   hours)  # fmt: skip
        return run_closed_loop(buildings, hours, aggregator, reference_net_kwh=rbc.district_net_kwh[0]).district_net_kwh

    planner = RecedingHorizonPlanner(n, ref, warm_start=True)
    planner._highs = quiet_highs()  # the planner's solver, set up to stop before any iteration
    planner._highs.setOptionValue("simplex_iteration_limit", 0)
    fallback = FilterAggregator(layout, theta, None, np.random.default_rng(0), flexibility=True)
    groups = np.arange(district.n_buildings) if pooled else None
    mpc = MpcAggregator(planner, fallback, 24, "oracle", groups=groups)
    fallen = run(mpc)
    alone = run(FilterAggregator(layout, theta, None, np.random.default_rng(0), flexibility=True))
    assert planner.failures == n
    np.testing.assert_array_equal(fallen, alone)


def test_the_aggregator_plans_its_groups_pooled(zone1: tuple[Any, CostReference]) -> None:
    """With groups, the aggregator's requests are the plan of the batteries pooled by group (``pool_batteries``),
    expanded to the tanks: by hand at the first hour, and not the plan of the tanks one by one."""
    from tclflex.aggregator.mpc import pool_batteries

    district, ref = zone1
    hours = slice(4344, 4356)
    n_b = district.n_buildings
    layout = PolicyLayout(12, n_b)
    theta = initial_theta(layout, no_storage_net_kwh(district.data)[district.data.month % 2 == 1])
    rbc = simulate(district, rbc_actions(district.data.hour[hours], n_b), start=hours.start)
    first: dict[str, Any] = {}

    class First(MpcAggregator):
        def plan(self, observation: Any) -> Any:
            requests = super().plan(observation)
            first.setdefault("pooled" if self.groups is not None else "alone", (observation, requests))
            return requests

    groups = np.array([0, 1] * (n_b // 2) + [0] * (n_b % 2))  # two groups, their buildings interleaved
    for g in (None, groups):
        fallback = FilterAggregator(layout, theta, None, np.random.default_rng(0), flexibility=True)
        mpc = First(RecedingHorizonPlanner(hours.stop - hours.start, ref), fallback, 24, "oracle", groups=g)
        buildings = LocalBuildings(district, controllers_for(district, learn=False), OracleForecaster(district.data),
                                   hours)  # fmt: skip
        run_closed_loop(buildings, hours, mpc, reference_net_kwh=rbc.district_net_kwh[0])
    observation, requests = first["pooled"]
    batteries = observation.virtual_batteries(24)
    pooled = pool_batteries(batteries, groups)
    u_pool = RecedingHorizonPlanner(hours.stop - hours.start, ref).plan(
        0, pooled.batteries, observation.net_forecast_kwh(24).sum(axis=0)
    )
    assert u_pool is not None
    t_h = observation.district_past_net_kwh.shape[0]
    by_hand = (pooled.expand(u_pool)[:, :t_h] / batteries.efficiency[:, :t_h]).sum(axis=2)[None]
    np.testing.assert_allclose(requests, by_hand, rtol=1e-9, atol=1e-9)
    assert not np.allclose(first["alone"][1], by_hand, atol=1e-3)


def test_a_closed_loop_run_past_one_load_factor_block() -> None:
    """770 hours of zone 1 (two load-factor blocks), oracle forecasts, buildings that know their models: every
    hourly LP solves and the pass lands within a point and a half of the perfect-foresight bound of those hours."""
    from tclflex.baselines.oracle import perfect_foresight
    from tclflex.scheme import run_scheme, training_net_demand
    from tclflex.scheme.config import load_config
    from tclflex.sim.evaluate import protocol_period

    data = load_zone(1)
    district, hours = protocol_period(data, "full-year", "0:770")
    config = load_config("mpc_weekly_true_parameters").replace(forecaster="oracle")
    training = training_net_demand(no_storage_net_kwh(data), data.month)
    run = run_scheme(district, hours, config, 0, training, training_data=data)
    bound = perfect_foresight(district, hours).evaluation.score
    assert run.lp_failures == 0
    assert bound - 0.05 <= run.evaluation.score <= bound + 1.5, (run.evaluation.score, bound)
