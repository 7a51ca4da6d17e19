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
from numpy.typing import NDArray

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

    def csc(self, n_cols: int) -> tuple[IntArray, IntArray, FloatArray]:
        """The matrix column-wise: (n_cols + 1,) column starts, the row indices and the values, rows ascending
        within each column."""
        rows, cols, vals = np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)
        if not np.isfinite(vals).all():  # HiGHS would not finish on them
            raise NumericalError("an LP coefficient or cost is not finite")
        order = np.argsort(cols * max(self.n_rows, 1) + rows, kind="stable")  # column-major, rows within
        start = np.searchsorted(cols[order], np.arange(n_cols + 1))
        return start, rows[order], vals[order]

    def highs_lp(self, costs: FloatArray, col_lower: FloatArray, col_upper: FloatArray) -> Any:
        """A ``highspy.HighsLp`` of these rows (column-wise), the costs and the column bounds."""
        import highspy

        if not np.isfinite(costs).all():
            raise NumericalError("an LP coefficient or cost is not finite")
        n_cols = len(costs)
        start, index, value = self.csc(n_cols)
        lp = highspy.HighsLp()  # an infinite bound is highspy.kHighsInf, which is float("inf")
        lp.num_col_, lp.num_row_ = n_cols, self.n_rows
        lp.col_cost_ = np.asarray(costs, dtype=np.float64)
        lp.col_lower_ = np.asarray(col_lower, dtype=np.float64)
        lp.col_upper_ = np.asarray(col_upper, dtype=np.float64)
        lp.row_lower_ = np.concatenate(self.lower)
        lp.row_upper_ = np.concatenate(self.upper)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = start.astype(np.int32)
        lp.a_matrix_.index_ = index.astype(np.int32)
        lp.a_matrix_.value_ = value
        return lp

    def pass_model(self, highs: Any, costs: FloatArray, col_lower: FloatArray, col_upper: FloatArray) -> None:
        """The LP of ``highs_lp`` handed to a ``highspy.Highs`` as arrays, which it copies at once (building a
        ``HighsLp`` converts each array element by element: about 10x the time for an MPC window)."""
        if not np.isfinite(costs).all():
            raise NumericalError("an LP coefficient or cost is not finite")
        n_cols = len(costs)
        start, index, value = self.csc(n_cols)
        status = highs.passModel(
            n_cols, self.n_rows, int(start[-1]), 1, 1, 0.0,  # column-wise, minimise, no offset
            np.asarray(costs, dtype=np.float64), np.asarray(col_lower, dtype=np.float64),
            np.asarray(col_upper, dtype=np.float64), np.concatenate(self.lower), np.concatenate(self.upper),
            start[:-1].astype(np.int32), index.astype(np.int32), value, np.zeros(n_cols, dtype=np.int32),
        )  # fmt: skip
        if status.value != 0:  # highspy.HighsStatus.kOk
            raise NumericalError(f"HiGHS refused the LP ({status})")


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
            np.bincount(pool, weight * decay, minlength=n_g).astype(np.float64),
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
    ramp_from: int,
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
    # the district rows: e[h] - sum_k (x[k,h] - a x[k,h-1]) / eta = idle[h] (- sum_k a x0 / eta at h = 0)
    terms, x0_shift = _tank_rows(rows, efficiency, u_low_kwh, u_high_kwh, decay, x0_kwh, None, h_len)
    r_e = rows.n_rows + hrs
    add(r_e, cols.e + hrs, np.ones(h_len))
    for hour, col, value in terms:
        add(r_e[hour], col, value)
    rhs = idle_kwh - x0_shift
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


def _tank_rows(rows: SparseRows, efficiency: FloatArray, u_low_kwh: FloatArray, u_high_kwh: FloatArray,
               decay: FloatArray, x0_kwh: FloatArray | None, tail: PooledTail | None, n_hours: int
               ) -> tuple[list[tuple[IntArray, IntArray, FloatArray]], FloatArray]:  # fmt: skip
    """The balance rows of the (K, T) tanks, columns 0 .. K T - 1 (u_low <= x[k,h] - a x[k,h-1] <= u_high, a x0
    moved to the bounds), then the pools' of a ``tail`` (columns after the tanks'); returned, the storages' terms
    in the district rows (``_storage_rows``) and (n_hours,) sum_k a x0 / eta, which leaves their first hour's
    right-hand side."""
    n_k, t_len = efficiency.shape
    inv = 1.0 / efficiency
    terms = _storage_rows(rows, np.arange(n_k * t_len).reshape(n_k, t_len), decay, inv, 0, None)
    offset = np.zeros((n_k, t_len))
    if x0_kwh is not None:
        offset[:, 0] = decay * x0_kwh
    rows.close(u_low_kwh.ravel() + offset.ravel(), u_high_kwh.ravel() + offset.ravel())
    if tail is not None:
        n_g = tail.decay.shape[0]
        pooled = n_k * t_len + np.arange(n_g * (n_hours - t_len)).reshape(n_g, n_hours - t_len)
        link = [np.flatnonzero(tail.pool == g) * t_len + t_len - 1 for g in range(n_g)]
        terms += _storage_rows(rows, pooled, tail.decay, 1.0 / tail.efficiency, t_len, link)
        rows.close(tail.u_low_kwh.ravel(), tail.u_high_kwh.ravel())
    return terms, np.pad((offset * inv).sum(axis=0), (0, n_hours - t_len))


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


def bounds(cols: CostColumns, capacity_kwh: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The columns' common bounds: 0 <= x <= capacity, r >= 0, pos >= 0, the rest free."""
    lower = np.full(cols.size, -np.inf)
    upper = np.full(cols.size, np.inf)
    lower[: cols.e] = 0.0
    upper[: cols.e] = np.repeat(capacity_kwh, cols.n_hours)
    lower[cols.r : cols.d] = 0.0  # ramps and positive parts
    return lower, upper


@dataclass(frozen=True)
class CompactColumns:
    """Where the compact district-cost LP's variables sit (``compact_cost_rows``): the tanks' and the pools' states
    as in ``CostColumns``, then the district load's positive and negative parts ``pos[h]``, ``neg[h]`` (e = pos -
    neg), the ramps up and down ``rp[h]``, ``rn[h]`` (from hour ``ramp_from``), each day's peak ``d[j]``, the peak
    ``P`` and each load-factor block's peak ``M[b]``."""

    n_tanks: int
    n_hours: int
    n_days: int
    n_blocks: int
    ramp_from: int
    tank_hours: int = -1
    n_pools: int = 0

    @property
    def x_hours(self) -> int:
        return self.n_hours if self.tank_hours < 0 else self.tank_hours

    @property
    def pooled(self) -> int:
        return self.n_tanks * self.x_hours

    @property
    def pos(self) -> int:
        return self.pooled + self.n_pools * (self.n_hours - self.x_hours)

    @property
    def neg(self) -> int:
        return self.pos + self.n_hours

    @property
    def rp(self) -> int:
        return self.neg + self.n_hours

    @property
    def rn(self) -> int:
        return self.rp + self.n_hours - self.ramp_from

    @property
    def d(self) -> int:
        return self.rn + self.n_hours - self.ramp_from

    @property
    def p(self) -> int:
        return self.d + self.n_days

    @property
    def m(self) -> int:
        return self.p + 1

    @property
    def size(self) -> int:
        return self.m + self.n_blocks


def compact_cost_rows(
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
    tail: PooledTail | None = None,
) -> tuple[SparseRows, CompactColumns]:
    """The LP of ``district_cost_rows`` with fewer rows, the same optimum: the district load split into its
    positive and negative parts (e = pos - neg, so no epigraph row for pos), each ramp an equality
    e[h] - e[h-1] = rp[h] - rn[h] (one row, not two), and the peak above each day's peak (P >= d[j], one row a day,
    not one an hour). The costs on e go on pos (+) and neg (-)."""
    n_k, t_len = efficiency.shape
    h_len = idle_kwh.shape[0]
    n_g = 0 if tail is None else tail.decay.shape[0]
    if (tail is None) != (t_len == h_len) or (tail is not None and tail.start != t_len):
        raise NumericalError(f"the tanks' {t_len} hours need a pooled tail from hour {t_len} of the {h_len}")
    first = 0 if previous_net_kwh is not None else 1
    n_days = int(day_index.max()) + 1
    cols = CompactColumns(n_k, h_len, n_days, int(block_index.max()) + 1, first, -1 if tail is None else t_len, n_g)
    rows = SparseRows()
    add = rows.add
    hrs = np.arange(h_len)
    terms, x0_shift = _tank_rows(rows, efficiency, u_low_kwh, u_high_kwh, decay, x0_kwh, tail, h_len)

    def load(r: IntArray, h: IntArray, sign: float) -> None:  # sign * e[h] in the rows r
        add(r, cols.pos + h, sign)
        add(r, cols.neg + h, -sign)

    r_e = rows.n_rows + hrs
    load(r_e, hrs, 1.0)
    for hour, col, value in terms:
        add(r_e[hour], col, value)
    rhs = idle_kwh - x0_shift
    rows.close(rhs, rhs)
    hh = hrs[first:]
    rr = rows.n_rows + np.arange(hh.size)  # e[h] - e[h-1] - rp[h] + rn[h] = 0 (e[-1] the metered hour)
    load(rr, hh, 1.0)
    inner = hh > 0
    load(rr[inner], hh[inner] - 1, -1.0)
    add(rr, cols.rp + hh - first, -1.0)
    add(rr, cols.rn + hh - first, 1.0)
    bound = np.zeros(hh.size)
    if previous_net_kwh is not None:
        bound[0] = previous_net_kwh
    rows.close(bound, bound)
    for target in (cols.d + day_index, cols.m + block_index):  # d[day of h], M[block of h] >= e[h]
        rr = rows.n_rows + hrs
        add(rr, target, 1.0)
        load(rr, hrs, -1.0)
        rows.close(np.zeros(h_len), np.full(h_len, np.inf))
    rr = rows.n_rows + np.arange(n_days)  # P >= d[j]
    add(rr, np.full(n_days, cols.p), 1.0)
    add(rr, cols.d + np.arange(n_days), -1.0)
    rows.close(np.zeros(n_days), np.full(n_days, np.inf))
    return rows, cols


def compact_bounds(cols: CompactColumns, capacity_kwh: FloatArray, pool_capacity_kwh: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The compact LP's common column bounds: 0 <= x <= capacity (each pool's states up to its capacity),
    pos, neg, rp, rn >= 0, the peaks free."""
    lower = np.full(cols.size, -np.inf)
    upper = np.full(cols.size, np.inf)
    lower[: cols.d] = 0.0
    upper[: cols.pooled] = np.repeat(capacity_kwh, cols.x_hours)
    upper[cols.pooled : cols.pos] = np.repeat(pool_capacity_kwh, cols.n_hours - cols.x_hours)
    return lower, upper


@dataclass(frozen=True)
class ColumnwiseLp:
    """An LP's constraint matrix column-wise, HiGHS's own form (``start`` (n_cols + 1,), the row ``index`` and
    ``value`` of each entry, rows ascending within a column), and its row bounds."""

    start: NDArray[np.int32]
    index: NDArray[np.int32]
    value: FloatArray
    row_lower: FloatArray
    row_upper: FloatArray

    def pass_model(self, highs: Any, costs: FloatArray, col_lower: FloatArray, col_upper: FloatArray) -> None:
        """This LP with the ``costs`` and column bounds handed to a ``highspy.Highs`` (as ``SparseRows.pass_model``)."""
        if not np.isfinite(costs).all():
            raise NumericalError("an LP coefficient or cost is not finite")
        n_cols = self.start.size - 1
        status = highs.passModel(  # HiGHS reads the first n_cols column starts of the n_cols + 1
            n_cols, self.row_lower.size, int(self.start[-1]), 1, 1, 0.0,  # column-wise, minimise, no offset
            costs, col_lower, col_upper, self.row_lower, self.row_upper, self.start, self.index, self.value,
            np.zeros(n_cols, dtype=np.int32),
        )  # fmt: skip
        if status.value != 0:  # highspy.HighsStatus.kOk
            raise NumericalError(f"HiGHS refused the LP ({status})")


@dataclass(frozen=True)
class _Pattern:
    """Where the compact LP's entries sit column-wise, and which entry of the hour's coefficients each takes."""

    cols: CompactColumns
    start: NDArray[np.int32]
    index: NDArray[np.int32]
    source: IntArray


class CompactPatterns:
    """``compact_cost_rows``'s LP built column-wise at once, the same bit for bit (the rows in the same order, each
    coefficient and bound computed the same way), faster: its sparsity pattern depends only on the window's
    shape (the tanks, the hours tank by tank, the pools, each hour's day and block, whether an hour was metered
    before it), so it is kept for the last ``size`` shapes seen, and each window computes only its coefficients
    (the decays and the inverse efficiencies) and its bounds."""

    def __init__(self, size: int = 64) -> None:
        # 64: a window of 36 hours meets 24 shapes (the hours of the day) and, where a load-factor block ends in
        # it, up to 36 more at once
        if size < 1:
            raise NumericalError(f"the patterns kept must be at least 1, got {size}")
        self.size = size
        self._kept: dict[tuple[Any, ...], _Pattern] = {}

    def __len__(self) -> int:
        """The patterns kept."""
        return len(self._kept)

    def build(
        self,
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
        tail: PooledTail | None = None,
    ) -> tuple[ColumnwiseLp, CompactColumns]:
        """The LP ``compact_cost_rows`` gives for these arguments, column-wise, and where its columns sit."""
        n_k, t_len = efficiency.shape
        h_len = idle_kwh.shape[0]
        if (tail is None) != (t_len == h_len) or (tail is not None and tail.start != t_len):
            raise NumericalError(f"the tanks' {t_len} hours need a pooled tail from hour {t_len} of the {h_len}")
        first = 0 if previous_net_kwh is not None else 1
        pools = None if tail is None else (tail.decay.shape[0], tail.pool.tobytes())
        key = (n_k, t_len, h_len, first, pools, day_index.tobytes(), block_index.tobytes())
        pattern = self._kept.pop(key, None)
        if pattern is None:
            pattern = _compact_pattern(n_k, t_len, h_len, first, tail, day_index, block_index)
            if len(self._kept) >= self.size:
                del self._kept[next(iter(self._kept))]  # the least recently used
        self._kept[key] = pattern
        inv = 1.0 / efficiency
        coefficients = [np.array([1.0, -1.0]), -decay, -inv.ravel(), (decay[:, None] * inv)[:, 1:].ravel()]
        offset = np.zeros((n_k, t_len))
        if x0_kwh is not None:
            offset[:, 0] = decay * x0_kwh
        lower = [u_low_kwh.ravel() + offset.ravel()]
        upper = [u_high_kwh.ravel() + offset.ravel()]
        if tail is not None:
            inv_pool = 1.0 / tail.efficiency
            a_inv = tail.decay[:, None] * inv_pool
            coefficients += [-tail.decay, -inv_pool.ravel(), a_inv[:, 1:].ravel(), a_inv[:, 0]]
            lower.append(tail.u_low_kwh.ravel())
            upper.append(tail.u_high_kwh.ravel())
        value = np.concatenate(coefficients)[pattern.source]
        if not np.isfinite(value).all():  # HiGHS would not finish on them
            raise NumericalError("an LP coefficient or cost is not finite")
        shift = np.zeros(h_len)  # sum_k a x0 / eta, the first hour's (the rest 0)
        shift[:t_len] = (offset * inv).sum(axis=0)
        rhs = idle_kwh - shift
        ramp = np.zeros(h_len - first)
        if previous_net_kwh is not None:
            ramp[0] = previous_net_kwh
        n_above = 2 * h_len + pattern.cols.n_days  # the epigraph rows: d and M >= e[h], P >= d[j]
        lower += [rhs, ramp, np.zeros(n_above)]
        upper += [rhs, ramp, np.full(n_above, np.inf)]
        lp = ColumnwiseLp(pattern.start, pattern.index, value, np.concatenate(lower), np.concatenate(upper))
        return lp, pattern.cols


def _compact_pattern(n_k: int, t_len: int, h_len: int, first: int, tail: PooledTail | None, day_index: IntArray,
                     block_index: IntArray) -> _Pattern:  # fmt: skip
    """The sparsity pattern of ``compact_cost_rows``'s LP; each entry's source is its position in the coefficients
    ``CompactPatterns.build`` lists: 1, -1, -a[k], -1 / eta[k, h], a[k] / eta[k, h] (h >= 1), then the pools' -a[g],
    -1 / eta[g, h], a[g] / eta[g, h] (h >= 1) and a[g] / eta[g, 0] (the link from the tanks' last hour)."""
    n_g = 0 if tail is None else int(tail.decay.shape[0])
    n_p = h_len - t_len
    n_days = int(day_index.max()) + 1
    cols = CompactColumns(n_k, h_len, n_days, int(block_index.max()) + 1, first, -1 if tail is None else t_len, n_g)
    one, minus = 0, 1
    s_a = 2  # where each group of coefficients starts
    s_inv = s_a + n_k
    s_a_inv = s_inv + n_k * t_len
    s_pool_a = s_a_inv + n_k * (t_len - 1)
    s_pool_inv = s_pool_a + n_g
    s_pool_a_inv = s_pool_inv + n_g * n_p
    s_link = s_pool_a_inv + n_g * max(n_p - 1, 0)
    r_pool = n_k * t_len  # where each group of rows starts
    r_e = r_pool + n_g * n_p
    r_ramp = r_e + h_len
    r_day = r_ramp + h_len - first
    r_block = r_day + h_len
    r_peak = r_block + h_len
    entries: list[tuple[IntArray, IntArray, IntArray]] = []  # (row, column, source)

    def put(row: Any, col: Any, source: Any) -> None:  # integer arrays or numbers, broadcast
        row, col, source = np.broadcast_arrays(row, col, source)
        entries.append((row.ravel(), col.ravel(), source.ravel()))

    def chain(x: IntArray, row0: int, hour0: int, s_decay: IntArray, s_inverse: IntArray, s_decayed: IntArray) -> None:
        """(S, n) storage states in the columns x from the window's hour hour0, their balance rows from row0:
        x[s,h] - a x[s,h-1], and their terms in the district rows: -x[s,h] / eta + a x[s,h-1] / eta."""
        n_s, n = x.shape
        r_hour = r_e + hour0 + np.arange(n)
        rows = row0 + np.arange(n_s * n).reshape(n_s, n)
        put(rows, x, one)
        put(rows[:, 1:], x[:, :-1], s_decay[:, None])
        put(r_hour, x, s_inverse)
        put(r_hour[1:], x[:, :-1], s_decayed)

    tanks = np.arange(n_k)
    chain(np.arange(n_k * t_len).reshape(n_k, t_len), 0, 0, s_a + tanks,
          s_inv + np.arange(n_k * t_len).reshape(n_k, t_len),
          s_a_inv + np.arange(n_k * (t_len - 1)).reshape(n_k, t_len - 1))  # fmt: skip
    if tail is not None:
        pools = np.arange(n_g)
        chain(cols.pooled + np.arange(n_g * n_p).reshape(n_g, n_p), r_pool, t_len, s_pool_a + pools,
              s_pool_inv + np.arange(n_g * n_p).reshape(n_g, n_p),
              s_pool_a_inv + np.arange(n_g * (n_p - 1)).reshape(n_g, n_p - 1))  # fmt: skip
        last = tanks * t_len + t_len - 1  # each tank's last state starts its pool's first balance
        put(r_pool + tail.pool * n_p, last, s_pool_a + tail.pool)  # the pools' first balance rows
        put(r_e + t_len, last, s_link + tail.pool)
    hrs = np.arange(h_len)
    for row, h, plus in [(r_e + hrs, hrs, True), (r_ramp + hrs[first:] - first, hrs[first:], True),
                         (r_ramp + hrs[max(first, 1):] - first, hrs[max(first, 1):] - 1, False),
                         (r_day + hrs, hrs, False), (r_block + hrs, hrs, False)]:  # fmt: skip
        put(row, cols.pos + h, one if plus else minus)  # +-e[h] = +-(pos[h] - neg[h])
        put(row, cols.neg + h, minus if plus else one)
    ramps = np.arange(h_len - first)
    put(r_ramp + ramps, cols.rp + ramps, minus)  # e[h] - e[h-1] - rp[h] + rn[h] = 0
    put(r_ramp + ramps, cols.rn + ramps, one)
    put(r_day + hrs, cols.d + day_index, one)
    put(r_block + hrs, cols.m + block_index, one)
    days = np.arange(n_days)
    put(r_peak + days, cols.p, one)  # P >= d[j]
    put(r_peak + days, cols.d + days, minus)
    row, col, source = (np.concatenate([entry[j] for entry in entries]) for j in range(3))
    order = np.lexsort((row, col))  # column-major, rows ascending within each column
    start = np.searchsorted(col[order], np.arange(cols.size + 1)).astype(np.int32)
    index = row[order].astype(np.int32)
    for kept in (start, index):  # shared by every LP of the shape
        kept.flags.writeable = False
    return _Pattern(cols, start, index, source[order])
