"""The learning signal by hand: the daily cost the evolution strategy's return is made of (the previous day's
last-hour ramp in, each peak counted as the 2020 cost counts it), the perturbed policy each online day runs
(theta + sigma eps, one eps a day), and the update the returns make."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from tclflex.aggregator import es
from tclflex.aggregator.base import DayOutcome
from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.policy import PolicyLayout, plan_shift
from tclflex.core.cost import day_relative_cost
from tclflex.core.errors import ConfigError


def test_daily_cost_by_hand() -> None:
    # ours 1, 4, 1 after a last hour of 3; the RBC 2, 3, 2 after 1
    #   ramping: |1-3| + |4-1| + |1-4| = 8 against |2-1| + |3-2| + |2-3| = 3
    #   1 - load factor: 1 - 2/4 = 1/2 against 1 - (7/3)/3 = 2/9
    #   daily peak and annual peak (the day's maximum, twice): 4 against 3
    #   net consumption: 6 against 7
    expected = (8 / 3 + (1 / 2) / (2 / 9) + 4 / 3 + 4 / 3 + 6 / 7) / 5
    got = day_relative_cost(np.array([1.0, 4.0, 1.0]), np.array([2.0, 3.0, 2.0]), 3.0, 1.0)
    assert got == pytest.approx(expected, rel=1e-12)
    # the first day has no ramp into it: 6 against 2
    first = (6 / 2 + (1 / 2) / (2 / 9) + 4 / 3 + 4 / 3 + 6 / 7) / 5
    assert day_relative_cost(np.array([1.0, 4.0, 1.0]), np.array([2.0, 3.0, 2.0]), None, None) == pytest.approx(first)
    # exports do not count as consumption (-1 + 3 + 1 -> 4) and a metric the RBC has at 0 counts as 1
    ours, ref = np.array([-1.0, 3.0, 1.0]), np.array([1.0, 1.0, 1.0])
    # ramping 7 (from 0) against 1 (from 0); 1 - LF: 1 - 1/3 = 2/3 against 0 -> 1; peaks 3 against 1; net 4 against 3
    assert day_relative_cost(ours, ref, 0.0, 0.0) == pytest.approx((7 / 1 + 1 + 3 + 3 + 4 / 3) / 5)


def test_ask_is_theta_plus_sigma_eps() -> None:
    config = es.ESConfig(sigma=0.3, population=2)
    theta = np.array([0.5, -1.0, 2.0])
    perturbed, eps = es.ask(es.init(theta), config, np.random.default_rng(11))
    np.testing.assert_array_equal(eps, np.random.default_rng(11).standard_normal(3))
    np.testing.assert_array_equal(perturbed, theta + 0.3 * eps)


def _hour(run_hour: int, past: np.ndarray, forecast: np.ndarray) -> Any:
    return SimpleNamespace(run_hour=run_hour, clock_hour=run_hour % 24, district_past_net_kwh=past,
                           district_forecast_net_kwh=forecast)  # fmt: skip


def test_the_online_days_run_theta_plus_sigma_eps_and_learn_from_their_costs() -> None:
    """Day d runs theta + sigma eps_d for all its hours (a fresh eps at each day's first hour), the ES is told
    -(the day's relative cost) with that eps, and after N = 2 days theta moves by Eq. (2)."""
    layout = PolicyLayout(3, 2)
    rng = np.random.default_rng(0)
    theta0 = rng.uniform(-0.5, 0.5, layout.size)
    config = es.ESConfig(learning_rate=0.2, sigma=0.05, population=2)
    aggregator = FilterAggregator(layout, theta0, config, np.random.default_rng(42))
    draws = np.random.default_rng(42)
    past, forecast = np.array([10.0, 12.0, 11.0]), np.array([13.0, 9.0, 14.0, 12.0])
    costs = [0.8, 0.6]
    eps_used = []
    for day, cost in enumerate(costs):
        eps = draws.standard_normal(layout.size)
        eps_used.append(eps)
        for hour in (0, 1, 23):
            out = aggregator.plan(cast(Any, _hour(24 * day + hour, past, forecast)))
            np.testing.assert_allclose(out.shift_kwh[0], plan_shift(layout, theta0 + 0.05 * eps, past, forecast, hour))
            np.testing.assert_allclose(out.share[0], layout.phi(theta0 + 0.05 * eps))
        np.testing.assert_array_equal(aggregator.theta, theta0)  # moves only after N days
        aggregator.end_of_day(DayOutcome(day, np.array([cost]), lambda: cast(Any, None)))
    f = -np.array(costs)  # returns: mean -0.7, population std 0.1
    step = 0.2 / (2 * 0.1) * ((f[0] - f.mean()) * eps_used[0] + (f[1] - f.mean()) * eps_used[1])
    np.testing.assert_allclose(aggregator.theta, theta0 + step, rtol=1e-12)


def test_init_holds_a_float_copy_of_theta() -> None:
    given = np.array([1, 2])
    state = es.init(given)
    given[0] = 5
    assert state.theta.dtype == np.float64 and state.theta.tolist() == [1.0, 2.0]


def test_antithetic_days_come_in_pairs_eps_and_minus_eps() -> None:
    config = es.ESConfig(sigma=0.5, population=4, antithetic=True)
    state, rng, drawn = es.init(np.zeros(2)), np.random.default_rng(2), []
    for day in range(4):
        theta_d, eps = es.ask(state, config, rng)
        np.testing.assert_array_equal(theta_d, state.theta + 0.5 * eps)
        drawn.append(eps)
        state = es.tell(state, config, eps, float(day))
    fresh = np.random.default_rng(2)
    first, second = fresh.standard_normal(2), fresh.standard_normal(2)
    np.testing.assert_array_equal(np.stack(drawn), np.stack([first, -first, second, -second]))


def test_tell_counts_updates_across_generations_and_refuses_a_non_finite_return() -> None:
    config = es.ESConfig(population=2)
    state = es.init(np.zeros(1))
    for day in range(3):  # one whole generation, then the first day of the next
        state = es.tell(state, config, np.array([1.0]), float(day))
    assert state.updates == 1 and len(state.returns) == 1
    with pytest.raises(ConfigError, match=r"^the daily return must be finite, got nan$"):
        es.tell(state, config, np.array([1.0]), float("nan"))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"learning_rate": 0.0}, r"^es\.learning_rate must be a finite number > 0, got 0\.0$"),
        ({"learning_rate": -0.1}, r"^es\.learning_rate must be a finite number > 0, got -0\.1$"),
        ({"sigma": 0.0}, r"^es\.sigma must be a finite number > 0, got 0\.0$"),
        ({"sigma": -1.0}, r"^es\.sigma must be a finite number > 0, got -1\.0$"),
        ({"population": 1}, r"^the ES population must be at least 2 \(and even when antithetic\)$"),
        ({"population": 3, "antithetic": True}, r"^the ES population must be at least 2 \(and even when antithetic\)$"),
    ],
)
def test_es_config_refuses_what_cannot_learn(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        es.ESConfig(**kwargs)
