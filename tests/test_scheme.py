"""The closed loop of the paper's scheme: invariants, the calibration figures, determinism, ``tclflex run``."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from tclflex.core.errors import ConfigError
from tclflex.data import load_zone
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.scheme import run_scheme, training_net_demand
from tclflex.scheme.config import BuildingsConfig, RunConfig
from tclflex.sim import District
from tclflex.sim.evaluate import protocol_district, rbc_raw_costs, score_district_net

# Measured outside the project (the aggregator issue): exact 2020 dynamics, full year, the paper's structure
# with its initial policy, no ES update, true building parameters, no parameter learning.
CALIBRATION = {
    "oracle": {1: 64.5, 2: 68.5, 3: 70.0, 4: 68.1},
    "yesterday": {1: 73.1, 2: 78.7, 3: 81.5, 4: 75.9},
}
FIXED = RunConfig(es_enabled=False, buildings=BuildingsConfig(learn_parameters=False, parameter_spread=0.0))


def _training(zone: int) -> np.ndarray:
    data = load_zone(zone)
    return training_net_demand(no_storage_net_kwh(data), data.month)


@pytest.mark.parametrize("forecaster", ["oracle", "yesterday"])
@pytest.mark.parametrize("zone", [1, 2, 3, 4])
def test_calibration_figures(zone: int, forecaster: str) -> None:
    district, hours = protocol_district(load_zone(zone), "full-year")
    run = run_scheme(district, hours, FIXED.replace(forecaster=forecaster), 0, _training(zone))
    # the figures are given to one decimal: tclflex lands within 0.05 of each (rounding) plus 0.01; a one-hour
    # leak of the current hour's load into the aggregator moves them by 0.4-0.5
    assert run.evaluation.score == pytest.approx(CALIBRATION[forecaster][zone], abs=0.06)


def test_invariants_over_a_few_days(zone1: District) -> None:
    hours = slice(4000, 4000 + 24 * 4)
    run = run_scheme(zone1, hours, FIXED.replace(es_enabled=True), 7, _training(1))
    assert run.phi.sum() == pytest.approx(1.0) and (run.phi > 0).all()
    assert run.clipped_tank_hours == 0.0  # true parameters, oracle forecasts: the physics never clips
    again = score_district_net(run.district_net_kwh, rbc_raw_costs(zone1, hours), zone="1", protocol="full-year")
    assert again == run.evaluation  # the score is the code of `tclflex evaluate`
    assert len(run.daily_relative_cost) == 4
    assert run.score_so_far[-1] == pytest.approx(run.evaluation.score)


def test_flexibility_apportioning_switch(zone1: District) -> None:
    hours = slice(4000, 4000 + 24 * 4)
    fixed = run_scheme(zone1, hours, FIXED, 0, _training(1))
    flex = run_scheme(zone1, hours, FIXED.replace(apportion="flexibility"), 0, _training(1))
    assert flex.clipped_tank_hours == 0.0  # the requests change, the QPs still keep every tank in its bounds
    assert not np.allclose(flex.district_net_kwh, fixed.district_net_kwh)
    again = run_scheme(zone1, hours, FIXED.replace(apportion="flexibility"), 0, _training(1))
    np.testing.assert_array_equal(again.district_net_kwh, flex.district_net_kwh)
    with pytest.raises(ConfigError, match="apportion"):
        RunConfig(apportion="dynamic")


def test_es_moves_the_policy_and_same_seed_same_run(zone1: District) -> None:
    hours = slice(0, 24 * 8)
    config = RunConfig()  # the paper's: ES on, kappa learned from a perturbed start
    a = run_scheme(zone1, hours, config, 3, _training(1))
    b = run_scheme(zone1, hours, config, 3, _training(1))
    np.testing.assert_array_equal(a.district_net_kwh, b.district_net_kwh)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.allclose(a.omega, 1 / 25)  # two ES updates happened
    c = run_scheme(zone1, hours, config, 4, _training(1))
    assert not np.array_equal(a.district_net_kwh, c.district_net_kwh)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tclflex.app.cli", *args], capture_output=True, text=True, timeout=600)


def test_cli_run_outputs_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "out"
    base = ["run", "--zone", "2", "--seeds", "2", "--hours", "0:72", "--out", str(out), "--jobs", "1",
            "--config", "paper", "--forecaster", "oracle"]  # fmt: skip
    first = run_cli(*base, "--json")
    assert first.returncode == 0, first.stderr
    results = json.loads(first.stdout)
    assert [r["seed"] for r in results] == [0, 1]
    assert set(results[0]) == {"zone", "protocol", "hours", "score", "metrics", "raw", "seed"}
    assert results[0]["hours"] == 72 and results[0]["zone"] == 2
    for name in ("config.json", "summary.json", "summary.csv", "table.txt"):
        assert (out / name).is_file()
    seed1 = out / "zone2_full-year" / "seed1"
    for name in ("result.json", "learning_curve.csv", "parameter_error.csv"):
        assert (seed1 / name).is_file()
    assert "omega" in json.loads((seed1 / "result.json").read_text())["policy"]
    assert "No storage" in (out / "table.txt").read_text()
    # results exist: a second run must be told to resume
    again = run_cli(*base)
    assert again.returncode == 2 and "--resume" in again.stderr
    # lose seed 1 (as if interrupted): --resume redoes only it, with the same numbers
    (seed1 / "result.json").unlink()
    resumed = run_cli(*base, "--resume", "--json")
    assert resumed.returncode == 0, resumed.stderr
    assert "1 of 2 passes already done" in resumed.stderr
    assert json.loads(resumed.stdout) == results


def test_cli_run_bad_config(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[es]\nsigmaa = 0.1\n")
    out = run_cli("run", "--zone", "1", "--seeds", "1", "--hours", "0:48", "--config", str(bad))
    assert out.returncode == 2 and "unknown configuration key 'es.sigmaa'" in out.stderr
    out = run_cli("run", "--zone", "1", "--seeds", "0")
    assert out.returncode == 2 and "--seeds" in out.stderr


def test_same_day_offline_es(zone1: District) -> None:
    hours = slice(0, 24 * 4)
    config = RunConfig(es_same_day_offline=True)
    a = run_scheme(zone1, hours, config, 1, _training(1), training_data=load_zone(1))
    b = run_scheme(zone1, hours, config, 1, _training(1), training_data=load_zone(1))
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.allclose(a.omega, 1 / 25)  # one update per day, from 4 same-day rollouts
    with pytest.raises(ConfigError, match="training_data"):
        run_scheme(zone1, hours, config, 1, _training(1))


@dataclass
class _HindsightSetup:
    """Zone 1's buildings (true kappa, learning), persistence forecasts, the RBC's load and the filter's initial
    policy over ``hours``: what the hindsight ES's tests build their evaluator and closed loop from."""

    district: District
    hours: slice
    controllers: Any
    forecaster: Any
    rbc_net_kwh: np.ndarray
    layout: Any
    theta0: np.ndarray

    @classmethod
    def of(cls, zone1: District, hours: slice, seed: int) -> _HindsightSetup:
        from tclflex.aggregator.base import AggregatorContext
        from tclflex.aggregator.policy import PolicyLayout, initial_theta_from_share
        from tclflex.forecast.base import PersistenceForecaster
        from tclflex.scheme.parts import building_controllers
        from tclflex.scheme.tracking import true_parameters
        from tclflex.sim import simulate
        from tclflex.sim.policies import rbc_actions

        rng = np.random.default_rng(seed)
        controllers = building_controllers(zone1, BuildingsConfig(), 12, true_parameters(zone1), rng)
        rbc = simulate(zone1, rbc_actions(zone1.data.hour[hours], zone1.n_buildings), start=hours.start)
        layout = PolicyLayout(12, zone1.n_buildings)
        context = AggregatorContext(zone1.n_buildings, 12, hours.stop - hours.start, 1, _training(1))
        assert context.training_share_kwh is not None
        theta0 = initial_theta_from_share(layout, context.training_share_kwh)
        return cls(
            zone1, hours, controllers, PersistenceForecaster(zone1.data), rbc.district_net_kwh[0], layout, theta0
        )

    def evaluator(self, kind: Any, es_config: Any, **switches: Any) -> Any:
        """A ``HindsightDays`` (or a subclass, ``kind``) of these hours."""
        return kind(self.district, self.hours, self.forecaster, self.rbc_net_kwh, self.layout, self.controllers.config,
                    es_config, self.controllers.parameters, **switches)  # fmt: skip

    def run(self, evaluator: Any, es_config: Any, **loop_options: Any) -> Any:
        """The closed loop of these hours, the filter learning from ``evaluator``."""
        from tclflex.aggregator.filter import FilterAggregator
        from tclflex.scheme.loop import LocalBuildings, run_closed_loop

        aggregator = FilterAggregator(self.layout, self.theta0, es_config, np.random.default_rng(9),
                                      day_evaluator=evaluator)  # fmt: skip
        buildings = LocalBuildings(self.district, self.controllers, self.forecaster, self.hours)
        return run_closed_loop(buildings, self.hours, aggregator, reference_net_kwh=self.rbc_net_kwh, **loop_options)


def test_hindsight_replays_the_day_as_it_happened(zone1: District) -> None:
    """The hindsight ES's replay of a day with the policy the online pass ran that day gives the online day
    again, hour by hour (the same start states, forecasts, kappa and the previous hour's load), while theta and
    kappa learn from day to day; each perturbation is theta + sigma eps."""
    from tclflex.aggregator.es import ESConfig
    from tclflex.scheme.offline_es import HindsightDays

    setup = _HindsightSetup.of(zone1, slice(4000, 4000 + 24 * 3), seed=4)
    theta0 = setup.theta0
    es_config = ESConfig(learning_rate=0.01, sigma=0.01, population=4, antithetic=True)
    replays: list[np.ndarray] = []
    day_costs: list[float] = []

    class Recording(HindsightDays):
        def evaluate_day(self, state, rng, kappa):  # type: ignore[no-untyped-def]
            again = self.replay([state.theta])
            replays.append(again.district_net_kwh[0])
            day_costs.append(float(again.daily_relative_cost[0, 0]))  # its ramp from the hour before the day too
            twin = np.random.default_rng()
            twin.bit_generator.state = rng.bit_generator.state
            eps = twin.standard_normal(state.theta.shape)  # the first pair's eps, as the ES will draw it
            pair = [state.theta + 0.01 * eps, state.theta - 0.01 * eps]
            expected = -self.replay(pair).daily_relative_cost[:, 0]
            new_state, returns = super().evaluate_day(state, rng, kappa)
            np.testing.assert_allclose(returns[:2], expected, rtol=1e-12)
            assert returns[0] != returns[1]
            return new_state, returns

    trace = setup.run(setup.evaluator(Recording, es_config), es_config)
    np.testing.assert_allclose(np.concatenate(replays), trace.district_net_kwh[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(day_costs, trace.daily_relative_cost[0], rtol=1e-9)
    assert trace.policy_by_day is not None
    assert not np.array_equal(trace.policy_by_day[0], theta0) and not np.array_equal(*trace.policy_by_day[:2])
    kappa = trace.buildings.parameters_by_day if trace.buildings is not None else None
    assert kappa is not None and not np.array_equal(kappa[0], kappa[1])  # the buildings learn kappa meanwhile


def test_a_confirmed_step_is_taken_only_when_the_days_after_it_cost_less(zone1: District) -> None:
    """With ``confirm_days``, the ES's step (Eq. (2) by hand) is a candidate theta + step; the next day is replayed
    with theta and the candidate side by side, and the candidate becomes the policy only if it cost less."""
    from tclflex.aggregator.es import ESConfig
    from tclflex.scheme.offline_es import HindsightDays

    setup = _HindsightSetup.of(zone1, slice(4000, 4000 + 24 * 6), seed=4)
    es_config = ESConfig(learning_rate=0.05, sigma=0.01, population=4, antithetic=True)
    verdicts: list[bool] = []

    class Recording(HindsightDays):
        def evaluate_day(self, state, rng, kappa):  # type: ignore[no-untyped-def]
            assert self.confirmation is not None
            candidate = self.confirmation.candidate
            if candidate is not None:  # the day replayed with theta and the candidate, apart from the ES's replay
                cost_theta, cost_candidate = self.replay([state.theta, candidate]).daily_relative_cost[:, 0]
            twin = np.random.default_rng()
            twin.bit_generator.state = rng.bit_generator.state
            first, second = twin.standard_normal(state.theta.shape), twin.standard_normal(state.theta.shape)
            noise = np.stack([first, -first, second, -second])
            new_state, returns = super().evaluate_day(state, rng, kappa)
            f = returns - returns.mean()
            step = 0.05 / (4 * f.std()) * ((f - f.mean())[:, None] * noise).sum(axis=0)  # Eq. (2)
            if candidate is None:
                np.testing.assert_array_equal(new_state.theta, state.theta)
                start = state.theta
            else:
                verdicts.append(bool(cost_candidate < cost_theta))
                start = candidate if verdicts[-1] else state.theta
                np.testing.assert_array_equal(new_state.theta, start)
            pending = self.confirmation.candidate
            assert pending is not None  # a step proposed every day (K = 1), judged the day after (M = 1)
            np.testing.assert_allclose(pending, start + step, rtol=1e-12, atol=1e-15)
            return new_state, returns

    evaluator = setup.evaluator(Recording, es_config, confirm_days=1)
    trace = setup.run(evaluator, es_config)
    assert trace.policy_by_day is not None and len(verdicts) == 5
    assert True in verdicts and False in verdicts, verdicts  # both a step taken and one rejected
    assert evaluator.confirmation is not None
    assert (evaluator.confirmation.taken, evaluator.confirmation.rejected) == (sum(verdicts), 5 - sum(verdicts))


@pytest.mark.parametrize("day_return", ["day", "score"])
def test_a_replayed_days_cost_by_hand(zone1: District, day_return: str) -> None:
    """A replayed scenario's cost: the day's cost relative to the RBC's (``day``), or the run's score over the
    metered hours before the day and the scenario's day (``score``); with ``stored_worth``, less the electricity
    its tanks' energy at the day's end stands for (kWh_th x the day's mean 1 / efficiency), priced as the
    consumption metric prices it (1/5 / the RBC's consumption over the hours counted), by hand."""
    from tclflex.aggregator.base import HourObservation
    from tclflex.aggregator.es import ESConfig
    from tclflex.core import cost
    from tclflex.scheme.offline_es import HindsightDays

    setup = _HindsightSetup.of(zone1, slice(4000, 4048), seed=1)
    ref, theta = setup.rbc_net_kwh, setup.theta0
    plain, worth = (
        setup.evaluator(HindsightDays, ESConfig(population=2), stored_worth=stored, day_return=day_return)
        for stored in (False, True)
    )
    start = np.zeros((1, zone1.n_buildings, 2))
    start[0, :, 1] = 0.5  # the hot-water tanks half full, the cooling ones empty, at the second day's start
    observation = cast(HourObservation, SimpleNamespace(run_hour=24, soc_fraction=start))  # what start_day reads
    metered = 0.9 * ref[:24]  # the first day as if it had been metered so
    for evaluator in (plain, worth):
        evaluator.start_day(observation, metered)
    trace = plain.replay([theta, theta * 1.3])
    assert trace.buildings is not None
    end_kwh = trace.buildings.soc_kwh[:, -1]  # (S, B, 2)
    assert end_kwh.sum() > 0
    if day_return == "day":
        by_hand = trace.daily_relative_cost[:, 0]
        counted_ref = ref[24:48]
    else:
        counted_ref = ref[:48]
        reference_raw = {m: float(v) for m, v in cost.raw_costs(counted_ref).items()}
        by_hand = np.array(
            [cost.score_against(np.concatenate([metered, net]), reference_raw) / 100 for net in trace.district_net_kwh]
        )
    np.testing.assert_allclose(plain.day_costs(trace), by_hand, rtol=1e-12)
    stored_kwh_el = (end_kwh * (1 / zone1.efficiency[4024:4048]).mean(axis=0)).sum(axis=(1, 2))
    by_hand = by_hand - stored_kwh_el / (5 * np.clip(counted_ref, 0, None).sum())
    np.testing.assert_allclose(worth.day_costs(trace), by_hand, rtol=1e-12)
    with pytest.raises(ValueError, match="run hour 24 needs as many metered hours"):
        plain.start_day(observation, metered[:-1])


def test_the_score_return_of_the_online_policy_is_the_runs_score_so_far(zone1: District) -> None:
    """With ``day_return = "score"``, the replay of the policy the online pass ran costs, each day, the score the
    loop reports for the run so far (``Trace.score_so_far``, computed from the metered hours apart)."""
    from tclflex.aggregator.es import ESConfig
    from tclflex.scheme.offline_es import HindsightDays

    setup = _HindsightSetup.of(zone1, slice(4000, 4000 + 24 * 3), seed=2)
    es_config = ESConfig(learning_rate=0.01, sigma=0.01, population=4, antithetic=True)
    replayed: list[float] = []

    class Recording(HindsightDays):
        def evaluate_day(self, state, rng, kappa):  # type: ignore[no-untyped-def]
            replayed.append(float(self.day_costs(self.replay([state.theta]))[0]))
            return super().evaluate_day(state, rng, kappa)

    trace = setup.run(setup.evaluator(Recording, es_config, day_return="score"), es_config, score_days=True)
    np.testing.assert_allclose(replayed, trace.score_so_far[0] / 100, rtol=1e-9)
    assert trace.policy_by_day is not None and not np.array_equal(trace.policy_by_day[0], setup.theta0)


def test_confirmed_steps_by_hand() -> None:
    """The candidate's margin sums its cost less theta's over the confirmation days; it is taken when that sum is
    negative, rejected otherwise; a step proposed while one is pending is discarded."""
    from tclflex.scheme.offline_es import ConfirmedSteps

    check = ConfirmedSteps(2)
    check.propose(np.array([1.0, 2.0]), np.array([0.5, -0.5]))
    check.propose(np.array([9.0, 9.0]), np.array([1.0, 1.0]))  # pending: discarded
    assert check.candidate is not None
    np.testing.assert_array_equal(check.candidate, [1.5, 1.5])
    assert not check.judge(0.70, 0.68)  # one day of two: not yet
    assert check.margin == pytest.approx(-0.02) and check.seen == 1
    assert check.judge(0.60, 0.61)  # -0.02 + 0.01 < 0: taken
    np.testing.assert_array_equal(check.take(), [1.5, 1.5])
    assert check.candidate is None and (check.taken, check.rejected) == (1, 0)
    check.propose(np.array([0.0, 0.0]), np.array([1.0, 0.0]))
    assert check.margin == 0 and check.seen == 0
    assert not check.judge(0.5, 0.49) and not check.judge(0.5, 0.52)  # +0.01: rejected
    assert check.candidate is None and (check.taken, check.rejected) == (1, 1)
    check.propose(np.array([0.0, 0.0]), np.array([1.0, 0.0]))
    assert not check.judge(0.5, 0.49) and not check.judge(0.5, 0.51)  # a tie is not a gain
    assert check.candidate is None
    for call in (check.take, lambda: check.judge(0.5, 0.5), lambda: ConfirmedSteps(0), lambda: ConfirmedSteps(1, 2.0)):
        with pytest.raises(ValueError):
            call()
    # with a t threshold: differences -0.03, -0.01 (mean -0.02, standard error 0.01, t = -2) pass 1.9, not 2.1
    for threshold, taken in ((1.9, True), (2.1, False)):
        check = ConfirmedSteps(2, threshold)
        check.propose(np.zeros(1), np.ones(1))
        assert not check.judge(0.5, 0.47)
        assert check.judge(0.5, 0.49) is taken


def test_tclflex_run_without_a_configuration_runs_the_best_one(tmp_path: Path) -> None:
    """No --config: mpc_district (the receding-horizon LP with the learned seq2seq+district+schedule+cooling+weekly
    forecasts), written as the run's resolved configuration; --config paper: the paper's scheme as published. --help
    names both. On a district of 40 days from 1 July (its forecasts, correction and cooling trees made in seconds,
    whatever the cache holds)."""
    from helpers import tiny_folder
    from tclflex.app.cli import main
    from tclflex.scheme.config import load_config

    folder = tiny_folder(tmp_path / "district", 1, 3, 40, 181)
    for extra, name in (([], "mpc_district"), (["--config", "paper"], "paper")):
        out = tmp_path / name
        args = ["run", "--data", str(folder), "--seeds", "1", "--hours", "0:24", "--out", str(out), "-q", *extra]
        assert main(args) == 0
        written = json.loads((out / "config.json").read_text())["config"]
        assert written == json.loads(json.dumps(load_config(name).to_dict()))
    best = load_config("mpc_district")
    assert best.aggregator == "mpc" and best.forecaster == "seq2seq+district+schedule+cooling+weekly"
    assert load_config("paper").aggregator == "filter" and load_config("paper").es_enabled
    text = run_cli("run", "--help").stdout
    assert "Without --config: mpc_district" in " ".join(text.split()) and "--config paper" in text
    out = run_cli("run", "--forecaster", "seq2seq+weekly+district", "--seeds", "1")  # options out of order
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "forecaster must be oracle, persistence, yesterday, or (seq2seq|seq2seq-mape)" in out.stderr.splitlines()[-1]
    # the forecasters by how their names are made, not the 75 names
    grammar = "(seq2seq|seq2seq-mape)[+gbm][+district][+schedule[+cooling]][+yesterday|+weekly]"
    assert "[--forecaster NAME]" in text and grammar in "".join(text.split())
