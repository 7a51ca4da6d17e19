"""The building's tracking QP (the paper's Eq. (9)) as data: a batch of problems, its solution and statuses.

For one building with K in {1, 2} tanks over a horizon of T hours, with m_{l,k} = 1 / eta_{l,k}:

    minimise    sum_l (DeltaP_l - sum_k m_{l,k} u_{l,k})^2  +  eps * ||u||^2                 (Eq. (9))
    subject to  lo_{l,k} <= u_{l,k} <= hi_{l,k}                                             (Eq. (7), U)
                0 <= x_{l+1,k} = a_k x_{l,k} + u_{l,k} <= capacity_k,  x_{0,k} = x0_k         (Eq. (7), X)

DeltaP is the electricity the aggregator asks the building to shift [kWh per hour, + = consume more];
sum_k u/eta is the electricity the tanks shift (Eq. (8)). eps (default 1e-6, absolute, in the objective's
kWh^2 units) makes the split between two tanks unique. Problems come in batches of P (buildings x scenarios),
padded to two tank slots with ``has_tank`` marking the real ones. The solvers are in ``control.qp``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from tclflex.core.errors import ConfigError
from tclflex.core.types import BoolArray, FloatArray, IntArray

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
    has_tank: BoolArray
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
    status: IntArray
    objective: FloatArray
    iterations: IntArray

    @property
    def optimal(self) -> BoolArray:
        return np.asarray(self.status == Status.OPTIMAL)


__all__ = ["DEFAULT_EPS", "Status", "TrackingProblem", "TrackingSolution"]
