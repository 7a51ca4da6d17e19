"""The building controllers in closed loop with the simulator: tracking, clipping, parameter learning."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tclflex.control.parameters import (
    AdagradConfig,
    MeteredHours,
    ModelParameters,
    adagrad_step,
    least_squares_parameters,
    pem_loss_and_gradient,
    predicted_electricity,
)
from tclflex.core.errors import ConfigError
from tclflex.core.physics import COP_LIMIT, carnot_cop
from tclflex.forecast.base import OracleForecaster
from tclflex.scheme.tracking import controllers_for, moving_average_requests, track_requests, true_parameters
from tclflex.sim import District, simulate

SRC = Path(__file__).resolve().parents[1] / "src" / "tclflex"


def feasible_requests(district: District, start: int, n: int):  # type: ignore[no-untyped-def]
    """Requests that a known plan meets: the shifts that charge-at-night, discharge-by-day actions realised
    (what the physics delivered, clipped or not, is feasible by construction)."""
    hour = district.data.hour[start : start + n]
    actions = np.where((hour >= 9) & (hour <= 21), -0.012, 0.03)[:, None, None] * np.ones((1, 9, 2))
    tr = simulate(district, actions, start=start, record=True)
    assert tr.device_electricity_kwh is not None
    idle = district.no_storage_electricity_kwh()[start : start + n].sum(-1)
    shift = tr.device_electricity_kwh[0].sum(-1) - idle  # (n, B)
    padded = np.concatenate([shift, np.zeros((24, 9))])

    def requests(t: int, horizon: int) -> np.ndarray:
        return np.ascontiguousarray(padded[t - start : t - start + horizon].T)

    return requests


def test_follows_a_feasible_request_without_clipping(zone1: District) -> None:
    start, n = 4008, 72  # from 1 a.m.: the schedule charges first
    assert zone1.data.hour[start] == 1
    run = track_requests(
        zone1, controllers_for(zone1, learn=False), feasible_requests(zone1, start, n), OracleForecaster(zone1.data),
        slice(start, start + n),
    )  # fmt: skip
    assert (run.status == 0).all()
    assert not run.clipped.any()
    # the only tracking error left is the eps * ||u||^2 bias, eps / (1/eta)^2 relative (~1e-5)
    err = np.abs(run.tracking_error_kwh)
    assert (err <= 1e-4 * np.abs(run.requested_kwh) + 1e-6).all()
    assert np.abs(run.requested_kwh).max() > 1.0  # the requests were not trivially zero


def test_true_parameters_never_clipped_under_the_aggregator(zone1: District) -> None:
    hours = slice(4300, 4300 + 96)
    run = track_requests(
        zone1, controllers_for(zone1, learn=False), moving_average_requests(zone1), OracleForecaster(zone1.data), hours
    )
    assert not run.clipped.any()
    assert run.clipped_energy_share() < 1e-12


def test_pem_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    truth = np.tile([0.2, 8.0, 500.0, 0.006, 0.9, 50.0, 0.008], (3, 1))
    initial = ModelParameters.perturbed(truth, rng)
    n = 24
    hours = MeteredHours(
        rng.uniform(1, 10, (3, n, 2)), rng.uniform(5, 50, (3, n, 2)), rng.uniform(15, 35, (3, n)),
        rng.uniform(0, 1, (3, n, 2)), rng.uniform(0, 1, (3, n, 2)),
    )  # fmt: skip
    mask = np.ones((3, 2), dtype=bool)
    theta = rng.uniform(0.9, 1.1, (3, 7))
    _, grad = pem_loss_and_gradient(theta, initial, hours, mask)
    for j in range(7):
        e = np.zeros(7)
        e[j] = 1e-6
        up = pem_loss_and_gradient(theta + e, initial, hours, mask)[0]
        down = pem_loss_and_gradient(theta - e, initial, hours, mask)[0]
        np.testing.assert_allclose(grad[:, j], (up - down) / 2e-6, rtol=1e-5, atol=1e-6)


def test_true_parameters_predict_the_meter_exactly(zone1: District) -> None:
    start, n = 3000, 48
    actions = np.random.default_rng(1).uniform(-0.1, 0.1, (n, 9, 2))
    tr = simulate(zone1, actions, start=start, record=True)
    assert tr.soc_kwh is not None and tr.device_electricity_kwh is not None
    cap = zone1.capacity_kwh
    after = tr.soc_kwh[0] / cap
    before = np.concatenate([np.zeros((1, 9, 2)), after[:-1]])
    t_out = zone1.data.weather[start : start + n, 0]
    hours = MeteredHours(
        np.moveaxis(tr.device_electricity_kwh[0], 0, 1),
        np.moveaxis(zone1.thermal_load_kwh[start : start + n], 0, 1),
        np.tile(t_out, (9, 1)),
        np.moveaxis(before, 0, 1),
        np.moveaxis(after, 0, 1),
    )
    pred = predicted_electricity(true_parameters(zone1), hours)
    np.testing.assert_allclose(pred[:, :, 0], hours.device_electricity_kwh[:, :, 0], rtol=1e-9, atol=1e-9)
    has = zone1.has_tank[:, 1]
    np.testing.assert_allclose(pred[has, :, 1], hours.device_electricity_kwh[has, :, 1], rtol=1e-9, atol=1e-9)


def _synthetic_hours(params: ModelParameters, t_out: np.ndarray, rng: np.random.Generator) -> MeteredHours:
    """Hours metered exactly as Eq. (8) says, for the given kappa: random loads and states of charge."""
    p, n = t_out.shape
    hours = MeteredHours(np.zeros((p, n, 2)), rng.uniform(5, 50, (p, n, 2)), t_out, rng.uniform(0.05, 0.95, (p, n, 2)),
                         rng.uniform(0.05, 0.95, (p, n, 2)))  # fmt: skip
    return MeteredHours(predicted_electricity(params, hours), *dataclasses.astuple(hours)[1:])


def test_least_squares_recovers_kappa_from_a_day_of_exact_data() -> None:
    """A day of hours that Eq. (8) describes exactly, from kappa 15 % off: every parameter to 1e-6, including a
    building whose outdoor temperature puts its COP at the 20 limit in some hours (those hours tell only the
    tank's capacity and loss), and another without a hot-water tank (its heater's values kept)."""
    rng = np.random.default_rng(3)
    truth = np.array([[0.2, 8.0, 900.0, 0.006, 0.9, 20.0, 0.008],
                      [0.24, 9.0, 200.0, 0.004, 0.85, 90.0, 0.01],
                      [0.22, 7.5, 600.0, 0.008, 0.9, 1e-5, 0.008]])  # fmt: skip
    t_out = rng.uniform(18.0, 34.0, (3, 24))
    t_out[0, :5] = [8.5, 9.0, 7.0, 10.0, 8.1]  # COP held at 20 at the truth: below 0, or above 20
    assert (carnot_cop(t_out[0, :5], 0.2, 8.0) == COP_LIMIT).all()
    mask = np.array([[True, True], [True, True], [True, False]])
    hours = _synthetic_hours(ModelParameters(truth), t_out, rng)
    initial = ModelParameters(truth * np.array([1.15, 0.87, 1.12, 0.85, 1.1, 0.9, 1.15]))
    fitted = least_squares_parameters(initial, initial, hours, mask)
    expected = truth.copy()
    expected[2, 4:] = initial.values[2, 4:]  # no hot-water tank: nothing to fit
    np.testing.assert_allclose(fitted.values, expected, rtol=1e-6)


def test_least_squares_keeps_kappa_where_the_data_do_not_determine_it() -> None:
    """A heat pump that stayed off all day (no electricity, no load) and a tank that never moved: their values are
    kept, not replaced by a degenerate fit; kappa stays within the theta bounds of the initial values."""
    rng = np.random.default_rng(4)
    truth = np.array([[0.2, 8.0, 900.0, 0.006, 0.9, 20.0, 0.008]] * 2)
    hours = _synthetic_hours(ModelParameters(truth), rng.uniform(20.0, 30.0, (2, 24)), rng)
    e, q, t, before, after = (x.copy() for x in dataclasses.astuple(hours))
    e[0, :, 0] = q[0, :, 0] = 0.0  # building 0's heat pump off, its tank idle
    after[0, :, 0] = before[0, :, 0] = 0.5
    after[1, :, 1] = before[1, :, 1] = 0.3  # building 1's hot-water tank never moved
    current = ModelParameters(truth * 1.1)
    fitted = least_squares_parameters(current, current, MeteredHours(e, q, t, before, after), np.ones((2, 2), bool))
    np.testing.assert_array_equal(fitted.values[0, :4], current.values[0, :4])
    np.testing.assert_array_equal(fitted.values[1, 4:], current.values[1, 4:])
    np.testing.assert_allclose(fitted.values[0, 4:], truth[0, 4:], rtol=1e-9)
    np.testing.assert_allclose(fitted.values[1, :4], truth[1, :4], rtol=1e-6)
    narrow = least_squares_parameters(current, ModelParameters(truth * 1.5), hours, np.ones((2, 2), bool), (0.9, 1.1))
    assert (narrow.values >= truth * 1.5 * 0.9 - 1e-12).all()  # the truth lies outside 1.5 x [0.9, 1.1]


def _started_off(zone1: District):  # type: ignore[no-untyped-def]
    """Zone 1's true kappa, an initial kappa 20 % off (seed 0), the moving-average requests, the oracle forecasts and
    the parameters the buildings have (eta_tech, T_target, cooling tank's two; the heater's three where a tank)."""
    truth = true_parameters(zone1).values
    initial = ModelParameters.perturbed(truth, np.random.default_rng(0))
    has = np.column_stack([np.ones((9, 4), dtype=bool), zone1.has_tank[:, [1, 1, 1]]])
    return truth, initial, moving_average_requests(zone1), OracleForecaster(zone1.data), has


def test_least_squares_learning_in_the_loop(zone1: District) -> None:
    """The buildings' controllers with ``estimator="least-squares"``, started 20 % off: after the first day's update
    every kappa is the truth to 1e-6 (Adagrad, the paper's, is still percents off); the log keeps the day's kappa."""
    truth, initial, requests, forecaster, has = _started_off(zone1)
    runs = {}
    for estimator in ("least-squares", "adagrad"):
        controllers = controllers_for(zone1, initial, estimator=estimator)
        track_requests(zone1, controllers, requests, forecaster, slice(3000, 3048))
        runs[estimator] = controllers
    fitted = runs["least-squares"].log[1].parameters
    np.testing.assert_allclose(fitted[has], truth[has], rtol=1e-6)
    np.testing.assert_array_equal(runs["least-squares"].log[0].parameters, initial.values)
    assert np.abs(runs["adagrad"].log[1].parameters / truth - 1)[has].max() > 0.05
    with pytest.raises(ConfigError, match="estimator must be one of 'adagrad', 'least-squares', got 'newton'"):
        controllers_for(zone1, estimator="newton")


def test_adagrad_step_by_hand() -> None:
    theta, acc = adagrad_step(np.ones((1, 2)), np.zeros((1, 2)), np.array([[2.0, -0.5]]), AdagradConfig())
    np.testing.assert_allclose(theta, [[1 - 0.01 * 2 / (2 + 1e-8), 1 + 0.01 * 0.5 / (0.5 + 1e-8)]])
    np.testing.assert_allclose(acc, [[4.0, 0.25]])


def test_learning_lowers_errors_and_clipping(zone1: District) -> None:
    truth = true_parameters(zone1).values
    initial = ModelParameters.perturbed(truth, np.random.default_rng(0))
    requests = moving_average_requests(zone1)
    forecaster = OracleForecaster(zone1.data)
    days = 150
    learned = track_requests(zone1, controllers_for(zone1, initial), requests, forecaster, slice(0, 24 * days))
    log = learned.learning_log
    assert len(log) == days
    rmse = np.array([e.prediction_rmse_kwh.mean() for e in log])
    assert rmse[-10:].mean() < 0.5 * rmse[:10].mean()
    identifiable = [0, 2, 4, 5]  # eta_tech, cooling capacity, heater efficiency, DHW capacity
    has = np.column_stack([np.ones((9, 3), dtype=bool), zone1.has_tank[:, [1, 1]]])
    err_start = np.abs(log[0].parameters / truth - 1)[:, identifiable][has[:, [0, 1, 2, 3]]].mean()
    err_end = np.abs(log[-1].parameters / truth - 1)[:, identifiable][has[:, [0, 1, 2, 3]]].mean()
    assert err_end < 0.6 * err_start
    # the same late hours with the initial, unlearned parameters clip more of the energy asked
    late = slice(24 * (days - 30), 24 * days)
    fixed = track_requests(
        zone1, controllers_for(zone1, initial, learn=False), requests, forecaster, slice(0, 24 * days)
    )
    assert learned.clipped_energy_share(late) < 0.5 * fixed.clipped_energy_share(late)


def test_same_seed_same_run(zone1: District) -> None:
    def run(seed: int) -> np.ndarray:
        initial = ModelParameters.perturbed(true_parameters(zone1).values, np.random.default_rng(seed))
        out = track_requests(
            zone1, controllers_for(zone1, initial), moving_average_requests(zone1), OracleForecaster(zone1.data),
            slice(0, 48),
        )  # fmt: skip
        return out.district_net_kwh

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_bad_parameters_and_config(zone1: District) -> None:
    bad = true_parameters(zone1).values.copy()
    bad[0, 2] = 0.0
    with pytest.raises(ConfigError, match="capacities must be positive"):
        ModelParameters(bad)
    with pytest.raises(ConfigError, match="horizon_h"):
        controllers_for(zone1, horizon_h=0)


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


@pytest.mark.parametrize("package", ["control", "aggregator"])
def test_controllers_never_import_the_simulator(package: str) -> None:
    files = list((SRC / package).glob("*.py"))
    if package == "control":
        assert files
    for path in files:
        assert not any(m.startswith("tclflex.sim") for m in _imports(path)), path


def test_early_fits_learn_kappa_within_the_first_day(zone1: District) -> None:
    """With ``early_fits``, the least squares also run at each hour's end before the first daily update: after two
    hours kappa is still the initial one (three hours at least), after twelve it is the truth to 1e-6, with no
    update logged yet; without them it stays the initial kappa until the day's end. Adagrad refuses them."""
    truth, initial, requests, forecaster, has = _started_off(zone1)
    kappa = {}
    for early, n in ((True, 2), (True, 12), (False, 12)):
        controllers = controllers_for(zone1, initial, estimator="least-squares", early_fits=early)
        track_requests(zone1, controllers, requests, forecaster, slice(3000, 3000 + n))
        assert controllers.log == []
        kappa[early, n] = controllers.parameters.values
    np.testing.assert_array_equal(kappa[True, 2], initial.values)
    np.testing.assert_allclose(kappa[True, 12][has], truth[has], rtol=1e-6)
    np.testing.assert_array_equal(kappa[False, 12], initial.values)
    with pytest.raises(ConfigError, match="early_fits needs the least-squares estimator, got 'adagrad'"):
        controllers_for(zone1, early_fits=True)
