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
        self.rows.append(np.asarray(r, dtype=np.int64).ravel())
        self.cols.append(np.asarray(c, dtype=np.int64).ravel())
        self.vals.append(np.broadcast_to(np.asarray(v, dtype=np.float64), np.shape(r)).ravel())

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
        order = np.argsort(cols * max(self.n_rows, 1) + rows, kind="stable")  # column-major, rows within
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
    """Where the district-cost LP's variables sit: the tanks' states ``x[k, h]`` (tank-major, over the first
    ``tank_hours`` hours), the pooled tanks' states ``X[g, h]`` (pool-major, over the hours after them), the
    district load ``e[h]``, the ramps ``r[h]`` (from hour ``ramp_from``), the positive parts ``pos[h]``, each day's
    peak ``d[j]``, the peak ``P`` and each load-factor block's peak ``M[b]``."""

    n_tanks: int
    n_hours: int
    n_days: int
    n_blocks: int
    ramp_from: int
    tank_hours: int = -1  # the hours with a column per tank; -1: all of them
    n_pools: int = 0

    @property
    def x_hours(self) -> int:
        return self.n_hours if self.tank_hours < 0 else self.tank_hours

    @property
    def pooled(self) -> int:
        return self.n_tanks * self.x_hours

    @property
    def e(self) -> int:
        return self.pooled + self.n_pools * (self.n_hours - self.x_hours)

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


@dataclass(frozen=True)
class PooledTail:
    """The hours of a window after its first ``start`` ones, where the tanks are pooled: each pool g of tanks (the
    same slot, cooling or hot water, of every building) is one storage with the sum of its tanks' capacities and
    bounds, the capacity-weighted mean of their decays, and an efficiency whose inverse is the capacity-weighted
    mean of theirs. Its state at ``start - 1`` is the sum of its tanks' there.

    Attributes:
        start: the hours with a column per tank (>= 1).
        pool: (K,) each tank's pool.
        efficiency, u_low_kwh, u_high_kwh: (G, H - start) the pools' eta and the bounds of their balances.
        decay: (G,) the pools' a.
    """

    start: int
    pool: IntArray
    efficiency: FloatArray
    u_low_kwh: FloatArray
    u_high_kwh: FloatArray
    decay: FloatArray

    @staticmethod
    def of(start: int, pool: IntArray, efficiency: FloatArray, u_low_kwh: FloatArray, u_high_kwh: FloatArray,
           decay: FloatArray, capacity_kwh: FloatArray) -> PooledTail:  # fmt: skip
        """The pools of the (K, H) tanks' hours from ``start`` on, with their (K,) ``pool`` and capacities."""
        n_g = int(pool.max()) + 1
        weight = capacity_kwh / np.bincount(pool, capacity_kwh, minlength=n_g)[pool]
        tail = slice(start, None)

        def pooled(values: FloatArray) -> FloatArray:
            out = np.zeros((n_g, values.shape[1]))
            np.add.at(out, pool, values)
            return out

        return PooledTail(
            start,
            pool,
            1.0 / pooled(weight[:, None] / efficiency[:, tail]),
            pooled(u_low_kwh[:, tail]),
            pooled(u_high_kwh[:, tail]),
            np.bincount(pool, weight * decay, minlength=n_g),
        )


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
    tail: PooledTail | None = None,
) -> tuple[SparseRows, CostColumns]:
    """The rows of the district-cost LP over H hours of K tanks (the perfect-foresight plan, ``aggregator.oracle``,
    and each hour's window of the receding-horizon aggregator, ``aggregator.mpc``), and where its columns sit:

        u_low <= x[k, h] - a_k x[k, h-1] <= u_high      (each tank's balance; x[k, -1] = x0, 0 when not given)
        e[h] - sum_k (x[k, h] - a_k x[k, h-1]) / eta[k, h] = idle[h]                       (the district load)
        r[h] >= +-(e[h] - e[h-1])   (from the previous metered hour when given, else from the second hour)
        pos[h], d[day of h], P, M[block of h] >= e[h]                                            (epigraphs)

    With a ``tail``, the tanks' rows stop at hour T = ``tail.start`` and the pools' take over: their balances and
    their share of the district load from hour T on, with X[g, T-1] = sum of the pool's x[k, T-1].

    Args:
        efficiency, u_low_kwh, u_high_kwh: (K, T) eta and the bounds of each tank's balance (T = H without a tail).
        decay: (K,) a = 1 - loss; idle_kwh: (H,) the district load with the tanks idle.
        day_index, block_index: (H,) each hour's day and load-factor block, 0-based within the window.
        ramp_from: the first hour with a ramp column (1 for a window with nothing metered before it).
    The column bounds and the costs are the caller's (``bounds`` gives the common ones).
    """
    n_k, t_len = efficiency.shape
    h_len = idle_kwh.shape[0]
    n_g = 0 if tail is None else tail.decay.shape[0]
    if (tail is None) != (t_len == h_len) or (tail is not None and tail.start != t_len):
        raise NumericalError(f"the tanks' {t_len} hours need a pooled tail from hour {t_len} of the {h_len}")
    cols = CostColumns(n_k, h_len, int(day_index.max()) + 1, int(block_index.max()) + 1, ramp_from,
                       -1 if tail is None else t_len, n_g)  # fmt: skip
    rows = SparseRows()
    add = rows.add
    hrs = np.arange(h_len)
    # balances: u_low <= x[k,h] - a x[k,h-1] <= u_high (x[k,-1] = x0 moves to the bounds); district rows:
    # e[h] - sum_k (x[k,h] - a x[k,h-1]) / eta = idle[h] (- sum_k a x0 / eta at h = 0)
    terms = _storage_rows(rows, np.arange(n_k * t_len).reshape(n_k, t_len), decay, 1.0 / efficiency, 0, None)
    offset = np.zeros((n_k, t_len))
    if x0_kwh is not None:
        offset[:, 0] = decay * x0_kwh
    rows.close(u_low_kwh.ravel() + offset.ravel(), u_high_kwh.ravel() + offset.ravel())
    if tail is not None:  # the pools' balances, X[g, T-1] the sum of their tanks' x[k, T-1]
        pooled = cols.pooled + np.arange(n_g * (h_len - t_len)).reshape(n_g, h_len - t_len)
        link = [np.flatnonzero(tail.pool == g) * t_len + t_len - 1 for g in range(n_g)]
        terms += _storage_rows(rows, pooled, tail.decay, 1.0 / tail.efficiency, t_len, link)
        rows.close(tail.u_low_kwh.ravel(), tail.u_high_kwh.ravel())
    r_e = rows.n_rows + hrs
    add(r_e, cols.e + hrs, np.ones(h_len))
    for hour, col, value in terms:  # each storage's electricity, -(x[h] - a x[h-1]) / eta, in its hour's row
        add(r_e[hour], col, value)
    rhs = idle_kwh - np.pad((offset * (1.0 / efficiency)).sum(axis=0), (0, h_len - t_len))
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


def _storage_rows(rows: SparseRows, x_col: IntArray, decay: FloatArray, inv_eta: FloatArray, first_hour: int,
                  link: list[IntArray] | None) -> list[tuple[IntArray, IntArray, FloatArray]]:  # fmt: skip
    """The balance rows x[s, h] - a_s x[s, h-1] of storages s whose (S, n) states sit in columns ``x_col``, over the
    hours from ``first_hour`` (the row bounds are the caller's); returned, their terms in the district rows, as
    (hour, column, value). ``link``: each storage's columns whose sum is its state before its first hour (the
    pooled tail), else none (x0, which the caller moves to the bounds)."""
    n_s, n = x_col.shape
    r = rows.n_rows + np.arange(n_s * n).reshape(n_s, n)
    hour = np.broadcast_to(first_hour + np.arange(n), (n_s, n))
    a = np.broadcast_to(decay[:, None], (n_s, n))
    rows.add(r, x_col, 1.0)
    rows.add(r[:, 1:], x_col[:, :-1], -a[:, 1:])
    terms = [(hour, x_col, -inv_eta), (hour[:, 1:], x_col[:, :-1], (a * inv_eta)[:, 1:])]
    for s, members in enumerate(link or []):
        rows.add(np.full(members.size, r[s, 0]), members, -decay[s])
        terms.append((np.full(members.size, first_hour), members, np.full(members.size, decay[s] * inv_eta[s, 0])))
    return terms


def bounds(cols: CostColumns, capacity_kwh: FloatArray, pool_capacity_kwh: FloatArray | None = None
           ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The columns' common bounds: 0 <= x <= capacity (the pools' capacities for their states), r >= 0, pos >= 0,
    the rest free."""
    lower = np.full(cols.size, -np.inf)
    upper = np.full(cols.size, np.inf)
    lower[: cols.e] = 0.0
    upper[: cols.pooled] = np.repeat(capacity_kwh, cols.x_hours)
    if cols.n_pools:
        if pool_capacity_kwh is None:
            raise NumericalError("the pooled tail's states need the pools' capacities")
        upper[cols.pooled : cols.e] = np.repeat(pool_capacity_kwh, cols.n_hours - cols.x_hours)
    lower[cols.r : cols.d] = 0.0  # ramps and positive parts
    return lower, upper
