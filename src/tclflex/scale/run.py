"""The coordinator: the aggregator of Eqs. (1a)-(1c) over a sharded synthetic district, hour by hour, and the
evolution strategy's rollouts spread over the same shards.

Each hour t: every shard reports (``Shard.report``); the aggregator sums the reports, masks the hours before
the run's start, computes the district's shift DeltaP over the horizon for each scenario's filter taps
(``district_shift``, Eqs. (1a)-(1b)) and the class weights of Phi, and sends the command down
(``Shard.act``, Eq. (1c) and the QPs); the shards answer their net electricity, whose sum is the district's.
The score is the 2020 cost relative to the RBC over the same hours (simulated by the shards alongside).

theta = [omega (2T+1 taps), phi (C class log-weights)], omega a moving average and phi = 0 at the start (the
paper's initial policy). The ES (``es_generation``) evaluates a population of perturbed thetas as S scenarios
of one run over training-month days, every shard carrying all S: the rollouts are spread over the backend's
workers with the buildings.
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator import es
from tclflex.aggregator.policy import district_shift
from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.scale.backends import Backend
from tclflex.scale.shard import Command, ScaleConfig, ShardOutcome, ShardReport, from_fixed, peak_memory_bytes

Progress = Callable[[int, int], None]
"""(hours done, hours in all) -> None."""


@dataclass(frozen=True)
class ClassPolicyLayout:
    """Where omega and the class log-weights phi sit in theta."""

    horizon_h: int
    n_classes: int

    @property
    def n_taps(self) -> int:
        return 2 * self.horizon_h + 1

    @property
    def size(self) -> int:
        return self.n_taps + self.n_classes

    def initial_theta(self) -> FloatArray:
        """omega the moving average, phi = 0 (Phi proportional to the training shares)."""
        return np.concatenate([np.full(self.n_taps, 1.0 / self.n_taps), np.zeros(self.n_classes)])

    def omega(self, theta: FloatArray) -> FloatArray:
        return np.asarray(theta[..., : self.n_taps])

    def class_weight(self, theta: FloatArray) -> FloatArray:
        """w_c = exp(phi_c), scaled by exp(-max phi) (Phi does not change)."""
        z = theta[..., self.n_taps :]
        return np.asarray(np.exp(z - z.max(axis=-1, keepdims=True)))


@dataclass(frozen=True)
class LargeRun:
    """One run of S scenarios over N hours of a sharded district.

    Attributes:
        district_net_kwh: (S, N) district net electricity per scenario.
        rbc_net_kwh: (N,) the RBC's over the same hours.
        scores: (S,) the 2020 score x 100 relative to the RBC.
        relative_costs: each metric relative to the RBC, (S,) arrays.
        seconds_per_step: mean seconds per hourly step: ``wall``, ``aggregator`` (the coordinator's own
            work), ``shards`` (the slowest shard's compute, report + act) and its parts (``expand_and_report``,
            ``requests``, ``qp``, ``simulator``), and ``overhead`` (wall - aggregator - shards: messages,
            waiting, serialisation).
        message_bytes: pickled size of one shard's messages in one step (``report``, ``command``,
            ``outcome``), measured at the first hour.
        clipped_tank_hours, qp_not_optimal: counts over the run, all scenarios.
        peak_memory_bytes: peak resident memory of the coordinator and of each shard's process.
    """

    district_net_kwh: FloatArray
    rbc_net_kwh: FloatArray
    scores: FloatArray
    relative_costs: dict[str, FloatArray]
    seconds_per_step: dict[str, float]
    message_bytes: dict[str, int]
    clipped_tank_hours: int
    qp_not_optimal: int
    peak_memory_bytes: dict[str, list[int]]


def run_district(
    backend: Backend,
    config: ScaleConfig,
    thetas: FloatArray,
    hours: slice,
    n_classes: int,
    *,
    progress: Progress | None = None,
    on_hour: Callable[[int], None] | None = None,
) -> LargeRun:
    """Run S = len(thetas) scenarios (thetas (S, P) or (P,)) over ``hours`` from empty tanks.

    ``on_hour(i)`` is called before each hour's messages (tests use it to kill a worker mid-run).
    """
    layout = ClassPolicyLayout(config.horizon_h, n_classes)
    theta = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    if theta.shape[1] != layout.size:
        raise ConfigError(f"theta must have {layout.size} entries (2T+1 taps, {n_classes} classes), got {theta.shape}")
    start, stop = hours.start, hours.stop
    n = stop - start
    if n < 2:
        raise ConfigError(f"a run needs at least 2 hours, got {n}")
    s_count = theta.shape[0]
    t_h = config.horizon_h
    k = backend.n_shards
    backend.call("begin", [(start, s_count)] * k)
    shares = from_fixed(np.sum(backend.call("class_shares", [()] * k), axis=0))  # (C,)
    omega = layout.omega(theta)
    weight = layout.class_weight(theta)  # (S, C)
    normaliser = weight @ shares  # (S,)
    if not (normaliser > 0).all():
        raise ConfigError("the district has no positive no-storage demand in the training months to apportion by")
    net = np.zeros((s_count, n))
    rbc = np.zeros(n)
    clipped = not_optimal = 0
    totals = dict.fromkeys(("wall", "aggregator", "shards", "expand_and_report", "requests", "qp", "simulator"), 0.0)
    message_bytes: dict[str, int] = {}
    for i in range(n):
        t = start + i
        if on_hour is not None:
            on_hour(i)
        c0 = time.perf_counter()
        reports: list[ShardReport] = backend.call("report", [(t,)] * k)
        c1 = time.perf_counter()
        idle = from_fixed(np.sum([r.idle_net_fixed for r in reports], axis=0))  # (3T,) hours t-T .. t+2T-1
        past = np.where(np.arange(t - t_h, t) >= start, idle[:t_h], np.nan)
        shift = np.stack([district_shift(omega[s], past, idle[t_h:]) for s in range(s_count)])
        flex_normaliser = None
        if config.apportion == "flexibility":
            flex = from_fixed(
                np.sum([r.flexibility_fixed for r in reports if r.flexibility_fixed is not None], axis=0)
            )  # (S, C, 2)
            flex_normaliser = np.einsum("sc,sck->sk", weight, flex)
        command = Command(shift, weight, normaliser, flex_normaliser)
        c2 = time.perf_counter()
        outcomes: list[ShardOutcome] = backend.call("act", [(t, command)] * k)
        c3 = time.perf_counter()
        net[:, i] = from_fixed(np.sum([o.net_fixed for o in outcomes], axis=0))
        rbc[i] = from_fixed(np.sum([o.rbc_net_fixed for o in outcomes], axis=0))[0]
        clipped += sum(o.clipped_tank_hours for o in outcomes)
        not_optimal += sum(o.qp_not_optimal for o in outcomes)
        c4 = time.perf_counter()
        if i == 0:
            message_bytes = {
                "report": len(pickle.dumps(reports[0], protocol=pickle.HIGHEST_PROTOCOL)),
                "command": len(pickle.dumps(command, protocol=pickle.HIGHEST_PROTOCOL)),
                "outcome": len(pickle.dumps(outcomes[0], protocol=pickle.HIGHEST_PROTOCOL)),
            }
        per_shard = [r.seconds + sum(o.seconds.values()) for r, o in zip(reports, outcomes, strict=True)]
        slowest = int(np.argmax(per_shard))
        totals["wall"] += c4 - c0
        totals["aggregator"] += (c2 - c1) + (c4 - c3)
        totals["shards"] += per_shard[slowest]
        totals["expand_and_report"] += reports[slowest].seconds
        for part in ("requests", "qp", "simulator"):
            totals[part] += outcomes[slowest].seconds[part]
        if progress is not None and (i + 1 == n or (i + 1) % 24 == 0):
            progress(i + 1, n)
    per_step = {key: v / n for key, v in totals.items()}
    per_step["overhead"] = max(0.0, per_step["wall"] - per_step["aggregator"] - per_step["shards"])
    relative = cost.relative_costs(cost.raw_costs(net), cost.raw_costs(rbc))
    memory = {
        "coordinator": [peak_memory_bytes()],
        "shards": [int(x) for x in backend.call("peak_memory_bytes", [()] * k)],
    }
    return LargeRun(
        district_net_kwh=net,
        rbc_net_kwh=rbc,
        scores=100 * cost.score(relative),
        relative_costs=relative,
        seconds_per_step=per_step,
        message_bytes=message_bytes,
        clipped_tank_hours=clipped,
        qp_not_optimal=not_optimal,
        peak_memory_bytes=memory,
    )


def training_day_starts(month: NDArray[np.int64], days: int) -> NDArray[np.int64]:
    """First hours of the runs of ``days`` whole days that lie inside one odd (training) month."""
    h = month.shape[0]
    starts = np.arange(0, h - 24 * days + 1, 24)
    inside = np.array([(month[s : s + 24 * days] == month[s]).all() and month[s] % 2 == 1 for s in starts])
    out = starts[inside] if starts.size else starts
    if out.size == 0:
        raise ConfigError(f"no run of {days} days inside an odd month")
    return np.asarray(out, dtype=np.int64)


@dataclass(frozen=True)
class GenerationResult:
    """One ES generation: the updated state, the population's returns (-score / 100) and the hours used."""

    state: es.ESState
    returns: FloatArray
    hours: slice


def es_generation(
    backend: Backend,
    config: ScaleConfig,
    state: es.ESState,
    es_config: es.ESConfig,
    rng: np.random.Generator,
    hours: slice,
    n_classes: int,
) -> GenerationResult:
    """Evaluate ``es_config.population`` perturbations theta + sigma eps (pairs eps, -eps if antithetic) as
    scenarios of one run over ``hours`` (training-month days), then move theta (Eq. (2), ``es.tell``)."""
    population = es_config.population
    eps = rng.standard_normal((population, state.theta.size))
    if es_config.antithetic:
        eps[1::2] = -eps[0::2]
    run = run_district(backend, config, state.theta[None] + es_config.sigma * eps, hours, n_classes)
    returns = -run.scores / 100.0
    for j in range(population):
        state = es.tell(state, es_config, eps[j], float(returns[j]))
    return GenerationResult(state, returns, hours)
