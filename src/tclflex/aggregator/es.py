"""Natural evolution strategy with the step normalised by the returns' spread (Eq. (2), Algorithm 1).

``ask`` / ``tell`` with an explicit state, as in evosax. Each day (episode) d runs theta_d = theta + sigma eps_d,
eps_d ~ N(0, I); after N days

    theta <- theta + alpha / (N sigma_R) * sum_d (F_d - mean F) eps_d

with sigma_R the population standard deviation of those N returns (Mania et al. 2018), and no step when it is
0. F_d is a reward (higher is better). Subtracting the mean is the usual baseline; it does not change the
expected step. With ``antithetic`` the days come in pairs eps, -eps (N must then be even).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tclflex.core.config import check_number
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray


@dataclass(frozen=True)
class ESConfig:
    """Hyper-parameters of the evolution strategy (the paper: alpha = sigma = 0.01, N = 4).

    Attributes:
        learning_rate: alpha, the step size.
        sigma: the standard deviation of the perturbations.
        population: N, the days per update.
        antithetic: draw the perturbations in pairs eps, -eps.
    """

    learning_rate: float = 0.01
    sigma: float = 0.01
    population: int = 4
    antithetic: bool = False

    def __post_init__(self) -> None:
        check_number("es.learning_rate", self.learning_rate, low=0, low_open=True)
        check_number("es.sigma", self.sigma, low=0, low_open=True)
        if self.population < 2 or (self.antithetic and self.population % 2):
            raise ConfigError("the ES population must be at least 2 (and even when antithetic)")


@dataclass(frozen=True)
class ESState:
    """theta and the perturbations and returns of the generation in progress."""

    theta: FloatArray
    noise: tuple[FloatArray, ...] = field(default_factory=tuple)
    returns: tuple[float, ...] = field(default_factory=tuple)
    updates: int = 0


def init(theta: FloatArray) -> ESState:
    return ESState(theta=np.array(theta, dtype=np.float64))


def ask(state: ESState, config: ESConfig, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """The next day's parameters theta + sigma eps and the eps drawn."""
    k = len(state.returns)
    antithetic_pair = config.antithetic and k % 2 == 1
    eps = -state.noise[k - 1] if antithetic_pair else rng.standard_normal(state.theta.shape)
    return state.theta + config.sigma * eps, eps


def tell(state: ESState, config: ESConfig, eps: FloatArray, daily_return: float) -> ESState:
    """Record a day's return; every N days move theta (Eq. (2) with the normalised step)."""
    if not np.isfinite(daily_return):
        raise ConfigError(f"the daily return must be finite, got {daily_return}")
    noise = (*state.noise, np.asarray(eps, dtype=np.float64))
    returns = (*state.returns, float(daily_return))
    if len(returns) < config.population:
        return ESState(state.theta, noise, returns, state.updates)
    f = np.array(returns)
    sigma_r = f.std()
    theta = state.theta
    if sigma_r > 0:
        step = ((f - f.mean())[:, None] * np.stack(noise)).sum(axis=0)
        theta = theta + config.learning_rate / (config.population * sigma_r) * step
    return ESState(theta, (), (), state.updates + 1)
