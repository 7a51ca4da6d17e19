"""Beyond the paper: a receding-horizon LP aggregator over the buildings' virtual batteries.

Every hour t the buildings report their virtual batteries over the next H hours, from their own models (the
QP's data, ``BuildingControllers.problem``): the stored energy now x0, the decay a, the capacity, the bounds
u_low <= u <= u_high of Eq. (7) and the efficiencies eta, all from their forecasts and their kappa. The
aggregator solves the LP of the district cost over t .. t+H-1 (the perfect-foresight LP of ``oracle.py`` cut
to a window, with the forecast no-storage demand instead of the truth):

    x_{h} = a x_{h-1} + u_h,  0 <= x_h <= capacity,  u_low <= u_h <= u_high
    e_h = P^_h + sum_{building, tank} u_h / eta_h                                   (the district load)

minimising, each divided by an estimate of the RBC's value over the run (the RBC on the training months, per
hour or per day, scaled to the run), ramping sum |e_h - e_{h-1}| (from the last metered hour), net consumption
sum max(e_h, 0), the increase of each day's peak over the day's peak so far, of the annual peak over the peak so
far, the 1-load-factor term linearised as in ``oracle.py`` (the block's maximum over its maximum so far, its
mean from the forecast; the maximum's term left out where that mean is not positive, as it would reward a higher
peak without bound), less the value of the energy left in the tanks at the window's end (each kWh_th saves
1 / eta kWh of later consumption). A building whose forecast load exceeds what its device supplies may
leave its tank idle in the plan, so the LP is always feasible; should HiGHS still fail, that hour's requests
are the filter's (``plan_requests``, flexibility-weighted). Each building is then asked to shift, over the QP's
horizon T <= H, the electricity the plan gives it (sum over its tanks of u_h / eta_h), which its QP tracks.

With ``tank_hours`` T' < H, the LP keeps a column per tank only over the first T' hours (at least the QP's T,
the hours the buildings are asked for); past them each slot's tanks (cooling, hot water) are pooled into one
storage with their summed capacities and bounds (``lp.PooledTail``), planned from the sum of the tanks' states at
hour T' - 1. The far hours shape the near ones only through the district load and the energy the tanks carry
there, which the pools keep; the LP has about half the columns (T' = 12 of H = 36: the same score, zone 1 and
the four zones' full years, 5 seeds, ``docs/controllers.md``). The plan's pooled hours are shared among the
pool's tanks by capacity.

The LP is written in its compact form (``lp.compact_cost_rows``): e = pos - neg, each ramp one equality
e[h] - e[h-1] = rp - rn, the peak above each day's peak; the same optimum with about a fifth fewer rows. It is
built column-wise by ``lp.CompactPatterns``, which keeps the sparsity pattern of each window shape (the hour of the
day, a block's end in the window) and computes only the coefficients and bounds: the same LP, bit for bit.

With ``groups`` (a large district: ``tclflex scale``), the buildings' batteries are pooled before the LP: each
group's tanks of a slot (a class of similar buildings' cooling, their hot water) become one battery of the summed
capacities, states and bounds (``pool_batteries``, the pooled tail's rules over the whole window), so that the LP
has 2 G storages whatever the number of buildings, and each tank is asked for its part of its pool's plan (in
proportion to what it can take or give, ``PooledBatteries.expand``). Groups of one building each plan the district
as without them.

Each hour's LP is the last hour's window moved on by one hour, so HiGHS starts from the last optimal basis,
mapped column by column and row by row onto the new window (``mpc_warm_start``, on by default), and runs primal
simplex from it (the carried plan is nearly feasible; about 0.6x the time of dual simplex from it). A solve from
scratch runs dual simplex.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator.base import DayOutcome, HourObservation, Requests
from tclflex.aggregator.filter import FilterAggregator
from tclflex.aggregator.lp import CompactPatterns, PooledTail, compact_bounds, quiet_highs
from tclflex.control.problem import TrackingProblem
from tclflex.core import cost
from tclflex.core.errors import ConfigError, NumericalError
from tclflex.core.types import FloatArray, IntArray

_BASIC, _LOWER, _UPPER, _ZERO = 1, 0, 2, 3  # highspy.HighsBasisStatus values
_DUAL, _PRIMAL = 1, 4  # HiGHS's simplex_strategy values


def _keys(group: int, tank: IntArray | int, hour: IntArray) -> IntArray:
    """What LP columns or rows stand for, as integers: their kind, tank and run hour (or day, or block)."""
    return (group * 10_000 + np.asarray(tank, dtype=np.int64)) * 10_000_000 + np.asarray(hour, dtype=np.int64)


def _optimal_statuses(highs: Any, bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
                      ) -> tuple[IntArray, IntArray]:  # fmt: skip
    """The optimal basis's statuses of the columns and of the rows (their ``bounds``), from the basic variables'
    indices and the solution (the lists of ``getBasis`` take 10x the time): a nonbasic variable is at the bound its
    value equals, a free one at zero. A fixed one (an equality row) is at its lower bound, where ``getBasis`` says
    upper if its dual is positive: HiGHS moves a fixed variable nowhere, and a row that is an equality in one hour's
    LP is one in the next's, so the next hour's solve is the same bit for bit."""
    col_lower, col_upper, row_lower, row_upper = bounds
    solution = highs.getSolution()
    _, basic = highs.getBasicVariables()  # a column's index, or -1 - a row's
    n_cols = col_lower.size
    lower, upper = np.concatenate([col_lower, row_lower]), np.concatenate([col_upper, row_upper])
    value = np.concatenate([solution.col_value, solution.row_value])
    status = np.where(value == lower, _LOWER, np.where(value == upper, _UPPER, _ZERO))
    status[np.where(basic >= 0, basic, n_cols - 1 - basic)] = _BASIC
    return status[:n_cols], status[n_cols:]


def _carry_index(old_keys: IntArray, new_keys: IntArray) -> IntArray:
    """For each new key, the index of the old key whose status it takes: its own, or where the old LP lacks it (the
    window's new last hour, a new day or block) the same kind's hour (day, block) before it; -1 where neither."""
    order = np.argsort(old_keys)
    ordered = old_keys[order]
    out = np.full(new_keys.size, -1, dtype=np.int64)
    if not ordered.size:
        return out
    for offset in (1, 0):  # the predecessor first, then the key's own where it has one
        key = new_keys - offset
        at = np.minimum(np.searchsorted(ordered, key), ordered.size - 1)
        hit = ordered[at] == key
        out[hit] = order[at[hit]]
    return out


def _nonbasic_at_bounds(status: IntArray, lower: FloatArray, upper: FloatArray) -> IntArray:
    """Nonbasic statuses made consistent with the bounds (a carried bound may have become infinite)."""
    out = status.copy()
    nonbasic = out != _BASIC
    lo, hi = np.isfinite(lower), np.isfinite(upper)
    out[nonbasic & (out == _LOWER) & ~lo] = _ZERO
    out[nonbasic & (out == _UPPER) & ~hi] = _ZERO
    zero = nonbasic & (out == _ZERO)
    out[zero & hi] = _UPPER
    out[zero & lo] = _LOWER
    return out


@dataclass(frozen=True)
class _Window:
    """What an hour's LP is laid out by, for the warm start: its ``shape`` (the tanks, the hours tank by tank, the
    window's hours, the pools' slots, the first ramp's hour, the days and blocks it reaches) and where it starts in
    the run (its ``hour``, ``day`` and ``block``)."""

    shape: tuple[int, int, int, tuple[int, ...], int, int, int]
    hour: int
    day: int
    block: int

    def keys(self) -> tuple[IntArray, IntArray]:
        """What each column and each row stands for (a kind, a tank or pool, a run hour, day or block)."""
        n_k, t_len, h_len, kinds_t, ramp_from, n_days, n_blocks = self.shape
        kinds = np.array(kinds_t, dtype=np.int64)
        run_hour = self.hour + np.arange(h_len)
        days, blocks = self.day + np.arange(n_days), self.block + np.arange(n_blocks)
        tank_h = (np.repeat(np.arange(n_k), t_len), np.tile(run_hour[:t_len], n_k))
        pool_h = (np.repeat(kinds, h_len - t_len), np.tile(run_hour[t_len:], kinds.size))
        ramped = run_hour[ramp_from:]
        col_keys = np.concatenate([
            _keys(0, *tank_h), _keys(7, *pool_h), _keys(1, 0, run_hour), _keys(9, 0, run_hour),
            _keys(2, 0, ramped), _keys(10, 0, ramped), _keys(4, 0, days),
            _keys(5, 0, np.zeros(1, dtype=np.int64)), _keys(6, 0, blocks),
        ])  # fmt: skip
        row_keys = np.concatenate([
            _keys(0, *tank_h), _keys(8, *pool_h), _keys(1, 0, run_hour), _keys(2, 0, ramped),
            _keys(4, 0, run_hour), _keys(7, 0, run_hour), _keys(5, 0, days),
        ])  # fmt: skip
        return col_keys, row_keys


def _carried_basis(cols: IntArray, rows: IntArray, bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
                   ) -> Any:  # fmt: skip
    """The previous hour's optimal statuses carried onto this hour's LP (its column and row ``bounds``) as an
    'alien' basis, which HiGHS repairs into a valid one (its count of basic variables may be off by the hours
    that left and entered the window)."""
    import highspy

    col_lower, col_upper, row_lower, row_upper = bounds
    cols = _nonbasic_at_bounds(cols, col_lower, col_upper)
    rows = _nonbasic_at_bounds(rows, row_lower, row_upper)
    basis = highspy.HighsBasis()
    members = [highspy.HighsBasisStatus(value) for value in range(5)]  # indexing them: 25x faster than building
    basis.col_status = [members[x] for x in cols.tolist()]
    basis.row_status = [members[x] for x in rows.tolist()]
    basis.valid = True
    basis.alien = True
    return basis


@dataclass(frozen=True)
class CostReference:
    """Estimates of the RBC's metrics over the run, from the RBC on the training months: ``ramping`` and
    ``net_electricity_consumption`` per hour, ``average_daily_peak``, ``peak_demand`` and ``1-load_factor``."""

    ramping_per_h: float
    consumption_per_h: float
    daily_peak: float
    peak: float
    one_minus_load_factor: float

    def __post_init__(self) -> None:
        values = dataclasses.asdict(self)
        bad = [name for name, value in values.items() if not (np.isfinite(value) and value > 0)]
        if bad:
            raise ConfigError(f"the RBC's {', '.join(bad)} over the training months must be positive to normalise the "
                              f"MPC's cost, got {', '.join(str(values[name]) for name in bad)}")  # fmt: skip

    @staticmethod
    def from_rbc_load(rbc_net_kwh: FloatArray) -> CostReference:
        raw = cost.raw_costs(rbc_net_kwh)
        n = rbc_net_kwh.shape[-1]
        return CostReference(
            float(raw["ramping"]) / n,
            float(raw["net_electricity_consumption"]) / n,
            float(raw["average_daily_peak"]),
            float(raw["peak_demand"]),
            float(raw["1-load_factor"]),
        )


class RecedingHorizonPlanner:
    """The LP of the module docstring, re-built and solved (HiGHS simplex) every hour of a run of ``n_hours``;
    with ``warm_start``, from the last hour's optimal basis, carried over by what each column and row stands for
    (a tank's state at a run hour, the district load at a run hour, a day's peak, ...); with ``tank_hours``, the
    tanks pooled by slot past that many hours of the window (None: tank by tank over all of it)."""

    def __init__(
        self, n_hours: int, reference: CostReference, warm_start: bool = True, tank_hours: int | None = None
    ) -> None:
        if n_hours < 2:
            raise ConfigError(f"a run needs at least 2 hours, got {n_hours}")
        if tank_hours is not None and tank_hours < 1:
            raise ConfigError(f"tank_hours must be at least 1, got {tank_hours}")
        self.tank_hours = tank_hours
        self.n_hours = n_hours
        self.ref = reference
        self.n_days = -(-n_hours // cost.DAY_HOURS)
        self.n_blocks = -(-n_hours // cost.LOAD_FACTOR_BLOCK_HOURS)
        self._realised = np.zeros(n_hours)  # the metered district load, hour by hour
        self._n_realised = 0
        self.failures = 0  # hours whose LP did not solve
        self.objective = float("nan")  # the last optimum's window cost (the module docstring's objective)
        self.simplex_iterations = 0  # over the run so far
        self.warm_start = warm_start
        self._basis: tuple[_Window, IntArray, IntArray] | None = None  # the last optimum's window and statuses
        self._carries: dict[tuple[Any, ...], tuple[IntArray, IntArray]] = {}  # _carry_index's of window pairs
        self._patterns = CompactPatterns()  # the LP's sparsity patterns of the last window shapes

    def record(self, district_net_kwh: float) -> None:
        """The metered district load of the hour just simulated."""
        if self._n_realised == self.n_hours:
            raise ConfigError(f"a run of {self.n_hours} hours has no hour {self.n_hours + 1} to record")
        self._realised[self._n_realised] = float(district_net_kwh)
        self._n_realised += 1

    def _carried(self, window: _Window, bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray]) -> Any:
        """The last optimum's statuses carried onto ``window``'s LP by what its columns and rows stand for
        (``_carry_index``); the mapping depends only on the two windows' shapes and how far apart they start, so it
        is kept for the pairs met (at most 256, then forgotten)."""
        assert self._basis is not None
        old, col_status, row_status = self._basis
        pair = (old.shape, window.shape, window.hour - old.hour, window.day - old.day, window.block - old.block)
        index = self._carries.get(pair)
        if index is None:
            (old_cols, old_rows), (new_cols, new_rows) = old.keys(), window.keys()
            index = (_carry_index(old_cols, new_cols), _carry_index(old_rows, new_rows))
            if len(self._carries) >= 256:
                self._carries.clear()
            self._carries[pair] = index
        cols = np.where(index[0] >= 0, col_status[index[0]], _LOWER)  # a new hour's column without one: nonbasic
        rows = np.where(index[1] >= 0, row_status[index[1]], _BASIC)  # a new row without one: its slack basic
        return _carried_basis(cols, rows, bounds)

    def plan(self, i: int, batteries: TrackingProblem, idle_forecast_kwh: FloatArray) -> FloatArray | None:
        """(B, H, 2) the planned net thermal energy into every tank at run hour i (H = the batteries' horizon),
        or None where HiGHS does not report an optimum (the caller falls back to the filter).

        Args:
            batteries: the buildings' virtual batteries over the window (its ``request_kwh`` is not used).
            idle_forecast_kwh: (H,) the forecast district no-storage net demand.
        """
        import highspy

        if self._n_realised != i:
            raise ConfigError(f"plan({i}) after {self._n_realised} recorded hours")
        if not np.isfinite(idle_forecast_kwh).all():
            raise NumericalError(f"run hour {i}: the forecast no-storage demand is not finite")
        vb = batteries
        n_b, h_len, _ = vb.efficiency.shape
        tank_b, tank_k = np.nonzero(vb.has_tank)  # the real tanks, building by building
        n_k = tank_b.size
        eff = vb.efficiency[tank_b, :, tank_k]  # (K, H)
        u_lo = vb.u_low_kwh[tank_b, :, tank_k]
        # Where a building forecasts more load than its device supplies (u_high < 0: the tank would have to
        # discharge, perhaps more than it holds), the LP may leave the tank idle: it is always feasible (u = 0
        # keeps 0 <= x <= capacity), and the simulator meets the load anyway.
        u_hi = np.maximum(vb.u_high_kwh[tank_b, :, tank_k], 0.0)
        decay = vb.decay[tank_b, tank_k]
        x0 = vb.x0_kwh[tank_b, tank_k]
        cap = vb.capacity_kwh[tank_b, tank_k]
        t_len = h_len if self.tank_hours is None or n_k == 0 else min(self.tank_hours, h_len)
        hrs = np.arange(h_len)
        run_hour = i + hrs
        day = run_hour // cost.DAY_HOURS
        block = run_hour // cost.LOAD_FACTOR_BLOCK_HOURS
        days = np.arange(day[0], day[-1] + 1)  # the window's days and blocks, each hour's consecutive
        blocks = np.arange(block[0], block[-1] + 1)
        prev = float(self._realised[i - 1]) if i else None
        tail, pool_cap, kinds = None, np.zeros(0), np.zeros(0, dtype=np.int64)
        if t_len < h_len:  # the hours past tank_hours: each slot's tanks pooled (lp.PooledTail)
            kinds, pool = np.unique(tank_k, return_inverse=True)
            tail = PooledTail.of(t_len, pool, eff, u_lo, u_hi, decay, cap)
            pool_cap = np.bincount(pool, cap).astype(np.float64)
        lp, cols = self._patterns.build(
            eff[:, :t_len], u_lo[:, :t_len], u_hi[:, :t_len], decay, idle_forecast_kwh, day - days[0],
            block - blocks[0], x0_kwh=x0, previous_net_kwh=prev, tail=tail,
        )  # fmt: skip
        window = _Window((n_k, t_len, h_len, tuple(kinds.tolist()), cols.ramp_from, days.size, blocks.size), i,
                         int(days[0]), int(blocks[0]))  # fmt: skip

        realised = self._realised[:i]
        col_lo, col_hi = compact_bounds(cols, cap, pool_cap)
        for j, d in enumerate(days):  # today's peak so far
            seen = realised[d * cost.DAY_HOURS : i]
            if seen.size:
                col_lo[cols.d + j] = seen.max()
        if realised.size:
            col_lo[cols.p] = realised.max()
        costs = np.zeros(cols.size)
        ref = self.ref
        costs[cols.rp : cols.d] = 1.0 / (ref.ramping_per_h * self.n_hours)  # each ramp, up or down
        costs[cols.pos : cols.neg] = 1.0 / (ref.consumption_per_h * self.n_hours)
        costs[cols.d : cols.p] = 1.0 / (self.n_days * ref.daily_peak)
        costs[cols.p] = 1.0 / ref.peak
        lf_scale = 1.0 / (self.n_blocks * ref.one_minus_load_factor)
        for j, blk in enumerate(blocks):
            start = blk * cost.LOAD_FACTOR_BLOCK_HOURS
            # the run's last block may be shorter; a block the window reaches past the run's end counts whole, as
            # the days past it do (its hours are not scored, and a length of 0 or less would flip its term's sign)
            length = min(cost.LOAD_FACTOR_BLOCK_HOURS, self.n_hours - start) if start < self.n_hours else (
                cost.LOAD_FACTOR_BLOCK_HOURS)  # fmt: skip
            seen = realised[start:i]
            ahead = idle_forecast_kwh[block == blk]
            max0 = max(seen.max() if seen.size else -np.inf, ahead.max())
            mean0 = float(np.concatenate([seen, ahead]).mean())
            if max0 <= 0:
                continue
            if seen.size:
                col_lo[cols.m + j] = seen.max()
            in_block = hrs[block == blk]
            costs[cols.pos + in_block] -= lf_scale / (max0 * length)  # the term's -e[h] / (max0 length)
            costs[cols.neg + in_block] += lf_scale / (max0 * length)
            # a block whose mean is not positive (more PV than load) would reward a higher peak: the epigraph M
            # could then grow without bound, so its term is left out there (the LP stays bounded)
            costs[cols.m + j] += lf_scale * max(mean0, 0.0) / max0**2
        worth = np.mean(1.0 / eff, axis=1) / (ref.consumption_per_h * self.n_hours)  # stored energy's worth
        if tail is None:
            costs[np.arange(n_k) * h_len + h_len - 1] -= worth  # each tank's state at the window's end
        else:  # each pool's, at its tanks' capacity-weighted worth
            n_pool_h = h_len - t_len
            costs[cols.pooled + np.arange(pool_cap.size) * n_pool_h + n_pool_h - 1] -= (
                np.bincount(tail.pool, cap * worth) / pool_cap
            )

        scale = float(np.abs(costs).max())
        if not hasattr(self, "_highs"):
            self._highs = quiet_highs()
        h = self._highs
        bounds = (col_lo, col_hi, lp.row_lower, lp.row_upper)
        starts = [self._carried(window, bounds), None] if self._basis is not None else [None]
        for start in starts:  # warm from the last hour's basis, carried over to this window; else from scratch
            h.clearModel()
            lp.pass_model(h, costs / scale, col_lo, col_hi)  # the same optimum, costs of order 1
            if start is not None:
                h.setBasis(start)
            # from a carried basis, primal simplex: about 0.6x the time of dual simplex over a pass (the carried
            # plan stays nearly feasible); from scratch, dual simplex, 0.6x the time of primal
            h.setOptionValue("simplex_strategy", _PRIMAL if start is not None else _DUAL)
            h.run()
            self.simplex_iterations += int(h.getInfo().simplex_iteration_count)
            if h.getModelStatus() == highspy.HighsModelStatus.kOptimal:
                break
        else:
            self.failures += 1
            self._basis = None
            return None
        self.objective = float(h.getInfo().objective_function_value) * scale
        if self.warm_start:
            self._basis = (window, *_optimal_statuses(h, bounds))
        u = np.zeros((n_b, h_len, 2))
        solution = np.asarray(h.getSolution().col_value)
        x = solution[: cols.pooled].reshape(n_k, t_len)
        x_prev = np.concatenate([x0[:, None], x[:, :-1]], axis=1)
        if tail is not None:  # each pool's balance shared by its tanks' capacities
            n_pool_h = h_len - t_len
            big_x = solution[cols.pooled : cols.pos].reshape(-1, n_pool_h)
            start = np.bincount(tail.pool, x[:, -1])
            big_u = big_x - tail.decay[:, None] * np.concatenate([start[:, None], big_x[:, :-1]], axis=1)
            share = cap / pool_cap[tail.pool]
        u[tank_b, :t_len, tank_k] = x - decay[:, None] * x_prev
        if tail is not None:
            u[tank_b, t_len:, tank_k] = share[:, None] * big_u[tail.pool]
        return u


@dataclass(frozen=True)
class PooledBatteries:
    """The buildings' virtual batteries pooled by group and slot (``pool_batteries``).

    Attributes:
        batteries: G rows, one per group (a slot without tanks in the group: ``has_tank`` False).
        source: the buildings' batteries (B rows).
        group_row: (B,) each building's row in ``batteries``.
    """

    batteries: TrackingProblem
    source: TrackingProblem
    group_row: IntArray

    def expand(self, u_pool_kwh: FloatArray) -> FloatArray:
        """(G, H, 2) the pools' planned net thermal energy -> (B, H, 2) each tank's part of it, hour by hour: a
        charge in proportion to what each tank can still take (its room, at most its device's headroom), a
        discharge to what each can give (its stored energy, at most its load), each at most that, its state carried
        on from its part. Each tank thus stays within its own bounds, and a pool of one tank is given its plan
        (within those bounds)."""
        vb = self.source
        tank_b, tank_k = np.nonzero(vb.has_tank)
        out = np.zeros(vb.efficiency.shape)
        if not tank_b.size:
            return out
        _, pool = np.unique(self.group_row[tank_b] * 2 + tank_k, return_inverse=True)
        plan = u_pool_kwh[self.group_row[tank_b], :, tank_k]  # (K, H) each tank's pool's plan
        decay = vb.decay[tank_b, tank_k]
        x = vb.x0_kwh[tank_b, tank_k].astype(np.float64)
        u = np.zeros(plan.shape)
        for h in range(plan.shape[1]):
            take, give = _take_and_give(vb, tank_b, tank_k, x, h)
            weight = np.where(plan[:, h] >= 0.0, take, give)
            total = np.bincount(pool, weight)[pool]
            part = np.minimum(np.abs(plan[:, h]) / np.where(total > 0.0, total, np.inf), 1.0)
            u[:, h] = np.sign(plan[:, h]) * part * weight
            x = decay * x + u[:, h]
        out[tank_b, :, tank_k] = u
        return out


def _take_and_give(vb: TrackingProblem, tank_b: IntArray, tank_k: IntArray, x_kwh: FloatArray,
                   hour: int) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """What each (K) tank holding ``x_kwh`` before ``hour`` can take then (its room after the decay, at most its
    device's headroom) and give (its kept energy, at most its load), both >= 0."""
    kept = vb.decay[tank_b, tank_k] * x_kwh
    room = vb.capacity_kwh[tank_b, tank_k] - kept
    take = np.clip(np.minimum(room, vb.u_high_kwh[tank_b, hour, tank_k]), 0.0, None)
    give = np.clip(np.minimum(kept, -vb.u_low_kwh[tank_b, hour, tank_k]), 0.0, None)
    return take, give


def pool_batteries(batteries: TrackingProblem, groups: IntArray) -> PooledBatteries:
    """Pool the (B rows) ``batteries`` by (B,) ``groups`` and slot: a pool's capacity, stored energy and bounds
    are its tanks' sums (the upper bound floored at 0 tank by tank first, as the planner floors it), its decay
    the capacity-weighted mean of theirs, the inverse of its efficiency the capacity-weighted mean of their
    inverses (``lp.PooledTail``'s rules over the whole window); in the first hour, whose states are known, its
    bounds are what its tanks can take and give then (``PooledBatteries.expand``)."""
    vb = batteries
    groups = np.asarray(groups, dtype=np.int64)
    if groups.shape != (vb.n_problems,):
        raise ConfigError(f"groups must have one entry per building ({vb.n_problems}), got shape {groups.shape}")
    names, group_row = np.unique(groups, return_inverse=True)
    n_g, h_len = names.size, vb.horizon
    tank_b, tank_k = np.nonzero(vb.has_tank)
    used, pool = np.unique(group_row[tank_b] * 2 + tank_k, return_inverse=True)  # each real tank's (group, slot)
    n_s = n_g * 2
    efficiency, u_low, u_high = np.ones((n_s, h_len)), np.zeros((n_s, h_len)), np.zeros((n_s, h_len))
    capacity, x0, decay = np.ones(n_s), np.zeros(n_s), np.ones(n_s)
    if tank_b.size:
        cap = vb.capacity_kwh[tank_b, tank_k]
        tail = PooledTail.of(
            0, pool, vb.efficiency[tank_b, :, tank_k], vb.u_low_kwh[tank_b, :, tank_k],
            np.maximum(vb.u_high_kwh[tank_b, :, tank_k], 0.0), vb.decay[tank_b, tank_k], cap,
        )  # fmt: skip
        efficiency[used], u_low[used], u_high[used], decay[used] = (
            tail.efficiency,
            tail.u_low_kwh,
            tail.u_high_kwh,
            tail.decay,
        )
        capacity[used] = np.bincount(pool, cap)
        x0[used] = np.bincount(pool, vb.x0_kwh[tank_b, tank_k])
        # the first hour's bounds exact: what the tanks can take or give now, from their own states (the sums of
        # the tanks' bounds and the pool's room would let the pool plan more than its tanks can do)
        take, give = _take_and_give(vb, tank_b, tank_k, vb.x0_kwh[tank_b, tank_k], 0)
        u_low[used, 0] = -np.bincount(pool, give)
        u_high[used, 0] = np.bincount(pool, take)
    has = np.zeros(n_s, dtype=bool)
    has[used] = True

    def slots(values: NDArray[Any]) -> NDArray[Any]:  # (2G, ...) -> (G, ..., 2)
        return np.moveaxis(values.reshape(n_g, 2, *values.shape[1:]), 1, -1)

    pooled = TrackingProblem(
        request_kwh=np.zeros((n_g, h_len)), efficiency=slots(efficiency), u_low_kwh=slots(u_low),
        u_high_kwh=slots(u_high), x0_kwh=slots(x0), capacity_kwh=slots(capacity), decay=slots(decay),
        has_tank=slots(has), eps=vb.eps,
    )  # fmt: skip
    return PooledBatteries(pooled, vb, group_row.astype(np.int64))


class MpcAggregator:
    """The receding-horizon LP as an aggregator (see the module docstring): each hour the buildings' virtual
    batteries over ``horizon_h`` hours (pooled by ``groups`` if given) and the forecast district no-storage demand
    go into the LP; each building is asked for the electricity its planned tank energy shifts over the QP's
    horizon. Where the LP fails, the hour's requests are the ``fallback`` filter's (which keeps its own ES, if
    any)."""

    needs_flexibility = True  # the fallback filter apportions by flexibility

    def __init__(
        self,
        planner: RecedingHorizonPlanner,
        fallback: FilterAggregator,
        horizon_h: int,
        forecaster_name: str,
        groups: IntArray | None = None,
    ) -> None:
        self.planner = planner
        self.fallback = fallback
        self.horizon_h = horizon_h
        self.forecaster_name = forecaster_name
        self.groups = None if groups is None else np.asarray(groups, dtype=np.int64)

    def plan(self, observation: HourObservation) -> Requests:
        self.fallback.start_hour(observation)
        h_mpc = self.horizon_h
        batteries = observation.virtual_batteries(h_mpc)
        idle_forecast = observation.net_forecast_kwh(h_mpc).sum(axis=0)
        if not np.isfinite(idle_forecast).all():
            raise ConfigError(f"the mpc aggregator needs {h_mpc} h of net-demand forecasts; {self.forecaster_name} "
                              "has fewer (use seq2seq+yesterday or seq2seq+weekly)")  # fmt: skip
        if self.groups is None:
            u_plan = self.planner.plan(observation.run_hour, batteries, idle_forecast)
        else:
            pooled = pool_batteries(batteries, self.groups)
            u_pool = self.planner.plan(observation.run_hour, pooled.batteries, idle_forecast)
            u_plan = None if u_pool is None else pooled.expand(u_pool)
        if u_plan is None:  # the LP did not solve: the filter's requests
            return self.fallback.requests(observation)
        t_h = observation.district_past_net_kwh.shape[0]
        return np.asarray((u_plan[:, :t_h] / batteries.efficiency[:, :t_h]).sum(axis=2))[None]

    def record(self, district_net_kwh: FloatArray) -> None:
        self.planner.record(float(district_net_kwh[0]))
        self.fallback.record(district_net_kwh)

    def end_of_day(self, outcome: DayOutcome) -> None:
        self.fallback.end_of_day(outcome)
