"""Each TCL as a virtual battery (the paper's Section III-C, Eqs. (5)-(7)).

In CityLearn a TCL is a device (heat pump or electric heater) with its storage tank. The paper's symbols
map to the simulator's quantities as follows (the 2020 CityLearn release and the paper):

=============  =====================================================================================
paper          tclflex / CityLearn 2020
=============  =====================================================================================
x_t            thermal energy stored in the tank at the start of hour t [kWh_th], soc * capacity
u_t            net thermal energy into the tank in hour t [kWh_th] (device supply minus the load)
a              1 - loss: the fraction of the stored energy kept over an hour (``loss_coefficient``)
delta          1 (the tank's efficiency is 1 in the 2020 release)
eta_t          the device's efficiency in hour t: the heat pump's cooling COP(t) or the heater's efficiency
P_m            the device's rated (nominal) electric power [kW]
Q_{0,t}        the hour's thermal load (cooling or hot-water demand) [kWh_th]: what the device supplies
               with the tank idle
C * Delta      the tank capacity: x in [0, capacity] (the paper's [-C Delta, C Delta] shifted to 0)
=============  =====================================================================================

Eq. (5): x_{t+1} = a x_t + delta u_t. Over a horizon of T hours (Eq. (6), with the paper's misprint
corrected: the inputs are U = [u_t, ..., u_{t+T-1}] and the first entry of C is a x_t) A X = B U + C, so
X = Lambda B U + Lambda C with Lambda = A^{-1}: Lambda[i, j] = a^{i-j} for j <= i.

Eq. (7): -Q_{0,t} <= u_t <= eta_t P_m - Q_{0,t} (the device supplies between nothing and its rated power) and
0 <= x <= capacity.
"""

from __future__ import annotations

import numpy as np

from tclflex.core.types import FloatArray


def condensed_dynamics(decay: float, horizon: int, x0_kwh: float, delta: float = 1.0) -> tuple[FloatArray, ...]:
    """The matrices A (T, T), B (T, T) and C (T,) of Eq. (6): A X = B U + C."""
    a_mat = np.eye(horizon) - decay * np.eye(horizon, k=-1)
    b_mat = delta * np.eye(horizon)
    c_vec = np.zeros(horizon)
    c_vec[0] = decay * x0_kwh
    return a_mat, b_mat, c_vec


def state_matrix(decay: float, horizon: int, delta: float = 1.0) -> FloatArray:
    """Lambda B of Eq. (7), (T, T): X = (Lambda B) U + Lambda C, lower triangular with a^{i-j} delta."""
    i, j = np.indices((horizon, horizon))
    return np.where(j <= i, decay ** np.maximum(i - j, 0), 0.0) * delta


def state_offset(decay: float, horizon: int, x0_kwh: float) -> FloatArray:
    """Lambda C of Eq. (7), (T,): the states with no input, a^{k+1} x_t."""
    return np.asarray(decay ** np.arange(1, horizon + 1) * x0_kwh, dtype=np.float64)


def input_bounds(
    thermal_load_kwh: FloatArray, efficiency: FloatArray, rated_power_kw: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """Eq. (7)'s bounds on u: (-Q0, eta * P_m - Q0), elementwise over any shape (1-hour steps)."""
    q0 = np.asarray(thermal_load_kwh, dtype=np.float64)
    return -q0, np.asarray(efficiency, dtype=np.float64) * rated_power_kw - q0


def predict_states(decay: float, x0_kwh: float, u_kwh: FloatArray) -> FloatArray:
    """The states x_{t+1}, ..., x_{t+T} that inputs (T,) give from x_t (Eq. (5) rolled out)."""
    out = np.empty(len(u_kwh))
    x = x0_kwh
    for k, u in enumerate(u_kwh):
        x = decay * x + u
        out[k] = x
    return out
