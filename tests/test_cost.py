"""The 2020 cost on hand-computed series."""

from __future__ import annotations

import numpy as np
import pytest

from tclflex.core import cost
from tclflex.core.errors import TclflexError


def test_hand_computed_metrics() -> None:
    # 26 hours: a day of 1, 3, 1, 3, ... then two hours of -2 and 5.
    e = np.array([1.0, 3.0] * 12 + [-2.0, 5.0])
    raw = cost.raw_costs(e)
    # ramping: 23 steps of 2 inside the first day, |1 - (-2)|... the step 3 -> -2 is 5, then -2 -> 5 is 7.
    assert raw["ramping"] == pytest.approx(23 * 2 + 5 + 7)
    # one 730-hour block (shorter than 730): 1 - mean / max.
    assert raw["1-load_factor"] == pytest.approx(1 - (48 + 3) / 26 / 5)
    # daily peaks: day 1 peaks at 3, the 2-hour remainder at 5.
    assert raw["average_daily_peak"] == pytest.approx((3 + 5) / 2)
    assert raw["peak_demand"] == 5.0
    assert raw["net_electricity_consumption"] == pytest.approx(48 + 5)
    assert raw["quadratic"] == pytest.approx(12 * (1 + 9) + 25)


def test_load_factor_blocks_of_730_hours() -> None:
    block1 = np.full(730, 2.0)
    block1[0] = 4.0  # mean (729 * 2 + 4) / 730, max 4
    block2 = np.array([1.0, 3.0])  # the last, shorter block: mean 2, max 3
    raw = cost.raw_costs(np.concatenate([block1, block2]))
    expected = ((1 - (729 * 2 + 4) / 730 / 4) + (1 - 2 / 3)) / 2
    assert raw["1-load_factor"] == pytest.approx(expected, rel=1e-12)


def test_batch_axes_match_single_series() -> None:
    rng = np.random.default_rng(3)
    e = rng.normal(100, 30, size=(2, 3, 800))
    batch = cost.raw_costs(e)
    for i in range(2):
        for j in range(3):
            single = cost.raw_costs(e[i, j])
            for metric in cost.ALL_METRICS:
                assert batch[metric][i, j] == pytest.approx(single[metric], rel=1e-12)


def test_normalised_by_itself_is_one() -> None:
    e = np.random.default_rng(0).uniform(10, 50, size=100)
    raw = cost.raw_costs(e)
    relative = cost.relative_costs(raw, raw)
    assert all(relative[m] == pytest.approx(1.0) for m in cost.ALL_METRICS)
    assert cost.score(relative) == pytest.approx(1.0)


def test_score_is_mean_of_five() -> None:
    relative = {m: float(i + 1) for i, m in enumerate(cost.SCORE_METRICS)} | {"quadratic": 100.0}
    assert cost.score(relative) == pytest.approx(3.0)


def test_too_short() -> None:
    with pytest.raises(TclflexError, match="at least 2 hours"):
        cost.raw_costs(np.array([1.0]))


def test_two_hours_is_enough_and_integers_give_floats() -> None:
    # the shortest series the cost takes, given as integers: the figures by hand, as float64
    raw = cost.raw_costs(np.array([2, 5]))
    assert {m: float(v) for m, v in raw.items()} == {
        "ramping": 3.0, "1-load_factor": 1 - 3.5 / 5, "average_daily_peak": 5.0, "peak_demand": 5.0,
        "net_electricity_consumption": 7.0, "quadratic": 29.0,
    }  # fmt: skip
    assert all(np.asarray(v).dtype == np.float64 for v in raw.values())


def test_score_keeps_the_batch_axes() -> None:
    relative = {m: np.array([1.0, 2.0 + i]) for i, m in enumerate(cost.SCORE_METRICS)}
    np.testing.assert_allclose(cost.score(relative), [1.0, 4.0])  # (2 + 3 + 4 + 5 + 6) / 5 for the second


@pytest.mark.parametrize(
    ("day", "expected_lf"),
    [
        (np.array([0.0, -1.0, 0.0]), 0.0),  # a day whose maximum is 0: its load factor counts as 0, not 1 - 0/0
        (np.array([0.5, 1.0, 0.0]), 0.5),  # a maximum of exactly 1: 1 - 0.5 / 1
    ],
)
def test_daily_load_factor_at_a_maximum_of_zero_and_one(day: np.ndarray, expected_lf: float) -> None:
    reference = np.array([1.0, 2.0, 1.0])  # ramping 2, 1 - LF 1 - (4/3)/2 = 1/3, peaks 2, net 4 (no previous day)
    ours = [np.abs(np.diff(day)).sum(), expected_lf, day.max(), day.max(), np.clip(day, 0, None).sum()]
    ref = [2.0, 1 / 3, 2.0, 2.0, 4.0]
    expected = np.mean([o / r for o, r in zip(ours, ref, strict=True)])
    assert cost.day_relative_cost(day, reference, None, None) == pytest.approx(expected, rel=1e-12)


def test_score_against_is_a_hundred_times_the_mean_of_the_five_ratios() -> None:
    rng = np.random.default_rng(5)
    ours, rbc = rng.uniform(20, 80, 60), rng.uniform(20, 80, 60)
    a, b = cost.raw_costs(ours), cost.raw_costs(rbc)
    expected = 100 * np.mean([a[m] / b[m] for m in cost.SCORE_METRICS])
    assert cost.score_against(ours, {m: float(v) for m, v in b.items()}) == pytest.approx(expected, rel=1e-12)
