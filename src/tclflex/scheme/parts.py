"""The parts of a closed-loop run, resolved from its configuration once: the buildings' controllers and the
aggregator (the paper's filter with its ES, the receding-horizon LP, or a user's ``module:Class``). The parts get
objects, never the whole configuration."""

from __future__ import annotations

import importlib
import os
import sys

import numpy as np

from tclflex.aggregator.base import Aggregator, AggregatorContext
from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.mpc import CostReference, MpcAggregator, RecedingHorizonPlanner
from tclflex.aggregator.oracle import PlanAggregator, plan_perfect_foresight
from tclflex.aggregator.policy import PolicyLayout, initial_theta_from_share
from tclflex.control.building import BuildingControllers, ControllerConfig
from tclflex.control.parameters import AdagradConfig, ModelParameters
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.data import DistrictData
from tclflex.forecast.base import Forecaster
from tclflex.scheme.config import BuildingsConfig, RunConfig
from tclflex.scheme.offline_es import HindsightDays, SameDayRollouts, training_district
from tclflex.scheme.tracking import controllers_for
from tclflex.sim import District, simulate
from tclflex.sim.evaluate import rbc_raw_costs
from tclflex.sim.policies import rbc_actions


def building_controllers(
    district: District,
    config: BuildingsConfig,
    horizon_h: int,
    truth: ModelParameters,
    rng: np.random.Generator,
) -> BuildingControllers:
    """The buildings' controllers, their kappa started at the truth perturbed by ``parameter_spread``."""
    spread = config.parameter_spread
    initial = ModelParameters.perturbed(truth.values, rng, spread) if spread > 0 else truth
    return controllers_for(
        district,
        initial,
        horizon_h=horizon_h,
        eps=config.qp_eps,
        solver=config.qp_solver,
        learn=config.learn_parameters,
        adagrad=AdagradConfig(learning_rate=config.pem_learning_rate),
        estimator=config.parameter_estimator,
        early_fits=config.early_parameter_fits,
    )


def oracle_plan_aggregator(district: District, hours: slice, horizon_h: int) -> PlanAggregator:
    """The perfect-foresight plan over ``hours`` (``aggregator.oracle.plan_perfect_foresight``) as requests: each
    building's planned device electricity minus its no-storage electricity, hour by hour."""

    def replay(actions: FloatArray) -> FloatArray:
        return np.asarray(simulate(district, actions, start=hours.start).district_net_kwh[0])

    plan = plan_perfect_foresight(district, hours, rbc_raw_costs(district, hours), replay)
    run = simulate(district, plan.actions, start=hours.start, record=True)
    assert run.device_electricity_kwh is not None
    shift = (run.device_electricity_kwh[0] - district.no_storage_electricity_kwh()[hours]).sum(axis=-1)
    return PlanAggregator(shift, horizon_h)


def _import_module(name: str) -> object:
    """The module ``name``, found on the path or, as ``python -m`` would find it, in the current folder."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        here = os.getcwd()
        if exc.name != name.split(".")[0] or here in sys.path:
            raise
        sys.path.insert(0, here)
        return importlib.import_module(name)


def user_aggregator(spec: str, context: AggregatorContext) -> Aggregator:
    """A user's aggregator from ``module:Class`` (or ``module:function``), built from the run's context."""
    module_name, _, attribute = spec.partition(":")
    try:
        factory = getattr(_import_module(module_name), attribute)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"aggregator {spec!r}: cannot be imported ({exc})") from None
    aggregator = factory(context)
    if not isinstance(aggregator, Aggregator):
        raise ConfigError(f"aggregator {spec!r} is not an Aggregator (needs_flexibility, plan, record, end_of_day)")
    return aggregator


def make_aggregator(
    config: RunConfig,
    context: AggregatorContext,
    rng: np.random.Generator,
    controller_config: ControllerConfig,
    training_data: DistrictData | None,
    *,
    district: District | None = None,
    hours: slice | None = None,
    forecaster: Forecaster | None = None,
    reference_net_kwh: FloatArray | None = None,
    initial_parameters: ModelParameters | None = None,
) -> Aggregator:
    """The aggregator ``config.aggregator`` names, with its ES (``rng``) and, for the ``mpc`` and the same-day
    rollouts, the district of the training months (``training_data``, the zone's full data); the ``oracle``
    plans the run's ``hours`` of the ``district`` with perfect foresight; the hindsight ES replays the run's days
    of the ``district`` with its ``forecaster`` and the buildings' kappa (from ``initial_parameters``) against the
    RBC's load (``reference_net_kwh``)."""
    if ":" in config.aggregator:
        return user_aggregator(config.aggregator, context)
    if config.aggregator == "oracle":
        if district is None or hours is None:
            raise ConfigError("the oracle aggregator needs the run's district and hours")
        return oracle_plan_aggregator(district, hours, config.horizon_h)
    layout = PolicyLayout(config.horizon_h, context.n_buildings, hourly_gain=config.hourly_gain)
    assert context.training_share_kwh is not None  # filled from training_net_kwh when not given
    theta = initial_theta_from_share(layout, context.training_share_kwh)
    if config.es_same_day_offline and config.apportion != "fixed":
        raise ConfigError("es_same_day_offline rollouts use the paper's fixed apportioning only")
    evaluator: SameDayRollouts | HindsightDays | None = None
    if config.es_enabled and config.es_hindsight:
        if district is None or hours is None or forecaster is None or reference_net_kwh is None:
            raise ConfigError("es_hindsight needs the run's district, hours, forecaster and reference load")
        if initial_parameters is None:
            raise ConfigError("es_hindsight needs the buildings' initial kappa")
        evaluator = HindsightDays(
            district, hours, forecaster, reference_net_kwh, layout, controller_config, config.es,
            initial_parameters, flexibility=config.apportion == "flexibility",
            days_per_update=config.es_hindsight_days, confirm_days=config.es_hindsight_confirm_days,
            confirm_t=config.es_hindsight_confirm_t,
            stored_worth=config.es_hindsight_stored_worth, day_return=config.es_hindsight_return,
        )  # fmt: skip
    if config.es_enabled and config.es_same_day_offline:
        if training_data is None:
            raise ConfigError("es_same_day_offline needs the zone's full data (training_data)")
        evaluator = SameDayRollouts(
            training_district(training_data),
            config.forecaster,
            training_data,
            layout,
            controller_config,
            config.es,
            config.forecast_weights,
        )
    es_config = config.es if config.es_enabled else None
    if config.aggregator == "filter":
        return FilterAggregator(
            layout, theta, es_config, rng, flexibility=config.apportion == "flexibility", day_evaluator=evaluator
        )
    if training_data is None:
        raise ConfigError("the mpc aggregator needs the zone's full data (training_data) for its cost reference")
    train = training_district(training_data)
    rbc_train = simulate(train, rbc_actions(train.data.hour, context.n_buildings)).district_net_kwh[0]
    planner = RecedingHorizonPlanner(
        context.n_hours, CostReference.from_rbc_load(rbc_train), config.mpc_warm_start, config.mpc_tank_hours or None
    )
    fallback = FilterAggregator(layout, theta, es_config, rng, flexibility=True, day_evaluator=evaluator)
    return MpcAggregator(planner, fallback, config.mpc_horizon_h, config.forecaster)
