"""The benchmark rule-based controller of the 2020 release (SPEC.md, "The benchmark rule-based controller")."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Action for the daytime hours 9..21 (CSV ``Hour``): release stored energy.
RBC_DAY_ACTION = -0.08
#: Action for the hours 1..8 and 22..24: store energy.
RBC_NIGHT_ACTION = 0.091


def rbc_actions(hour_of_day: NDArray[np.int64], n_buildings: int) -> NDArray[np.float64]:
    """(N,) CSV hours (1..24) of the hours being simulated -> (N, B, 2) the same action for every tank."""
    hour = np.asarray(hour_of_day)
    per_hour = np.where((hour >= 9) & (hour <= 21), RBC_DAY_ACTION, RBC_NIGHT_ACTION)
    return np.ascontiguousarray(np.broadcast_to(per_hour[:, None, None], (hour.shape[0], n_buildings, 2)))
