"""The district-cost LP's rows (``aggregator.lp``) written out by hand on a tank and three hours, and the HiGHS
instance that prints nothing: the pieces both the perfect-foresight plan and the MPC build their LPs from."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tclflex.aggregator.lp import (
    CompactPatterns,
    PooledTail,
    bounds,
    compact_bounds,
    compact_cost_rows,
    district_cost_rows,
    quiet_highs,
)
from tclflex.core.errors import NumericalError

INF = np.inf


def _dense(rows, n_cols):  # type: ignore[no-untyped-def]
    matrix = np.zeros((rows.n_rows, n_cols))
    np.add.at(matrix, (np.concatenate(rows.rows), np.concatenate(rows.cols)), np.concatenate(rows.vals))
    return matrix, np.concatenate(rows.lower), np.concatenate(rows.upper)


def _case(x0, previous, ramp_from):  # type: ignore[no-untyped-def]
    return district_cost_rows(
        np.full((1, 3), 2.0),  # eta = 2
        np.array([[-1.0, -1.0, -1.0]]),  # u_low
        np.array([[3.0, 3.0, 3.0]]),  # u_high
        np.array([0.5]),  # a
        np.array([1.0, 2.0, 3.0]),  # idle
        np.zeros(3, dtype=np.int64),
        np.zeros(3, dtype=np.int64),
        x0_kwh=x0,
        previous_net_kwh=previous,
        ramp_from=ramp_from,
    )


def test_rows_with_a_start_state_and_a_metered_hour_by_hand() -> None:
    """x0 = 4, the last metered hour 10 kWh: balances, the district load, the ramps up and down from 10, and the
    epigraphs, each coefficient and bound written out."""
    rows, cols = _case(np.array([4.0]), 10.0, 0)
    # columns: x 0-2, e 3-5, r 6-8, pos 9-11, the day's peak 12, the peak 13, the block's peak 14
    assert (cols.e, cols.r, cols.pos, cols.d, cols.p, cols.m, cols.size) == (3, 6, 9, 12, 13, 14, 15)
    matrix, lower, upper = _dense(rows, cols.size)
    expected = np.zeros((24, 15))
    expected[0, 0] = 1  # x0 - a * 4 in [u_low, u_high]: the 2 moves to the bounds
    expected[1, [1, 0]] = [1, -0.5]
    expected[2, [2, 1]] = [1, -0.5]
    expected[3, [3, 0]] = [1, -0.5]  # e0 - (x0 - 2) / 2 = 1: the constant moves to the right-hand side
    expected[4, [4, 1, 0]] = [1, -0.5, 0.25]
    expected[5, [5, 2, 1]] = [1, -0.5, 0.25]
    expected[6, [6, 3]] = [1, -1]  # r0 >= e0 - 10
    expected[7, [7, 4, 3]] = [1, -1, 1]  # r1 >= e1 - e0
    expected[8, [8, 5, 4]] = [1, -1, 1]
    expected[9, [6, 3]] = [1, 1]  # r0 >= 10 - e0
    expected[10, [7, 4, 3]] = [1, 1, -1]
    expected[11, [8, 5, 4]] = [1, 1, -1]
    for j, target in enumerate([[9, 10, 11], [12] * 3, [13] * 3, [14] * 3]):  # pos, d, P, M >= e
        for h in range(3):
            expected[12 + 3 * j + h, [target[h], 3 + h]] = [1, -1]
    np.testing.assert_array_equal(matrix, expected)
    np.testing.assert_array_equal(lower[:6], [1.0, -1.0, -1.0, 0.0, 2.0, 3.0])
    np.testing.assert_array_equal(upper[:6], [5.0, 3.0, 3.0, 0.0, 2.0, 3.0])
    np.testing.assert_array_equal(lower[6:12], [-10.0, 0, 0, 10.0, 0, 0])
    np.testing.assert_array_equal(upper[6:], INF)
    np.testing.assert_array_equal(lower[12:], 0.0)


def test_rows_of_a_plan_with_nothing_before_it_by_hand() -> None:
    """No start state (x[-1] = 0) and no metered hour: ramps from the second hour, their columns from ramp_from."""
    rows, cols = _case(None, None, 1)
    assert (cols.e, cols.r, cols.pos, cols.d, cols.size) == (3, 6, 8, 11, 14)
    matrix, lower, _ = _dense(rows, cols.size)
    assert matrix.shape == (22, 14)
    np.testing.assert_array_equal(matrix[3, :6], [-0.5, 0, 0, 1, 0, 0])  # e0 - x0 / 2 = idle0
    np.testing.assert_array_equal(lower[:6], [-1.0, -1.0, -1.0, 1.0, 2.0, 3.0])
    ramp = np.zeros((4, 14))
    ramp[0, [6, 4, 3]] = [1, -1, 1]  # r[1] (the first ramp column) >= e1 - e0
    ramp[1, [7, 5, 4]] = [1, -1, 1]
    ramp[2, [6, 4, 3]] = [1, 1, -1]
    ramp[3, [7, 5, 4]] = [1, 1, -1]
    np.testing.assert_array_equal(matrix[6:10], ramp)
    np.testing.assert_array_equal(lower[6:10], 0.0)
    np.testing.assert_array_equal(matrix[10:13, 8:11], np.eye(3))  # pos[h] >= e[h]
    lo, hi = bounds(cols, np.array([7.0]))
    np.testing.assert_array_equal(lo, [0, 0, 0, -INF, -INF, -INF, 0, 0, 0, 0, 0, -INF, -INF, -INF])
    np.testing.assert_array_equal(hi, [7, 7, 7] + [INF] * 11)


def test_csc_by_hand() -> None:
    """The triplets column-wise: n_cols + 1 column starts (an empty column a repeated start), rows ascending
    within each column whatever order they were added in."""
    from tclflex.aggregator.lp import SparseRows

    rows = SparseRows()
    rows.add(np.array([2, 0]), np.array([3, 3]), np.array([5.0, 6.0]))  # column 3, rows 2 then 0
    rows.add(np.array([1, 0, 2]), np.array([0, 0, 1]), 7.0)
    rows.close(np.zeros(3), np.ones(3))
    start, index, value = rows.csc(5)  # columns 2 and 4 empty
    np.testing.assert_array_equal(start, [0, 2, 3, 3, 5, 5])
    np.testing.assert_array_equal(index, [0, 1, 2, 0, 2])
    np.testing.assert_array_equal(value, [7.0, 7.0, 7.0, 6.0, 5.0])


def test_highs_lp_solves_the_rows_and_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    """The rows as a highspy LP, solved by a quiet single-threaded HiGHS: min pos sums (net consumption) with the
    tank able to take 3 kWh_th an hour."""
    import highspy

    rows, cols = _case(np.array([0.0]), None, 1)
    lo, hi = bounds(cols, np.array([10.0]))
    costs = np.zeros(cols.size)
    costs[cols.pos : cols.pos + 3] = 1.0
    h = quiet_highs()
    assert h.getOptionValue("output_flag")[1] is False and h.getOptionValue("threads")[1] == 1
    h.passModel(rows.highs_lp(costs, lo, hi))
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    # discharging is impossible (empty tank, u >= -1 but x >= 0 at the start): the best is idle, 1 + 2 + 3 = 6
    assert h.getInfo().objective_function_value == pytest.approx(6.0)
    assert capfd.readouterr().out == ""


def test_an_lp_with_a_coefficient_that_is_not_finite_is_refused() -> None:
    from tclflex.core.errors import NumericalError

    rows, cols = _case(None, None, 1)
    lo, hi = bounds(cols, np.array([10.0]))
    rows.add(np.array([0]), np.array([0]), np.nan)
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        rows.highs_lp(np.zeros(cols.size), lo, hi)
    rows, cols = _case(None, None, 1)
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        rows.highs_lp(np.full(cols.size, np.inf), lo, hi)
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        rows.pass_model(quiet_highs(), np.full(cols.size, np.nan), lo, hi)


def test_an_lp_highs_refuses_stops_with_its_status() -> None:
    """A coefficient in a row the LP does not have: HiGHS refuses the model, and pass_model says so."""
    rows, cols = _case(None, None, 1)
    lo, hi = bounds(cols, np.array([10.0]))
    rows.add(np.array([rows.n_rows + 3]), np.array([0]), 1.0)
    with pytest.raises(NumericalError, match=r"^HiGHS refused the LP \(HighsStatus.kError\)$"):
        rows.pass_model(quiet_highs(), np.zeros(cols.size), lo, hi)


def test_pass_model_gives_highs_the_lp_of_highs_lp() -> None:
    """The arrays handed to HiGHS make the same LP as the ``HighsLp``: the same optimal solution, bit for bit."""
    import highspy

    rows, cols = _case(np.array([2.0]), 4.0, 0)
    lo, hi = bounds(cols, np.array([10.0]))
    costs = np.zeros(cols.size)
    costs[cols.r : cols.pos] = 0.3
    costs[cols.pos : cols.pos + 3] = 1.0
    costs[cols.p] = 0.5
    solutions = []
    for give in (lambda h: h.passModel(rows.highs_lp(costs, lo, hi)), lambda h: rows.pass_model(h, costs, lo, hi)):
        h = quiet_highs()
        give(h)
        h.run()
        assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
        assert h.getLp().num_col_ == cols.size and h.getLp().num_row_ == rows.n_rows
        solutions.append(np.array(h.getSolution().col_value))
    np.testing.assert_array_equal(solutions[0], solutions[1])


def test_compact_rows_with_a_pooled_tail_by_hand() -> None:
    """Two tanks over three hours, tank by tank for two, pooled in the third: the pool's capacity-weighted decay
    and inverse efficiency, its summed bounds, its balance from the sum of its tanks' last states, its term in the
    third hour's district row; the district load as pos - neg, each ramp one equality, the peak above the day's
    peak; each written out."""
    eff = np.array([[2.0, 2.0, 2.0], [4.0, 4.0, 4.0]])
    u_lo, u_hi = np.full((2, 3), -1.0), np.full((2, 3), 3.0)
    decay, cap = np.array([0.5, 0.8]), np.array([1.0, 3.0])
    tail = PooledTail.of(2, np.array([0, 0]), eff, u_lo, u_hi, decay, cap)
    assert tail.decay == pytest.approx([0.25 * 0.5 + 0.75 * 0.8])  # 0.725
    assert 1.0 / tail.efficiency[0, 0] == pytest.approx(0.25 / 2.0 + 0.75 / 4.0)  # 0.3125
    np.testing.assert_array_equal(tail.u_low_kwh, [[-2.0]])
    np.testing.assert_array_equal(tail.u_high_kwh, [[6.0]])
    zeros = np.zeros(3, dtype=np.int64)
    rows, cols = compact_cost_rows(eff[:, :2], u_lo[:, :2], u_hi[:, :2], decay, np.array([1.0, 2.0, 3.0]), zeros,
                                   zeros, x0_kwh=np.array([4.0, 0.0]), previous_net_kwh=10.0, tail=tail)  # fmt: skip
    # columns: x[0, 0:2] 0-1, x[1, 0:2] 2-3, the pool's X[2] 4, pos 5-7, neg 8-10, rp 11-13, rn 14-16, d 17, P 18, M 19
    assert (cols.pooled, cols.pos, cols.neg, cols.rp, cols.rn, cols.d, cols.p, cols.m, cols.size) == (
        4, 5, 8, 11, 14, 17, 18, 19, 20)  # fmt: skip
    matrix, lower, upper = _dense(rows, cols.size)
    assert matrix.shape == (18, 20)
    np.testing.assert_array_equal(matrix[0, :5], [1, 0, 0, 0, 0])  # x[0, 0] - 0.5 * 4: the 2 in the bounds
    np.testing.assert_array_equal(matrix[3, :5], [0, 0, -0.8, 1, 0])
    np.testing.assert_allclose(matrix[4, :5], [0, -0.725, 0, -0.725, 1])  # X[2] - a_pool (x[0, 1] + x[1, 1])
    np.testing.assert_array_equal(lower[:5], [-1.0 + 2.0, -1.0, -1.0, -1.0, -2.0])
    np.testing.assert_array_equal(upper[:5], [3.0 + 2.0, 3.0, 3.0, 3.0, 6.0])
    district = np.zeros((3, 20))
    district[0, [0, 5, 8]] = [-0.5, 1, -1]  # pos0 - neg0 - (x[0,0] - 2) / 2 - x[1,0] / 4 = 1
    district[0, 2] = -0.25
    district[1, [0, 1, 2, 3, 6, 9]] = [0.25, -0.5, 0.2, -0.25, 1, -1]  # hour 1: the tanks alone
    district[2, [1, 3, 4, 7, 10]] = [0.725 * 0.3125, 0.725 * 0.3125, -0.3125, 1, -1]  # hour 2: the pool alone
    np.testing.assert_allclose(matrix[5:8], district)
    np.testing.assert_allclose([lower[5], upper[5]], [1.0 - 2.0 / 2.0] * 2)
    ramps = np.zeros((3, 20))
    ramps[0, [5, 8, 11, 14]] = [1, -1, -1, 1]  # e0 - rp0 + rn0 = 10, the metered hour
    ramps[1, [6, 9, 5, 8, 12, 15]] = [1, -1, -1, 1, -1, 1]  # e1 - e0 - rp1 + rn1 = 0
    ramps[2, [7, 10, 6, 9, 13, 16]] = [1, -1, -1, 1, -1, 1]
    np.testing.assert_array_equal(matrix[8:11], ramps)
    np.testing.assert_array_equal([lower[8:11], upper[8:11]], [[10.0, 0, 0]] * 2)
    for h in range(3):  # d >= e[h], M >= e[h]
        np.testing.assert_array_equal(matrix[11 + h, [17, 5 + h, 8 + h]], [1, -1, 1])
        np.testing.assert_array_equal(matrix[14 + h, [19, 5 + h, 8 + h]], [1, -1, 1])
    np.testing.assert_array_equal(matrix[17, [17, 18]], [-1, 1])  # P >= d
    np.testing.assert_array_equal(lower[11:], 0.0)
    np.testing.assert_array_equal(upper[11:], INF)
    lo, hi = compact_bounds(cols, cap, np.array([4.0]))
    np.testing.assert_array_equal(hi[:5], [1, 1, 3, 3, 4])
    np.testing.assert_array_equal(lo[:17], 0.0)
    np.testing.assert_array_equal(lo[17:], -INF)
    np.testing.assert_array_equal(hi[5:], INF)
    with pytest.raises(NumericalError, match="need a pooled tail from hour 2 of the 3"):
        compact_cost_rows(eff[:, :2], u_lo[:, :2], u_hi[:, :2], decay, np.ones(3), zeros, zeros)


def test_compact_rows_of_a_window_with_nothing_before_it_by_hand() -> None:
    """No metered hour: ramps from the second hour (their columns too), no start state (x[-1] = 0)."""
    rows, cols = compact_cost_rows(np.full((1, 3), 2.0), np.full((1, 3), -1.0), np.full((1, 3), 3.0),
                                   np.array([0.5]), np.array([1.0, 2.0, 3.0]), np.zeros(3, dtype=np.int64),
                                   np.zeros(3, dtype=np.int64))  # fmt: skip
    # columns: x 0-2, pos 3-5, neg 6-8, rp 9-10, rn 11-12, d 13, P 14, M 15
    assert (cols.ramp_from, cols.rp, cols.rn, cols.d, cols.size) == (1, 9, 11, 13, 16)
    matrix, lower, _ = _dense(rows, cols.size)
    assert matrix.shape == (3 + 3 + 2 + 3 + 3 + 1, 16)
    np.testing.assert_array_equal(matrix[3, :9], [-0.5, 0, 0, 1, 0, 0, -1, 0, 0])  # e0 - x0 / 2 = idle0
    np.testing.assert_array_equal(lower[:6], [-1.0, -1.0, -1.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(matrix[6, [3, 4, 6, 7, 9, 11]], [-1, 1, 1, -1, -1, 1])  # e1 - e0 = rp1 - rn1
    np.testing.assert_array_equal(lower[6:8], 0.0)


def _window(rng, n_k, t_len, h_len, first_hour, *, metered, start):  # type: ignore[no-untyped-def]
    """compact_cost_rows's arguments for a random window of ``h_len`` hours from run hour ``first_hour``: K tanks
    in two pools past ``t_len`` hours, each hour's day and load-factor block within the window."""
    eff = rng.uniform(0.5, 4.0, (n_k, h_len))
    u_lo, u_hi = -rng.uniform(0.0, 3.0, (n_k, h_len)), rng.uniform(0.0, 3.0, (n_k, h_len))
    decay, cap = rng.uniform(0.9, 1.0, n_k), rng.uniform(1.0, 5.0, n_k)
    run_hour = first_hour + np.arange(h_len)
    day, block = run_hour // 24, run_hour // 730
    tail = None
    if t_len < h_len:
        tail = PooledTail.of(t_len, np.arange(n_k) % 2, eff, u_lo, u_hi, decay, cap)
    args = (eff[:, :t_len], u_lo[:, :t_len], u_hi[:, :t_len], decay, rng.normal(100.0, 10.0, h_len),
            np.unique(day, return_inverse=True)[1], np.unique(block, return_inverse=True)[1])  # fmt: skip
    keywords = {"x0_kwh": rng.uniform(0.0, 1.0, n_k) if start else None,
                "previous_net_kwh": float(rng.normal(100.0, 10.0)) if metered else None, "tail": tail}  # fmt: skip
    return args, keywords


@pytest.mark.parametrize("shape", [(3, 3, 3), (4, 2, 5), (18, 12, 36), (2, 1, 3), (5, 4, 5)])
def test_compact_patterns_give_compact_cost_rows_bit_for_bit(shape: tuple[int, int, int]) -> None:
    """The column-wise builder against the triplets of compact_cost_rows, sorted column-wise by SparseRows.csc:
    the same columns, column starts, row indices, coefficients and row bounds, bit for bit, over windows that
    cross a day's and a load-factor block's end, with and without a metered hour and a start state; a shape met
    again (its pattern kept) with new values, and shapes beyond the patterns kept (the oldest rebuilt)."""
    rng = np.random.default_rng(sum(shape))
    patterns = CompactPatterns(size=2)
    first_hours = [0, 20, 715, 729, 20, 0, 3000, 715]  # two met again after others
    for j, first_hour in enumerate(first_hours):
        args, keywords = _window(rng, *shape, first_hour, metered=j % 3 != 0, start=j % 4 != 1)
        rows, cols = compact_cost_rows(*args, **keywords)
        lp, built_cols = patterns.build(*args, **keywords)
        assert built_cols == cols
        start, index, value = rows.csc(cols.size)
        row_bounds = [(lp.row_lower, np.concatenate(rows.lower)), (lp.row_upper, np.concatenate(rows.upper))]
        for ours, theirs in [(lp.start, start), (lp.index, index), (lp.value, value), *row_bounds]:
            assert ours.shape == theirs.shape and ours.tobytes() == theirs.astype(ours.dtype).tobytes()
        assert lp.start.dtype == lp.index.dtype == np.int32
        assert len(patterns) <= 2


def test_a_pattern_is_kept_for_its_shape_alone() -> None:
    """A window of a shape met before reuses its pattern (the same arrays); another pooling of its tanks, another
    hour of the day or a block's end is another shape; the last 64 shapes are kept, the oldest dropped first."""
    rng = np.random.default_rng(11)
    patterns = CompactPatterns()
    assert patterns.size == 64 and len(patterns) == 0
    args, keywords = _window(rng, 4, 2, 5, 20, metered=True, start=True)
    first, _ = patterns.build(*args, **keywords)
    again, _ = patterns.build(*_window(rng, 4, 2, 5, 44, metered=True, start=True)[0], **keywords)  # a day later
    assert again.start is first.start and again.index is first.index and len(patterns) == 1
    decay = args[3]
    full = [rng.uniform(0.5, 4.0, (4, 5)), -rng.uniform(0.0, 3.0, (4, 5)), rng.uniform(0.0, 3.0, (4, 5))]
    pooled_otherwise = PooledTail.of(2, np.array([0, 0, 0, 1]), *full, decay, np.ones(4))  # (0, 1, 0, 1) before
    other = {**keywords, "tail": pooled_otherwise}
    rows, cols = compact_cost_rows(*args, **other)
    lp, _ = patterns.build(*args, **other)
    assert lp.start is not first.start and len(patterns) == 2
    assert lp.value.tobytes() == rows.csc(cols.size)[2].tobytes()
    for h_len in range(3, 3 + 64):  # 64 more shapes: the first two dropped
        more_args, more_keywords = _window(rng, 2, 1, h_len, 0, metered=True, start=True)
        patterns.build(*more_args, **more_keywords)
    assert len(patterns) == 64
    assert patterns.build(*args, **keywords)[0].start is not first.start  # rebuilt
    with pytest.raises(ValueError, match="read-only"):
        first.start[0] = 1  # the kept pattern is every later LP's of its shape
    with pytest.raises(NumericalError, match=r"^the patterns kept must be at least 1, got 0$"):
        CompactPatterns(size=0)
    one = CompactPatterns(size=1)  # the least that works: each shape built anew after another
    assert one.build(*args, **keywords)[0].start is not first.start and len(one) == 1


def test_the_pattern_used_least_recently_is_dropped() -> None:
    """With two patterns kept: shapes A and B built, A built again, then C: B is dropped, not A."""
    rng = np.random.default_rng(5)
    patterns = CompactPatterns(size=2)
    lengths = {"A": 4, "B": 5, "C": 6}
    windows = {name: _window(rng, 3, 2, h_len, 0, metered=True, start=True) for name, h_len in lengths.items()}
    built = {name: patterns.build(*args, **keywords)[0] for name, (args, keywords) in windows.items() if name != "C"}
    patterns.build(*windows["A"][0], **windows["A"][1])
    patterns.build(*windows["C"][0], **windows["C"][1])
    assert patterns.build(*windows["A"][0], **windows["A"][1])[0].start is built["A"].start
    assert patterns.build(*windows["B"][0], **windows["B"][1])[0].start is not built["B"].start


def test_compact_patterns_pass_the_lp_of_the_rows_and_refuse_what_highs_cannot_solve() -> None:
    """The column-wise LP handed to HiGHS gives the optimum of SparseRows.pass_model's, bit for bit; a cost or a
    coefficient that is not finite is refused, as is a window whose tanks' hours do not meet its tail."""
    import highspy

    rng = np.random.default_rng(7)
    args, keywords = _window(rng, 4, 2, 5, 20, metered=True, start=True)
    rows, cols = compact_cost_rows(*args, **keywords)
    lp, _ = CompactPatterns().build(*args, **keywords)
    lo, hi = compact_bounds(cols, rng.uniform(1.0, 5.0, 4), np.array([4.0, 5.0]))
    costs = rng.uniform(0.0, 1.0, cols.size)
    solutions = []
    for give in (rows.pass_model, lp.pass_model):
        h = quiet_highs()
        give(h, costs, lo, hi)
        h.run()
        assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
        solutions.append(np.array(h.getSolution().col_value))
    assert solutions[0].tobytes() == solutions[1].tobytes()
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        lp.pass_model(quiet_highs(), np.full(cols.size, np.nan), lo, hi)
    with pytest.raises(NumericalError, match=r"^HiGHS refused the LP \(HighsStatus.kError\)$"):
        outside = lp.index.copy()
        outside[0] = lp.row_lower.size + 3  # a coefficient in a row the LP does not have
        dataclasses.replace(lp, index=outside).pass_model(quiet_highs(), costs, lo, hi)
    bad = (np.where(np.arange(args[0].size).reshape(args[0].shape) == 3, np.nan, args[0]), *args[1:])
    with pytest.raises(NumericalError, match=r"^an LP coefficient or cost is not finite$"):
        CompactPatterns().build(*bad, **keywords)
    with pytest.raises(NumericalError, match="need a pooled tail from hour 2 of the 5"):
        CompactPatterns().build(*args, **{**keywords, "tail": None})
