"""Model forms shared by the simulator and the building controllers (no parameters, no data).

The simulator evaluates them with the true attributes; a building controller evaluates the same forms with
the parameters it has learned (its kappa). Keeping one definition here is what lets ``control/`` stay free
of any import from ``sim/``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from tclflex.core.types import FloatArray

#: The COP the 2020 release uses where its formula gives a value below 0 or above 20.
COP_LIMIT = 20.0
KELVIN = 273.15


def carnot_cop(outdoor_temperature_c: ArrayLike, technical_efficiency: ArrayLike, t_target_c: ArrayLike) -> FloatArray:
    """Cooling COP eta_tech * (T_target + 273.15) / (T_out - T_target), elementwise with broadcasting.

    A value below 0 or above 20 (including the division by zero at T_out = T_target) is set to 20, as the
    2020 release does.
    """
    t_out = np.asarray(outdoor_temperature_c, dtype=np.float64)
    target = np.asarray(t_target_c, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        cop = np.asarray(technical_efficiency, dtype=np.float64) * (target + KELVIN) / (t_out - target)
    return np.asarray(np.where(np.isnan(cop) | (cop < 0) | (cop > COP_LIMIT), COP_LIMIT, cop), dtype=np.float64)


def carnot_cop_gradient(
    outdoor_temperature_c: ArrayLike, technical_efficiency: ArrayLike, t_target_c: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """d COP / d eta_tech and d COP / d T_target (zero where the COP is held at its limit)."""
    t_out = np.asarray(outdoor_temperature_c, dtype=np.float64)
    target = np.asarray(t_target_c, dtype=np.float64)
    eta = np.asarray(technical_efficiency, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        diff = t_out - target
        raw = eta * (target + KELVIN) / diff
        d_eta = (target + KELVIN) / diff
        d_target = eta * (t_out + KELVIN) / diff**2
    held = np.isnan(raw) | (raw < 0) | (raw > COP_LIMIT)
    return np.where(held, 0.0, d_eta), np.where(held, 0.0, d_target)
