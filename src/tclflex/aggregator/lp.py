"""The pieces of the district-cost LPs (the perfect-foresight plan and the receding-horizon aggregator): sparse
rows collected as triplets and handed to HiGHS, and a HiGHS instance that prints nothing."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from tclflex.core.errors import NumericalError
from tclflex.core.types import FloatArray, IntArray


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class SparseRows:
    """The rows of a sparse LP, collected as (row, column, value) triplets, with their bounds."""

    def __init__(self) -> None:
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.vals: list[FloatArray] = []
        self.lower: list[FloatArray] = []
        self.upper: list[FloatArray] = []
        self.n_rows = 0

    def add(self, r: IntArray, c: IntArray, v: FloatArray | float) -> None:
        """Coefficients v of the columns c in the rows r (broadcast)."""
        self.rows.append(np.asarray(r, dtype=np.int64))
        self.cols.append(np.asarray(c, dtype=np.int64))
        self.vals.append(np.broadcast_to(np.asarray(v, dtype=np.float64), np.shape(r)).copy())

    def close(self, lower: FloatArray, upper: FloatArray) -> None:
        """The bounds of the next len(lower) rows, whose coefficients have been added."""
        self.lower.append(np.asarray(lower, dtype=np.float64))
        self.upper.append(np.asarray(upper, dtype=np.float64))
        self.n_rows += len(lower)

    def highs_lp(self, costs: FloatArray, col_lower: FloatArray, col_upper: FloatArray) -> Any:
        """A ``highspy.HighsLp`` of these rows (column-wise), the costs and the column bounds."""
        import highspy

        rows, cols, vals = np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)
        if not (np.isfinite(vals).all() and np.isfinite(costs).all()):  # HiGHS would not finish on them
            raise NumericalError("an LP coefficient or cost is not finite")
        n_cols = len(costs)
        order = np.lexsort((rows, cols))
        lp = highspy.HighsLp()  # an infinite bound is highspy.kHighsInf, which is float("inf")
        lp.num_col_, lp.num_row_ = n_cols, self.n_rows
        lp.col_cost_ = np.asarray(costs, dtype=np.float64)
        lp.col_lower_ = np.asarray(col_lower, dtype=np.float64)
        lp.col_upper_ = np.asarray(col_upper, dtype=np.float64)
        lp.row_lower_ = np.concatenate(self.lower)
        lp.row_upper_ = np.concatenate(self.upper)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.searchsorted(cols[order], np.arange(n_cols + 1)).astype(np.int32)
        lp.a_matrix_.index_ = rows[order].astype(np.int32)
        lp.a_matrix_.value_ = vals[order]
        return lp


def quiet_highs() -> Any:
    """A single-threaded ``highspy.Highs`` that prints nothing."""
    import highspy

    with _stdout_silenced():  # HiGHS prints a banner on construction, before any option can stop it
        h = highspy.Highs()  # type: ignore[no-untyped-call]
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    return h


@dataclass(frozen=True)
class CostColumns:
    """Where the district-cost LP's variables sit: the tanks' states ``x[k, h]`` (tank-major), the district load
    ``e[h]``, the ramps ``r[h]`` (from hour ``ramp_from``), the positive parts ``pos[h]``, each day's peak ``d[j]``,
    the peak ``P`` and each load-factor block's peak ``M[b]``."""

    n_tanks: int
    n_hours: int
    n_days: int
    n_blocks: int
    ramp_from: int

    @property
    def e(self) -> int:
        return self.n_tanks * self.n_hours

    @property
    def r(self) -> int:
        return self.e + self.n_hours

    @property
    def pos(self) -> int:
        return self.r + self.n_hours - self.ramp_from

    @property
    def d(self) -> int:
        return self.pos + self.n_hours

    @property
    def p(self) -> int:
        return self.d + self.n_days

    @property
    def m(self) -> int:
        return self.p + 1

    @property
    def size(self) -> int:
        return self.m + self.n_blocks


def district_cost_rows(
    efficiency: FloatArray,
    u_low_kwh: FloatArray,
    u_high_kwh: FloatArray,
    decay: FloatArray,
    idle_kwh: FloatArray,
    day_index: IntArray,
    block_index: IntArray,
    *,
    x0_kwh: FloatArray | None = None,
    previous_net_kwh: float | None = None,
    ramp_from: int = 0,
) -> tuple[SparseRows, CostColumns]:
    """The rows of the district-cost LP over H hours of K tanks (the perfect-foresight plan, ``aggregator.oracle``,
    and each hour's window of the receding-horizon aggregator, ``aggregator.mpc``), and where its columns sit:

        u_low <= x[k, h] - a_k x[k, h-1] <= u_high      (each tank's balance; x[k, -1] = x0, 0 when not given)
        e[h] - sum_k (x[k, h] - a_k x[k, h-1]) / eta[k, h] = idle[h]                       (the district load)
        r[h] >= +-(e[h] - e[h-1])   (from the previous metered hour when given, else from the second hour)
        pos[h], d[day of h], P, M[block of h] >= e[h]                                            (epigraphs)

    Args:
        efficiency, u_low_kwh, u_high_kwh: (K, H) eta and the bounds of each tank's balance.
        decay: (K,) a = 1 - loss; idle_kwh: (H,) the district load with the tanks idle.
        day_index, block_index: (H,) each hour's day and load-factor block, 0-based within the window.
        ramp_from: the first hour with a ramp column (1 for a window with nothing metered before it).
    The column bounds and the costs are the caller's (``bounds`` gives the common ones).
    """
    n_k, h_len = efficiency.shape
    cols = CostColumns(n_k, h_len, int(day_index.max()) + 1, int(block_index.max()) + 1, ramp_from)
    rows = SparseRows()
    add = rows.add
    hrs = np.arange(h_len)
    x_col = (np.arange(n_k)[:, None] * h_len + hrs[None, :]).ravel()
    has_prev = np.tile(hrs > 0, n_k)
    decay_kh = np.repeat(decay, h_len)
    inv = (1.0 / efficiency).ravel()
    # balances: u_low <= x[k,h] - a x[k,h-1] <= u_high (x[k,-1] = x0 moves to the bounds)
    r = rows.n_rows + np.arange(n_k * h_len)
    add(r, x_col, np.ones(n_k * h_len))
    add(r[has_prev], x_col[has_prev] - 1, -decay_kh[has_prev])
    if x0_kwh is None:
        rows.close(u_low_kwh.ravel(), u_high_kwh.ravel())
    else:
        offset = np.where(hrs[None, :] == 0, decay[:, None] * x0_kwh[:, None], 0.0).ravel()
        rows.close(u_low_kwh.ravel() + offset, u_high_kwh.ravel() + offset)
    # the district load: e[h] - sum_k (x[k,h] - a x[k,h-1]) / eta = idle[h] (- sum_k a x0 / eta at h = 0)
    r_e = rows.n_rows + hrs
    add(r_e, cols.e + hrs, np.ones(h_len))
    r_kh = np.tile(r_e, n_k)
    add(r_kh, x_col, -inv)
    add(r_kh[has_prev], x_col[has_prev] - 1, (decay_kh * inv)[has_prev])
    rhs = (
        idle_kwh if x0_kwh is None else idle_kwh - np.bincount(np.tile(hrs, n_k), weights=offset * inv, minlength=h_len)
    )
    rows.close(rhs, rhs)
    # ramping: r[h] >= +-(e[h] - e[h-1]), e[-1] the previous metered hour (none: from h = 1)
    first = 0 if previous_net_kwh is not None else 1
    hh = hrs[first:]
    for sign in (1.0, -1.0):
        rr = rows.n_rows + np.arange(hh.size)
        add(rr, cols.r + hh - ramp_from, np.ones(hh.size))
        add(rr, cols.e + hh, -sign * np.ones(hh.size))
        inner = hh > 0
        add(rr[inner], cols.e + hh[inner] - 1, sign * np.ones(int(inner.sum())))
        bound = np.zeros(hh.size)
        if previous_net_kwh is not None:
            bound[0] = -sign * previous_net_kwh
        rows.close(bound, np.full(hh.size, np.inf))
    # epigraphs: pos, the day's peak, the peak, the block's peak, each >= e[h]
    for target in (cols.pos + hrs, cols.d + day_index, np.full(h_len, cols.p), cols.m + block_index):
        rr = rows.n_rows + hrs
        add(rr, target, np.ones(h_len))
        add(rr, cols.e + hrs, -np.ones(h_len))
        rows.close(np.zeros(h_len), np.full(h_len, np.inf))
    return rows, cols


def bounds(cols: CostColumns, capacity_kwh: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The columns' common bounds: 0 <= x <= capacity, r >= 0, pos >= 0, the rest free."""
    lower = np.full(cols.size, -np.inf)
    upper = np.full(cols.size, np.inf)
    lower[: cols.e] = 0.0
    upper[: cols.e] = np.repeat(capacity_kwh, cols.n_hours)
    lower[cols.r : cols.d] = 0.0  # ramps and positive parts
    return lower, upper
