"""The paper's aggregator: the filter and apportioning of Eqs. (1a)-(1c), trained online by the evolution strategy.

Each day the aggregator runs theta + sigma eps (a fresh eps, ``es.ask``) and, after the day, gives the ES the
day's return F_d = -(the day's cost relative to the RBC) (``es.tell``); every N days theta moves (Eq. (2)).
Beyond the paper, a :class:`DayEvaluator` can take over the learning: the online pass then runs the unperturbed
theta and, after each day, the evaluator moves theta from returns it measures itself (the same-day rollouts of
``scheme.offline_es``: on a training day, or the run's own day replayed in hindsight).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from tclflex.aggregator import es
from tclflex.aggregator.base import Apportioned, DayOutcome, HourObservation
from tclflex.aggregator.policy import Layout, plan_shift
from tclflex.control.parameters import ModelParameters
from tclflex.core.types import FloatArray


class DayEvaluator(Protocol):
    """Moves theta after each online day from returns it measures itself (``scheme.offline_es``)."""

    def start_day(self, observation: HourObservation, metered_net_kwh: FloatArray) -> None:
        """The first hour of a run day: its observation and the metered district load of the run's hours before
        it, (run_hour,)."""
        ...

    def evaluate_day(
        self, state: es.ESState, rng: np.random.Generator, kappa: ModelParameters
    ) -> tuple[es.ESState, FloatArray]: ...


class FilterAggregator:
    """Eqs. (1a)-(1c) with theta = [omega, phi (, hourly gains)] (``PolicyLayout``), learning by the ES.

    Args:
        layout: where omega and phi sit in theta.
        theta: the initial policy (``policy.initial_theta``).
        es_config: the ES's hyper-parameters, or None for no learning (theta kept).
        rng: the ES's random numbers.
        flexibility: apportion by what the buildings can still absorb or shed (beyond the paper).
        day_evaluator: learn from same-day rollouts instead of the online days' returns.
    """

    def __init__(
        self,
        layout: Layout,
        theta: FloatArray,
        es_config: es.ESConfig | None,
        rng: np.random.Generator,
        *,
        flexibility: bool = False,
        day_evaluator: DayEvaluator | None = None,
    ) -> None:
        self.layout = layout
        self.state = es.init(theta)
        self.es_config = es_config
        self.rng = rng
        self.needs_flexibility = flexibility
        self.day_evaluator = day_evaluator
        self._theta_day, self._eps_day = self.state.theta, np.zeros_like(self.state.theta)
        self._metered_kwh: list[float] = []  # the district's metered load hour by hour (scenario 0)

    @property
    def theta(self) -> FloatArray:
        """The current (unperturbed) policy."""
        return self.state.theta

    def start_hour(self, observation: HourObservation) -> None:
        """At the first hour of each run day: the day's theta, perturbed by a fresh eps with the online ES."""
        if observation.run_hour % 24 == 0:
            if self.day_evaluator is not None:
                self.day_evaluator.start_day(observation, np.array(self._metered_kwh))
            if self.es_config is not None and self.day_evaluator is None:
                self._theta_day, self._eps_day = es.ask(self.state, self.es_config, self.rng)
            else:
                self._theta_day = self.state.theta

    def requests(self, observation: HourObservation) -> Apportioned:
        """Eqs. (1a)-(1c) with the day's theta, for one scenario: the district's shift and Phi."""
        shift = plan_shift(
            self.layout,
            self._theta_day,
            observation.district_past_net_kwh,
            observation.district_forecast_net_kwh,
            hour_of_day=observation.clock_hour,
        )
        return Apportioned(shift[None], self.layout.phi(self._theta_day)[None], self.needs_flexibility)

    def plan(self, observation: HourObservation) -> Apportioned:
        self.start_hour(observation)
        return self.requests(observation)

    def record(self, district_net_kwh: FloatArray) -> None:
        self._metered_kwh.append(float(district_net_kwh[0]))

    def end_of_day(self, outcome: DayOutcome) -> None:
        if self.day_evaluator is not None:
            self.state, _ = self.day_evaluator.evaluate_day(self.state, self.rng, outcome.parameters)
        elif self.es_config is not None:
            self.state = es.tell(self.state, self.es_config, self._eps_day, -float(outcome.relative_cost[0]))


class ScenarioFilter:
    """Eqs. (1a)-(1c) with one fixed theta per scenario (the ES's perturbations evaluated side by side)."""

    def __init__(self, layout: Layout, thetas: list[FloatArray] | FloatArray, *, flexibility: bool = False) -> None:
        self.layout = layout
        self.thetas = list(thetas)
        self.needs_flexibility = flexibility
        self._shares = np.stack([layout.phi(theta) for theta in self.thetas])  # fixed: computed once

    def plan(self, observation: HourObservation) -> Apportioned:
        past, forecast = observation.district_past_net_kwh, observation.district_forecast_net_kwh
        shifts = [plan_shift(self.layout, theta, past, forecast, observation.clock_hour) for theta in self.thetas]
        return Apportioned(np.stack(shifts), self._shares, self.needs_flexibility)

    def record(self, district_net_kwh: FloatArray) -> None:
        pass

    def end_of_day(self, outcome: DayOutcome) -> None:
        pass
