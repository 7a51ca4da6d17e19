"""The receding-horizon LP aggregator (aggregator/mpc.py): its LP against CVXPY, and the scheme with it."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from tclflex.aggregator.lp import quiet_highs
from tclflex.aggregator.mpc import CostReference, RecedingHorizonPlanner, pool_batteries
from tclflex.baselines import rbc_actions
from tclflex.control.problem import TrackingProblem
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import load_zone
from tclflex.forecast import registry
from tclflex.forecast.base import OracleForecaster, no_storage_net_kwh
from tclflex.forecast.registry import register_model
from tclflex.scheme import run_scheme, training_net_demand
from tclflex.scheme.config import BuildingsConfig, RunConfig
from tclflex.scheme.offline_es import training_district
from tclflex.scheme.tracking import controllers_for
from tclflex.sim import build_district, simulate

HOUR = 4400
WINDOW = 24


@pytest.fixture(scope="module")
def zone1():  # type: ignore[no-untyped-def]
    data = load_zone(1)
    district = build_district(data)
    train = training_district(data)
    rbc = simulate(train, rbc_actions(train.data.hour, train.n_buildings)).district_net_kwh[0]
    return data, district, CostReference.from_rbc_load(rbc)


def _batteries(district, soc_fraction, hour=HOUR):  # type: ignore[no-untyped-def]
    controllers = controllers_for(district, learn=False)
    fc = OracleForecaster(district.data)
    b = district.n_buildings
    return controllers.problem(
        soc_fraction,
        np.zeros((b, WINDOW)),
        fc.thermal_loads_kwh(hour, WINDOW),
        np.broadcast_to(fc.outdoor_temperature_c(hour, WINDOW), (b, WINDOW)),
    ), fc.net_demand_kwh(hour, WINDOW).sum(axis=0)


def _assert_feasible_and_optimal(district, vb, idle, u, realised, i, n_run, ref, objective=None):  # type: ignore[no-untyped-def]
    """The plan u of the window at run hour i, after the metered hours ``realised`` (none at the run's start), is
    feasible in the batteries and reaches the optimum CVXPY (Clarabel) finds for the objective written
    independently: the ramps from the last metered hour (none without one), the day's and the run's peaks
    against what was metered, the load factor's linearisation, the stored energy's worth; the planner's
    ``objective``, if given, is that optimum (the sum of the five costs, not their mean)."""
    has = vb.has_tank
    # feasible in the batteries: bounds, state of charge inside [0, capacity]
    assert np.all(u[~has[:, None, :].repeat(WINDOW, 1)] == 0)
    x = vb.x0_kwh.copy()
    for h in range(WINDOW):
        assert np.all(u[:, h][has] >= vb.u_low_kwh[:, h][has] - 1e-6)
        assert np.all(u[:, h][has] <= np.maximum(vb.u_high_kwh[:, h], 0.0)[has] + 1e-6)
        x = vb.decay * x + u[:, h]
        assert np.all(x[has] >= -1e-6) and np.all(x[has] <= vb.capacity_kwh[has] + 1e-6)

    # the same objective, written with CVXPY
    tanks = [(b, k) for b in range(district.n_buildings) for k in range(2) if has[b, k]]
    xs = cp.Variable((len(tanks), WINDOW))
    cons, e = [], idle.copy().astype(object)
    inv = np.array([1.0 / vb.efficiency[b, :, k] for b, k in tanks])
    for j, (b, k) in enumerate(tanks):
        prev = cp.hstack([vb.x0_kwh[b, k], xs[j, :-1]])
        uj = xs[j] - vb.decay[b, k] * prev
        cons += [xs[j] >= 0, xs[j] <= vb.capacity_kwh[b, k], uj >= vb.u_low_kwh[b, :, k],
                 uj <= np.maximum(vb.u_high_kwh[b, :, k], 0.0)]  # fmt: skip
        e = e + cp.multiply(inv[j], uj)
    e = cp.hstack([e[h] for h in range(WINDOW)])
    run_hours = i + np.arange(WINDOW)
    days = run_hours // 24
    ramps = cp.hstack([e[0] - realised[-1], e[1:] - e[:-1]]) if realised.size else e[1:] - e[:-1]
    obj = cp.sum(cp.abs(ramps)) / (ref.ramping_per_h * n_run)
    obj += cp.sum(cp.pos(e)) / (ref.consumption_per_h * n_run)
    n_days = -(-n_run // 24)
    for d in np.unique(days):
        seen = realised[d * 24 : i]
        day_peak = cp.maximum(cp.max(e[days == d]), seen.max()) if seen.size else cp.max(e[days == d])
        obj += day_peak / (n_days * ref.daily_peak)
    peak = cp.maximum(cp.max(e), realised.max()) if realised.size else cp.max(e)
    obj += peak / ref.peak
    lf = 1.0 / ref.one_minus_load_factor  # one block of 730 h in a 240-hour run
    max0 = max(realised.max(), idle.max()) if realised.size else idle.max()
    mean0 = np.concatenate([realised, idle]).mean()
    obj += lf * (-cp.sum(e) / (max0 * n_run) + mean0 / max0**2 * peak)
    obj -= cp.sum(cp.multiply(inv.mean(axis=1), xs[:, -1])) / (ref.consumption_per_h * n_run)
    problem = cp.Problem(cp.Minimize(obj * n_run), cons)  # scaled to order 1 for the solver's tolerances
    problem.solve(solver=cp.CLARABEL)

    plan_x = np.zeros((len(tanks), WINDOW))
    for j, (b, k) in enumerate(tanks):
        x_now = vb.x0_kwh[b, k]
        for h in range(WINDOW):
            x_now = vb.decay[b, k] * x_now + u[b, h, k]
            plan_x[j, h] = x_now
    optimum = float(problem.value) / n_run / 5
    xs.value = plan_x
    ours = float(obj.value) / 5
    assert ours == pytest.approx(optimum, rel=1e-5, abs=1e-7)
    if objective is not None:
        assert objective / 5 == pytest.approx(optimum, rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("warm_start", [False, True])
def test_window_lp_is_optimal_against_cvxpy(zone1, warm_start: bool) -> None:  # type: ignore[no-untyped-def]
    """The planner's plan after 30 metered hours is feasible in the buildings' models and reaches the optimum
    that CVXPY (Clarabel) finds for the same objective written independently; warm-started from the plans of
    the three hours before (other windows, states and metered hours), in fewer simplex iterations than cold."""
    _, district, ref = zone1
    vb, idle = _batteries(district, np.full((district.n_buildings, 2), 0.3))
    n_run = 24 * 10
    planner = RecedingHorizonPlanner(n_run, ref, warm_start)
    rng = np.random.default_rng(0)
    realised = idle.mean() + 5 * rng.standard_normal(30)
    for j, e in enumerate(realised):
        if warm_start and j >= 27:  # the hours before: their own windows, starting states and forecasts
            soc = np.clip(0.3 + 0.1 * rng.standard_normal((district.n_buildings, 2)), 0.0, 1.0)
            assert planner.plan(j, *_batteries(district, soc, HOUR - 30 + j)) is not None
        planner.record(e)
    i = len(realised)
    before = planner.simplex_iterations
    u = planner.plan(i, vb, idle)
    if warm_start:
        cold = RecedingHorizonPlanner(n_run, ref, warm_start=False)
        for e in realised:
            cold.record(e)
        assert cold.plan(i, vb, idle) is not None
        assert 0 < planner.simplex_iterations - before < cold.simplex_iterations / 2
    _assert_feasible_and_optimal(district, vb, idle, u, realised, i, n_run, ref, planner.objective)


def test_the_first_window_of_a_run_is_optimal_against_cvxpy(zone1) -> None:  # type: ignore[no-untyped-def]
    """At run hour 0 nothing is metered: no ramp into the window's first hour, the peaks and the load factor from
    the forecast alone; the plan is CVXPY's optimum of that objective."""
    _, district, ref = zone1
    vb, idle = _batteries(district, np.full((district.n_buildings, 2), 0.6), 4411)  # the load falls 92 kWh at first
    n_run = 24 * 10
    planner = RecedingHorizonPlanner(n_run, ref)
    u = planner.plan(0, vb, idle)
    assert u is not None
    _assert_feasible_and_optimal(district, vb, idle, u, np.zeros(0), 0, n_run, ref, planner.objective)


def test_mpc_aggregator_in_closed_loop_beats_the_filter(zone1) -> None:  # type: ignore[no-untyped-def]
    """Two summer days of zone 1, oracle forecasts, true parameters: the LP aggregator's requests are tracked
    with no clipping and score better than the flexibility-weighted filter."""
    data, district, _ = zone1
    hours = slice(4344, 4392)
    buildings = BuildingsConfig(learn_parameters=False, parameter_spread=0.0)
    training = training_net_demand(no_storage_net_kwh(data), data.month)
    mpc = run_scheme(district, hours, RunConfig(es_enabled=False, aggregator="mpc", mpc_horizon_h=24,
                     buildings=buildings), 0, training, training_data=data)  # fmt: skip
    flex = run_scheme(district, hours, RunConfig(es_enabled=False, apportion="flexibility", buildings=buildings), 0,
                      training, training_data=data)  # fmt: skip
    assert mpc.evaluation.score < flex.evaluation.score - 1.0
    assert mpc.clipped_energy_share < 1e-3
    assert mpc.lp_failures == 0 and mpc.lp_simplex_iterations > 0 and flex.lp_simplex_iterations == 0


class _TwelveHours(OracleForecaster):
    """The truth for leads 0..12 and nothing after (NaN), the horizon of the seq2seq models without a filler
    (torch-free: mutmut's forked workers cannot run torch)."""

    def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
        out = super().net_demand_kwh(hour, horizon)
        out[:, 13:] = np.nan
        return out


def test_mpc_configuration_errors(zone1, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    data, district, _ = zone1
    with pytest.raises(ConfigError, match="aggregator"):
        RunConfig(aggregator="lp")
    with pytest.raises(ConfigError, match="mpc_horizon_h"):
        RunConfig(aggregator="mpc", mpc_horizon_h=6)
    for tank_hours in (11, 25):  # below the QP's 12 hours (the buildings' requests), above the window's 24
        message = rf"^mpc_tank_hours must be a finite number >= 12 and <= 24 h, got {tank_hours}"
        with pytest.raises(ConfigError, match=message):
            RunConfig(aggregator="mpc", mpc_horizon_h=24, mpc_tank_hours=tank_hours)
    training = training_net_demand(no_storage_net_kwh(data), data.month)
    with pytest.raises(ConfigError, match="training_data"):
        run_scheme(district, slice(0, 24), RunConfig(es_enabled=False, aggregator="mpc"), 0, training)
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))  # the registration ends with the test
    register_model("twelve-hours", lambda data, full, spec: _TwelveHours(data))  # as seq2seq: NaN past lead 12
    with pytest.raises(ConfigError, match=r"^the mpc aggregator needs 48 h of net-demand forecasts; twelve-hours "
                       r"has fewer \(use seq2seq\+yesterday or seq2seq\+weekly\)$"):  # fmt: skip
        run_scheme(district, slice(100, 124), RunConfig(forecaster="twelve-hours", es_enabled=False,
                   aggregator="mpc"), 0, training, training_data=data)  # fmt: skip
    _, ref = district, zone1[2]
    planner = RecedingHorizonPlanner(48, ref)
    planner.record(1.0)
    with pytest.raises(ConfigError, match=r"^plan\(5\) after 1 recorded hours$"):
        planner.plan(5, *_batteries(district, np.zeros((district.n_buildings, 2))))
    with pytest.raises(ConfigError, match=r"^a run needs at least 2 hours, got 1$"):
        RecedingHorizonPlanner(1, ref)
    assert RecedingHorizonPlanner(48, ref, tank_hours=1).tank_hours == 1  # the shortest tank-by-tank part
    with pytest.raises(ConfigError, match=r"^tank_hours must be at least 1, got 0$"):
        RecedingHorizonPlanner(48, ref, tank_hours=0)


def test_window_lp_stays_feasible_when_a_forecast_exceeds_the_device(zone1) -> None:  # type: ignore[no-untyped-def]
    """A building that forecasts more load than its device supplies (u_high < 0) with an empty tank cannot
    discharge what the bound asks: the plan leaves that tank idle instead of failing."""
    from dataclasses import replace

    _, district, ref = zone1
    vb, idle = _batteries(district, np.zeros((district.n_buildings, 2)))
    u_high = vb.u_high_kwh.copy()
    u_high[0, :, 0] = -5.0
    planner = RecedingHorizonPlanner(240, ref)
    u = planner.plan(0, replace(vb, u_high_kwh=u_high), idle)
    assert u is not None and planner.failures == 0
    np.testing.assert_allclose(u[0, :, 0], 0.0, atol=1e-9)
    assert np.abs(u[1:]).sum() > 0  # the others still plan


def test_basis_carry_maps_by_meaning_and_fills_the_new_hour() -> None:
    """The warm start's mapping, by hand: a window of a tank's hours 10-12 moved on to 11-13 keeps each hour's
    status, hour 13 takes hour 12's; kinds do not mix; nonbasic statuses follow the bounds."""
    from tclflex.aggregator.mpc import _BASIC, _LOWER, _UPPER, _ZERO, _carry_index, _keys, _nonbasic_at_bounds

    old = np.concatenate([_keys(0, 2, np.array([10, 12, 11])), _keys(1, 0, np.array([10, 11, 12]))])  # any order
    new = np.concatenate([_keys(0, 2, np.array([11, 12, 13])), _keys(1, 0, np.array([11, 12, 13])),
                          _keys(0, 3, np.array([11]))])  # fmt: skip
    np.testing.assert_array_equal(_carry_index(old, new), [2, 1, 1, 4, 5, 5, -1])
    assert _carry_index(old[:0], new).tolist() == [-1] * 7  # nothing to carry from
    inf = np.inf
    fixed = _nonbasic_at_bounds(
        np.array([_LOWER, _UPPER, _ZERO, _BASIC, _ZERO, _UPPER, _LOWER, _BASIC]),
        np.array([-inf, 0.0, 1.0, -inf, -inf, 0.0, 0.0, 0.0]),
        np.array([5.0, inf, 2.0, inf, inf, 1.0, 1.0, 1.0]),
    )  # a status the bounds allow is kept: at an upper or lower bound that is finite, basic
    np.testing.assert_array_equal(fixed, [_UPPER, _LOWER, _LOWER, _BASIC, _ZERO, _UPPER, _LOWER, _BASIC])


def test_the_optimal_statuses_by_hand() -> None:
    """min x0 + x1 / 2 with x0 + x1 >= 1 and x1 - x2 = 0, 0 <= x0 <= 5, 0 <= x1 <= 0.5, x2 <= 2, and x3 free in
    no row: x1 = 0.5 nonbasic at its upper bound, x0 = x2 = 0.5 basic, x3 nonbasic at zero; the first row nonbasic
    at its lower bound, the equality row at its lower one (getBasis may say upper). What getBasis gives otherwise."""
    import highspy

    from tclflex.aggregator.mpc import _BASIC, _LOWER, _UPPER, _ZERO, _optimal_statuses

    h = quiet_highs()
    inf = np.inf
    col_lo, col_hi = np.array([0.0, 0.0, -inf, -inf]), np.array([5.0, 0.5, 2.0, inf])
    row_lo, row_hi = np.array([1.0, 0.0]), np.array([inf, 0.0])
    h.passModel(4, 2, 4, 1, 1, 0.0, np.array([1.0, 0.5, 0.0, 0.0]), col_lo, col_hi, row_lo, row_hi,
                np.array([0, 1, 3, 4], dtype=np.int32), np.array([0, 0, 1, 1], dtype=np.int32),
                np.array([1.0, 1.0, 1.0, -1.0]), np.zeros(4, dtype=np.int32))  # fmt: skip
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    cols, rows = _optimal_statuses(h, (col_lo, col_hi, row_lo, row_hi))
    basis = h.getBasis()
    listed = [np.array([int(x) for x in status]) for status in (basis.col_status, basis.row_status)]
    np.testing.assert_array_equal(cols, listed[0])
    np.testing.assert_array_equal(cols, [_BASIC, _UPPER, _BASIC, _ZERO])
    np.testing.assert_array_equal(rows, [_LOWER, _LOWER])
    assert listed[1][0] == _LOWER and cols.dtype.kind == rows.dtype.kind == "i"


@pytest.mark.parametrize("tank_hours", [None, 12])
def test_the_kept_basis_is_highs_own_but_at_its_fixed_variables(zone1, tank_hours) -> None:  # type: ignore[no-untyped-def]
    """The statuses kept for the next hour's warm start, read from the basic variables and the solution, are the
    ones HiGHS's getBasis lists, but that an equality row getBasis says is at its upper bound is at its lower one
    (the rows that are equalities in one hour's LP are in the next's); the next hours' plans from them and from
    getBasis's own statuses are the same bit for bit, tank by tank and with the tanks pooled past 12 hours."""
    from tclflex.aggregator.mpc import _BASIC, _LOWER, _UPPER

    _, district, ref = zone1
    kept, listed = (RecedingHorizonPlanner(24 * 10, ref, tank_hours=tank_hours) for _ in range(2))
    rng = np.random.default_rng(3)
    n_upper = 0
    for j in range(8):
        soc = np.clip(0.3 + 0.1 * rng.standard_normal((district.n_buildings, 2)), 0.0, 1.0)
        window = _batteries(district, soc, HOUR + j)
        plans = [planner.plan(j, *window) for planner in (kept, listed)]
        assert plans[0] is not None and plans[1] is not None
        assert plans[0].tobytes() == plans[1].tobytes()
        laid_out, cols, rows = listed._basis  # type: ignore[misc]
        basis = listed._highs.getBasis()
        own = [np.array([int(x) for x in status]) for status in (basis.col_status, basis.row_status)]
        np.testing.assert_array_equal(cols, own[0])
        lower, upper = listed._highs.getLp().row_lower_, listed._highs.getLp().row_upper_
        at_upper = (own[1] == _UPPER) & (np.asarray(lower) == np.asarray(upper))
        n_upper += int(at_upper.sum())
        np.testing.assert_array_equal(rows, np.where(at_upper, _LOWER, own[1]))
        assert (rows == _BASIC).sum() == (own[1] == _BASIC).sum() > 0
        listed._basis = (laid_out, own[0], own[1])  # getBasis's own statuses carried
        for planner in (kept, listed):
            planner.record(float(window[1][0]))
    assert n_upper > 0  # the case the statuses differ in is met


def test_the_carried_statuses_and_the_mapping_kept_for_a_pair_of_windows() -> None:
    """RecedingHorizonPlanner._carried by hand: two tanks' windows of hours 10-11 carried onto a window of the same
    hours with a third tank: each column and row its own status (the first ones included), the third tank's columns
    nonbasic at their lower bound and its rows' slacks basic; the mapping is kept for the pair of shapes and their
    offsets, and reused for another pair of windows as far apart (the same hour, day and block later on)."""
    from tclflex.aggregator.mpc import _BASIC, _LOWER, _UPPER, _Window

    planner = RecedingHorizonPlanner(100, CostReference(1.0, 1.0, 1.0, 1.0, 1.0))
    old_shape, new_shape = (2, 2, 2, (), 0, 1, 1), (3, 2, 2, (), 0, 1, 1)  # tanks, hours, no pools, 1 day, 1 block
    n_old_cols, n_old_rows = 4 + 2 * 4 + 3, 4 + 2 * 4 + 1  # tanks' states, pos, neg, rp, rn, d, P, M; their rows
    old_cols = np.array([_UPPER, _BASIC, _LOWER, _UPPER] + [_BASIC] * (n_old_cols - 4))
    old_rows = np.array([_LOWER, _BASIC, _UPPER, _BASIC] + [_BASIC] * (n_old_rows - 4))
    bounds = (np.r_[np.zeros(6), np.zeros(8), -np.inf * np.ones(3)], np.r_[np.ones(6), np.full(11, np.inf)],
              np.r_[-np.ones(6), np.zeros(9)], np.r_[np.ones(6), np.zeros(4), np.full(5, np.inf)])  # fmt: skip
    kept = []
    for hour, day, block in [(10, 0, 0), (40, 1, 0), (740, 30, 1)]:
        planner._basis = (_Window(old_shape, hour, day, block), old_cols, old_rows)
        basis = planner._carried(_Window(new_shape, hour, day, block), bounds)
        cols = [int(x) for x in basis.col_status]
        rows = [int(x) for x in basis.row_status]
        assert cols[:6] == [_UPPER, _BASIC, _LOWER, _UPPER, _LOWER, _LOWER]  # the third tank's: none to carry
        assert rows[:6] == [_LOWER, _BASIC, _UPPER, _BASIC, _BASIC, _BASIC]
        assert cols[6:] == [_BASIC] * 11 and rows[6:] == [_BASIC] * 9
        assert len(planner._carries) == 1
        kept.append(next(iter(planner._carries.values())))
    assert kept[0] is not None and kept[0] is kept[1] is kept[2]
    # a window an hour on, into the next day and block: each day's and block's peak column takes its own day's or
    # block's status, a new one its predecessor's
    shape = (2, 2, 2, (), 0, 2, 2)  # two days, two blocks: d at columns 12-13, P 14, M 15-16
    old_cols = np.array([_BASIC] * 12 + [_LOWER, _BASIC, _BASIC, _LOWER, _BASIC])
    bounds = (np.zeros(17), np.r_[np.ones(4), np.full(13, np.inf)], np.r_[-np.ones(4), np.zeros(10)],
              np.r_[np.ones(4), np.zeros(4), np.full(6, np.inf)])  # fmt: skip
    planner._basis = (_Window(shape, 10, 0, 0), old_cols, np.full(14, _BASIC))
    cols = [int(x) for x in planner._carried(_Window(shape, 11, 1, 1), bounds).col_status]
    assert cols[12:] == [_BASIC, _BASIC, _BASIC, _BASIC, _BASIC]  # days 1, 2 from day 1; blocks 1, 2 from block 1
    planner._basis = (_Window(shape, 10, 0, 0), old_cols, np.full(14, _BASIC))
    cols = [int(x) for x in planner._carried(_Window(shape, 10, 0, 0), bounds).col_status]
    assert cols[12:] == [_LOWER, _BASIC, _BASIC, _LOWER, _BASIC]  # the same window: its own


def test_mpc_pass_reports_its_lps_in_result_json(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A pass's result.json says how many hours' LPs failed and how many simplex iterations they took; only an
    mpc pass has the entry."""
    import json

    from tclflex.app.experiment import jobs_for, run_job

    job = jobs_for(["1"], ["full-year"], 1, "4344:4368")[0]
    mpc = run_job(job, RunConfig(es_enabled=False, aggregator="mpc", mpc_horizon_h=24), tmp_path, None)
    assert mpc["mpc_lp"]["failed_hours"] == 0 and mpc["mpc_lp"]["simplex_iterations"] > 0
    assert json.loads((tmp_path / job.key / "result.json").read_text())["mpc_lp"] == mpc["mpc_lp"]
    assert "mpc_lp" not in run_job(job, RunConfig(es_enabled=False), None, None)


def test_cost_reference_by_hand() -> None:
    """The RBC's figures the LP divides by: per hour for the ramping and the consumption, per run for the rest."""
    rbc = np.tile([1.0, 3.0], 24)  # 48 hours alternating 1 and 3 kWh
    ref = CostReference.from_rbc_load(rbc)
    assert ref.ramping_per_h == pytest.approx(47 * 2.0 / 48, rel=1e-12)
    assert ref.consumption_per_h == pytest.approx(2.0, rel=1e-12)
    assert ref.daily_peak == pytest.approx(3.0) and ref.peak == pytest.approx(3.0)
    assert ref.one_minus_load_factor == pytest.approx(1 - 2.0 / 3.0, rel=1e-12)


def test_lp_columns_and_rows_each_stand_for_one_thing(zone1) -> None:  # type: ignore[no-untyped-def]
    """The warm start maps the last optimum by what each column and row stands for: every key unique, one per
    column and row, at the run's first hour (day 0, block 0, no metered hour) and later, tank by tank and with the
    tanks pooled past 12 hours (the pools' own columns and rows)."""
    _, district, ref = zone1
    for tank_hours in (None, 12):
        planner = RecedingHorizonPlanner(24 * 40, ref, tank_hours=tank_hours)
        for i in range(3):
            vb, idle = _batteries(district, np.full((district.n_buildings, 2), 0.2), HOUR + i)
            assert planner.plan(i, vb, idle) is not None
            assert planner._basis is not None
            window, col_status, row_status = planner._basis
            cols, rows = window.keys()
            assert np.unique(cols).size == cols.size == col_status.size == planner._highs.getNumCol()
            assert np.unique(rows).size == rows.size == row_status.size == planner._highs.getNumRow()
            planner.record(float(i))


def test_a_district_without_tanks_plans_nothing(zone1) -> None:  # type: ignore[no-untyped-def]
    from dataclasses import replace

    _, district, ref = zone1
    vb, idle = _batteries(district, np.zeros((district.n_buildings, 2)))
    u = RecedingHorizonPlanner(240, ref).plan(0, replace(vb, has_tank=np.zeros_like(vb.has_tank)), idle)
    assert u is not None and u.shape == (district.n_buildings, WINDOW, 2)
    np.testing.assert_array_equal(u, 0.0)


def test_the_mpc_fallback_learns_from_the_days(zone1) -> None:  # type: ignore[no-untyped-def]
    """With the ES on, the mpc's fallback filter is told each day's return: its theta moves after N days."""
    from tclflex.aggregator.es import ESConfig

    data, district, _ = zone1
    training = training_net_demand(no_storage_net_kwh(data), data.month)
    hours = slice(4344, 4392)
    base = RunConfig(aggregator="mpc", mpc_horizon_h=24, es=ESConfig(population=2))
    learned = run_scheme(district, hours, base, 0, training, training_data=data)
    kept = run_scheme(district, hours, base.replace(es_enabled=False), 0, training, training_data=data)
    assert not np.array_equal(learned.theta, kept.theta)


def test_keys_are_distinct_integers_over_a_run() -> None:
    """What the warm start maps columns and rows by: one int64 per (kind, tank, hour) over a year's hours and a
    district's tanks, the same hour a key apart from the next."""
    from tclflex.aggregator.mpc import _keys

    hours = np.arange(0, 8760 + 48, 7)
    keys = np.concatenate([_keys(g, t, hours) for g in range(8) for t in (0, 1, 17, 199)])
    assert keys.dtype == np.int64 and np.unique(keys).size == keys.size
    np.testing.assert_array_equal(np.diff(_keys(3, 5, np.arange(10))), 1)


def test_planner_counts_from_zero(zone1) -> None:  # type: ignore[no-untyped-def]
    _, _, ref = zone1
    planner = RecedingHorizonPlanner(30, ref)
    assert (planner.n_days, planner.n_blocks, planner.failures, planner.simplex_iterations) == (2, 1, 0, 0)
    assert isinstance(planner.objective, float) and np.isnan(planner.objective)  # no optimum yet
    assert planner.warm_start
    assert RecedingHorizonPlanner(2, ref).n_days == 1  # the shortest run
    for _ in range(30):
        planner.record(1.0)
    with pytest.raises(ConfigError, match=r"^a run of 30 hours has no hour 31 to record$"):
        planner.record(1.0)


def test_highspy_infinity_is_numpys() -> None:
    """The LPs pass numpy's inf as HiGHS's infinite bound: highspy's kHighsInf is that value."""
    import highspy

    assert highspy.kHighsInf == np.inf


def test_a_reference_that_cannot_normalise_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^the RBC's ramping_per_h, one_minus_load_factor over the training months "
                       r"must be positive to normalise the MPC's cost, got 0.0, 0.0$"):  # fmt: skip
        CostReference.from_rbc_load(np.full(48, 2.0))  # a flat load: no ramping, a load factor of 1
    with pytest.raises(ConfigError, match="peak, one_minus_load_factor"):
        CostReference(1.0, 1.0, 1.0, float("nan"), 0.0)


def test_a_forecast_that_is_not_finite_stops_the_planner(zone1) -> None:  # type: ignore[no-untyped-def]
    from tclflex.core.errors import NumericalError

    _, district, ref = zone1
    vb, idle = _batteries(district, np.zeros((district.n_buildings, 2)))
    idle = idle.copy()
    idle[3] = np.nan
    with pytest.raises(NumericalError, match=r"^run hour 0: the forecast no-storage demand is not finite$"):
        RecedingHorizonPlanner(240, ref).plan(0, vb, idle)
    broken = CostReference(1.0, 1.0, 1.0, 1.0, 1.0)
    object.__setattr__(broken, "ramping_per_h", float("nan"))  # past its checks: the LP's (SparseRows.highs_lp)
    _, finite = _batteries(district, np.zeros((district.n_buildings, 2)))
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        RecedingHorizonPlanner(240, broken).plan(0, vb, finite)


def test_pools_of_one_building_plan_as_the_buildings_do(zone1) -> None:  # type: ignore[no-untyped-def]
    """Pooling by groups of one building each (``pool_batteries``) gives the LP of the buildings themselves: the
    same optimum, and, the groups in the buildings' order, each tank its own plan back (the LP is degenerate: in
    another order its columns reach another vertex of the same optimum)."""
    _, district, ref = zone1
    vb, idle = _batteries(district, np.full((district.n_buildings, 2), 0.3))
    unpooled = RecedingHorizonPlanner(240, ref)
    u = unpooled.plan(0, vb, idle)
    assert u is not None
    for labels in (np.arange(district.n_buildings) * 7 + 3, np.arange(district.n_buildings)[::-1]):
        pooled = pool_batteries(vb, labels)
        planner = RecedingHorizonPlanner(240, ref)
        u_pool = planner.plan(0, pooled.batteries, idle)
        assert u_pool is not None
        assert planner.objective == pytest.approx(unpooled.objective, rel=1e-12)
        if labels[0] < labels[-1]:
            np.testing.assert_allclose(pooled.expand(u_pool), u, atol=1e-9)


def test_two_copies_pooled_in_pairs_reach_the_copies_optimum(zone1) -> None:  # type: ignore[no-untyped-def]
    """Two copies of the district, each building pooled with its copy: the pooled LP (half the storages) reaches
    the optimum of the LP of all the tanks, and each copy is given the same plan."""
    from dataclasses import fields, replace

    _, district, ref = zone1
    b = district.n_buildings
    vb, idle = _batteries(district, np.full((b, 2), 0.4))
    twice = {f.name: np.concatenate([getattr(vb, f.name)] * 2) for f in fields(vb) if f.name != "eps"}
    vb2 = replace(vb, **twice)
    full = RecedingHorizonPlanner(240, ref)
    assert full.plan(0, vb2, 2 * idle) is not None
    pooled = pool_batteries(vb2, np.tile(np.arange(b), 2))
    assert pooled.batteries.n_problems == b
    np.testing.assert_array_equal(pooled.batteries.has_tank, vb.has_tank)
    np.testing.assert_allclose(pooled.batteries.capacity_kwh[vb.has_tank], 2 * vb.capacity_kwh[vb.has_tank])
    planner = RecedingHorizonPlanner(240, ref)
    u_pool = planner.plan(0, pooled.batteries, 2 * idle)
    assert u_pool is not None
    assert planner.objective == pytest.approx(full.objective, rel=1e-9)
    u = pooled.expand(u_pool)
    np.testing.assert_allclose(u[:b], u[b:], atol=1e-12)
    np.testing.assert_allclose(u[:b] + u[b:], u_pool, atol=1e-9)


def test_pooled_batteries_by_hand() -> None:
    """Two heat-pump tanks in one pool (the hot-water slot empty): the pool's sums and weighted means by hand,
    and its plan shared by what each tank can take (a charge) or give (a discharge), capped at that."""
    eff = np.array([[[2.0, 1.0]] * 3, [[4.0, 1.0]] * 3])  # (2, 3, 2)
    vb = TrackingProblem(
        request_kwh=np.zeros((2, 3)), efficiency=eff,
        u_low_kwh=np.array([[[-5.0, 0.0]] * 3, [[-30.0, 0.0]] * 3]),
        u_high_kwh=np.array([[[50.0, 0.0]] * 3, [[-1.0, 0.0]] * 3]),  # the second device cannot meet its load
        x0_kwh=np.array([[10.0, 0.0], [30.0, 0.0]]), capacity_kwh=np.array([[20.0, 1.0], [60.0, 1.0]]),
        decay=np.array([[1.0, 1.0], [0.5, 1.0]]), has_tank=np.array([[True, False], [True, False]]),
    )  # fmt: skip
    pooled = pool_batteries(vb, np.array([3, 3]))
    p = pooled.batteries
    assert p.has_tank.tolist() == [[True, False]]
    np.testing.assert_allclose(p.capacity_kwh[0], [80.0, 1.0])
    np.testing.assert_allclose(p.x0_kwh[0, 0], 40.0)
    np.testing.assert_allclose(p.decay[0, 0], 0.25 * 1.0 + 0.75 * 0.5)
    np.testing.assert_allclose(p.efficiency[0, :, 0], 1.0 / (0.25 / 2.0 + 0.75 / 4.0))
    # past the first hour the tanks' summed bounds (the negative upper one floored at 0 first); in the first, what
    # they can give (10 kept, load 5; 15 kept, load 30) and take (room 10, device 50; room 45, device -1)
    np.testing.assert_allclose(p.u_low_kwh[0, :, 0], [-20.0, -35.0, -35.0])
    np.testing.assert_allclose(p.u_high_kwh[0, :, 0], [10.0, 50.0, 50.0])
    # hour 0, a charge of 8: room 20 - 10 = 10 (device 50) and 60 - 15 = 45 (device 0): all to the first tank;
    # hour 1, a charge of 20: the first tank can take 2 more, the second nothing: capped at 2;
    # hour 2, a discharge of 25: the first holds 20 (its load 5), the second 30 x 0.5^3 = 3.75 (load 30)
    u = pooled.expand(np.array([[[8.0, 0.0], [20.0, 0.0], [-25.0, 0.0]]]))
    np.testing.assert_allclose(u[0, :, 0], [8.0, 2.0, -5.0])
    np.testing.assert_allclose(u[1, :, 0], [0.0, 0.0, -3.75])
    np.testing.assert_array_equal(u[:, :, 1], 0.0)
    # a discharge within what the tanks can give is shared in proportion to it
    u = pooled.expand(np.array([[[-10.0, 0.0], [0.0, 0.0], [0.0, 0.0]]]))
    np.testing.assert_allclose(u[:, 0, 0], [-10.0 * 5 / 20, -10.0 * 15 / 20])
    assert p.has_tank.dtype == np.bool_
    with pytest.raises(ConfigError, match="one entry per building"):
        pool_batteries(vb, np.array([0, 1, 2]))
    # a discharge of 3 from a pool of a tank that can give 5 and one whose device must charge 2 (it gives nothing):
    # 3 from the first; a plan of 0 for a pool whose one tank is full (it can take nothing): 0
    vb = TrackingProblem(
        request_kwh=np.zeros((3, 1)), efficiency=np.full((3, 1, 2), 2.0),
        u_low_kwh=np.array([[[-5.0, 0.0]], [[2.0, 0.0]], [[-5.0, 0.0]]]),
        u_high_kwh=np.array([[[5.0, 0.0]], [[6.0, 0.0]], [[5.0, 0.0]]]),
        x0_kwh=np.array([[10.0, 0.0], [10.0, 0.0], [20.0, 0.0]]), capacity_kwh=np.full((3, 2), 20.0),
        decay=np.ones((3, 2)), has_tank=np.array([[True, False]] * 3),
    )  # fmt: skip
    u = pool_batteries(vb, np.array([0, 0, 1])).expand(np.array([[[-3.0, 0.0]], [[0.0, 0.0]]]))
    np.testing.assert_array_equal(u[:, 0, 0], [-3.0, 0.0, 0.0])


def test_a_window_past_the_runs_end_counts_the_next_block_whole(zone1) -> None:  # type: ignore[no-untyped-def]
    """A window that reaches past the run's end into a load-factor block the run does not score: the block counts
    as a whole one (as the days past the end do). A run that ends on a block's boundary (730 hours) plans, and one
    that ends an hour before it (729) plans nearly the same window (their costs differ by 1/730 in the
    normalisations), where a block of length 0 or -1 made the LP's costs infinite or flipped their sign."""
    _, district, ref = zone1
    vb, idle = _batteries(district, np.full((district.n_buildings, 2), 0.4))
    i = 730 - WINDOW // 2
    objectives = []
    for n_run in (729, 730):
        planner = RecedingHorizonPlanner(n_run, ref)
        for _ in range(i):
            planner.record(float(idle.mean()))
        assert planner.plan(i, vb, idle) is not None
        objectives.append(planner.objective)
    assert np.isfinite(objectives).all()
    assert objectives[0] == pytest.approx(objectives[1], rel=0.01)
