"""The building's tracking QP (the paper's Eq. (9)) and the registry of solvers behind one interface.

For one building with K in {1, 2} tanks over a horizon of T hours, with m_{l,k} = 1 / eta_{l,k}:

    minimise    sum_l (DeltaP_l - sum_k m_{l,k} u_{l,k})^2  +  eps * ||u||^2                 (Eq. (9))
    subject to  lo_{l,k} <= u_{l,k} <= hi_{l,k}                                             (Eq. (7), U)
                0 <= x_{l+1,k} = a_k x_{l,k} + u_{l,k} <= capacity_k,  x_{0,k} = x0_k         (Eq. (7), X)

DeltaP is the electricity the aggregator asks the building to shift [kWh per hour, + = consume more];
sum_k u/eta is the electricity the tanks shift (Eq. (8)). eps (default 1e-6, absolute, in the objective's
kWh^2 units) makes the split between two tanks unique. Problems come in batches of P (buildings x scenarios),
padded to two tank slots with ``has_tank`` marking the real ones.

A solver never raises on a problem it cannot solve: it returns a status per problem and a safe fallback plan
(``fallback_plan``: hour by hour, the input nearest to 0 that keeps that hour's bounds on u and on the state,
or the state bounds alone where the model is inconsistent). The solvers: ``active-set`` (the fast exact path,
compiled, batched) and ``cvxpy`` (the reference: the paper's CVXPY, with Clarabel at tight tolerances).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from tclflex.errors import ConfigError

FloatArray = NDArray[np.float64]
DEFAULT_EPS = 1e-6


class Status(IntEnum):
    """Outcome of one QP; anything but OPTIMAL comes with the fallback plan."""

    OPTIMAL = 0
    INFEASIBLE = 1
    INVALID_INPUT = 2
    MAX_ITERATIONS = 3


@dataclass(frozen=True)
class TrackingProblem:
    """A batch of P tracking QPs (Eq. (9)) over T hours, two tank slots each (cooling, hot water).

    Attributes:
        request_kwh: (P, T) DeltaP, the electricity to shift in each hour of the horizon.
        efficiency: (P, T, 2) eta, the device efficiency (COP) the building believes for each hour.
        u_low_kwh: (P, T, 2) lower bound on u (-Q0).
        u_high_kwh: (P, T, 2) upper bound on u (eta * P_m - Q0).
        x0_kwh: (P, 2) stored energy now.
        capacity_kwh: (P, 2) tank capacity the building believes.
        decay: (P, 2) a = 1 - loss.
        has_tank: (P, 2) which slots are real tanks.
        eps: the regulariser on ||u||^2.
    """

    request_kwh: FloatArray
    efficiency: FloatArray
    u_low_kwh: FloatArray
    u_high_kwh: FloatArray
    x0_kwh: FloatArray
    capacity_kwh: FloatArray
    decay: FloatArray
    has_tank: NDArray[np.bool_]
    eps: float = DEFAULT_EPS

    def __post_init__(self) -> None:
        p, t = np.shape(self.request_kwh)
        if t < 1:
            raise ConfigError(f"the QP's horizon must be at least 1 hour, got {t}")
        for name in ("efficiency", "u_low_kwh", "u_high_kwh"):
            if np.shape(getattr(self, name)) != (p, t, 2):
                raise ConfigError(f"{name} must have shape ({p}, {t}, 2), got {np.shape(getattr(self, name))}")
        for name in ("x0_kwh", "capacity_kwh", "decay", "has_tank"):
            if np.shape(getattr(self, name)) != (p, 2):
                raise ConfigError(f"{name} must have shape ({p}, 2), got {np.shape(getattr(self, name))}")
        if not (np.isfinite(self.eps) and self.eps > 0):
            raise ConfigError(f"eps must be a positive number, got {self.eps}")

    @property
    def n_problems(self) -> int:
        return int(np.shape(self.request_kwh)[0])

    @property
    def horizon(self) -> int:
        return int(np.shape(self.request_kwh)[1])

    def objective(self, u_kwh: FloatArray) -> FloatArray:
        """(P,) the value of Eq. (9) at u (P, T, 2); absent tanks do not count."""
        u = np.where(self.has_tank[:, None, :], u_kwh, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            shifted = np.where(self.has_tank[:, None, :], u / self.efficiency, 0.0).sum(axis=-1)
        return np.asarray(((self.request_kwh - shifted) ** 2).sum(axis=-1) + self.eps * (u**2).sum(axis=(1, 2)))

    def states(self, u_kwh: FloatArray) -> FloatArray:
        """(P, T, 2) the states x_{t+1}..x_{t+T} that u gives (Eq. (5))."""
        out = np.empty_like(u_kwh)
        x = np.array(self.x0_kwh, dtype=np.float64)
        for k in range(self.horizon):
            x = self.decay * x + u_kwh[:, k]
            out[:, k] = x
        return out

    def max_violation(self, u_kwh: FloatArray) -> FloatArray:
        """(P,) the largest violation of any constraint by u [kWh] (0 when feasible)."""
        x = self.states(u_kwh)
        mask = self.has_tank[:, None, :]
        viol = np.maximum.reduce(
            [
                self.u_low_kwh - u_kwh,
                u_kwh - self.u_high_kwh,
                -x,
                x - self.capacity_kwh[:, None, :],
                np.zeros_like(u_kwh),
            ]
        )
        return np.asarray(np.where(mask, viol, 0.0).max(axis=(1, 2)))


@dataclass(frozen=True)
class TrackingSolution:
    """Solutions of a batch: u (P, T, 2) (0 on absent tanks), status, objective and iterations (P,)."""

    u_kwh: FloatArray
    status: NDArray[np.int64]
    objective: FloatArray
    iterations: NDArray[np.int64]

    @property
    def optimal(self) -> NDArray[np.bool_]:
        return np.asarray(self.status == Status.OPTIMAL)


Solver = Callable[[TrackingProblem], TrackingSolution]
_REGISTRY: dict[str, Callable[[], Solver]] = {}


def register(name: str) -> Callable[[Callable[[], Solver]], Callable[[], Solver]]:
    """Register a factory that imports a backend lazily and returns its solve function."""

    def wrap(factory: Callable[[], Solver]) -> Callable[[], Solver]:
        _REGISTRY[name] = factory
        return factory

    return wrap


def solver_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def get_solver(name: str) -> Solver:
    """The solve function of a registered backend (raises ConfigError with an install hint if missing)."""
    if name not in _REGISTRY:
        raise ConfigError(f"QP solver must be one of {solver_names()}, got {name!r}")
    return _REGISTRY[name]()


def solve(problem: TrackingProblem, solver: str = "active-set") -> TrackingSolution:
    """Solve a batch of tracking QPs with the named backend."""
    return get_solver(solver)(problem)


@register("active-set")
def _active_set() -> Solver:
    from tclflex.control.qp_active_set import solve_active_set

    return solve_active_set


@register("cvxpy")
def _cvxpy() -> Solver:
    from tclflex.control.qp_cvxpy import solve_cvxpy

    return solve_cvxpy
