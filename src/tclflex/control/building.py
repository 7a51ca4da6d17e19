"""The building-level controller (Section III-C): receding-horizon tracking QP and parameter learning.

A :class:`BuildingControllers` object is the controllers of P buildings, batched so that their QPs are
solved together; each building uses only its own row of every array: its observation, its forecasts, its
rated powers and the aggregator's command. It never sees the simulator.

Every hour (``plan``): x_t = soc_t * capacity_hat; eta over the horizon from the COP model at the forecast
outdoor temperature (or the heater's efficiency); Eq. (7)'s bounds from the forecast thermal loads and the
rated power; the QP of Eq. (9); the first hour's u, projected onto that hour's bounds (so that the action is
feasible in the building's own model), becomes the CityLearn action u / capacity_hat. After the hour
(``record``) the metered electricity joins the day's data; every ``update_every_hours`` hours kappa takes one
Adagrad step on Eq. (10), or (beyond the paper, ``estimator = "least-squares"``) is fitted to those hours.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tclflex.control.parameters import (
    N_PARAMETERS,
    AdagradConfig,
    MeteredHours,
    ModelParameters,
    adagrad_step,
    least_squares_parameters,
    pem_loss_and_gradient,
    predicted_electricity,
)
from tclflex.control.problem import DEFAULT_EPS, TrackingProblem, TrackingSolution
from tclflex.control.qp import Solver, get_solver
from tclflex.control.virtual_battery import input_bounds
from tclflex.core.config import check_choice
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray

ESTIMATORS: tuple[str, ...] = ("adagrad", "least-squares")
EARLY_FIT_MIN_HOURS = 3  # the heater's three unknowns (eta, C, C loss) need at least three hours


def check_early_fits(prefix: str, early_fits: bool, estimator: str) -> None:
    """ConfigError where a configuration asks for early fits (``{prefix}early_parameter_fits``) with an estimator
    (``{prefix}parameter_estimator``) other than least squares."""
    if early_fits and estimator != "least-squares":
        raise ConfigError(f"{prefix}early_parameter_fits needs {prefix}parameter_estimator = 'least-squares', got "
                          f"{estimator!r}")  # fmt: skip


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the building controllers.

    Attributes:
        horizon_h: the QP's horizon T [h] (the paper: 12).
        eps: the QP's regulariser on ||u||^2 [kWh^2 units].
        solver: a registered QP solver (``active-set``, ``cvxpy``).
        learn: learn kappa by prediction error (Eq. (10)); off means the initial kappa is kept.
        update_every_hours: hours of data per parameter update (the paper: a day).
        adagrad: the optimiser's settings.
        estimator: how kappa learns from each update's hours: ``adagrad`` (the paper: one Adagrad step on
            Eq. (10)) or ``least-squares`` (beyond the paper: Eq. (8) fitted to the hours at once,
            ``parameters.least_squares_parameters``; Adagrad's theta bounds apply).
        early_fits: with ``least-squares``, kappa is also fitted at the end of each hour before the first update,
            to the hours metered so far (from ``EARLY_FIT_MIN_HOURS`` on): the initial kappa, off by up to the
            parameter spread, plans only the first few hours instead of the whole first day. A device the
            hours do not determine yet keeps its values, as in the daily fit.
    """

    horizon_h: int = 12
    eps: float = DEFAULT_EPS
    solver: str = "active-set"
    learn: bool = True
    update_every_hours: int = 24
    adagrad: AdagradConfig = field(default_factory=AdagradConfig)
    estimator: str = "adagrad"
    early_fits: bool = False

    def __post_init__(self) -> None:
        check_choice("estimator", self.estimator, ESTIMATORS)
        if self.early_fits and self.estimator != "least-squares":
            raise ConfigError(f"early_fits needs the least-squares estimator, got {self.estimator!r}")
        if self.horizon_h < 1:
            raise ConfigError(f"horizon_h must be at least 1, got {self.horizon_h}")
        if self.update_every_hours < 1:
            raise ConfigError(f"update_every_hours must be at least 1, got {self.update_every_hours}")


@dataclass(frozen=True)
class Plan:
    """One hour's decisions of P buildings.

    Attributes:
        actions: (P, 2) the CityLearn actions (fraction of the believed capacity; 0 on absent tanks).
        u_kwh: (P, T, 2) the planned net thermal energy into each tank over the horizon.
        predicted_shift_kwh: (P,) the electricity the first hour's u shifts in the building's model.
        status: (P,) the QP's status (``qp.Status``).
    """

    actions: FloatArray
    u_kwh: FloatArray
    predicted_shift_kwh: FloatArray
    status: NDArray[np.int64]


@dataclass(frozen=True)
class LearningLogEntry:
    """One parameter update: kappa before it, the mean squared prediction error of the data it used."""

    hour: int
    parameters: FloatArray  # (P, 7) kappa used over the period
    prediction_rmse_kwh: FloatArray  # (P,) root mean squared error of Eq. (8) over the period, both devices


class BuildingControllers:
    """The controllers of P buildings (see the module docstring)."""

    def __init__(
        self,
        rated_power_kw: FloatArray,
        has_tank: NDArray[np.bool_],
        initial_parameters: ModelParameters,
        config: ControllerConfig | None = None,
        solve: Solver | None = None,
    ) -> None:
        """``solve`` replaces the registered solver ``config.solver`` (to record or instrument the QPs)."""
        self.config = config or ControllerConfig()
        self.rated_power_kw = np.asarray(rated_power_kw, dtype=np.float64)
        self.has_tank = np.asarray(has_tank, dtype=np.bool_)
        n = self.rated_power_kw.shape[0]
        if self.rated_power_kw.shape != (n, 2) or self.has_tank.shape != (n, 2):
            raise ConfigError("rated_power_kw and has_tank must have shape (P, 2)")
        if initial_parameters.values.shape[0] != n:
            raise ConfigError(f"initial parameters for {initial_parameters.values.shape[0]} buildings, expected {n}")
        self.initial = initial_parameters
        self.theta = np.ones((n, N_PARAMETERS))
        self._kappa: tuple[FloatArray, ModelParameters] | None = None  # theta and the kappa it gives
        self._accumulated = np.zeros((n, N_PARAMETERS))
        self._solve = solve if solve is not None else get_solver(self.config.solver)
        self._buffer: list[tuple[FloatArray, ...]] = []
        self.log: list[LearningLogEntry] = []
        self._hours_seen = 0

    @property
    def n_buildings(self) -> int:
        return int(self.rated_power_kw.shape[0])

    @property
    def parameters(self) -> ModelParameters:
        """The current kappa (computed again only after ``theta`` is replaced by an update)."""
        if self._kappa is None or self._kappa[0] is not self.theta:
            self._kappa = (self.theta, ModelParameters(self.initial.values * self.theta))
        return self._kappa[1]

    def problem(
        self,
        soc_fraction: FloatArray,
        request_kwh: FloatArray,
        thermal_load_forecast_kwh: FloatArray,
        outdoor_temperature_forecast_c: FloatArray,
    ) -> TrackingProblem:
        """The QP of Eq. (9) for every building from its observation, forecasts and command (shapes as ``plan``)."""
        kappa = self.parameters
        eff = kappa.efficiency(outdoor_temperature_forecast_c)
        lo, hi = input_bounds(thermal_load_forecast_kwh, eff, self.rated_power_kw[:, None, :])
        cap = kappa.capacity_kwh
        return TrackingProblem(
            request_kwh=np.asarray(request_kwh, dtype=np.float64),
            efficiency=eff,
            u_low_kwh=lo,
            u_high_kwh=hi,
            x0_kwh=np.asarray(soc_fraction, dtype=np.float64) * cap,
            capacity_kwh=cap,
            decay=1 - kappa.loss_per_h,
            has_tank=self.has_tank,
            eps=self.config.eps,
        )

    def plan(
        self,
        soc_fraction: FloatArray,
        request_kwh: FloatArray,
        thermal_load_forecast_kwh: FloatArray,
        outdoor_temperature_forecast_c: FloatArray,
    ) -> Plan:
        """Decide this hour's actions.

        Args:
            soc_fraction: (P, 2) the tanks' state of charge now (0..1).
            request_kwh: (P, T) the aggregator's command DeltaP^(i) over the horizon.
            thermal_load_forecast_kwh: (P, T, 2) forecast cooling and hot-water loads over the horizon.
            outdoor_temperature_forecast_c: (P, T) forecast outdoor temperature over the horizon.
        """
        problem = self.problem(soc_fraction, request_kwh, thermal_load_forecast_kwh, outdoor_temperature_forecast_c)
        solution: TrackingSolution = self._solve(problem)
        u0 = solution.u_kwh[:, 0, :]
        kept = problem.decay * problem.x0_kwh
        lower = np.maximum(problem.u_low_kwh[:, 0], -kept)
        upper = np.minimum(problem.u_high_kwh[:, 0], problem.capacity_kwh - kept)
        consistent = lower <= upper
        u0 = np.where(
            consistent, np.clip(u0, lower, np.maximum(lower, upper)), np.clip(u0, -kept, problem.capacity_kwh - kept)
        )
        u0 = np.where(self.has_tank, u0, 0.0)
        shift = (u0 / problem.efficiency[:, 0, :]).sum(axis=1)
        actions = np.where(self.has_tank, u0 / problem.capacity_kwh, 0.0)
        return Plan(actions=actions, u_kwh=solution.u_kwh, predicted_shift_kwh=shift, status=solution.status)

    def record(
        self,
        hour: int,
        device_electricity_kwh: FloatArray,
        thermal_load_kwh: FloatArray,
        outdoor_temperature_c: FloatArray,
        soc_before: FloatArray,
        soc_after: FloatArray,
    ) -> LearningLogEntry | None:
        """What each building metered in the hour just simulated ((P, 2), (P, 2), (P,), (P, 2), (P, 2)).

        Every ``update_every_hours`` hours kappa takes one Adagrad step on Eq. (10), or is fitted to those hours
        (``estimator``), if learning is on; the log entry of that update is returned and kept in ``log``.
        """
        self._buffer.append(
            (
                np.asarray(device_electricity_kwh, dtype=np.float64),
                np.asarray(thermal_load_kwh, dtype=np.float64),
                np.asarray(outdoor_temperature_c, dtype=np.float64),
                np.asarray(soc_before, dtype=np.float64),
                np.asarray(soc_after, dtype=np.float64),
            )
        )
        if len(self._buffer) < self.config.update_every_hours:
            early = self.config.early_fits and self.config.learn and not self.log
            if early and len(self._buffer) >= EARLY_FIT_MIN_HOURS:
                self._fit(self._metered())
            return None
        hours = self._metered()
        self._buffer = []
        kappa = self.parameters
        resid = np.where(
            self.has_tank[:, None, :], predicted_electricity(kappa, hours) - hours.device_electricity_kwh, 0
        )
        rmse = np.sqrt((resid**2).sum(axis=(1, 2)) / np.maximum(1, resid.shape[1] * self.has_tank.sum(axis=1)))
        entry = LearningLogEntry(hour=hour, parameters=kappa.values, prediction_rmse_kwh=rmse)
        self.log.append(entry)
        if self.config.learn and self.config.estimator == "least-squares":
            self._fit(hours)
        elif self.config.learn:
            _, grad = pem_loss_and_gradient(self.theta, self.initial, hours, self.has_tank)
            grad = np.where(np.isfinite(grad), grad, 0.0)
            self.theta, self._accumulated = adagrad_step(self.theta, self._accumulated, grad, self.config.adagrad)
        return entry

    def _metered(self) -> MeteredHours:
        """The hours recorded since the last update, as arrays (P, hours, ...)."""
        return MeteredHours(*(np.stack(col, axis=1) for col in zip(*self._buffer, strict=True)))

    def _fit(self, hours: MeteredHours) -> None:
        """kappa <- the least squares of Eq. (8) over ``hours`` (``parameters.least_squares_parameters``)."""
        fitted = least_squares_parameters(
            self.parameters, self.initial, hours, self.has_tank, self.config.adagrad.theta_bounds
        )
        self.theta = fitted.values / self.initial.values
