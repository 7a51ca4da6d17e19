"""Evolution-strategy rollouts on the same day in parallel scenarios (switches, off in the paper's setup).

The paper's ES perturbs the policy online, one perturbation per day, so the N returns of an update come from N
different days and differ mostly by the days, not by the perturbations. With this switch the online pass runs
the unperturbed policy, and each day the aggregator evaluates N perturbations of theta on one and the same day
of a district built from the training (odd) months of the zone, autosized on those hours like the test split,
as N parallel scenarios of the simulator (common random numbers): the returns then differ only by the
perturbations. A "shadow" scenario runs the unperturbed policy through the training days one after the other;
each day the N perturbed scenarios start from the shadow's tank states. Their building controllers use the
online buildings' current kappa, frozen. The training district's days are used in a cycle.

Beyond that, :class:`HindsightDays` evaluates the N perturbations on the run's own day, once it has ended: the day
is replayed from the states it started from (the tanks' charge observed at its first hour, the district load of
the hour before) with each perturbed policy, as N parallel scenarios of the run's district, with the forecasts the
buildings made that day and the buildings' kappa as it stands at the day's end. Everything it reads was metered
by the end of the day: no data of a later hour. With a confirmation (:class:`ConfirmedSteps`), a step of theta is
only a candidate until the replays of the days after it show that it pays on days it was not fitted on.
"""

from __future__ import annotations

from dataclasses import replace
from typing import get_args

import numpy as np

from tclflex.aggregator import es
from tclflex.aggregator.base import HourObservation
from tclflex.aggregator.filter import ScenarioFilter
from tclflex.aggregator.policy import PolicyLayout
from tclflex.control.building import BuildingControllers, ControllerConfig
from tclflex.control.parameters import ModelParameters
from tclflex.core import cost
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData
from tclflex.forecast.base import Forecaster, no_storage_net_kwh
from tclflex.forecast.registry import make_forecaster
from tclflex.scheme.config import HindsightReturn
from tclflex.scheme.loop import LocalBuildings, Trace, run_closed_loop
from tclflex.sim import District, build_district, simulate
from tclflex.sim.policies import rbc_actions

DAY_RETURNS: tuple[str, ...] = get_args(HindsightReturn)


def training_district(data: DistrictData) -> District:
    """The odd months of the data concatenated, a district of its own (devices autosized on those hours)."""
    return build_district(data.take_hours(np.flatnonzero(data.month % 2 == 1)))


def frozen_controllers(
    district: District, config: ControllerConfig, kappa: ModelParameters, n_scen: int
) -> BuildingControllers:
    """The district's controllers for ``n_scen`` scenarios at once, with ``kappa`` (B rows) and no learning."""
    cfg = ControllerConfig(horizon_h=config.horizon_h, eps=config.eps, solver=config.solver, learn=False)
    return BuildingControllers(
        np.tile(district.nominal_power_kw, (n_scen, 1)),
        np.tile(district.has_tank, (n_scen, 1)),
        ModelParameters(np.tile(kappa.values, (n_scen, 1))),
        cfg,
    )


def perturbations(
    state: es.ESState, config: es.ESConfig, rng: np.random.Generator
) -> tuple[list[FloatArray], list[FloatArray]]:
    """The N perturbed policies theta + sigma eps of one update and their eps (in pairs where antithetic)."""
    thetas, noise = [], []
    probe = state
    for _ in range(config.population):
        theta, eps = es.ask(probe, config, rng)
        noise.append(eps)
        probe = es.ESState(probe.theta, (*probe.noise, eps), (*probe.returns, 0.0), probe.updates)
        thetas.append(theta)
    return thetas, noise


class SameDayRollouts:
    """The offline evaluator (see the module docstring)."""

    def __init__(
        self,
        district: District,
        forecaster: str,
        full_data: DistrictData,
        layout: PolicyLayout,
        controller_config: ControllerConfig,
        es_config: es.ESConfig,
        forecast_weights: str = "",
    ) -> None:
        self.district = district
        self.layout = layout
        self.es_config = es_config
        self.controller_config = controller_config
        self.forecaster = make_forecaster(forecaster, district.data, full_data, weights=forecast_weights)
        self.idle_net = no_storage_net_kwh(district.data)
        n = district.n_hours
        self.rbc_net = simulate(district, rbc_actions(district.data.hour[:n], district.n_buildings)).district_net_kwh[0]
        self.n_days = n // 24
        self.day = 0
        self.shadow_soc = np.zeros((district.n_buildings, 2))
        self.shadow_prev: float | None = None

    def start_day(self, observation: HourObservation, metered_net_kwh: FloatArray) -> None:
        """Nothing: the offline days start from the shadow scenario's states."""

    def _controllers(self, kappa: ModelParameters, n_scen: int) -> BuildingControllers:
        values = kappa.values.copy()
        values[:, [2, 5]] = self.district.capacity_kwh  # the ratio to their own capacity, not this district's
        return frozen_controllers(self.district, self.controller_config, ModelParameters(values), n_scen)

    def evaluate_day(
        self, state: es.ESState, rng: np.random.Generator, kappa: ModelParameters
    ) -> tuple[es.ESState, FloatArray]:
        """Evaluate N perturbations of theta on the next training day; returns the updated state and the returns."""
        cfg = self.es_config
        d = self.district
        n_b = d.n_buildings
        perturbed, noise = perturbations(state, cfg, rng)
        thetas = [state.theta, *perturbed]
        n_scen = len(thetas)
        start = 24 * self.day
        before = (self.shadow_prev, float(self.rbc_net[start - 1])) if self.shadow_prev is not None else None
        day = slice(start, start + 24)
        buildings = LocalBuildings(
            d,
            self._controllers(kappa, n_scen),
            self.forecaster,
            day,
            n_scenarios=n_scen,
            initial_soc_kwh=np.tile(self.shadow_soc, (n_scen, 1, 1)),
            known_from_hour=0,  # the training days before this one are the aggregator's past
            meter=False,
        )
        trace = run_closed_loop(
            buildings, day, ScenarioFilter(self.layout, thetas), reference_net_kwh=self.rbc_net[day], before=before
        )
        returns = -trace.daily_relative_cost[1:, 0]
        for eps, value in zip(noise, returns, strict=True):
            state = es.tell(state, cfg, eps, float(value))
        self.shadow_soc = trace.soc_kwh[0, -1]
        self.shadow_prev = float(trace.district_net_kwh[0, -1])
        self.day += 1
        if self.day >= self.n_days:  # a new cycle through the training days starts from empty tanks
            self.day, self.shadow_soc, self.shadow_prev = 0, np.zeros((n_b, 2)), None
        return state, returns


class ConfirmedSteps:
    """A step of theta taken only once days it was not fitted on confirm it (``es_hindsight_confirm_days``).

    A step the ES proposes is held as a candidate theta + step; each of the next ``days`` days is replayed with
    the current theta and the candidate side by side (common random numbers), and the candidate replaces theta
    when its cost relative to the RBC, summed over those days, is lower; with ``t_threshold`` > 0, only when the
    days' differences are also significant: their mean over its standard error (a one-sided t statistic) below
    ``-t_threshold`` (where the differences do not vary, their sum's sign alone decides). The costs are those
    the evaluator's returns are the negatives of (``HindsightDays.day_costs``). One candidate at a time: a step
    proposed while one is pending is discarded (with K = 7 days a step and M = 14, every other one). The ES keeps
    perturbing the current theta meanwhile; a step proposed the day a candidate is taken was fitted around the
    theta before it and starts from the candidate, and where M is not a multiple of K a candidate taken within a
    generation leaves that generation's perturbations drawn around two thetas.
    """

    def __init__(self, days: int, t_threshold: float = 0.0) -> None:
        if days < 1:
            raise ValueError(f"a confirmation needs at least one day, got {days}")
        if t_threshold < 0 or (t_threshold > 0 and days < 2):
            raise ValueError(f"a t threshold ({t_threshold}) must be >= 0, and > 0 only over 2 days or more")
        self.days = days
        self.t_threshold = t_threshold
        self._differences: list[float] = []  # the candidate's cost less the current theta's, day by day
        self.candidate: FloatArray | None = None
        self.taken = 0  # candidates taken, and rejected at their verdict (a diagnostic)
        self.rejected = 0

    @property
    def margin(self) -> float:
        """The candidate's cost less the current theta's, summed over the days judged so far."""
        return float(sum(self._differences))

    @property
    def seen(self) -> int:
        """The days judged so far."""
        return len(self._differences)

    def judge(self, current_cost: float, candidate_cost: float) -> bool:
        """Record one confirmation day's costs (relative to the RBC); True when the candidate is now taken."""
        if self.candidate is None:
            raise ValueError("no candidate to judge")
        self._differences.append(candidate_cost - current_cost)
        if self.seen < self.days:
            return False
        taken = self.margin < 0
        spread = float(np.std(self._differences, ddof=1)) if self.t_threshold else 0.0
        if taken and spread > 0:
            taken = bool(self.margin / self.seen / (spread / np.sqrt(self.seen)) < -self.t_threshold)
        self.taken += taken
        self.rejected += not taken
        if not taken:
            self.candidate = None
        return taken

    def propose(self, theta: FloatArray, step: FloatArray) -> None:
        """A new step from ``theta``: the candidate, unless one is still pending."""
        if self.candidate is None:
            self.candidate, self._differences = theta + step, []

    def take(self) -> FloatArray:
        """The confirmed candidate, which is then no longer pending."""
        if self.candidate is None:
            raise ValueError("no candidate to take")
        theta, self.candidate = self.candidate, None
        return theta


class HindsightDays:
    """The hindsight evaluator (see the module docstring): after each day of the run, its N perturbations replayed
    on that day, from its start, in parallel scenarios; theta moves every K days (``es.tell`` on the pooled
    returns), or, with a confirmation, when the days after a step confirm it.

    The replay is the day as it happened but for the policy: the same tank states at its start, the same
    forecasts, the same kappa (the buildings update theirs at the end of each run day, so a day runs on the kappa
    of the day before's end), the same district load before it; the unperturbed theta replayed gives the online
    day again.

    Args:
        district: the run's district; hours: the run's hours.
        forecaster: the run's forecaster (its forecasts for the day's hours are the ones the buildings made).
        reference_net_kwh: (N,) the RBC's district load over the run's hours (the returns are relative to it).
        initial_parameters: the buildings' kappa at the start of the run.
        days_per_update: K, the days whose replays one update pools (N perturbations a day, each day's returns
            less their mean, so that the days' differences cancel): theta moves every K days.
        known_from_hour: the first hour whose no-storage demand the aggregator knows (the run's first).
        confirm_days: M > 0: each step a candidate until M replayed days confirm it (:class:`ConfirmedSteps`).
        confirm_t: the t statistic the confirmation days' gain must pass (0: a lower sum is enough).
        stored_worth: value the energy a replay leaves in the tanks at the day's end (:meth:`day_costs`).
        day_return: what a replayed day's return is the negative of (:meth:`day_costs`): ``day``, the day's cost
            relative to the RBC (the paper's daily return); ``score``, the run's score so far with the day as
            the scenario replayed it.
    """

    def __init__(
        self,
        district: District,
        hours: slice,
        forecaster: Forecaster,
        reference_net_kwh: FloatArray,
        layout: PolicyLayout,
        controller_config: ControllerConfig,
        es_config: es.ESConfig,
        initial_parameters: ModelParameters,
        *,
        flexibility: bool = False,
        days_per_update: int = 1,
        known_from_hour: int | None = None,
        confirm_days: int = 0,
        confirm_t: float = 0.0,
        stored_worth: bool = False,
        day_return: HindsightReturn = "day",
    ) -> None:
        self.district, self.start, self.stop = district, hours.start, hours.stop
        self.forecaster = forecaster
        self.reference_net_kwh = np.asarray(reference_net_kwh, dtype=np.float64)
        self.layout, self.controller_config, self.es_config = layout, controller_config, es_config
        # what an update pools (ESConfig refuses a population below 2, so K below 1 too)
        self.pooled = replace(es_config, population=es_config.population * days_per_update)
        self.flexibility = flexibility
        self.known = hours.start if known_from_hour is None else known_from_hour
        self._kappa = initial_parameters  # what the buildings run the current day on
        self._day: tuple[int, FloatArray, float | None] | None = None  # the day's first run hour, its states
        self.confirmation = ConfirmedSteps(confirm_days, confirm_t) if confirm_days else None
        self.stored_worth = stored_worth
        if day_return not in DAY_RETURNS:
            raise ValueError(f"day_return must be one of {DAY_RETURNS}, got {day_return!r}")
        self.day_return = day_return
        self._metered_kwh = np.zeros(0)  # the district's metered load of the run's hours before the day

    def start_day(self, observation: HourObservation, metered_net_kwh: FloatArray) -> None:
        """The states the day starts from: the tanks' charge now (one scenario) and the metered load before it."""
        soc_kwh = np.asarray(observation.soc_fraction)[0] * self.district.capacity_kwh
        self._metered_kwh = np.asarray(metered_net_kwh, dtype=np.float64)
        if self._metered_kwh.shape != (observation.run_hour,):
            raise ValueError(
                f"run hour {observation.run_hour} needs as many metered hours, got {self._metered_kwh.shape}"
            )
        previous = float(self._metered_kwh[-1]) if self._metered_kwh.size else None
        self._day = (observation.run_hour, soc_kwh, previous)

    def _hours(self) -> tuple[slice, FloatArray]:
        """The day begun at the last ``start_day``: its hours of the data and the RBC's load over them."""
        if self._day is None:
            raise ValueError("a replay needs the day's start (start_day)")
        first = self._day[0]
        begin = self.start + first
        day = slice(begin, min(begin + 24, self.stop))
        return day, self.reference_net_kwh[first : first + day.stop - day.start]

    def replay(self, thetas: list[FloatArray]) -> Trace:
        """The day begun at the last ``start_day``, replayed with each policy of ``thetas`` as a scenario."""
        day, ref = self._hours()
        assert self._day is not None
        first, soc_kwh, previous = self._day
        n_scen = len(thetas)
        before = (previous, float(self.reference_net_kwh[first - 1])) if previous is not None and first > 0 else None
        buildings = LocalBuildings(
            self.district,
            frozen_controllers(self.district, self.controller_config, self._kappa, n_scen),
            self.forecaster,
            day,
            n_scenarios=n_scen,
            initial_soc_kwh=np.tile(soc_kwh, (n_scen, 1, 1)),
            known_from_hour=self.known,
            meter=False,
        )
        policies = ScenarioFilter(self.layout, thetas, flexibility=self.flexibility)
        return run_closed_loop(buildings, day, policies, reference_net_kwh=ref, before=before)

    def day_costs(self, trace: Trace) -> FloatArray:
        """(S,) what each replayed scenario's day cost: with ``day_return = "day"``, the day's cost relative to the
        RBC (``core.cost.day_relative_cost``, the paper's daily return); with ``"score"``, the run's score (the
        five metrics relative to the RBC's, ``core.cost.score``) over its hours so far, the metered ones before the
        day and the scenario's day. The day's relative cost weighs each day by the RBC's own that day and knows
        nothing of the run's peak or its 730-hour load-factor blocks; the score so far is what the run is judged by.

        With ``stored_worth``, less the worth of the energy left in the scenario's tanks at the day's end. A day's
        cost alone rewards a policy for ending the day with emptier tanks: the energy it did not buy that day must
        be bought the next. Each kWh of heat stored is worth the electricity that makes it, the day's mean of
        1 / efficiency (the heat pump's COP, the heater's efficiency), priced as the consumption metric prices
        electricity: 1/5 divided by the RBC's consumption over the hours the cost counts (all of it, even where the
        next hours' net load will be negative and that energy free to the metric). The day's own hours only:
        nothing of the next day is read. With ``"score"``, a day's differences between scenarios shrink as the run
        goes on (one day among more), so a confirmation's sum weighs early days more."""
        day, ref = self._hours()
        if self.day_return == "day":
            costs = np.asarray(trace.daily_relative_cost[:, 0], dtype=np.float64)
            counted_ref = ref
        else:
            counted_ref = np.concatenate([self.reference_net_kwh[: self._metered_kwh.size], ref])
            n_scen = trace.district_net_kwh.shape[0]
            so_far = np.concatenate([np.tile(self._metered_kwh, (n_scen, 1)), trace.district_net_kwh], axis=1)
            costs = cost.score(cost.relative_costs(cost.raw_costs(so_far), cost.raw_costs(counted_ref)))
        ref_kwh = float(np.clip(counted_ref, 0.0, None).sum())
        if not self.stored_worth or trace.buildings is None or ref_kwh <= 0:
            return costs
        kwh_el_per_kwh_th = np.mean(1.0 / self.district.efficiency[day], axis=0)  # (B, 2)
        stored_kwh_el = (trace.buildings.soc_kwh[:, -1] * kwh_el_per_kwh_th).sum(axis=(1, 2))  # (S,)
        return np.asarray(costs - stored_kwh_el / (5 * ref_kwh), dtype=np.float64)

    def evaluate_day(
        self, state: es.ESState, rng: np.random.Generator, kappa: ModelParameters
    ) -> tuple[es.ESState, FloatArray]:
        """Replay the day just ended with N perturbations of theta; the updated state and the N returns.
        ``kappa``: the buildings' parameters at the day's end (the next day's). With a confirmation, the state's
        theta is the current one or the candidate just confirmed, and Eq. (2)'s step goes to a new candidate."""
        thetas, noise = perturbations(state, self.es_config, rng)
        check = self.confirmation
        candidate = check.candidate if check is not None else None
        costs = self.day_costs(self.replay(thetas if candidate is None else [*thetas, state.theta, candidate]))
        returns = -costs[: len(thetas)]
        before = state
        for eps, value in zip(noise, returns - returns.mean(), strict=True):  # the day's own baseline
            state = es.tell(state, self.pooled, eps, float(value))
        if check is not None:
            theta = before.theta
            if candidate is not None:
                current_cost, candidate_cost = costs[-2:]
                if check.judge(float(current_cost), float(candidate_cost)):
                    theta = check.take()
            step = state.theta - before.theta
            if state.updates > before.updates and step.any():  # Eq. (2)'s step (none where the returns tied)
                check.propose(theta, step)
            state = replace(state, theta=theta)
        self._kappa, self._day = kappa, None
        return state, returns
