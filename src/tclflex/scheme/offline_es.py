"""Evolution-strategy rollouts on the same day in parallel scenarios, offline (a switch, off in the paper's setup).

The paper's ES perturbs the policy online, one perturbation per day, so the N returns of an update come from N
different days and differ mostly by the days, not by the perturbations. With this switch the online pass runs
the unperturbed policy, and each day the aggregator evaluates N perturbations of theta on one and the same day
of a district built from the training (odd) months of the zone, autosized on those hours like the test split,
as N parallel scenarios of the simulator (common random numbers): the returns then differ only by the
perturbations. A "shadow" scenario runs the unperturbed policy through the training days one after the other;
each day the N perturbed scenarios start from the shadow's tank states. Their building controllers use the
online buildings' current kappa, frozen. The training district's days are used in a cycle.
"""

from __future__ import annotations

import numpy as np

from tclflex.aggregator import es
from tclflex.aggregator.filter import ScenarioFilter
from tclflex.aggregator.policy import PolicyLayout
from tclflex.control.building import BuildingControllers, ControllerConfig
from tclflex.control.parameters import ModelParameters
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.forecast.registry import make_forecaster
from tclflex.scheme.loop import LocalBuildings, run_closed_loop
from tclflex.sim import District, build_district, simulate
from tclflex.sim.policies import rbc_actions


def training_district(data: DistrictData) -> District:
    """The odd months of the data concatenated, a district of its own (devices autosized on those hours)."""
    return build_district(data.take_hours(np.flatnonzero(data.month % 2 == 1)))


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

    def _controllers(self, kappa: ModelParameters, n_scen: int) -> BuildingControllers:
        d = self.district
        cfg = ControllerConfig(
            horizon_h=self.controller_config.horizon_h,
            eps=self.controller_config.eps,
            solver=self.controller_config.solver,
            learn=False,
        )
        values = kappa.values.copy()
        values[:, [2, 5]] = d.capacity_kwh  # the buildings know the ratio to their own capacity, not this district's
        return BuildingControllers(
            np.tile(d.nominal_power_kw, (n_scen, 1)),
            np.tile(d.has_tank, (n_scen, 1)),
            ModelParameters(np.tile(values, (n_scen, 1))),
            cfg,
        )

    def evaluate_day(
        self, state: es.ESState, rng: np.random.Generator, kappa: ModelParameters
    ) -> tuple[es.ESState, FloatArray]:
        """Evaluate N perturbations of theta on the next training day; returns the updated state and the returns."""
        cfg = self.es_config
        d = self.district
        n_b = d.n_buildings
        thetas, noise = [state.theta], []
        probe = state
        for _ in range(cfg.population):
            theta, eps = es.ask(probe, cfg, rng)
            noise.append(eps)
            probe = es.ESState(probe.theta, (*probe.noise, eps), (*probe.returns, 0.0), probe.updates)
            thetas.append(theta)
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
