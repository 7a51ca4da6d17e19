"""The reference path for the tracking QP: CVXPY, as in the paper, with Clarabel at tight tolerances.

Two ways, both solving exactly the problem of :mod:`tclflex.control.qp`:

* :func:`solve_cvxpy` builds a new ``cvxpy.Problem`` for every QP (the straightforward paper implementation);
* :class:`ParametrisedCvxpy` builds one problem per (horizon, tank layout) with ``cvxpy.Parameter`` s and only
  updates their values (CVXPY's disciplined parametrised programming).

CVXPY is an optional dependency (``pip install 'tclflex[cvxpy]'``); it is imported only here.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from tclflex.control.problem import Status, TrackingProblem, TrackingSolution
from tclflex.control.qp_active_set import solve_active_set
from tclflex.control.virtual_battery import state_matrix, state_offset
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray

CLARABEL_SETTINGS: dict[str, Any] = {"tol_gap_abs": 1e-14, "tol_gap_rel": 1e-14, "tol_feas": 1e-13, "max_iter": 500}


def _cvxpy() -> Any:
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ConfigError("the 'cvxpy' QP solver needs CVXPY and Clarabel: pip install 'tclflex[cvxpy]'") from exc
    return cp


def _valid(problem: TrackingProblem, p: int, tanks: list[int]) -> bool:
    arrays = [
        problem.request_kwh[p],
        problem.efficiency[p][:, tanks],
        problem.u_low_kwh[p][:, tanks],
        problem.u_high_kwh[p][:, tanks],
        problem.x0_kwh[p, tanks],
        problem.capacity_kwh[p, tanks],
        problem.decay[p, tanks],
    ]
    return all(np.isfinite(a).all() for a in arrays) and bool((problem.efficiency[p][:, tanks] > 0).all())


def _fallback_for(problem: TrackingProblem, p: int) -> FloatArray:
    """The same fallback plan as the fast path (one problem)."""
    single = TrackingProblem(
        request_kwh=np.full((1, problem.horizon), np.nan),  # forces the fallback
        efficiency=problem.efficiency[p : p + 1],
        u_low_kwh=problem.u_low_kwh[p : p + 1],
        u_high_kwh=problem.u_high_kwh[p : p + 1],
        x0_kwh=problem.x0_kwh[p : p + 1],
        capacity_kwh=problem.capacity_kwh[p : p + 1],
        decay=problem.decay[p : p + 1],
        has_tank=problem.has_tank[p : p + 1],
        eps=problem.eps,
    )
    return np.asarray(solve_active_set(single).u_kwh[0], dtype=np.float64)


def _build(cp: Any, problem: TrackingProblem, p: int, tanks: list[int]) -> Any:
    t = problem.horizon
    u = cp.Variable((t, len(tanks)))
    inv_eff = 1.0 / problem.efficiency[p][:, tanks]
    shifted = cp.sum(cp.multiply(inv_eff, u), axis=1)
    objective = cp.sum_squares(problem.request_kwh[p] - shifted) + problem.eps * cp.sum_squares(u)
    constraints = [u >= problem.u_low_kwh[p][:, tanks], u <= problem.u_high_kwh[p][:, tanks]]
    for j, k in enumerate(tanks):
        a = float(problem.decay[p, k])
        x = state_matrix(a, t) @ u[:, j] + state_offset(a, t, float(problem.x0_kwh[p, k]))  # Eq. (7)
        constraints += [x >= 0, x <= problem.capacity_kwh[p, k]]
    return cp.Problem(cp.Minimize(objective), constraints), u


def _collect(problem: TrackingProblem, results: list[tuple[FloatArray, int, int]]) -> TrackingSolution:
    u = np.stack([r[0] for r in results])
    status = np.array([r[1] for r in results], dtype=np.int64)
    iterations = np.array([r[2] for r in results], dtype=np.int64)
    return TrackingSolution(u, status, problem.objective(u), iterations)


def _run(
    cp: Any, prob: Any, var: Any, problem: TrackingProblem, p: int, tanks: list[int]
) -> tuple[FloatArray, int, int]:
    out = np.zeros((problem.horizon, 2))
    try:
        with warnings.catch_warnings():  # "optimal inaccurate" at these tight tolerances is still accepted
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL, **CLARABEL_SETTINGS)
    except cp.error.SolverError:
        return _fallback_for(problem, p), int(Status.INFEASIBLE), 0
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or var.value is None:
        return _fallback_for(problem, p), int(Status.INFEASIBLE), 0
    out[:, tanks] = var.value
    iters = int(prob.solver_stats.num_iters or 0)
    return out, int(Status.OPTIMAL), iters


def _each_problem(
    problem: TrackingProblem, solve_one: Callable[[int, list[int]], tuple[FloatArray, int, int]]
) -> TrackingSolution:
    """Solve problem by problem: no tank -> nothing to do; bad input -> the fallback; else ``solve_one``."""
    results = []
    for p in range(problem.n_problems):
        tanks = [k for k in (0, 1) if problem.has_tank[p, k]]
        if not tanks:
            results.append((np.zeros((problem.horizon, 2)), int(Status.OPTIMAL), 0))
        elif not _valid(problem, p, tanks):
            results.append((_fallback_for(problem, p), int(Status.INVALID_INPUT), 0))
        else:
            results.append(solve_one(p, tanks))
    return _collect(problem, results)


def solve_cvxpy(problem: TrackingProblem) -> TrackingSolution:
    """Build and solve one CVXPY problem per QP of the batch."""
    cp = _cvxpy()

    def one(p: int, tanks: list[int]) -> tuple[FloatArray, int, int]:
        prob, var = _build(cp, problem, p, tanks)
        return _run(cp, prob, var, problem, p, tanks)

    return _each_problem(problem, one)


class ParametrisedCvxpy:
    """CVXPY with parameters: one compiled problem per (horizon, tanks), re-solved with new parameter values."""

    def __init__(self) -> None:
        self._cp = _cvxpy()
        self._cache: dict[tuple[int, tuple[int, ...]], tuple[Any, Any, dict[str, Any]]] = {}

    def _problem(self, horizon: int, tanks: tuple[int, ...], eps: float) -> tuple[Any, Any, dict[str, Any]]:
        key = (horizon, tanks)
        if key not in self._cache:
            cp = self._cp
            n_tank = len(tanks)
            u = cp.Variable((horizon, n_tank))
            par = {
                "request": cp.Parameter(horizon),
                "inv_eff": cp.Parameter((horizon, n_tank), nonneg=True),
                "lo": cp.Parameter((horizon, n_tank)),
                "hi": cp.Parameter((horizon, n_tank)),
                "cap": cp.Parameter(n_tank),
            }
            shifted = cp.sum(cp.multiply(par["inv_eff"], u), axis=1)
            objective = cp.sum_squares(par["request"] - shifted) + eps * cp.sum_squares(u)
            constraints = [u >= par["lo"], u <= par["hi"]]
            for j in range(n_tank):
                lam = cp.Parameter((horizon, horizon), name=f"lam{j}")
                off = cp.Parameter(horizon, name=f"off{j}")
                par[f"lam{j}"], par[f"off{j}"] = lam, off
                x = lam @ u[:, j] + off
                constraints += [x >= 0, x <= par["cap"][j]]
            self._cache[key] = (self._cp.Problem(self._cp.Minimize(objective), constraints), u, par)
        return self._cache[key]

    def __call__(self, problem: TrackingProblem) -> TrackingSolution:
        return _each_problem(problem, lambda p, tanks: self._solve_one(problem, p, tanks))

    def _solve_one(self, problem: TrackingProblem, p: int, tanks: list[int]) -> tuple[FloatArray, int, int]:
        prob, var, par = self._problem(problem.horizon, tuple(tanks), problem.eps)
        par["request"].value = problem.request_kwh[p]
        par["inv_eff"].value = 1.0 / problem.efficiency[p][:, tanks]
        par["lo"].value = problem.u_low_kwh[p][:, tanks]
        par["hi"].value = problem.u_high_kwh[p][:, tanks]
        par["cap"].value = problem.capacity_kwh[p, tanks]
        for j, k in enumerate(tanks):
            a = float(problem.decay[p, k])
            par[f"lam{j}"].value = state_matrix(a, problem.horizon)
            par[f"off{j}"].value = state_offset(a, problem.horizon, float(problem.x0_kwh[p, k]))
        return _run(self._cp, prob, var, problem, p, tanks)
