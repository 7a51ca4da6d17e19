"""The perfect-foresight optimum of the district cost: a linear program over every tank's hourly energy balance.

Decision variables, for each tank k that exists and each simulated hour t (N hours from ``hours.start``, the
tanks empty before the first): the stored energy ``soc[k, t]`` [kWh] after the hour. The hour's balance
``E[k, t] = soc[k, t] - (1 - loss_k) soc[k, t - 1]`` is what the simulator's step 2-3 (sim/core.py) delivers, and
the LP keeps it inside the simulator's exact bounds, so that replaying ``action = E / capacity`` reproduces the
plan without any clipping:

    -Load[k, t] <= E[k, t] <= P_nom,k efficiency[k, t] - Load[k, t]      (the device's headroom)
    0 <= soc[k, t] <= capacity_k
    e[t] = sum_b (non-shiftable - PV)[b, t] + sum_k (Load[k, t] + E[k, t]) / efficiency[k, t]

The objective is the 2020 score, each metric divided by the RBC's over the same hours: ramping (sum of
``r[t] >= |e[t] - e[t-1]|``), average daily peak (``d[j] >= e[t]`` in day j), annual peak (``P >= e[t]``) and
net consumption (``n[t] >= max(e[t], 0)``) are exactly linear. The 1-load-factor term, the mean over 730-hour
blocks of ``1 - mean_j / max_j``, is a sum of ratios: it is linearised around the previous solution's block
means and maxima (mean_j / max_j ~ mean_j / M0_j - mean0_j max_j / M0_j^2 + const, the first-order Taylor
expansion, which is also Dinkelbach's parametric form of each ratio scaled by 1 / M0_j) and the LP re-solved;
the first solve linearises around the no-storage load. The best plan over the iterations, by its true score
(the simulator's, on the replayed actions), is kept; the iterations stop early once a re-solve leaves the score
unchanged (on the bundled zones, after the second).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tclflex.aggregator.base import DayOutcome, HourObservation
from tclflex.aggregator.lp import bounds, district_cost_rows, quiet_highs
from tclflex.core import cost
from tclflex.core.errors import TclflexError
from tclflex.core.protocols import DistrictArrays
from tclflex.core.types import FloatArray


class OracleError(TclflexError):
    """The linear program could not be solved."""


@dataclass(frozen=True)
class OracleSolution:
    """The perfect-foresight plan, the best of the linearised LP's solves by its true score.

    Attributes:
        actions: (N, B, 2) the plan as actions (fractions of capacity; 0 where a tank does not exist).
        planned_net_kwh: (N,) the district load the LP planned.
        replayed_net_kwh: (N,) the district load the simulator computed for the actions.
        score: the replayed load's 2020 score x 100 against the reference.
        iteration_scores: the true score after each solve of the linearised LP.
        lp_objectives: each solve's LP objective (x 100, the linearised score).
        seconds: wall-clock seconds, all solves.
    """

    actions: FloatArray
    planned_net_kwh: FloatArray
    replayed_net_kwh: FloatArray
    score: float
    iteration_scores: list[float]
    lp_objectives: list[float]
    seconds: float

    @property
    def replay_gap_kwh(self) -> float:
        """The largest hourly difference between the planned and the replayed district load."""
        return float(np.abs(self.planned_net_kwh - self.replayed_net_kwh).max())


Replay = Callable[[FloatArray], FloatArray]
"""(N, B, 2) actions -> (N,) the district net load the simulator computes for them over the planned hours."""


def plan_perfect_foresight(
    district: DistrictArrays,
    hours: slice,
    reference_raw: dict[str, float],
    replay: Replay,
    *,
    iterations: int = 4,
) -> OracleSolution:
    """The perfect-foresight plan over ``hours`` of the district (see the module docstring), scored by replaying
    each solve's actions (``replay``, the simulator) against the RBC's raw metrics over the same hours
    (``reference_raw``)."""
    if iterations < 1:
        raise TclflexError(f"iterations must be at least 1, got {iterations}")
    t0 = time.perf_counter()
    start, n = hours.start, hours.stop - hours.start
    tanks = [(b, k) for b in range(district.n_buildings) for k in range(2) if district.has_tank[b, k]]
    n_tanks = len(tanks)
    if n_tanks == 0:
        raise OracleError(f"district {district.name}: no tank has a capacity above 0, so there is nothing to plan "
                          "(the bound is the no-storage score: tclflex evaluate --policy none)")  # fmt: skip
    days = np.arange(n) // cost.DAY_HOURS
    blocks = np.arange(n) // cost.LOAD_FACTOR_BLOCK_HOURS
    sl = slice(start, start + n)
    load = np.stack([district.thermal_load_kwh[sl, b, k] for b, k in tanks])  # (K, N)
    eff = np.stack([district.efficiency[sl, b, k] for b, k in tanks])
    headroom = np.stack([district.headroom_kwh[sl, b, k] for b, k in tanks])
    cap = np.array([district.capacity_kwh[b, k] for b, k in tanks])
    keep = np.array([1.0 - district.loss_per_h[b, k] for b, k in tanks])
    idle_kwh = (
        district.non_shiftable_kwh[sl].sum(axis=1)
        - district.pv_kwh[sl].sum(axis=1)
        + (district.thermal_load_kwh[sl] / district.efficiency[sl]).sum(axis=(1, 2))
    )  # (N,) the district load with the tanks idle

    lp_rows, lay = district_cost_rows(eff, -load, headroom, keep, idle_kwh, days, blocks, ramp_from=1)
    lower, upper = bounds(lay, cap)
    t = np.arange(n)
    solver = _Solver(lp_rows.highs_lp(np.zeros(lay.size), lower, upper))

    reference = reference_raw
    base = np.zeros(lay.size)
    base[lay.r : lay.pos] = 1.0 / reference["ramping"]
    base[lay.pos : lay.d] = 1.0 / reference["net_electricity_consumption"]
    base[lay.d : lay.p] = 1.0 / (lay.n_days * reference["average_daily_peak"])
    base[lay.p] = 1.0 / reference["peak_demand"]
    block_len = np.bincount(blocks).astype(np.float64)

    def block_stats(e: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.bincount(blocks, e) / block_len, np.maximum.reduceat(
            e, np.r_[0, np.cumsum(block_len)[:-1]].astype(int)
        )

    mean0, max0 = block_stats(idle_kwh)
    if (max0 <= 0).any():
        raise OracleError(f"district {district.name}: a 730-hour block's peak load is not positive; the "
                          "1-load-factor linearisation needs positive peaks")  # fmt: skip
    best: tuple[float, FloatArray, FloatArray, FloatArray] | None = None
    scores: list[float] = []
    objectives: list[float] = []
    for _ in range(iterations):
        c = base.copy()
        scale = 1.0 / (lay.n_blocks * reference["1-load_factor"])
        c[lay.e + t] -= scale / (max0[blocks] * block_len[blocks])  # - mean_j / M0_j
        # + mean0_j max_j / M0_j^2; a block whose mean is not positive (more PV than load) would reward a higher
        # peak, and its epigraph M_j would grow without bound: that term is left out there
        c[lay.m : lay.size] += scale * np.maximum(mean0, 0.0) / max0**2
        x, objective = solver.solve(c / 5.0, district.name)
        soc = np.clip(x[: lay.e].reshape(n_tanks, n), 0.0, cap[:, None])
        balance = soc - keep[:, None] * np.concatenate([np.zeros((n_tanks, 1)), soc[:, :-1]], axis=1)
        balance = np.clip(balance, -load, headroom)
        planned = idle_kwh + (balance / eff).sum(axis=0)
        actions = np.zeros((n, district.n_buildings, 2))
        for k, (b, j) in enumerate(tanks):
            actions[:, b, j] = balance[k] / cap[k]
        replayed = replay(actions)
        score = cost.score_against(replayed, reference)
        scores.append(score)
        objectives.append(100.0 * objective)
        if best is None or score < best[0]:
            best = (score, actions, planned, replayed)
        if len(scores) >= 2 and abs(scores[-1] - scores[-2]) < 1e-9:
            break  # the linearisation no longer moves the plan
        mean0, max0 = block_stats(planned)
    assert best is not None
    return OracleSolution(
        actions=best[1],
        planned_net_kwh=best[2],
        replayed_net_kwh=best[3],
        score=best[0],
        iteration_scores=scores,
        lp_objectives=objectives,
        seconds=time.perf_counter() - t0,
    )


class _Solver:
    """HiGHS on the LP: the first solve by the interior-point method with crossover (the fastest here for a
    year's LP), the re-solves (only the costs change) by simplex from the previous basis."""

    def __init__(self, lp: Any) -> None:
        self._highs = quiet_highs()
        self._highs.passModel(lp)
        self._highs.setOptionValue("solver", "ipm")
        self._highs.setOptionValue("run_crossover", "on")
        self._n_cols = int(lp.num_col_)

    def solve(self, costs: FloatArray, name: str) -> tuple[FloatArray, float]:
        import highspy

        h = self._highs
        h.changeColsCost(self._n_cols, np.arange(self._n_cols, dtype=np.int32), costs)
        h.run()
        status = h.getModelStatus()
        if status != highspy.HighsModelStatus.kOptimal:
            raise OracleError(f"district {name}: the LP did not solve ({h.modelStatusToString(status)})")
        h.setOptionValue("solver", "simplex")  # re-solves start from this basis
        return np.asarray(h.getSolution().col_value), float(h.getInfo().objective_function_value)


class PlanAggregator:
    """The perfect-foresight plan as an aggregator: each hour every building is asked for the electricity shift
    the plan gives it over the QP's horizon (its planned device electricity minus its no-storage electricity), and
    its own QP tracks that request with its own model and forecasts. The gap between this run's score and the
    bound's is what the building layer (the tracking QPs, the buildings' models) costs the best plan there is.

    Args:
        shift_kwh: (N, B) the plan's electricity shift of each building in each hour of the run.
        horizon_h: T, the requests' length (zero past the run's last hour).
    """

    needs_flexibility = False

    def __init__(self, shift_kwh: FloatArray, horizon_h: int) -> None:
        b = np.shape(shift_kwh)[1]
        self.padded = np.concatenate([np.asarray(shift_kwh, dtype=np.float64), np.zeros((horizon_h, b))])
        self.horizon_h = horizon_h

    def plan(self, observation: HourObservation) -> FloatArray:
        i = observation.run_hour
        return np.asarray(self.padded[i : i + self.horizon_h].T)[None]

    def record(self, district_net_kwh: FloatArray) -> None:
        pass

    def end_of_day(self, outcome: DayOutcome) -> None:
        pass
