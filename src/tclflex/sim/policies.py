"""The two reference policies of the 2020 benchmark: no storage, and the release's rule-based controller.

The RBC is the normaliser of every score (the 2020 release's benchmark rule-based controller), so it lives beside
the simulator that scores; ``tclflex.baselines`` re-exports both as baselines.
"""

from __future__ import annotations

import numpy as np

from tclflex.core.types import FloatArray, IntArray

#: Action for the daytime hours 9..21 (CSV ``Hour``): release stored energy.
RBC_DAY_ACTION = -0.08
#: Action for the hours 1..8 and 22..24: store energy.
RBC_NIGHT_ACTION = 0.091


def rbc_actions(hour_of_day: IntArray, n_buildings: int) -> FloatArray:
    """(N,) CSV hours (1..24) of the hours being simulated -> (N, B, 2) the same action for every tank."""
    hour = np.asarray(hour_of_day)
    per_hour = np.where((hour >= 9) & (hour <= 21), RBC_DAY_ACTION, RBC_NIGHT_ACTION)
    return np.ascontiguousarray(np.broadcast_to(per_hour[:, None, None], (hour.shape[0], n_buildings, 2)))


def no_storage_actions(n_hours: int, n_buildings: int) -> FloatArray:
    """(N, B, 2) zeros: every tank idle (action 0), so each device meets its load hour by hour."""
    return np.zeros((n_hours, n_buildings, 2))
