"""The two evaluation protocols of the paper's benchmark: its test split and the 2020 challenge's full year.

* ``full-year``: the district as loaded; by default the release's period, hours 0..H-2 (8,759 hours of
  the 8,760-hour year).
* ``test-split``: the paper's 180-day test set: the rows of the even months (Feb, Apr, Jun, Aug, Oct, Dec)
  concatenated in order and cut to at most 4,320 hours (December loses its 31st), a district of its own
  (devices and tanks autosized on these hours); by default simulated as one episode of H-1 hours.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from tclflex.core.errors import ConfigError, DataError
from tclflex.data import DistrictData

ProtocolName = Literal["full-year", "test-split"]
PROTOCOLS: tuple[str, ...] = get_args(ProtocolName)
TEST_SPLIT_HOURS = 4320


def protocol_data(data: DistrictData, protocol: str) -> DistrictData:
    """The data a protocol simulates, from a district's full data."""
    if protocol == "full-year":
        return data
    if protocol == "test-split":
        hours = np.flatnonzero(data.month % 2 == 0)[:TEST_SPLIT_HOURS]
        if hours.size < 2:
            raise DataError(f"district {data.name}: the test split needs at least 2 hours of even months")
        return data.take_hours(hours)
    raise ConfigError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")


def protocol_hours(data: DistrictData, protocol: str, hours: str | None) -> slice:
    """The hours of ``protocol_data(data, protocol)`` a run covers (its default period, or ``hours``), without
    building the protocol's data."""
    if protocol == "full-year":
        n = data.n_hours
    elif protocol == "test-split":
        n = min(int((data.month % 2 == 0).sum()), TEST_SPLIT_HOURS)
    else:
        raise ConfigError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    return default_hours(n) if hours is None else parse_hours(hours, n)


def default_hours(n_hours: int) -> slice:
    """The release's default period over H hours of data: hours 0..H-2 (H-1 steps)."""
    return slice(0, n_hours - 1)


def parse_hours(text: str, n_hours: int) -> slice:
    """``START:END`` (a Python slice of the protocol's hours, end excluded, negatives from the end)."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError(f"--hours must be START:END, got {text!r}")
    try:
        start = int(parts[0]) if parts[0].strip() else None
        end = int(parts[1]) if parts[1].strip() else None
    except ValueError:
        raise ConfigError(f"--hours must be START:END with integers, got {text!r}") from None
    for value in (start, end):
        if value is not None and not -n_hours <= value <= n_hours:
            raise ConfigError(f"--hours {text!r}: {value} is outside the protocol's {n_hours} hours "
                              f"(-{n_hours}..{n_hours})")  # fmt: skip
    lo, hi, _ = slice(start, end).indices(n_hours)
    if hi - lo < 2:
        raise ConfigError(f"--hours {text!r} selects {max(hi - lo, 0)} of the {n_hours} hours; at least 2 are needed")
    return slice(lo, hi)
