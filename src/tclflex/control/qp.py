"""The registry of the tracking QP's solvers (Eq. (9), ``control.problem``) behind one interface.

A solver never raises on a problem it cannot solve: it returns a status per problem and a safe fallback plan
(``qp_active_set._fallback``: hour by hour, the input nearest to 0 that keeps that hour's bounds on u and on the state,
or the state bounds alone where the model is inconsistent). The solvers: ``active-set`` (the fast exact path,
compiled, batched) and ``cvxpy`` (the reference: the paper's CVXPY, with Clarabel at tight tolerances).
"""

from __future__ import annotations

from collections.abc import Callable

from tclflex.control.problem import DEFAULT_EPS, Status, TrackingProblem, TrackingSolution
from tclflex.core.errors import ConfigError

__all__ = [
    "DEFAULT_EPS",
    "Solver",
    "Status",
    "TrackingProblem",
    "TrackingSolution",
    "get_solver",
    "solve",
    "solver_names",
]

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
