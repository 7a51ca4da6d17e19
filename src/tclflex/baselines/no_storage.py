"""No storage: every tank idle (action 0), so each device meets its load hour by hour."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def no_storage_actions(n_hours: int, n_buildings: int) -> NDArray[np.float64]:
    """(N, B, 2) zeros."""
    return np.zeros((n_hours, n_buildings, 2))
