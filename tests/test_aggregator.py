"""The aggregator: the NES update by hand and on a quadratic, the filter and apportioning, configuration."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tclflex.aggregator import es
from tclflex.aggregator.policy import PolicyLayout, initial_theta, plan_requests
from tclflex.core.errors import ConfigError
from tclflex.forecast.base import OracleForecaster, no_storage_net_kwh
from tclflex.scheme.config import BuildingsConfig, RunConfig, config_from_dict, load_config, named_configs
from tclflex.scheme.tracking import moving_average_requests
from tclflex.sim import District


def test_one_update_by_hand() -> None:
    config = es.ESConfig(learning_rate=0.5, sigma=0.1, population=2)
    state = es.init(np.array([1.0, 2.0]))
    e1, e2 = np.array([1.0, 0.0]), np.array([0.0, 2.0])
    state = es.tell(state, config, e1, 3.0)
    assert state.updates == 0 and np.array_equal(state.theta, [1.0, 2.0])
    state = es.tell(state, config, e2, 1.0)
    # mean F = 2, sigma_R = 1: theta + 0.5 / (2 * 1) * ((3 - 2) e1 + (1 - 2) e2) = [1.25, 1.5]
    np.testing.assert_allclose(state.theta, [1.25, 1.5])
    assert state.updates == 1 and state.returns == ()


def test_no_step_when_returns_are_equal() -> None:
    config = es.ESConfig(population=2)
    state = es.init(np.zeros(3))
    for eps in (np.ones(3), -np.ones(3)):
        state = es.tell(state, config, eps, 5.0)
    assert np.array_equal(state.theta, np.zeros(3)) and state.updates == 1


def test_antithetic_pairs() -> None:
    config = es.ESConfig(population=4, antithetic=True, sigma=0.5)
    state = es.init(np.zeros(4))
    rng = np.random.default_rng(0)
    theta1, eps1 = es.ask(state, config, rng)
    state = es.tell(state, config, eps1, 1.0)
    theta2, eps2 = es.ask(state, config, rng)
    np.testing.assert_array_equal(eps2, -eps1)
    np.testing.assert_allclose(theta1 + theta2, 0.0)
    with pytest.raises(ConfigError, match="even"):
        es.ESConfig(population=3, antithetic=True)


def test_converges_on_a_quadratic() -> None:
    target = np.array([0.5, -1.0, 2.0])
    config = es.ESConfig(learning_rate=0.05, sigma=0.1, population=8, antithetic=True)
    rng = np.random.default_rng(1)
    state = es.init(np.zeros(3))
    for _ in range(8 * 400):
        theta, eps = es.ask(state, config, rng)
        state = es.tell(state, config, eps, -float(((theta - target) ** 2).sum()))
    assert np.linalg.norm(state.theta - target) < 0.1


def test_same_seed_same_trajectory() -> None:
    def run(seed: int) -> np.ndarray:
        config, rng, state = es.ESConfig(), np.random.default_rng(seed), es.init(np.ones(5))
        for _ in range(12):
            theta, eps = es.ask(state, config, rng)
            state = es.tell(state, config, eps, float(-np.abs(theta).sum()))
        return state.theta

    np.testing.assert_array_equal(run(2), run(2))
    assert not np.array_equal(run(2), run(3))


def test_initial_policy(zone1: District) -> None:
    layout = PolicyLayout(12, 9)
    net = no_storage_net_kwh(zone1.data)
    training = net[zone1.data.month % 2 == 1]
    theta = initial_theta(layout, training)
    np.testing.assert_allclose(layout.omega(theta), 1 / 25)
    share = np.clip(training, 0, None).sum(axis=0)
    np.testing.assert_allclose(layout.phi(theta), share / share.sum(), rtol=1e-12)
    # any perturbation keeps Phi on the simplex
    noisy = theta + np.random.default_rng(0).normal(0, 3, theta.shape)
    phi = layout.phi(noisy)
    assert (phi > 0).all() and phi.sum() == pytest.approx(1.0)


def test_plan_requests_by_hand() -> None:
    layout = PolicyLayout(horizon_h=1, n_buildings=2)  # 3 taps, horizon 1
    theta = np.array([0.2, 0.5, 0.3, 0.0, np.log(3.0)])  # Phi = [1/4, 3/4]
    past = np.array([[1.0], [3.0]])  # aggregate 4 at t-1
    forecast = np.array([[2.0, 1.0], [4.0, 5.0]])  # aggregate 6 at t, 6 at t+1
    requests = plan_requests(layout, theta, past, forecast)
    delta = 0.2 * 4 + 0.5 * 6 + 0.3 * 6 - 6  # (1a) - (1b)
    np.testing.assert_allclose(requests[:, 0], [delta / 4, 3 * delta / 4])


def test_hourly_gain_by_hand(zone1: District) -> None:
    """The richer policy: hour t+k's shift times 1 + g of its hour of the day; g = 0 is the paper's policy."""
    layout = PolicyLayout(horizon_h=2, n_buildings=2, hourly_gain=True)
    assert layout.size == 5 + 2 + 24
    plain = PolicyLayout(horizon_h=2, n_buildings=2)
    theta = np.concatenate([[0.0, 0.0, 0.5, 0.5, 0.0], [0.0, np.log(3.0)], np.zeros(24)])
    past = np.zeros((2, 2))
    forecast = np.array([[1.0, 0.0, 3.0, 3.0], [1.0, 0.0, 3.0, 3.0]])  # aggregate 2, 0, 6, 6
    paper = plan_requests(plain, theta[:7], past, forecast)  # t: (2 + 0) / 2 - 2 = -1; t+1: (0 + 6) / 2 = +3
    np.testing.assert_allclose(paper.sum(axis=0), [-1.0, 3.0])
    np.testing.assert_array_equal(plan_requests(layout, theta, past, forecast, hour_of_day=5), paper)
    theta[7 + 23], theta[7 + 0] = 0.5, -0.25  # hour 23 shifts 1.5x, hour 0 0.75x
    requests = plan_requests(layout, theta, past, forecast, hour_of_day=23)  # t at 23:00, t+1 at 0:00
    np.testing.assert_allclose(requests.sum(axis=0), [-1.5, 2.25])
    np.testing.assert_allclose(requests[:, 1], [2.25 / 4, 3 * 2.25 / 4])  # Phi unchanged
    np.testing.assert_allclose(layout.phi(theta), plain.phi(theta[:7]))
    with pytest.raises(ConfigError, match="hour of the day"):
        plan_requests(layout, theta, past, forecast)
    training = no_storage_net_kwh(zone1.data)[zone1.data.month % 2 == 1]
    nine = PolicyLayout(horizon_h=2, n_buildings=9, hourly_gain=True)
    start = initial_theta(nine, training)
    np.testing.assert_array_equal(nine.gain(start), 1.0)
    np.testing.assert_array_equal(start[:-24], initial_theta(PolicyLayout(2, 9), training))
    with pytest.raises(ConfigError, match="hourly_gain"):
        RunConfig(hourly_gain=True, es_same_day_offline=True)
    with pytest.raises(ConfigError, match="es_hindsight and es_same_day_offline"):
        RunConfig(es_hindsight=True, es_same_day_offline=True)
    for key in ("es_hindsight", "es_same_day_offline"):
        with pytest.raises(ConfigError, match=f"^{key} is a way to evaluate the ES, which es_enabled = false switch"):
            RunConfig(es_enabled=False, **{key: True})
    with pytest.raises(ConfigError, match=r"^es_hindsight replays the filter aggregator's days; the 'mpc' aggregator"):
        RunConfig(es_hindsight=True, aggregator="mpc")
    with pytest.raises(ConfigError, match="es_hindsight_days must be"):
        RunConfig(es_hindsight=True, es_hindsight_days=0)
    with pytest.raises(ConfigError, match=r"^buildings.early_parameter_fits needs buildings.parameter_estimator = 'l"):
        BuildingsConfig(early_parameter_fits=True)
    with pytest.raises(ConfigError, match=r"^es_hindsight_confirm_days changes the hindsight ES; set es_hindsight = t"):
        RunConfig(es_hindsight_confirm_days=7)
    with pytest.raises(ConfigError, match=r"^es_hindsight_stored_worth changes the hindsight ES; set es_hindsight = t"):
        RunConfig(es_hindsight_stored_worth=True)
    with pytest.raises(ConfigError, match=r"^es_hindsight_return changes the hindsight ES; set es_hindsight = t"):
        RunConfig(es_hindsight_return="score")
    with pytest.raises(ConfigError, match=r"^es_hindsight_confirm_t tests the confirmation days' gain; it needs es_h"):
        RunConfig(es_hindsight=True, es_hindsight_confirm_days=1, es_hindsight_confirm_t=1.9)
    with pytest.raises(ConfigError, match=r"^es_hindsight_return must be one of 'day', 'score', got 'year'"):
        RunConfig(es_hindsight=True, es_hindsight_return="year")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^es_hindsight_confirm_days must be a finite number >= 0 and <= 366"):
        RunConfig(es_hindsight=True, es_hindsight_confirm_days=-1)


def test_flexibility_apportioning_by_hand() -> None:
    layout = PolicyLayout(horizon_h=2, n_buildings=2)  # 5 taps, horizon 2
    theta = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, np.log(3.0)])  # omega = identity, Phi = [1/4, 3/4]
    past = np.zeros((2, 2))
    forecast = np.array([[2.0, 1.0, 0.0, 0.0], [4.0, 5.0, 0.0, 0.0]])
    identity = plan_requests(layout, theta, past, forecast)
    np.testing.assert_allclose(identity, 0.0)  # an identity filter asks for no shift
    theta[1], theta[2], theta[3] = 0.5, 0.5, 0.0  # aggregate 6, 6: target(t) = (0 + 6) / 2 = 3 -> -3; t+1: 0
    flexibility = np.array([[1.0, 2.0], [3.0, 0.0]])  # up: 1, 3; down: 2, 0
    requests = plan_requests(layout, theta, past, forecast, flexibility)
    # shed 3 kWh at t: all from building 1 (Phi 1/4 x 2 against 3/4 x 0); hour t+1 asks nothing
    np.testing.assert_allclose(requests[:, 0], [-3.0, 0.0])
    np.testing.assert_allclose(requests[:, 1], [0.0, 0.0], atol=1e-12)
    theta[1], theta[2], theta[3] = 0.0, 0.5, 0.5
    forecast_up = np.array([[1.0, 0.0, 3.0, 3.0], [1.0, 0.0, 3.0, 3.0]])  # aggregate 2, 0, 6, 6
    requests = plan_requests(layout, theta, past, forecast_up, flexibility)  # t+1: (0 + 6) / 2 - 0 = +3
    np.testing.assert_allclose(requests[:, 0], [-1.0, 0.0])  # t: (2 + 0) / 2 - 2 = -1, all from building 1
    np.testing.assert_allclose(requests[:, 1], [3.0 * 0.25 * 1 / (0.25 + 2.25), 3.0 * 2.25 / 2.5])
    none = plan_requests(layout, theta, past, forecast_up, np.zeros((2, 2)))  # no flexibility: the paper's Phi
    np.testing.assert_allclose(none, plan_requests(layout, theta, past, forecast_up))


def test_plan_requests_truncates_and_rescales() -> None:
    layout = PolicyLayout(horizon_h=1, n_buildings=1)
    theta = np.array([0.2, 0.5, 0.3, 0.0])
    past = np.array([[np.nan]])  # before the start of the run
    forecast = np.array([[6.0, 2.0]])
    delta = (0.5 * 6 + 0.3 * 2) * (1.0 / 0.8) - 6
    np.testing.assert_allclose(plan_requests(layout, theta, past, forecast)[0, 0], delta)


def test_filter_equals_the_fixed_moving_average(zone1: District) -> None:
    # two implementations of the paper's initial policy with oracle forecasts agree (away from the edges)
    layout = PolicyLayout(12, 9)
    net = no_storage_net_kwh(zone1.data)
    theta = initial_theta(layout, net)  # Phi over the whole year, as moving_average_requests uses
    fixed = moving_average_requests(zone1)
    oracle = OracleForecaster(zone1.data)
    for t in (100, 3000, 7000):
        ours = plan_requests(layout, theta, net[t - 12 : t].T, oracle.net_demand_kwh(t, 24))
        np.testing.assert_allclose(ours, fixed(t, 12), rtol=1e-9, atol=1e-9)


def test_config_files(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text('forecaster = "yesterday"\nes_enabled = false\n[es]\nsigma = 0.05\n[buildings]\nqp_eps = 1e-5\n')
    config = load_config(toml)
    assert config.forecaster == "yesterday" and not config.es_enabled
    assert config.es.sigma == 0.05 and config.buildings.qp_eps == 1e-5
    yaml_file = tmp_path / "c.yaml"
    yaml_file.write_text("es:\n  population: 6\n")
    assert load_config(yaml_file).es.population == 6
    with pytest.raises(ConfigError, match=r"unknown configuration key 'es\.sigmaa'"):
        config_from_dict({"es": {"sigmaa": 1}})
    with pytest.raises(ConfigError, match="must be a number"):
        config_from_dict({"horizon_h": "twelve"})
    with pytest.raises(ConfigError, match="unknown configuration key 'foo'"):
        config_from_dict({"foo": 1})
    assert config_from_dict(RunConfig().to_dict()) == RunConfig()


def test_shipped_configurations_load() -> None:
    """Every file of configs/ is a valid configuration (unknown keys and bad values are errors), and the
    mpc ones say what the README's rows say."""
    from pathlib import Path

    from tclflex.forecast.registry import FORECASTER_NAMES

    folder = Path(__file__).resolve().parents[1] / "configs"  # the repository's link to the shipped ones
    configs = {p.stem: load_config(p) for p in sorted(folder.glob("*.toml"))}
    assert len(configs) >= 9
    assert set(configs) == set(named_configs())
    assert all(load_config(name) == config for name, config in configs.items())  # by name, from any folder
    for config in configs.values():
        assert config.forecaster in FORECASTER_NAMES
    assert (configs["mpc"].mpc_horizon_h, configs["mpc"].forecaster) == (24, "oracle")
    weekly = configs["mpc_weekly"]
    assert (weekly.aggregator, weekly.mpc_horizon_h, weekly.forecaster) == ("mpc", 36, "seq2seq+weekly")
    assert (weekly.mpc_tank_hours, configs["mpc"].mpc_tank_hours) == (12, 0)
    assert (weekly.buildings.parameter_estimator, configs["paper"].buildings.parameter_estimator) == (
        "least-squares", "adagrad")  # fmt: skip
    truth = configs["mpc_weekly_true_parameters"]
    assert not truth.buildings.learn_parameters and truth.buildings.parameter_spread == 0
    assert truth.replace(buildings=weekly.buildings) == weekly  # mpc_weekly but for the buildings' models
    assert configs["paper_hindsight_confirmed"] == configs["paper_hindsight"].replace(
        es_hindsight_confirm_days=14, es_hindsight_confirm_t=1.771
    )
    from tclflex.app.reproduce import default_methods

    rows = {m.name: m.config for m in default_methods(quick=True)}
    assert rows["mpc_seq2seq_weekly"] == weekly  # the report's rows are the files' configurations
    early = dataclasses.replace(weekly.buildings, early_parameter_fits=True)
    best = weekly.replace(forecaster="seq2seq+district+schedule+cooling+weekly", buildings=early)
    assert rows["mpc_seq2seq_district"] == configs["mpc_district"] == best
    assert rows["mpc_oracle"] == best.replace(forecaster="oracle")  # the best controller with oracle forecasts
    assert rows["ours_seq2seq"] == configs["paper"] == RunConfig(forecaster="seq2seq")  # the paper's defaults
    assert rows["ours_oracle"] == RunConfig()
    assert rows["flex_no_es_seq2seq_yday"] == RunConfig(
        forecaster="seq2seq+yesterday", apportion="flexibility", es_enabled=False
    )


def test_configuration_errors_name_the_file_key_value_and_choices(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # a named configuration is found from any folder
    assert load_config("mpc_weekly").mpc_horizon_h == 36
    with pytest.raises(ConfigError, match=r"no configuration named 'nope'; the named ones are .*mpc_weekly"):
        load_config("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text('aggregator = "lp"\n')
    allowed = (
        r"bad.toml: aggregator must be one of 'filter', 'mpc', 'oracle' \(or a module:Class of your own\); got 'lp'"
    )
    with pytest.raises(ConfigError, match=allowed):
        load_config(bad)
    bad.write_text('[buildings]\nqp_solver = "osqp"\n')
    with pytest.raises(ConfigError, match=r"buildings.qp_solver must be one of 'active-set', 'cvxpy'; got 'osqp'"):
        load_config(bad)
    bad.write_text('forecaster = "prophet"\n')
    with pytest.raises(
        ConfigError, match=r"bad.toml: forecaster must be oracle, .*\(seq2seq\|seq2seq-mape\)\[\+gbm\].*; got 'prophet'"
    ):
        load_config(bad)
    bad.write_text("[es]\nsigmaa = 0.1\n")
    with pytest.raises(ConfigError, match=r"unknown configuration key 'es.sigmaa' \(the keys of \[es\]: learning_rate"):
        load_config(bad)
