"""Configuration of a closed-loop run: frozen dataclasses, one docstring per field, read from TOML or YAML.

A configuration file has the top-level keys of :class:`RunConfig`, with the sections ``[es]`` and
``[buildings]``; an unknown key anywhere is an error, and so is a value of the wrong type or outside a key's
choices (the message names the file, the key, the value and what is allowed). The named configurations ship
inside the package (``tclflex/configs/NAME.toml``, :func:`named_configs`): ``load_config("mpc_weekly")`` works
from any folder, and a path works too. Every run writes its resolved configuration next to its results
(``to_dict``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, get_args

from tclflex.aggregator.es import ESConfig
from tclflex.control.building import ESTIMATORS, check_early_fits
from tclflex.core.config import check_choice, check_number, from_dict, read_table
from tclflex.core.errors import ConfigError
from tclflex.forecast.registry import ForecasterSpec

#: What a hindsight replay's return is the negative of (``RunConfig.es_hindsight_return``).
HindsightReturn = Literal["day", "score"]

#: The aggregators built in (``scheme.parts.make_aggregator``).
AGGREGATORS: tuple[str, ...] = ("filter", "mpc", "oracle")


@dataclass(frozen=True)
class BuildingsConfig:
    """The building-level controllers.

    Attributes:
        learn_parameters: learn kappa by prediction error (Eq. (10)) once a day.
        parameter_spread: initial kappa ~ Uniform(1 - spread, 1 + spread) x the truth (0: the truth).
        pem_learning_rate: Adagrad's learning rate for kappa.
        parameter_estimator: ``adagrad`` (the paper: an Adagrad step on Eq. (10) a day) or ``least-squares``
            (beyond the paper: Eq. (8) fitted to each day's metered hours, ``control.parameters``).
        early_parameter_fits: with ``least-squares``, kappa is also fitted at the end of each hour of the first
            day to the hours so far (``control.building.ControllerConfig.early_fits``), not only at the day's end.
        qp_solver: the registered QP solver (``active-set`` or ``cvxpy``).
        qp_eps: the QP's regulariser on ||u||^2.
    """

    learn_parameters: bool = True
    parameter_spread: float = 0.2
    pem_learning_rate: float = 0.01
    parameter_estimator: Literal["adagrad", "least-squares"] = "adagrad"
    early_parameter_fits: bool = False
    qp_solver: Literal["active-set", "cvxpy"] = "active-set"
    qp_eps: float = 1e-6

    def __post_init__(self) -> None:
        check_number("buildings.parameter_spread", self.parameter_spread, low=0, high=1, high_open=True)
        check_number("buildings.pem_learning_rate", self.pem_learning_rate, low=0, low_open=True)
        check_choice("buildings.parameter_estimator", self.parameter_estimator, ESTIMATORS)
        check_early_fits("buildings.", self.early_parameter_fits, self.parameter_estimator)
        check_number("buildings.qp_eps", self.qp_eps, low=0, high=1)


@dataclass(frozen=True)
class RunConfig:
    """A run of the paper's distributed control scheme (the defaults are the paper's).

    Attributes:
        forecaster: where forecasts come from (``oracle``, ``persistence``, ``yesterday``, the learned models).
        forecast_weights: a weights folder of ``tclflex forecast train`` for the learned models (``seq2seq...``)
            instead of the shipped ones, e.g. models trained on the run's own district; empty: the shipped ones.
        horizon_h: T, the QP's horizon and the filter's half-width (2T + 1 taps).
        es_enabled: train the aggregator's policy online with the evolution strategy.
        es_same_day_offline: evaluate the N perturbations of an update on the same day, in parallel scenarios of
            a district built from the training months, while the online pass runs the unperturbed policy
            (``tclflex.scheme.offline_es``); off in the paper's setup.
        es_hindsight: beyond the paper: after each day of the run, evaluate the N perturbations of an update on
            that day, replayed from its start in parallel scenarios (``offline_es.HindsightDays``), while the
            online pass runs the unperturbed policy; theta moves every ``es_hindsight_days`` days.
        es_hindsight_days: K, the days of replays (``es.population`` perturbations each) one hindsight update pools.
        es_hindsight_confirm_days: M > 0: a hindsight step is only a candidate until the M days after it, each
            replayed with the current theta and the candidate side by side, have cost less with the candidate
            (summed over the M days); the online pass keeps the current theta until then. 0: every step taken.
        es_hindsight_confirm_t: > 0: the M days' gain must also be significant: the mean of the candidate's cost
            less theta's over its standard error below minus this (a one-sided t test; 1.943 is the 5 % level over
            7 days, 1.771 over 14).
        es_hindsight_stored_worth: a replayed day's cost counts the energy left in the tanks at its end at the
            electricity that makes it (``HindsightDays.day_costs``); off: the day's cost alone, which rewards a
            policy for ending its days with emptier tanks.
        es_hindsight_return: what a replayed day's return is the negative of: ``day``, its cost relative to the
            RBC that day (the paper's daily return); ``score``, the run's score so far with that day replayed
            (``HindsightDays.day_costs``).
        apportion: ``fixed`` (the paper's time-invariant Phi, Eq. (1c)) or ``flexibility`` (beyond the paper: Phi
            weighted each hour by what each building's tanks can still absorb or release, ``plan_requests``).
        aggregator: ``filter`` (the paper's Eqs. (1a)-(1c)), ``mpc`` (beyond the paper: a receding-horizon LP
            over the buildings' virtual batteries, ``aggregator/mpc.py``; the ES and ``apportion`` do not apply),
            ``oracle`` (the perfect-foresight plan of the run's hours as requests, tracked by the buildings' QPs:
            what the building layer costs the best plan), or ``module:Class``, a user's aggregator
            (``aggregator.base.Aggregator``) built from the run's ``AggregatorContext``.
        mpc_horizon_h: the ``mpc`` aggregator's window H [h] (>= horizon_h).
        mpc_warm_start: start each hour's LP from the last hour's optimal basis (a pass 2.5x faster; the same optimum to
            the solver's tolerance, though a tie between optimal plans may break the other way); off: every LP
            from scratch, as for the figures measured before 2026-12-16.
        mpc_tank_hours: the hours of the ``mpc`` window planned tank by tank (>= horizon_h, the hours the buildings
            are asked for); past them, each slot's tanks are pooled into one storage (``lp.PooledTail``), a
            smaller LP. 0: every hour of the window tank by tank.
        hourly_gain: beyond the paper, the filter policy gets a gain per hour of the day on its shift, trained by
            the ES with the rest (``aggregator/policy.py``).
        es: the evolution strategy's hyper-parameters.
        buildings: the building controllers' settings.
    """

    forecaster: str = "oracle"
    forecast_weights: str = ""
    horizon_h: int = 12
    es_enabled: bool = True
    es_same_day_offline: bool = False
    es_hindsight: bool = False
    es_hindsight_days: int = 1
    es_hindsight_confirm_days: int = 0
    es_hindsight_confirm_t: float = 0.0
    es_hindsight_stored_worth: bool = False
    es_hindsight_return: HindsightReturn = "day"
    apportion: Literal["fixed", "flexibility"] = "fixed"
    aggregator: str = "filter"
    mpc_horizon_h: int = 48
    mpc_warm_start: bool = True
    mpc_tank_hours: int = 0
    hourly_gain: bool = False
    es: ESConfig = field(default_factory=ESConfig)
    buildings: BuildingsConfig = field(default_factory=BuildingsConfig)

    def __post_init__(self) -> None:
        spec = ForecasterSpec.parse(self.forecaster)  # a registered model with the options it takes
        if self.forecast_weights:
            dataclasses.replace(spec, weights=self.forecast_weights)  # a learned model, which reads weights
        check_number("horizon_h", self.horizon_h, low=1, high=168, unit="h")
        check_number("mpc_horizon_h", self.mpc_horizon_h, low=1, high=24 * 28, unit="h")
        if self.apportion not in ("fixed", "flexibility"):
            raise ConfigError(f"apportion must be 'fixed' or 'flexibility', got {self.apportion!r}")
        module, colon, attribute = self.aggregator.partition(":")
        if self.aggregator not in AGGREGATORS and not (colon and module and attribute.isidentifier()):
            raise ConfigError(f"aggregator must be one of {', '.join(map(repr, AGGREGATORS))} (or a module:Class of "
                              f"your own); got {self.aggregator!r}")  # fmt: skip
        if self.mpc_horizon_h < self.horizon_h:
            raise ConfigError(f"mpc_horizon_h must be at least horizon_h ({self.horizon_h}), got {self.mpc_horizon_h}")
        if self.mpc_tank_hours:
            check_number("mpc_tank_hours", self.mpc_tank_hours, low=self.horizon_h, high=self.mpc_horizon_h, unit="h")
        check_number("es_hindsight_days", self.es_hindsight_days, low=1, high=366)
        check_number("es_hindsight_confirm_days", self.es_hindsight_confirm_days, low=0, high=366)
        check_number("es_hindsight_confirm_t", self.es_hindsight_confirm_t, low=0, high=100)
        if self.es_hindsight_confirm_t and self.es_hindsight_confirm_days < 2:
            raise ConfigError(
                "es_hindsight_confirm_t tests the confirmation days' gain; it needs es_hindsight_confirm_days >= 2"
            )
        check_choice("es_hindsight_return", self.es_hindsight_return, get_args(HindsightReturn))
        changes = {"es_hindsight_confirm_days": 0, "es_hindsight_stored_worth": False, "es_hindsight_return": "day"}
        for key, off in changes.items():
            if getattr(self, key) != off and not self.es_hindsight:
                raise ConfigError(f"{key} changes the hindsight ES; set es_hindsight = true")
        for key in ("es_hindsight", "es_same_day_offline"):
            if getattr(self, key) and not self.es_enabled:
                raise ConfigError(f"{key} is a way to evaluate the ES, which es_enabled = false switches off")
        if self.es_hindsight and self.aggregator != "filter":
            raise ConfigError(f"es_hindsight replays the filter aggregator's days; the {self.aggregator!r} aggregator "
                              "has no policy it trains")  # fmt: skip
        if self.es_hindsight and self.es_same_day_offline:
            raise ConfigError("es_hindsight and es_same_day_offline are two ways to evaluate the ES; choose one")
        if self.hourly_gain and self.es_same_day_offline:
            raise ConfigError("hourly_gain is not implemented for es_same_day_offline rollouts")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


def config_from_dict(values: dict[str, Any]) -> RunConfig:
    """A RunConfig from nested plain values (unknown keys and wrong types are errors; ``core.config``)."""
    return from_dict(RunConfig, values)


def named_configs_dir() -> Path:
    """The folder of the named configurations shipped in the package."""
    return Path(str(resources.files("tclflex").joinpath("configs")))


def named_configs() -> tuple[str, ...]:
    """The names of the shipped configurations (``paper``, ``mpc_weekly``, ...)."""
    return tuple(sorted(p.stem for p in named_configs_dir().glob("*.toml")))


def config_path(name_or_path: str | Path) -> Path:
    """The file of a named configuration (a bare name such as ``mpc_weekly``) or the path given."""
    text = str(name_or_path)
    if isinstance(name_or_path, str) and Path(text).suffix == "" and "/" not in text and "\\" not in text:
        path = named_configs_dir() / f"{text}.toml"
        if not path.is_file():
            raise ConfigError(f"no configuration named {text!r}; the named ones are {', '.join(named_configs())}, "
                              "or give a .toml / .yaml file")  # fmt: skip
        return path
    return Path(name_or_path)


def load_config(name_or_path: str | Path) -> RunConfig:
    """Read a configuration of the scheme: a named one (``load_config("mpc_weekly")``, :func:`named_configs`) or
    a TOML (``.toml``) or YAML (``.yaml``/``.yml``) file."""
    path = config_path(name_or_path)
    values = read_table(path)  # its errors name the file
    try:
        return config_from_dict(values)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def config_json(config: RunConfig) -> str:
    return json.dumps(config.to_dict(), indent=2, sort_keys=True)
