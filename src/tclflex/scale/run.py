"""The coordinator: the closed loop (``scheme.loop.run_closed_loop``) over a sharded synthetic district, and the
evolution strategy's rollouts spread over the same shards.

:class:`ShardedBuildings` is the loop's building layer for a district split into shards on a backend. Each hour t
every shard reports (``Shard.report``); the layer sums the reports exactly, masks the hours before the run's start
and hands the aggregator an observation with the district's sums (what the paper's filter, Eqs. (1a)-(1b), reads)
and the per-building fields gathered from the shards only if the aggregator reads them. The aggregator's requests go
down (``Shard.act``): the district's shift and, when they changed, the buildings' shares Phi (Eq. (1c)), or each
shard's rows of per-building requests; the shards answer their net electricity and their RBC twin's, whose sums
are the district's. Any aggregator runs here: the paper's filter with a per-class Phi
(``aggregator.policy.ClassPolicyLayout``), online ES included, or a user's.

theta = [omega (2T+1 taps), phi (C class log-weights)], omega a moving average and phi = 0 at the start (the
paper's initial policy). The ES (``es_generation``) evaluates a population of perturbed thetas as S scenarios
of one run over training-month days, every shard carrying all S: the rollouts are spread over the backend's
workers with the buildings.
"""

from __future__ import annotations

import itertools
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tclflex.aggregator import es
from tclflex.aggregator.base import Aggregator, AggregatorContext, Apportioned, HourObservation, Requests
from tclflex.aggregator.filter import FilterAggregator, ScenarioFilter
from tclflex.aggregator.mpc import CostReference, MpcAggregator, RecedingHorizonPlanner
from tclflex.aggregator.policy import ClassPolicyLayout
from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import TrackingProblem
from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray, IntArray
from tclflex.scale.backends import Backend
from tclflex.scale.shard import ScaleConfig, ShardCommand, ShardOutcome, ShardReport, from_fixed, peak_memory_bytes
from tclflex.scheme.loop import HourResult, run_closed_loop

Progress = Callable[[int, int], None]
"""(hours done, hours in all) -> None."""

AggregatorBuilder = Callable[[AggregatorContext, ClassPolicyLayout], Aggregator]
"""Builds a run's aggregator from its context and the district's per-class policy layout."""

_PARTS = ("wall", "aggregator", "shards", "expand_and_report", "requests", "qp", "simulator", "learning")


def _concat_problems(parts: list[TrackingProblem], n_scenarios: int) -> TrackingProblem:
    """The shards' (S x n_k)-row problems as one scenario-major (S x B)-row problem."""

    def join(name: str) -> FloatArray:
        arrays = [np.asarray(getattr(p, name)) for p in parts]
        split = [a.reshape(n_scenarios, -1, *a.shape[1:]) for a in arrays]
        joined = np.concatenate(split, axis=1)
        return np.asarray(joined.reshape(-1, *joined.shape[2:]))

    return TrackingProblem(
        request_kwh=join("request_kwh"),
        efficiency=join("efficiency"),
        u_low_kwh=join("u_low_kwh"),
        u_high_kwh=join("u_high_kwh"),
        x0_kwh=join("x0_kwh"),
        capacity_kwh=join("capacity_kwh"),
        decay=join("decay"),
        has_tank=join("has_tank").astype(np.bool_),
        eps=parts[0].eps,
    )


class ShardedBuildings:
    """The closed loop's building layer over the shards of a backend (see the module docstring).

    Args:
        initial_kappa: (S x B, 7) the controllers' initial kappa, scenario-major (default: the truth).
    """

    def __init__(
        self,
        backend: Backend,
        config: ScaleConfig,
        start_hour: int,
        n_scenarios: int,
        initial_kappa: FloatArray | None = None,
    ) -> None:
        self.backend, self.config = backend, config
        self.horizon_h = config.horizon_h
        self.n_scenarios = n_scenarios
        self.start = start_hour
        k = backend.n_shards
        layouts = backend.call("layout", [()] * k)
        self.shard_sizes = [int(c.shape[0]) for c, _, _ in layouts]
        self.classes: NDArray[np.int64] = np.concatenate([c for c, _, _ in layouts])
        self.share_kwh: FloatArray = np.concatenate([w for _, w, _ in layouts])
        self.clock_hour = (np.asarray(layouts[0][2], dtype=np.int64) - 1) % 24  # the data's hours are 1..24
        self.n_buildings = int(self.classes.shape[0])
        bounds = np.cumsum([0, *self.shard_sizes])
        self._ranges = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        kappa: list[FloatArray | None] = [None] * k
        if initial_kappa is not None:
            rows = np.asarray(initial_kappa).reshape(n_scenarios, self.n_buildings, -1)
            kappa = [rows[:, r].reshape(-1, rows.shape[-1]) for r in self._ranges]
        backend.call("begin", [(start_hour, n_scenarios, kappa[j]) for j in range(k)])
        self._reports: list[ShardReport] = []
        self._sent_share: FloatArray | None = None  # the shares the shards hold
        self.totals = dict.fromkeys(_PARTS, 0.0)
        self.message_bytes: dict[str, int] = {}
        self.clipped_tank_hours = 0
        self.qp_not_optimal = 0
        self._hours = 0
        self._c_observe = 0.0
        self._c_observed = 0.0  # when the last observation was handed to the aggregator
        self._planning_s = 0.0  # the aggregators' plans, between observe and act (in the loop's aggregator time)

    def _gather(self, method: str, *args: Any) -> list[Any]:
        return self.backend.call(method, [args] * self.backend.n_shards)

    def _rows(self, per_shard: list[FloatArray], axis: int = 0) -> FloatArray:
        return np.asarray(np.concatenate(per_shard, axis=axis))

    @property
    def parameters(self) -> ModelParameters:
        """The buildings' current kappa, gathered from the shards (S x B rows, scenario-major)."""
        parts = [np.asarray(v).reshape(self.n_scenarios, -1, 7) for v in self._gather("parameters")]
        return ModelParameters(np.concatenate(parts, axis=1).reshape(-1, 7))

    def observe(self, run_hour: int, hour: int, flexibility: bool) -> HourObservation:
        self._c_observe = time.perf_counter()
        t, t_h = hour, self.horizon_h
        self._reports = self._gather("report", t)
        idle = from_fixed(np.sum([r.idle_net_fixed for r in self._reports], axis=0))  # (3T,) t-T .. t+2T-1
        past_sum = np.where(np.arange(t - t_h, t) >= self.start, idle[:t_h], np.nan)
        window: list[tuple[FloatArray, FloatArray]] = []

        def windows() -> list[tuple[FloatArray, FloatArray]]:
            if not window:
                window.extend(self._gather("window", self.start))
            return window

        s_count = self.n_scenarios
        self._c_observed = time.perf_counter()
        return HourObservation(
            run_hour,
            t,
            int(self.clock_hour[t]),
            past_net_kwh=lambda: self._rows([w[0] for w in windows()]),
            forecast_net_kwh=lambda: self._rows([w[1] for w in windows()]),
            soc_fraction=lambda: self._rows(self._gather("soc_fraction"), axis=1),
            flexibility_kwh=(lambda: self._rows(self._gather("flexibility"), axis=1)) if flexibility else None,
            virtual_batteries=lambda h: _concat_problems(self._gather("problem", h), s_count),
            net_forecast_kwh=lambda h: self._rows(self._gather("net_forecast", h)),
            district_past_net_kwh=past_sum,
            district_forecast_net_kwh=idle[t_h:],
        )

    def act(self, hour: int, requests: Requests) -> HourResult:
        c1 = time.perf_counter()
        self._planning_s += c1 - self._c_observed
        reports = self._reports
        k = self.backend.n_shards
        if isinstance(requests, Apportioned):
            share = np.asarray(requests.share, dtype=np.float64)
            flex_parts = [r.flexibility_fixed for r in reports]
            if self._sent_share is None or not np.array_equal(share, self._sent_share):
                flex_parts = self.backend.call("set_share", [(share[:, r],) for r in self._ranges])
                self._sent_share = share.copy()
            total = None
            if requests.by_flexibility:
                sums = [f for f in flex_parts if f is not None]
                if len(sums) != k:
                    raise ConfigError("requests apportioned by flexibility need ScaleConfig(apportion='flexibility')")
                total = from_fixed(np.sum(sums, axis=0))  # (S, 2)
            commands = [ShardCommand(shift_kwh=np.asarray(requests.shift_kwh), flexibility_total=total)] * k
        else:
            rows = np.asarray(requests).reshape(self.n_scenarios, self.n_buildings, -1)
            commands = [ShardCommand(requests_kwh=rows[:, r]) for r in self._ranges]
        c2 = time.perf_counter()
        outcomes: list[ShardOutcome] = self.backend.call("act", [(hour, commands[j]) for j in range(k)])
        c3 = time.perf_counter()
        net = from_fixed(np.sum([o.net_fixed for o in outcomes], axis=0))
        rbc = float(from_fixed(np.sum([o.rbc_net_fixed for o in outcomes], axis=0))[0])
        self.clipped_tank_hours += sum(o.clipped_tank_hours for o in outcomes)
        self.qp_not_optimal += sum(o.qp_not_optimal for o in outcomes)
        c4 = time.perf_counter()
        if not self.message_bytes:
            self.message_bytes = {
                "report": len(pickle.dumps(reports[0], protocol=pickle.HIGHEST_PROTOCOL)),
                "command": len(pickle.dumps(commands[0], protocol=pickle.HIGHEST_PROTOCOL)),
                "outcome": len(pickle.dumps(outcomes[0], protocol=pickle.HIGHEST_PROTOCOL)),
            }
        per_shard = [r.seconds + sum(o.seconds.values()) for r, o in zip(reports, outcomes, strict=True)]
        slowest = int(np.argmax(per_shard))
        tot = self.totals
        tot["wall"] += c4 - self._c_observe
        tot["aggregator"] += (c2 - c1) + (c4 - c3)
        tot["shards"] += per_shard[slowest]
        tot["expand_and_report"] += reports[slowest].seconds
        for part in ("requests", "qp", "simulator", "learning"):
            tot[part] += outcomes[slowest].seconds[part]
        self._hours += 1
        return HourResult(net, rbc)

    def seconds_per_step(self, loop_aggregator_s: float) -> dict[str, float]:
        """Mean seconds per hourly step by part (see :class:`LargeRun`), the aggregator's planning included."""
        n = max(1, self._hours)
        per_step = {key: v / n for key, v in self.totals.items()}
        per_step["aggregator"] += loop_aggregator_s / n
        # the wall from each observation to its act's end holds the plan already; add the loop's bookkeeping after
        # act (metering, the end of a day) alone
        per_step["wall"] += max(0.0, loop_aggregator_s - self._planning_s) / n
        per_step["overhead"] = max(0.0, per_step["wall"] - per_step["aggregator"] - per_step["shards"])
        return per_step


@dataclass(frozen=True)
class LargeRun:
    """One run of S scenarios over N hours of a sharded district.

    Attributes:
        district_net_kwh: (S, N) district net electricity per scenario.
        rbc_net_kwh: (N,) the RBC's over the same hours.
        scores: (S,) the 2020 score x 100 relative to the RBC.
        relative_costs: each metric relative to the RBC, (S,) arrays.
        daily_relative_cost: (S, D) each day's cost relative to the RBC (the aggregator's returns).
        seconds_per_step: mean seconds per hourly step: ``wall``, ``aggregator`` (the coordinator's own
            work, the aggregator's planning included), ``shards`` (the slowest shard's compute, report + act) and
            its parts (``expand_and_report``, ``requests``, ``qp``, ``simulator``, ``learning``), and ``overhead``
            (wall - aggregator - shards: messages, waiting, serialisation).
        message_bytes: pickled size of one shard's messages in one step (``report``, ``command``,
            ``outcome``), measured at the first hour.
        clipped_tank_hours, qp_not_optimal: counts over the run, all scenarios.
        peak_memory_bytes: peak resident memory of the coordinator and of each shard's process.
        aggregator: the run's aggregator, as it ended (its learned theta, for instance).
    """

    district_net_kwh: FloatArray
    rbc_net_kwh: FloatArray
    scores: FloatArray
    relative_costs: dict[str, FloatArray]
    daily_relative_cost: FloatArray
    seconds_per_step: dict[str, float]
    message_bytes: dict[str, int]
    clipped_tank_hours: int
    qp_not_optimal: int
    peak_memory_bytes: dict[str, list[int]]
    aggregator: Aggregator | None = None


def run_district(
    backend: Backend,
    config: ScaleConfig,
    hours: slice,
    n_classes: int,
    *,
    thetas: FloatArray | None = None,
    aggregator: AggregatorBuilder | None = None,
    initial_kappa: FloatArray | None = None,
    progress: Progress | None = None,
    on_hour: Callable[[int], None] | None = None,
) -> LargeRun:
    """Run the closed loop over ``hours`` of the sharded district from empty tanks: S = len(thetas) scenarios of
    the paper's filter with fixed thetas ((S, P) or (P,); default the initial policy), or one scenario of the
    aggregator ``aggregator(context, layout)`` builds.

    ``on_hour(i)`` is called before each hour's messages (tests use it to kill a worker mid-run).
    """
    start, stop = hours.start, hours.stop
    n = stop - start
    if n < 2:
        raise ConfigError(f"a run needs at least 2 hours, got {n}")
    theta = None if thetas is None else np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    s_count = 1 if theta is None or aggregator is not None else theta.shape[0]
    buildings = ShardedBuildings(backend, config, start, s_count, initial_kappa)
    layout = ClassPolicyLayout(config.horizon_h, buildings.classes, buildings.share_kwh, n_classes)
    if aggregator is not None:
        context = AggregatorContext(
            buildings.n_buildings, config.horizon_h, n, s_count, training_share_kwh=buildings.share_kwh
        )
        agent = aggregator(context, layout)
    else:
        theta = layout.initial_theta()[None] if theta is None else theta
        if theta.shape[1] != layout.size:
            raise ConfigError(
                f"theta must have {layout.size} entries (2T+1 taps, {n_classes} classes), got {theta.shape}"
            )
        agent = ScenarioFilter(layout, theta, flexibility=config.apportion == "flexibility")

    def days(done: int, total: int, _score: float) -> None:
        if progress is not None:
            progress(min(24 * done, n), n)

    trace = run_closed_loop(buildings, hours, agent, progress=days if progress else None, on_hour=on_hour)
    assert trace.reference_net_kwh is not None
    net, rbc = trace.district_net_kwh, trace.reference_net_kwh
    relative = cost.relative_costs(cost.raw_costs(net), cost.raw_costs(rbc))
    memory = {
        "coordinator": [peak_memory_bytes()],
        "shards": [int(x) for x in backend.call("peak_memory_bytes", [()] * backend.n_shards)],
    }
    return LargeRun(
        district_net_kwh=net,
        rbc_net_kwh=rbc,
        scores=100 * cost.score(relative),
        relative_costs=relative,
        daily_relative_cost=trace.daily_relative_cost,
        seconds_per_step=buildings.seconds_per_step(trace.time_split["aggregator"]),
        message_bytes=buildings.message_bytes,
        clipped_tank_hours=buildings.clipped_tank_hours,
        qp_not_optimal=buildings.qp_not_optimal,
        peak_memory_bytes=memory,
        aggregator=agent,
    )


def online_filter(
    theta: FloatArray | None, es_config: es.ESConfig | None, rng: np.random.Generator, flexibility: bool
) -> AggregatorBuilder:
    """The paper's aggregator over a sharded district: the filter with a per-class Phi from ``theta`` (default
    the initial policy), learning online by the ES (a perturbation a day, Eq. (2)) when ``es_config`` is given."""

    def build(context: AggregatorContext, layout: ClassPolicyLayout) -> Aggregator:
        start = layout.initial_theta() if theta is None else theta
        return FilterAggregator(layout, start, es_config, rng, flexibility=flexibility)

    return build


def rbc_training_reference(backend: Backend) -> CostReference:
    """The ``mpc`` aggregator's cost reference: the RBC over the district's odd (training) months, each shard
    simulating its buildings (``Shard.rbc_training_net``), summed exactly."""
    net = from_fixed(np.sum(backend.call("rbc_training_net", [()] * backend.n_shards), axis=0))
    return CostReference.from_rbc_load(net)


def mpc_builder(
    reference: CostReference,
    horizon_h: int,
    groups: IntArray | None,
    theta: FloatArray | None,
    rng: np.random.Generator,
    flexibility: bool,
    tank_hours: int | None = None,
) -> AggregatorBuilder:
    """The receding-horizon LP (``aggregator.mpc``) over a sharded district: ``horizon_h`` hours, the buildings'
    batteries pooled by (B,) ``groups`` and slot (None: by class), so that the LP's size is set by the groups, not
    the buildings; the pools planned one by one over the first ``tank_hours`` hours and pooled by slot past them
    (``RecedingHorizonPlanner``); the costs normalised by ``reference``; where an LP fails, the paper's filter at
    ``theta`` plans the hour."""
    fallback = online_filter(theta, None, rng, flexibility)

    def build(context: AggregatorContext, layout: ClassPolicyLayout) -> Aggregator:
        filt = fallback(context, layout)
        assert isinstance(filt, FilterAggregator)
        planner = RecedingHorizonPlanner(context.n_hours, reference, tank_hours=tank_hours)
        pools = layout.classes if groups is None else groups
        return MpcAggregator(planner, filt, horizon_h, "oracle", groups=pools)

    return build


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
    run = run_district(backend, config, hours, n_classes, thetas=state.theta[None] + es_config.sigma * eps)
    returns = -run.scores / 100.0
    for j in range(population):
        state = es.tell(state, es_config, eps[j], float(returns[j]))
    return GenerationResult(state, returns, hours)
