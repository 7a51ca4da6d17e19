"""The 2020 CityLearn cost: five metrics of the district net electricity e(t), normalised by the RBC.

For e(t), t = 0..N-1, over the simulated hours (the 2020 CityLearn cost):

* ramping = sum over t >= 1 of |e(t) - e(t-1)|
* 1-load_factor = mean over consecutive 730-hour blocks from the first simulated hour (the last block may
  be shorter) of 1 - mean(block) / max(block)
* average_daily_peak = mean over consecutive 24-hour blocks (the last may be shorter) of the block maximum
* peak_demand = max e(t)
* net_electricity_consumption = sum of max(e(t), 0)
* quadratic = sum of max(e(t), 0)^2 (computed by the release, not part of the score)

Each is divided by the RBC's value over the same hours; the score is the mean of the five ratios.
All functions take arrays with any leading batch axes, (..., N).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from tclflex.core.errors import TclflexError
from tclflex.core.types import FloatArray

#: The five metrics of the 2020 score, in the release's order.
SCORE_METRICS: tuple[str, ...] = (
    "ramping",
    "1-load_factor",
    "average_daily_peak",
    "peak_demand",
    "net_electricity_consumption",
)
#: Every metric computed, the quadratic one included.
ALL_METRICS: tuple[str, ...] = (*SCORE_METRICS, "quadratic")
LOAD_FACTOR_BLOCK_HOURS = 730  # int(8760 / 12) in the release
DAY_HOURS = 24


def _block_reduce(e: FloatArray, block: int) -> tuple[FloatArray, FloatArray]:
    """(..., n_blocks) mean and max over consecutive blocks of ``block`` hours (last block may be shorter)."""
    n = e.shape[-1]
    starts = range(0, n, block)
    means = np.stack([e[..., i : i + block].mean(axis=-1) for i in starts], axis=-1)
    maxes = np.stack([e[..., i : i + block].max(axis=-1) for i in starts], axis=-1)
    return means, maxes


def raw_costs(district_net_kwh: FloatArray) -> dict[str, FloatArray]:
    """The un-normalised metrics of e(t), (..., N) -> each (...,). N must be at least 2."""
    e = np.asarray(district_net_kwh, dtype=np.float64)
    if e.shape[-1] < 2:
        raise TclflexError(f"the cost needs at least 2 hours, got {e.shape[-1]}")
    positive = np.clip(e, 0.0, None)
    lf_mean, lf_max = _block_reduce(e, LOAD_FACTOR_BLOCK_HOURS)
    n = e.shape[-1]
    n_full_days = n // DAY_HOURS
    daily = e[..., : n_full_days * DAY_HOURS].reshape(*e.shape[:-1], n_full_days, DAY_HOURS).max(axis=-1)
    if n % DAY_HOURS:
        daily = np.concatenate([daily, e[..., n_full_days * DAY_HOURS :].max(axis=-1, keepdims=True)], axis=-1)
    return {
        "ramping": np.abs(np.diff(e, axis=-1)).sum(axis=-1),
        "1-load_factor": (1.0 - lf_mean / lf_max).mean(axis=-1),
        "average_daily_peak": daily.mean(axis=-1),
        "peak_demand": e.max(axis=-1),
        "net_electricity_consumption": positive.sum(axis=-1),
        "quadratic": (positive**2).sum(axis=-1),
    }


def relative_costs(
    raw: Mapping[str, FloatArray | float], reference: Mapping[str, FloatArray | float]
) -> dict[str, FloatArray]:
    """Each metric divided by the reference's (the RBC over the same hours): 1.0 means as good as the RBC."""
    return {m: np.asarray(raw[m], dtype=np.float64) / np.asarray(reference[m], dtype=np.float64) for m in raw}


def score(relative: Mapping[str, FloatArray | float]) -> FloatArray:
    """The 2020 score: the mean of the five ratios (below 1 beats the RBC; the paper prints it x 100)."""
    stacked = np.stack([np.asarray(relative[m], dtype=np.float64) for m in SCORE_METRICS])
    return np.asarray(stacked.mean(axis=0), dtype=np.float64)


def score_against(district_net_kwh: FloatArray, reference_raw: Mapping[str, float]) -> float:
    """The 2020 score x 100 of a (N,) district load against the reference's (the RBC's) raw metrics."""
    raw = {m: float(v) for m, v in raw_costs(district_net_kwh).items()}
    return 100.0 * float(score(relative_costs(raw, reference_raw)))


def day_relative_cost(
    day_kwh: FloatArray, reference_day_kwh: FloatArray, previous_kwh: float | None, reference_previous_kwh: float | None
) -> float:
    """One day's cost relative to the reference (the RBC) on the same day: the daily return is its negative.

    The five metrics on the day's hours e(t), each divided by the reference's on the same hours, averaged:

    * ramping: sum of |e(t) - e(t-1)| over the day, including the step from the previous day's last hour into
      the day's first (so the days' rampings add up to the episode's), none before the first day;
    * 1-load_factor: 1 - mean / max of the day;
    * average_daily_peak and peak_demand: both the day's maximum (so the peak counts twice within a day);
    * net_electricity_consumption: sum of max(e(t), 0) over the day.

    A metric whose reference value is 0 counts as 1.
    """

    def metrics(e: FloatArray, prev: float | None) -> FloatArray:
        ramp_series = e if prev is None else np.concatenate([[prev], e])
        return np.array(
            [
                np.abs(np.diff(ramp_series)).sum(),
                1.0 - e.mean() / e.max() if e.max() != 0 else 0.0,
                e.max(),
                e.max(),
                np.clip(e, 0.0, None).sum(),
            ]
        )

    ours = metrics(np.asarray(day_kwh, dtype=np.float64), previous_kwh)
    ref = metrics(np.asarray(reference_day_kwh, dtype=np.float64), reference_previous_kwh)
    ratio = np.divide(ours, ref, out=np.ones(5), where=ref != 0)
    return float(ratio.mean())
