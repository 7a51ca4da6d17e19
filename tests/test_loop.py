"""The one closed loop: a new aggregator written in a few lines runs through ``run_closed_loop``, ``tclflex run``
and the configuration; its result checked against an independent path (the simulator under no storage)."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tclflex.aggregator.base import Aggregator, AggregatorContext, DayOutcome, HourObservation
from tclflex.app import cli
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import load_zone
from tclflex.forecast.base import OracleForecaster
from tclflex.scheme.loop import LocalBuildings, run_closed_loop
from tclflex.scheme.parts import user_aggregator
from tclflex.scheme.tracking import controllers_for
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_period

HOURS = "0:168"
NO_SHIFT = '''
import numpy as np


class NoShift:
    """Always request the no-storage load: a shift of 0 for every building and hour."""

    needs_flexibility = False

    def __init__(self, context):
        self.shape = (context.n_scenarios, context.n_buildings, context.horizon_h)
        self.days = []

    def plan(self, observation):
        return np.zeros(self.shape)

    def record(self, district_net_kwh):
        pass

    def end_of_day(self, outcome):
        self.days.append(float(outcome.relative_cost[0]))
'''


class NoShift:
    """The same aggregator, here, counting what the loop tells it."""

    needs_flexibility = False

    def __init__(self, context: AggregatorContext) -> None:
        self.shape = (context.n_scenarios, context.n_buildings, context.horizon_h)
        self.seen: list[HourObservation] = []
        self.recorded: list[FloatArray] = []
        self.days: list[DayOutcome] = []

    def plan(self, observation: HourObservation) -> FloatArray:
        self.seen.append(observation)
        return np.zeros(self.shape)

    def record(self, district_net_kwh: FloatArray) -> None:
        self.recorded.append(district_net_kwh)

    def end_of_day(self, outcome: DayOutcome) -> None:
        self.days.append(outcome)


def test_a_new_aggregator_runs_through_the_loop_as_no_storage() -> None:
    """Requests of 0 make every QP's optimum u = 0 (the regulariser keeps it unique), so the loop's district load
    is the simulator's under the no-storage policy, hour for hour."""
    district, hours = protocol_period(load_zone(1), "full-year", HOURS)
    n = hours.stop - hours.start
    context = AggregatorContext(district.n_buildings, 12, n, 1, np.ones((10, district.n_buildings)))
    aggregator = NoShift(context)
    assert isinstance(aggregator, Aggregator)
    controllers = controllers_for(district, learn=False)
    buildings = LocalBuildings(district, controllers, OracleForecaster(district.data), hours)
    trace = run_closed_loop(buildings, hours, aggregator)
    _, idle = evaluate_actions(district, policy_actions(district, "none", hours), hours, protocol="full-year")
    np.testing.assert_allclose(trace.district_net_kwh[0], idle.district_net_kwh[0], rtol=0, atol=1e-9)
    assert np.abs(trace.actions).max() < 1e-9
    assert [o.run_hour for o in aggregator.seen] == list(range(n))
    assert [o.hour for o in aggregator.seen] == list(range(hours.start, hours.stop))
    first = aggregator.seen[0]
    assert np.isnan(first.past_net_kwh).all()  # nothing before the run is known to the aggregator
    assert first.forecast_net_kwh.shape == (district.n_buildings, 24) and first.flexibility_kwh is None
    later = aggregator.seen[30].past_net_kwh
    assert np.isfinite(later).all()  # 12 hours of the run behind it
    np.testing.assert_allclose(np.concatenate(aggregator.recorded), trace.district_net_kwh[0], rtol=0, atol=0)
    assert [d.day for d in aggregator.days] == list(range(7))
    assert np.isnan([d.relative_cost[0] for d in aggregator.days]).all()  # no reference given: no returns


def test_tclflex_run_takes_a_users_aggregator(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--aggregator module:Class`` (and the same key in a configuration) runs the user's class; with the
    buildings' true parameters its score is ``tclflex evaluate --policy none``'s over the same hours."""
    (tmp_path / "my_aggregators.py").write_text(textwrap.dedent(NO_SHIFT))
    monkeypatch.syspath_prepend(str(tmp_path))
    truth = "[buildings]\nlearn_parameters = false\nparameter_spread = 0.0\n"
    (tmp_path / "truth.toml").write_text(truth)
    (tmp_path / "mine.toml").write_text('aggregator = "my_aggregators:NoShift"\n' + truth)
    district, hours = protocol_period(load_zone(1), "full-year", HOURS)
    evaluation, _ = evaluate_actions(district, policy_actions(district, "none", hours), hours, protocol="full-year")
    argv = ["run", "--zone", "1", "--hours", HOURS, "--seeds", "1"]
    for options in (["--config", str(tmp_path / "truth.toml"), "--aggregator", "my_aggregators:NoShift"],
                    ["--config", str(tmp_path / "mine.toml")]):  # fmt: skip
        out = tmp_path / f"run{len(options)}"
        assert cli.main([*argv, *options, "--out", str(out)]) == 0
        (result_file,) = out.rglob("result.json")
        assert json.loads(result_file.read_text())["score"] == pytest.approx(evaluation.score, abs=1e-9)
        assert json.loads((out / "config.json").read_text())["config"]["aggregator"] == "my_aggregators:NoShift"
    assert cli.main([*argv, "--aggregator", "my_aggregators:Missing"]) == 2
    assert cli.main([*argv, "--aggregator", "lp"]) == 2
    with pytest.raises(ConfigError, match="aggregator 'my_aggregators:Missing': cannot be imported"):
        user_aggregator("my_aggregators:Missing", AggregatorContext(9, 12, 168, 1, np.ones((10, 9))))


def test_forecasters_as_specs_and_a_users_model(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every forecaster name is a spec's name; a model registered by a user composes with a filler, by hand."""
    from tclflex.forecast import registry
    from tclflex.forecast.base import no_storage_net_kwh
    from tclflex.forecast.registry import FORECASTER_NAMES, ForecasterSpec, make_forecaster, register_model
    from tclflex.scheme.config import RunConfig

    for name in FORECASTER_NAMES:
        assert ForecasterSpec.parse(name).name == name
    assert ForecasterSpec.parse("seq2seq-mape+gbm+weekly") == ForecasterSpec("seq2seq-mape", "gbm", "weekly")
    for bad in ("seq2seq+weekly+gbm", "seq2seq+gbm+gbm", "seq2seq+", "oracle+weekly", "prophet", "seq2seq+daily"):
        with pytest.raises(ConfigError, match="forecaster"):
            ForecasterSpec.parse(bad)
    monkeypatch.setattr(registry, "_MODELS", dict(registry._MODELS))  # the registration ends with the test

    class ThreeHours(OracleForecaster):
        """The truth for 3 hours, nothing after (NaN)."""

        def net_demand_kwh(self, hour: int, horizon: int) -> FloatArray:
            out = super().net_demand_kwh(hour, horizon)
            out[:, 3:] = np.nan
            return out

    register_model("three-hours", lambda data, full, spec: ThreeHours(data), composable=True)
    with pytest.raises(ConfigError, match="three-hours"):
        RunConfig(forecaster="three-hours+monthly")
    assert RunConfig(forecaster="three-hours+yesterday").forecaster == "three-hours+yesterday"
    data = load_zone(2)
    forecast = make_forecaster("three-hours+yesterday", data).net_demand_kwh(500, 10)
    truth = no_storage_net_kwh(data)  # (H, B)
    np.testing.assert_allclose(forecast[:, :3], truth[500:503].T, rtol=0, atol=0)
    np.testing.assert_allclose(forecast[:, 3:], truth[503 - 24 : 510 - 24].T, rtol=0, atol=0)  # yesterday's hours


def test_worker_processes_report_their_progress_to_the_parent(caplog: pytest.LogCaptureFixture) -> None:
    """Passes run in worker processes send their days up a queue; the parent logs them with the passes done."""
    import logging

    from tclflex.app.experiment import jobs_for, run_all
    from tclflex.scheme.config import RunConfig

    jobs = jobs_for(["1"], ["full-year"], 2, "0:48")
    with caplog.at_level(logging.INFO, logger="tclflex"):
        results = list(run_all(jobs, RunConfig(es_enabled=False), None, n_workers=2))
    assert sorted(job.seed for job, _ in results) == [0, 1]
    for seed in (0, 1):
        assert f"zone1_full-year/seed{seed}: day 2/2, score so far" in caplog.text  # from the worker
    assert "[2/2] zone1_full-year/seed" in caplog.text


def test_the_trace_keeps_each_days_learning() -> None:
    """The paper's online ES moves theta after every N = 2 days (its population) and only then; the buildings'
    kappa, learned by prediction error from a perturbed start, moves after each day (one update a day)."""
    from tclflex.aggregator.es import ESConfig
    from tclflex.aggregator.filter import FilterAggregator
    from tclflex.aggregator.policy import PolicyLayout, initial_theta
    from tclflex.control.parameters import ModelParameters
    from tclflex.forecast.base import no_storage_net_kwh
    from tclflex.scheme.online import training_net_demand
    from tclflex.scheme.tracking import true_parameters
    from tclflex.sim import simulate
    from tclflex.sim.policies import rbc_actions

    data = load_zone(1)
    district, hours = protocol_period(data, "full-year", "0:96")
    layout = PolicyLayout(12, district.n_buildings)
    theta0 = initial_theta(layout, training_net_demand(no_storage_net_kwh(data), data.month))
    es_config = ESConfig(learning_rate=0.05, sigma=0.05, population=2)
    aggregator = FilterAggregator(layout, theta0, es_config, np.random.default_rng(0))
    start = ModelParameters.perturbed(true_parameters(district).values, np.random.default_rng(1), 0.2)
    controllers = controllers_for(district, start, learn=True)
    rbc = simulate(district, rbc_actions(district.data.hour[hours], district.n_buildings), start=0)
    buildings = LocalBuildings(district, controllers, OracleForecaster(district.data), hours)
    trace = run_closed_loop(buildings, hours, aggregator, reference_net_kwh=rbc.district_net_kwh[0])
    assert np.isnan(trace.score_so_far).all()  # kept only when asked for (score_days)
    assert trace.buildings is not None and trace.buildings.qp_status.dtype == np.int64
    policy = trace.policy_by_day
    assert policy is not None and policy.shape == (4, layout.size)
    np.testing.assert_array_equal(policy[0], theta0)  # day 0: no update yet
    assert not np.array_equal(policy[1], policy[0])  # after day 1: the first update (days 0 and 1)
    np.testing.assert_array_equal(policy[2], policy[1])
    assert not np.array_equal(policy[3], policy[2])
    kappa = trace.buildings.parameters_by_day if trace.buildings is not None else None
    assert kappa is not None and kappa.shape == (4, district.n_buildings, 7)
    for d in range(1, 4):
        assert np.abs(kappa[d] - kappa[d - 1]).max() > 0
    assert np.abs(kappa[0] - start.values).max() > 0  # the first update at the end of day 0
    # each day's row is kappa after that day's update: what the next update starts from, the last one at the end
    log = controllers.log
    assert [entry.hour for entry in log] == [23, 47, 71, 95]
    for d in range(3):
        np.testing.assert_array_equal(kappa[d], log[d + 1].parameters)
    np.testing.assert_array_equal(kappa[3], controllers.parameters.values)
    # 25 days and a quarter, learning every 6 hours: each day's row is kappa after its last update, and the last
    # row, of a day the run ends within, kappa after the run's last update
    n_long = 25 * 24 + 6
    long_run = controllers_for(district, start, learn=True, update_every_hours=6)
    part = run_closed_loop(
        LocalBuildings(district, long_run, OracleForecaster(district.data), slice(0, n_long)), slice(0, n_long),
        FilterAggregator(layout, theta0, es_config, np.random.default_rng(0)),
        reference_net_kwh=simulate(district, rbc_actions(district.data.hour[:n_long], 9), start=0).district_net_kwh[0],
    )  # fmt: skip
    assert part.buildings is not None and [entry.hour for entry in long_run.log] == list(range(5, n_long, 6))
    by_day = part.buildings.parameters_by_day
    assert by_day.shape == (26, district.n_buildings, 7)
    for d in range(25):
        np.testing.assert_array_equal(by_day[d], long_run.log[4 * d + 4].parameters)
    np.testing.assert_array_equal(by_day[25], long_run.parameters.values)
    # the clipped tank-hours kept are the simulator's for the actions applied
    clipped = trace.buildings.clipped if trace.buildings is not None else None
    assert clipped is not None and clipped.any()
    replay = simulate(district, trace.buildings.actions[0], start=0)
    np.testing.assert_array_equal(clipped.sum(axis=1), replay.clipped_hours * district.has_tank)


def test_the_oracles_plan_tracked_by_the_buildings_comes_near_the_bound(tmp_path: Path) -> None:
    """``--aggregator oracle``: the perfect-foresight plan's per-building shifts as requests, tracked by the buildings'
    QPs (true models, oracle forecasts), score within a point of the bound over the same hours and never below it
    (a plan shifted by an hour, or of the wrong sign, lands far from it)."""
    from tclflex.baselines.oracle import perfect_foresight

    (tmp_path / "truth.toml").write_text("[buildings]\nlearn_parameters = false\nparameter_spread = 0.0\n")
    out = tmp_path / "tracked"
    argv = ["run", "--zone", "1", "--hours", "0:48", "--seeds", "1", "--config", str(tmp_path / "truth.toml")]
    assert cli.main([*argv, "--aggregator", "oracle", "--out", str(out)]) == 0
    (result_file,) = out.rglob("result.json")
    tracked = json.loads(result_file.read_text())["score"]
    district, hours = protocol_period(load_zone(1), "full-year", "0:48")
    bound = perfect_foresight(district, hours).evaluation.score
    assert bound - 0.05 <= tracked <= bound + 1.0, (tracked, bound)


def test_the_loops_boundary_errors_say_what_is_wrong() -> None:
    """Requests apportioned by flexibility with no flexibility to weight them, and a trace asked for the buildings'
    part that its layer did not keep, each stop with the sentence that names the cause."""
    from tclflex.aggregator.base import Apportioned
    from tclflex.scheme.loop import Trace, expand_requests

    requests = Apportioned(np.zeros((1, 3)), np.full((1, 2), 0.5), True)
    with pytest.raises(ConfigError, match=r"^requests apportioned by flexibility need an aggregator with "
                       r"needs_flexibility = True$"):  # fmt: skip
        expand_requests(requests, None)
    assert expand_requests(requests._replace(by_flexibility=False), None).shape == (1, 2, 3)
    # by hand: a shift of +2 then -2 kWh, shares 1/4 and 3/4; building 1 can add 3 kWh and shed none, building 2
    # add and shed 1: weighted, the shift up splits 0.75 : 0.75, the shift down goes to building 2 alone
    shift = Apportioned(np.array([[2.0, -2.0]]), np.array([[0.25, 0.75]]), False)
    flex = np.array([[[3.0, 0.0], [1.0, 1.0]]])
    np.testing.assert_allclose(expand_requests(shift, flex)[0], [[0.5, -0.5], [1.5, -1.5]])  # Phi alone
    np.testing.assert_allclose(expand_requests(shift._replace(by_flexibility=True), flex)[0],
                               [[1.0, 0.0], [1.0, -2.0]])  # fmt: skip
    trace = Trace(np.zeros((1, 2)), None, np.zeros((1, 1)), np.zeros((1, 1)))
    with pytest.raises(ValueError, match=r"^this run's building layer kept no per-building trace$"):
        _ = trace.actions
    district, hours = protocol_period(load_zone(1), "full-year", "100:110")
    buildings = LocalBuildings(district, controllers_for(district), OracleForecaster(district.data), hours)
    with pytest.raises(ValueError, match=r"^act\(100\) must follow observe\(100\)$"):
        buildings.act(100, np.zeros((1, 9, 12)))
    buildings.observe(0, 100, False)
    buildings.act(100, np.zeros((1, 9, 12)))
    with pytest.raises(ValueError, match=r"^act\(101\) must follow observe\(101\)$"):  # once per observe
        buildings.act(101, np.zeros((1, 9, 12)))
    with pytest.raises(ValueError, match=r"^9 controllers for 2 scenarios of 9 buildings$"):
        LocalBuildings(district, controllers_for(district), OracleForecaster(district.data), hours, n_scenarios=2)


class _OwnReference:
    """A building layer that is not ``LocalBuildings`` (as a sharded district is not): another layer's answers,
    with a reference of its own for each hour (from hour 100)."""

    def __init__(self, inner: LocalBuildings, reference: FloatArray) -> None:
        self.inner, self.reference = inner, reference
        self.n_scenarios, self.n_buildings, self.horizon_h = 1, inner.n_buildings, inner.horizon_h

    def observe(self, run_hour: int, hour: int, flexibility: bool) -> HourObservation:
        return self.inner.observe(run_hour, hour, flexibility)

    def act(self, hour: int, requests: object) -> object:
        from tclflex.scheme.loop import HourResult

        return HourResult(self.inner.act(hour, requests).district_net_kwh, float(self.reference[hour - 100]))

    @property
    def parameters(self) -> object:
        return self.inner.parameters


def test_the_time_split_adds_up_each_hour() -> None:
    """An aggregator that takes 5 ms to plan and 5 ms to record each hour, and a QP solver that takes 5 ms: over 10
    hours the aggregator's part holds at least 100 ms and the QPs' 50 ms (the building layer's, for a layer other
    than ``LocalBuildings``, too), and no part, nor their sum, more than the run took."""
    import time

    from tclflex.control.qp import get_solver
    from tclflex.scheme.tracking import ControllerConfig

    district, hours = protocol_period(load_zone(1), "full-year", "100:110")
    solve = get_solver(ControllerConfig().solver)

    def slow_solve(problem: object) -> object:
        time.sleep(0.005)
        return solve(problem)

    class SlowZeros:
        needs_flexibility = False

        def plan(self, observation: HourObservation) -> np.ndarray:
            time.sleep(0.005)
            return np.zeros((1, district.n_buildings, 12))

        def record(self, district_net_kwh: FloatArray) -> None:
            time.sleep(0.005)

        def end_of_day(self, outcome: DayOutcome) -> None:
            pass

    def layer() -> LocalBuildings:
        controllers = controllers_for(district, solve=slow_solve)
        return LocalBuildings(district, controllers, OracleForecaster(district.data), hours)

    for buildings, part in ((layer(), "qp"), (_OwnReference(layer(), np.zeros(10)), "building_layer")):
        t0 = time.perf_counter()
        split = run_closed_loop(buildings, hours, SlowZeros()).time_split
        wall = time.perf_counter() - t0
        assert split["aggregator"] >= 0.1 and split[part] >= 0.05
        assert all(v >= 0 for v in split.values()) and sum(split.values()) <= wall


def test_a_layer_that_simulates_its_own_reference_is_scored_against_it() -> None:
    """A building layer that answers the reference's hour with its own (as a sharded district and the TCL
    populations do) gives the run the same reference, daily costs and scores as the reference passed in, which wins
    where both are given; over a day and 16 hours, the days' costs and scores by hand (the second day's ramp from
    the first day's last hour), the progress and the days' ends; an integer reference is taken as floats."""
    from tclflex.core import cost
    from tclflex.sim import simulate
    from tclflex.sim.policies import rbc_actions

    n = 40
    district, hours = protocol_period(load_zone(1), "full-year", "100:140")
    rbc = simulate(district, rbc_actions(district.data.hour[hours], 9), start=100).district_net_kwh[0]

    def layer() -> LocalBuildings:
        return LocalBuildings(district, controllers_for(district), OracleForecaster(district.data), hours)

    context = AggregatorContext(9, 12, n, 1, np.ones((10, 9)))
    seen: list[int] = []
    calls: list[tuple[int, int, float]] = []
    aggregator = NoShift(context)
    own = run_closed_loop(_OwnReference(layer(), rbc), hours, aggregator, score_days=True, on_hour=seen.append,
                          progress=lambda *args: calls.append(args))  # fmt: skip
    assert seen == list(range(n))  # the hook sees each run hour's index
    given = run_closed_loop(layer(), hours, NoShift(context), reference_net_kwh=rbc, score_days=True)
    assert own.reference_net_kwh is not None and given.reference_net_kwh is not None
    np.testing.assert_array_equal(own.reference_net_kwh, rbc)
    assert own.reference_net_kwh.dtype == np.float64 and own.score_so_far.dtype == np.float64
    np.testing.assert_array_equal(own.daily_relative_cost, given.daily_relative_cost)
    np.testing.assert_array_equal(own.score_so_far, given.score_so_far)
    net = own.district_net_kwh[0]
    assert own.daily_relative_cost[0, 0] == cost.day_relative_cost(net[:24], rbc[:24], None, None)
    assert own.daily_relative_cost[0, 1] == cost.day_relative_cost(net[24:], rbc[24:], float(net[23]), float(rbc[23]))
    first_day = cost.relative_costs(cost.raw_costs(net[:24]), cost.raw_costs(rbc[:24]))
    assert own.score_so_far[0, 0] == 100 * float(cost.score(first_day))
    assert np.isfinite(own.score_so_far).all() and [d.day for d in aggregator.days] == [0, 1]
    assert [c[:2] for c in calls] == [(1, 2), (2, 2)] and calls[1][2] == own.score_so_far[0, 1]
    other = run_closed_loop(_OwnReference(layer(), rbc + 1.0), hours, NoShift(context), reference_net_kwh=rbc)
    assert other.reference_net_kwh is not None
    np.testing.assert_array_equal(other.reference_net_kwh, rbc)
    as_ints = run_closed_loop(layer(), hours, NoShift(context), reference_net_kwh=np.round(rbc).astype(int))
    assert as_ints.reference_net_kwh is not None and as_ints.reference_net_kwh.dtype == np.float64
    # an aggregator's policy vector kept each day as floats, whatever its own type
    with_theta = NoShift(context)
    with_theta.theta = [1, 2, 3]  # type: ignore[attr-defined]
    policy = run_closed_loop(layer(), hours, with_theta).policy_by_day
    assert policy is not None and policy.dtype == np.float64 and policy.tolist() == [[1.0, 2.0, 3.0]] * 2


def test_the_observation_by_hand() -> None:
    """At hour 5 of a run from hour 0: the past no-storage demand of hours 0-4 and NaN before. At hour 84, with the
    tanks half full, each building's flexibility is, summed over its tanks, what it can add now (the room after
    the hour's loss, at most the device's headroom, which is below 1 kWh for one tank then) and shed now (the
    stored energy, at most the load), each over the COP."""
    from tclflex.forecast.base import no_storage_net_kwh

    district, hours = protocol_period(load_zone(1), "full-year", "0:96")
    half = district.capacity_kwh / 2
    buildings = LocalBuildings(district, controllers_for(district), OracleForecaster(district.data), hours,
                               initial_soc_kwh=half[None])  # fmt: skip
    obs = buildings.observe(0, 5, False)
    idle = no_storage_net_kwh(district.data)
    assert np.isnan(obs.past_net_kwh[:, :7]).all() and obs.flexibility_kwh is None
    assert (obs.run_hour, obs.hour, obs.clock_hour) == (0, 5, 5)  # the data's hour 6 of 1..24
    np.testing.assert_array_equal(obs.past_net_kwh[:, 7:], idle[0:5].T)
    t = 84
    obs = buildings.observe(1, t, True)
    assert obs.clock_hour == 12  # the data's hour 13
    expected = np.zeros((9, 2))
    limited_by_room = limited_by_device = False
    for b in range(9):
        for k in range(2):
            if not district.has_tank[b, k]:
                continue
            stored = half[b, k] * (1 - district.loss_per_h[b, k])
            headroom = max(float(district.headroom_kwh[t, b, k]), 0.0)
            room = min(district.capacity_kwh[b, k] - stored, headroom)
            limited_by_room |= room < headroom
            limited_by_device |= headroom < 1.0 and room == headroom
            eff = district.efficiency[t, b, k]
            expected[b, 0] += room / eff
            expected[b, 1] += min(stored, district.thermal_load_kwh[t, b, k]) / eff
    assert limited_by_room and limited_by_device
    assert obs.flexibility_kwh is not None
    np.testing.assert_allclose(obs.flexibility_kwh[0], expected, rtol=1e-12)
    np.testing.assert_allclose(obs.soc_fraction[0][district.has_tank], 0.5)
