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
from tclflex.core.physics import carnot_cop, carnot_cop_gradient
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
