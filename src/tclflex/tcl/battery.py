"""A TCL population's flexibility as a generalised battery (Hao, Sanandaji, Poolla, Vincent 2015), from the
devices' parameters or identified from measured data.

Per device (the first-order model, or the second-order model's first-order equivalent), around its setpoint
theta_s and at ambient theta_a, with eta its COP and Delta half its deadband:

    P0   = (theta_a - theta_s) / (R eta)  for a cooler (clipped to [0, P_m]),  the power that holds the setpoint
    n-   = P0,  n+ = P_m - P0                      the power the device can shed or add around P0
    C_b  = C Delta / eta                           the electrical energy its band stores on each side of theta_s
    x    = (C / eta)(theta_s - theta)              its state of charge (a heater: theta - theta_s)
    dx/dt = -a x + (P - P0),  a = 1 / (R C)        (Hao et al. 2015, Eq. (5) written in x)

and the population's battery is the sum: -n-(t) <= u(t) <= n+(t), |x| <= C_b, with the dissipation a the
capacity-weighted mean of the devices'.

``identify`` estimates the same battery from data only: the aggregate power, the ambient, and the devices'
on/off states and sensed temperatures over a day (no R, C, P_m or eta), by the prediction-error method the
paper uses for its buildings' virtual batteries (Eq. (10), the squared error of a prediction like Eq. (8)'s):
the battery's one-step prediction of the aggregate power is linear in its unknowns, so minimising its squared
error is a least-squares fit. A house of the second-order model keeps most of its energy in its mass, which no
sensor sees; the mass follows the air with a first-order lag (time constant C_m / H_m in GridLAB-D's model), so
the fit may add a second charge, the air's lagged by tau, and picks tau and whether to add it by the Bayesian
information criterion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tclflex.core.errors import ConfigError, NumericalError
from tclflex.core.types import BoolArray, FloatArray
from tclflex.tcl.devices import Tcls
from tclflex.tcl.population import first_order_equivalent


@dataclass(frozen=True)
class GeneralisedBattery:
    """The population's battery over n steps (see the module docstring).

    Attributes:
        baseline_kw: (n,) P0, the aggregate power that holds every setpoint.
        lower_kw: (n,) -n-, the most power the population can shed below P0 (negative).
        upper_kw: (n,) n+, the most it can add above P0.
        capacity_kwh: C_b, the energy it stores on each side of its setpoints.
        dissipation_per_h: a.
    """

    baseline_kw: FloatArray
    lower_kw: FloatArray
    upper_kw: FloatArray
    capacity_kwh: float
    dissipation_per_h: float

    def offer_kw(self, signal_energy_h: float, margin: float = 0.8) -> float:
        """The regulation capacity F [kW] the battery can hold for a signal in [-1, 1] whose running integral
        reaches ``signal_energy_h`` [h] at most: ``margin`` times the least of the power bounds over the steps
        and C_b / signal_energy_h."""
        if not (0 < margin <= 1):
            raise ConfigError(f"margin must be in (0, 1], got {margin}")
        power = min(float(-self.lower_kw.max()), float(self.upper_kw.min()))
        energy = self.capacity_kwh / signal_energy_h if signal_energy_h > 0 else np.inf
        return margin * max(min(power, energy), 0.0)


def _signed(devices: Tcls) -> FloatArray:
    return np.where(devices.cooler, 1.0, -1.0)


def battery_from_parameters(
    devices: Tcls, ambient_c: FloatArray, gain_profile_kw: FloatArray | None = None
) -> GeneralisedBattery:
    """The battery of the devices' true parameters (Hao et al. 2015) at each step's ambient ``ambient_c`` (n,),
    with the heat gains g = ``gain_scale`` x ``gain_profile_kw`` (n,) where given: P0 = s ((theta_a - theta_s)
    / R + g) / eta (s = +1 for a cooler, -1 for a heater: a water heater's draws, negative gains, raise its P0)."""
    r, c = first_order_equivalent(devices)
    th = devices.thermostats
    amb = np.asarray(ambient_c, dtype=np.float64)
    gains = np.zeros(amb.size) if gain_profile_kw is None else np.asarray(gain_profile_kw, dtype=np.float64)
    if gains.shape != amb.shape:
        raise ConfigError(f"gain_profile_kw must have the ambient's {amb.size} steps, got {gains.size}")
    p_max = devices.electric_power_kw
    sign, to_power = _signed(devices), 1.0 / devices.cop
    baseline = np.empty(amb.size)
    chunk = max(1, 2**22 // devices.n_devices)  # steps at a time: (chunk, N) stays about 32 MB
    for start in range(0, amb.size, chunk):
        block = (amb[start : start + chunk, None] - th.setpoint_c) / r + gains[start : start + chunk, None] * (
            devices.gain_scale
        )
        baseline[start : start + chunk] = np.clip(sign * block * to_power, 0.0, p_max).sum(axis=1)
    cap = c * (th.deadband_c / 2) / devices.cop
    a = 1.0 / (r * c)
    return GeneralisedBattery(
        baseline_kw=baseline,
        lower_kw=-baseline,
        upper_kw=p_max.sum() - baseline,
        capacity_kwh=float(cap.sum()),
        dissipation_per_h=float((a * cap).sum() / cap.sum()),
    )


def state_of_charge_kwh(devices: Tcls, temperature_c: FloatArray) -> FloatArray:
    """(..., ) the true battery state x = sum (C / eta)(theta_s - theta) (a heater's sign reversed) of the
    devices' temperatures (..., N)."""
    _, c = first_order_equivalent(devices)
    th = devices.thermostats
    return np.asarray((_signed(devices) * c / devices.cop * (th.setpoint_c - temperature_c)).sum(axis=-1))


def normalised_charge(devices_setpoint_c: FloatArray, deadband_c: FloatArray, cooler: BoolArray,
                      temperature_c: FloatArray) -> FloatArray:  # fmt: skip
    """(...,) the mean over the devices of (theta_s - theta) / Delta (a heater's sign reversed), in [-1, 1]
    while every device is in its band: what the temperatures alone say of the battery's charge."""
    sign = np.where(cooler, 1.0, -1.0)
    return np.asarray((sign * (devices_setpoint_c - temperature_c) / (deadband_c / 2)).mean(axis=-1))


#: the lags tau [h] of the mass charge ``identify`` tries: from three minutes to half a day
MASS_LAGS_H = tuple(float(v) for v in np.geomspace(0.05, 12.0, 40))


@dataclass(frozen=True)
class IdentifiedBattery:
    """The battery identified from data (``identify``): P0(t) = beta0 + beta1 theta_a(t), C_b, a, and the
    population's rated power sum P_m (from the power per device on), with the fit's root-mean-square error, the
    lag of its mass charge (0 where the fit has none), the population's mean charge z_bar over the data and the
    dissipation's power there, a x_bar (the fit's a C z_bar terms)."""

    beta0_kw: float
    beta1_kw_per_c: float
    capacity_kwh: float
    dissipation_per_h: float
    rated_kw: float
    rms_error_kw: float
    mass_lag_h: float = 0.0
    mean_charge: float = 0.0
    mean_charge_kw: float = 0.0

    def battery(self, ambient_c: FloatArray) -> GeneralisedBattery:
        """The identified battery at each step's ambient (n,), about the charge the population keeps on its own.

        Thermostats do not hold the setpoints on average (a house's air sits above its setpoint: its band is
        wide and its mass slow), so the power that holds the data's mean charge x_bar, P0 + a x_bar, is the
        baseline, and C_b (1 - |z_bar|), the room on the nearer side of x_bar, the capacity.
        """
        baseline = np.clip(self.beta0_kw + self.beta1_kw_per_c * np.asarray(ambient_c) + self.mean_charge_kw, 0.0,
                           self.rated_kw)  # fmt: skip
        room = self.capacity_kwh * max(0.0, 1.0 - abs(self.mean_charge))
        return GeneralisedBattery(baseline, -baseline, self.rated_kw - baseline, room, self.dissipation_per_h)


def identify(
    power_kw: FloatArray,
    ambient_c: FloatArray,
    on_count: FloatArray,
    n_devices: int,
    charge: FloatArray,
    dt_s: float,
    mass_lags_h: tuple[float, ...] = MASS_LAGS_H,
) -> IdentifiedBattery:
    """The generalised battery from measured data only (the module docstring).

    With z(t) the normalised charge of the temperatures (``normalised_charge``, so x = C_b z), the battery's
    balance C_b dz/dt = -a C_b z + P - P0 predicts the aggregate power of each step as

        P(t) = beta0 + beta1 theta_a(t) + C_b (z(t+1) - z(t)) / dt + (a C_b) (z(t) + z(t+1)) / 2,

    linear in (beta0, beta1, C_b, a C_b): the prediction-error fit is a least-squares one. With a mass, the
    stored energy is C_a z + C_m z_m, z_m the charge lagged by tau (dz_m/dt = (z - z_m) / tau, from z_m = z at
    the start), and the prediction gains the two terms of z_m: C_b = C_a + C_m, a = (a_a C_a + a_m C_m) / C_b.
    Each tau of ``mass_lags_h`` (none: the air alone) is fitted; the least Bayesian information criterion,
    n ln(RSS / n) + k ln n (k = 4 unknowns without a mass, 7 with one, tau counted), among the fits with
    positive capacities and dissipation picks the battery. The rated power P_m is the number of devices times
    the power per device on (the least-squares fit of P = p n_on).

    Args:
        power_kw: (n,) the aggregate power of each step (a step may be a mean over several simulated ones).
        ambient_c: (n,) the ambient of each step.
        on_count: (n,) the devices on in each step (their mean, for a mean step).
        n_devices: N.
        charge: (n + 1,) the normalised charge at each step's start and the last step's end.
        dt_s: the step's length.
    """
    power = np.asarray(power_kw, dtype=np.float64)
    amb = np.asarray(ambient_c, dtype=np.float64)
    z = np.asarray(charge, dtype=np.float64)
    n = power.size
    if amb.shape != (n,) or z.shape != (n + 1,):
        raise ConfigError(f"identify needs n powers and ambients and n + 1 charges; got {n}, {amb.size}, {z.size}")
    n_on = np.asarray(on_count, dtype=np.float64)
    if n_on.shape != (n,):
        raise ConfigError(f"identify needs n = {n} counts of the devices on, got {n_on.size}")
    if any(not (math.isfinite(tau) and tau > 0) for tau in mass_lags_h):
        raise ConfigError(f"mass_lags_h must be positive hours, got {mass_lags_h}")
    dt_h = dt_s / 3600.0
    air = np.column_stack([np.ones(n), amb, np.diff(z) / dt_h, (z[1:] + z[:-1]) / 2])
    coef, *_ = np.linalg.lstsq(air, power, rcond=None)
    beta0, beta1, cap, a_cap = (float(v) for v in coef)
    if not (np.isfinite(coef).all() and cap > 0):
        raise NumericalError(f"the data do not identify a battery (capacity {cap:.3g} kWh): excite the population "
                             "more (longer, or larger power swings)")  # fmt: skip
    rss = float(np.sum((air @ coef - power) ** 2))
    z_mid = float(air[:, 3].mean())
    best = (n * math.log(max(rss, 1e-300) / n) + 4 * math.log(n), beta0, beta1, cap, a_cap / cap, rss, 0.0,
            a_cap * z_mid)  # fmt: skip
    for tau in mass_lags_h:
        zm = _lagged(z, dt_h / tau)
        design = np.column_stack([air, np.diff(zm) / dt_h, (zm[1:] + zm[:-1]) / 2])
        c, *_ = np.linalg.lstsq(design, power, rcond=None)
        total, dissipated = float(c[2] + c[4]), float(c[3] + c[5])
        if not (np.isfinite(c).all() and c[2] > 0 and c[4] > 0 and dissipated > 0):
            continue
        rss = float(np.sum((design @ c - power) ** 2))
        bic = n * math.log(max(rss, 1e-300) / n) + 7 * math.log(n)
        if bic < best[0]:
            best = (bic, float(c[0]), float(c[1]), total, dissipated / total, rss, tau,
                    float(c[3] * z_mid + c[5] * design[:, 5].mean()))  # fmt: skip
    _, beta0, beta1, cap, a, rss, lag, held_kw = best
    per_device = float(n_on @ power / (n_on @ n_on)) if (n_on > 0).any() else 0.0
    return IdentifiedBattery(beta0, beta1, cap, a, per_device * n_devices, math.sqrt(rss / n), lag, z_mid, held_kw)


def _lagged(z: FloatArray, step: float) -> FloatArray:
    """z_m with dz_m/dt = (z - z_m) / tau over steps of ``step`` = dt / tau (z taken linear over each step),
    from z_m = z at the first sample."""
    decay = math.exp(-step)
    gain_end = 1.0 - (1.0 - decay) / step  # the weight of a step's end value in an exact linear-input update
    out = np.empty_like(z)
    out[0] = z[0]
    for i in range(1, z.size):
        out[i] = decay * out[i - 1] + (1.0 - decay - gain_end) * z[i - 1] + gain_end * z[i]
    return out
