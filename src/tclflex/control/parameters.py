"""kappa: what a building does not know exactly about its TCLs, and its learning by prediction error (Eq. (10)).

Per building (batched over P buildings), seven parameters, in this order (``PARAMETER_NAMES``):

0. the heat pump's technical efficiency eta_tech, and 1. its target temperature T_target [C] (the COP model
   COP(t) = eta_tech (T_target + 273.15) / (T_out(t) - T_target), held at 20 outside 0..20);
2. the chilled-water tank's capacity [kWh] and 3. its hourly loss fraction;
4. the electric heater's efficiency, 5. the hot-water tank's capacity [kWh] and 6. its loss fraction.

Eq. (8) per device: the metered electricity of hour t is predicted as

    E_hat_t = (Q0_t + capacity * (soc_{t+1} - (1 - loss) soc_t)) / eta_t

from the hour's thermal load Q0_t, the observed state-of-charge fractions and the efficiency model, so
capacity, loss and efficiency each have a gradient. Eq. (10): L = sum_t (E_hat_t - E_t)^2 over the hours
since the last update (a day), summed over the building's devices. The parameters are learned as scale
factors theta = kappa / kappa_init (all start at 1), so that one Adagrad learning rate fits all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError
from tclflex.core.physics import COP_LIMIT, KELVIN, carnot_cop, carnot_cop_gradient
from tclflex.core.types import FloatArray

PARAMETER_NAMES: tuple[str, ...] = (
    "hp_technical_efficiency",
    "hp_t_target_c",
    "cooling_capacity_kwh",
    "cooling_loss_per_h",
    "heater_efficiency",
    "dhw_capacity_kwh",
    "dhw_loss_per_h",
)
N_PARAMETERS = len(PARAMETER_NAMES)
_CAPACITY = (2, 5)
_LOSS = (3, 6)


@dataclass(frozen=True)
class ModelParameters:
    """kappa for P buildings: ``values`` (P, 7) in the order of ``PARAMETER_NAMES``."""

    values: FloatArray

    def __post_init__(self) -> None:
        if np.ndim(self.values) != 2 or np.shape(self.values)[1] != N_PARAMETERS:
            raise ConfigError(f"model parameters must have shape (P, {N_PARAMETERS}), got {np.shape(self.values)}")
        if not np.isfinite(self.values).all():
            raise ConfigError("model parameters must be finite")
        if (self.capacity_kwh <= 0).any():
            raise ConfigError("tank capacities must be positive")
        if (self.values[:, [0, 4]] <= 0).any():
            raise ConfigError("device efficiencies must be positive")

    @property
    def capacity_kwh(self) -> FloatArray:
        """(P, 2) tank capacities."""
        return np.asarray(self.values[:, _CAPACITY])

    @property
    def loss_per_h(self) -> FloatArray:
        """(P, 2) hourly loss fractions."""
        return np.asarray(self.values[:, _LOSS])

    def efficiency(self, outdoor_temperature_c: FloatArray) -> FloatArray:
        """(P, T) outdoor temperature -> (P, T, 2) the COP model and the heater's efficiency."""
        t_out = np.asarray(outdoor_temperature_c, dtype=np.float64)
        cop = carnot_cop(t_out, self.values[:, 0:1], self.values[:, 1:2])
        heater = np.broadcast_to(self.values[:, 4:5], t_out.shape)
        return np.stack([cop, heater], axis=-1)

    @staticmethod
    def perturbed(truth: FloatArray, rng: np.random.Generator, spread: float = 0.2) -> ModelParameters:
        """Each parameter drawn from Uniform((1 - spread) kappa, (1 + spread) kappa) around the truth (P, 7)."""
        if not 0 <= spread < 1:
            raise ConfigError(f"spread must be in [0, 1), got {spread}")
        true = np.asarray(truth, dtype=np.float64)
        return ModelParameters(true * rng.uniform(1 - spread, 1 + spread, size=true.shape))


@dataclass(frozen=True)
class MeteredHours:
    """What P buildings measured over N past hours (the data of Eq. (10)).

    Attributes:
        device_electricity_kwh: (P, N, 2) metered electricity of the heat pump and the heater.
        thermal_load_kwh: (P, N, 2) cooling and hot-water load of each hour.
        outdoor_temperature_c: (P, N) outdoor temperature of each hour.
        soc_before: (P, N, 2) state-of-charge fraction at the start of each hour.
        soc_after: (P, N, 2) state-of-charge fraction at its end.
    """

    device_electricity_kwh: FloatArray
    thermal_load_kwh: FloatArray
    outdoor_temperature_c: FloatArray
    soc_before: FloatArray
    soc_after: FloatArray


def predicted_electricity(params: ModelParameters, hours: MeteredHours) -> FloatArray:
    """Eq. (8) per device: (P, N, 2) the electricity the model predicts for the metered hours."""
    eff = params.efficiency(hours.outdoor_temperature_c)
    cap = params.capacity_kwh[:, None, :]
    balance = cap * (hours.soc_after - (1 - params.loss_per_h[:, None, :]) * hours.soc_before)
    return np.asarray((hours.thermal_load_kwh + balance) / eff)


def pem_loss_and_gradient(
    theta: FloatArray, initial: ModelParameters, hours: MeteredHours, tank_mask: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray]:
    """Eq. (10): (P,) loss and (P, 7) its gradient with respect to theta = kappa / kappa_init."""
    kappa = ModelParameters(initial.values * theta)
    values = kappa.values
    t_out = hours.outdoor_temperature_c
    eff = kappa.efficiency(t_out)  # (P, N, 2)
    cap = kappa.capacity_kwh[:, None, :]
    keep = 1 - kappa.loss_per_h[:, None, :]
    delta = hours.soc_after - keep * hours.soc_before
    work = hours.thermal_load_kwh + cap * delta  # thermal energy the device supplied
    pred = work / eff
    resid = np.where(tank_mask[:, None, :], pred - hours.device_electricity_kwh, 0.0)
    loss = (resid**2).sum(axis=(1, 2))
    g_pred = 2 * resid  # dL / d pred
    d_eff = -work / eff**2  # d pred / d eta
    d_cop_eta, d_cop_target = carnot_cop_gradient(t_out, values[:, 0:1], values[:, 1:2])
    grad = np.empty_like(values)
    grad[:, 0] = (g_pred[..., 0] * d_eff[..., 0] * d_cop_eta).sum(axis=1)
    grad[:, 1] = (g_pred[..., 0] * d_eff[..., 0] * d_cop_target).sum(axis=1)
    grad[:, 4] = (g_pred[..., 1] * d_eff[..., 1]).sum(axis=1)
    for k, (ci, li) in enumerate(zip(_CAPACITY, _LOSS, strict=True)):
        grad[:, ci] = (g_pred[..., k] * delta[..., k] / eff[..., k]).sum(axis=1)
        grad[:, li] = (g_pred[..., k] * values[:, ci : ci + 1] * hours.soc_before[..., k] / eff[..., k]).sum(axis=1)
    return loss, grad * initial.values  # chain rule through kappa = kappa_init * theta


@dataclass(frozen=True)
class AdagradConfig:
    """Adagrad on theta (the paper: learning rate 0.01, one update a day).

    Attributes:
        learning_rate: step size on the scale factors theta.
        epsilon: added to the root of the accumulated squared gradients.
        theta_bounds: theta is kept in this range (a model never becomes non-physical).
    """

    learning_rate: float = 0.01
    epsilon: float = 1e-8
    theta_bounds: tuple[float, float] = (0.2, 5.0)


def adagrad_step(
    theta: FloatArray, accumulated: FloatArray, gradient: FloatArray, config: AdagradConfig
) -> tuple[FloatArray, FloatArray]:
    """One Adagrad update: (new theta, new accumulated squared gradients)."""
    acc = accumulated + gradient**2
    step = config.learning_rate * gradient / (np.sqrt(acc) + config.epsilon)
    return np.clip(theta - step, *config.theta_bounds), acc


_GRID_POINTS = 17  # the coarse search over T_target, before the golden section
_GOLDEN_STEPS = 30  # the bracket shrinks to 0.618^30 ~ 5e-7 of a grid step


def _balance_fit(
    column: FloatArray, rhs: FloatArray, delta_soc: FloatArray, soc_before: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Least squares of ``column * a - C * delta_soc - beta * soc_before = rhs`` over the hours (last axis), for
    each leading index: ((..., 3) the solution (a, C, beta), (...) the residual sum of squares, (...) whether the
    scaled normal matrix is well enough conditioned to trust it)."""
    column, delta_soc, soc_before, rhs = np.broadcast_arrays(column, delta_soc, soc_before, rhs)
    cols = np.stack([column, -delta_soc, -soc_before], axis=-1)  # (..., N, 3)
    scale = np.sqrt((cols**2).sum(axis=-2))  # (..., 3)
    scale = np.where(scale > 0, scale, 1.0)
    scaled = cols / scale[..., None, :]
    normal = np.einsum("...ni,...nj->...ij", scaled, scaled)
    moment = np.einsum("...ni,...n->...i", scaled, rhs)
    ok = np.linalg.det(normal) > 1e-12  # the columns scaled to unit length: 1 when orthogonal, 0 when dependent
    normal = np.where(ok[..., None, None], normal, np.eye(3))
    y = np.linalg.solve(normal, moment[..., None])[..., 0]
    resid = np.einsum("...ni,...i->...n", scaled, y) - rhs
    return y / scale, (resid**2).sum(axis=-1), ok


def least_squares_parameters(
    current: ModelParameters,
    initial: ModelParameters,
    hours: MeteredHours,
    tank_mask: NDArray[np.bool_],
    theta_bounds: tuple[float, float] = (0.2, 5.0),
) -> ModelParameters:
    """Beyond the paper: kappa fitted to the metered hours at once, instead of Adagrad's steps on Eq. (10).

    Eq. (8) multiplied through by the efficiency is linear in (eta, C, C * loss) once the COP's shape is fixed:

        eta_t E_t - C (soc_after - soc_before) - (C loss) soc_before = Q0_t,

    with eta_t the heater's efficiency, or eta_tech (T_target + 273.15) / (T_out - T_target) for the heat pump
    (the COP held at 20 where the model puts it outside 0..20, whose hours then tell only C and loss). The
    heater's three parameters are its least squares; the heat pump's T_target is searched (a grid, then a golden
    section; its hours held at 20 taken from the current kappa, the fit done twice), the other three are the
    least squares at it (variable projection). On data the model describes exactly, as the simulator's, the fit is
    exact: a day of a zone's hours gives every parameter to 1e-6. Where a device's data do not determine its
    parameters (a device that stayed off, a tank that never moved), or the fit is not physical, the current
    values are kept. kappa stays within ``theta_bounds`` times ``initial``, as Adagrad's does.

    Args:
        current: kappa now (P, 7); initial: the first kappa, the bounds' reference.
        hours: the metered hours to fit (P, N, ...).
        tank_mask: (P, 2) the real tanks.
    """
    values = current.values.copy()
    e, q = hours.device_electricity_kwh, hours.thermal_load_kwh
    delta = hours.soc_after - hours.soc_before
    before = hours.soc_before
    # the heater: eta, C, C loss in one least squares
    fit, _, ok = _balance_fit(e[..., 1], q[..., 1], delta[..., 1], before[..., 1])
    heater = ok & tank_mask[:, 1] & (fit[:, 0] > 0) & (fit[:, 1] > 0) & (fit[:, 2] >= 0) & (fit[:, 2] < fit[:, 1])
    values[heater, 4] = fit[heater, 0]
    values[heater, 5] = fit[heater, 1]
    values[heater, 6] = fit[heater, 2] / fit[heater, 1]
    # the heat pump: T_target searched, eta_tech, C, C loss the least squares at each T_target
    t_out = hours.outdoor_temperature_c  # (P, N)
    t0 = initial.values[:, 1]
    low = np.maximum(t0 - np.maximum(4.0, 0.5 * np.abs(t0)), np.minimum(*(t0 * b for b in theta_bounds)))
    high = np.minimum(t0 + np.maximum(4.0, 0.5 * np.abs(t0)), np.maximum(*(t0 * b for b in theta_bounds)))
    held = carnot_cop(t_out, values[:, 0:1], values[:, 1:2]) >= COP_LIMIT
    for _ in range(2):  # the hours held at 20 from the current kappa, then, if they change, from the first fit's

        def rss(target: FloatArray, held: NDArray[np.bool_] = held) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
            """(P, G) targets -> the fit, residual and trust at each."""
            with np.errstate(divide="ignore", invalid="ignore"):
                shape = (target[..., None] + KELVIN) / (t_out[:, None, :] - target[..., None])  # (P, G, N)
            column = np.where(held[:, None, :], 0.0, shape * e[:, None, :, 0])
            rhs = q[:, None, :, 0] - np.where(held[:, None, :], COP_LIMIT * e[:, None, :, 0], 0.0)
            return _balance_fit(column, rhs, delta[:, None, :, 0], before[:, None, :, 0])

        grid = low[:, None] + (high - low)[:, None] * np.linspace(0.0, 1.0, _GRID_POINTS)[None, :]
        _, res, ok = rss(grid)
        best = np.argmin(np.where(ok, res, np.inf), axis=1)
        step = (high - low) / (_GRID_POINTS - 1)
        a = np.maximum(grid[np.arange(len(best)), best] - step, low)
        b = np.minimum(grid[np.arange(len(best)), best] + step, high)
        ratio = (np.sqrt(5.0) - 1.0) / 2.0
        for _ in range(_GOLDEN_STEPS):  # golden section on [a, b], every building at once
            c, d = b - ratio * (b - a), a + ratio * (b - a)
            _, res2, _ = rss(np.stack([c, d], axis=1))
            left = res2[:, 0] <= res2[:, 1]
            b = np.where(left, d, b)
            a = np.where(left, a, c)
        target = (a + b) / 2
        fit, _, ok = rss(target[:, None])
        fit, ok = fit[:, 0], ok[:, 0]
        pump = ok & tank_mask[:, 0] & (fit[:, 0] > 0) & (fit[:, 1] > 0) & (fit[:, 2] >= 0) & (fit[:, 2] < fit[:, 1])
        values[pump, 0] = fit[pump, 0]
        values[pump, 1] = target[pump]
        values[pump, 2] = fit[pump, 1]
        values[pump, 3] = fit[pump, 2] / fit[pump, 1]
        now_held = carnot_cop(t_out, values[:, 0:1], values[:, 1:2]) >= COP_LIMIT
        if (now_held == held).all():
            break
        held = now_held
    low_k = np.minimum(initial.values * theta_bounds[0], initial.values * theta_bounds[1])
    high_k = np.maximum(initial.values * theta_bounds[0], initial.values * theta_bounds[1])
    return ModelParameters(np.clip(values, low_k, high_k))
