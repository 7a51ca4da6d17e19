"""A shard of the building layer: some buildings' controllers and their simulated physics, behind messages.

The coordinator (``scale.run.ShardedBuildings``, the closed loop's building layer) never holds a building. Each
hour t it gets from every shard a :class:`ShardReport` (the shard's summed no-storage net demand over
t-T .. t+2T-1, its forecast part included, and, for requests apportioned by flexibility, the sum over its
buildings of Phi_i times what each can still absorb or shed) and sends back a :class:`ShardCommand`: the
district's shift DeltaP over the horizon, the buildings' shares Phi only when they changed, or, for an
aggregator that plans each building, the shard's rows of the requests. The shard turns that into each building's
request (Eq. (1c)), solves its buildings' QPs in one batch (Eq. (9)), applies the first hour and steps its part of
the simulator, meters the hour (parameter learning, Eq. (10), when on) and answers a :class:`ShardOutcome` (its
net electricity and its RBC twin's). With the paper's aggregator the messages are O(T) floats a step whatever the
shard's size (and O(buildings) once, when the shares change); an aggregator that reads per-building fields of its
observation makes the coordinator gather them from the shards (``window``, ``soc_fraction``, ``flexibility``,
``problem``), which costs O(buildings) a step.

A shard may carry S scenarios (copies of its buildings with their own tanks and commands): the evolution
strategy's perturbations are evaluated that way, all in the same QP batch.

Sums across buildings (the reports, the district's net electricity) are exact: each building's value is
rounded to a multiple of 2^-24 (about 6e-8 of its unit) and the multiples are added as integers, so that the
results do not depend on how the buildings are split into shards or in what order the shards answer: every
backend and every shard count gives bit-identical results.

Forecasts are the oracle (the expanded future hours, clamped at the data's end, as ``OracleForecaster``). The
buildings start from their true parameters, or from the truth perturbed by the coordinator, and learn them by
prediction error when ``ScaleConfig.learn_parameters`` is on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from tclflex.control.building import ESTIMATORS, BuildingControllers, ControllerConfig, check_early_fits
from tclflex.control.parameters import AdagradConfig, ModelParameters
from tclflex.control.problem import DEFAULT_EPS, Status, TrackingProblem
from tclflex.core.config import check_choice
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.scale.synth import HourlyPhysics, SyntheticDistrict
from tclflex.sim import HourPhysics, step_physics
from tclflex.sim.policies import rbc_actions


@dataclass(frozen=True)
class ScaleConfig:
    """The control scheme at scale.

    Attributes:
        horizon_h: T, the QP's horizon and the filter's half-width.
        apportion: ``fixed`` (the paper's Phi) or ``flexibility`` (Phi weighted each hour by what each
            building's tanks can still absorb or shed, as ``RunConfig.apportion``).
        qp_eps: the QP's regulariser.
        qp_solver: the registered QP solver.
        learn_parameters: the buildings learn kappa by prediction error (Eq. (10)) from what they meter.
        parameter_spread: their initial kappa is the truth times Uniform(1 - spread, 1 + spread), drawn by the
            coordinator from the run's seed (0: the truth).
        pem_learning_rate: Adagrad's step for kappa.
        parameter_estimator: ``adagrad`` (the paper's) or ``least-squares`` (Eq. (8) fitted to each day's hours,
            as ``BuildingsConfig.parameter_estimator``).
        early_parameter_fits: with ``least-squares``, also fitted at each hour's end of the first day
            (``BuildingsConfig.early_parameter_fits``).
    """

    horizon_h: int = 12
    apportion: str = "fixed"
    qp_eps: float = DEFAULT_EPS
    qp_solver: str = "active-set"
    learn_parameters: bool = False
    parameter_spread: float = 0.0
    pem_learning_rate: float = AdagradConfig().learning_rate
    parameter_estimator: str = "adagrad"
    early_parameter_fits: bool = False

    def __post_init__(self) -> None:
        check_choice("parameter_estimator", self.parameter_estimator, ESTIMATORS)
        check_early_fits("", self.early_parameter_fits, self.parameter_estimator)
        if self.horizon_h < 1:
            raise ConfigError(f"horizon_h must be at least 1, got {self.horizon_h}")
        if self.apportion not in ("fixed", "flexibility"):
            raise ConfigError(f"apportion must be 'fixed' or 'flexibility', got {self.apportion!r}")
        if not 0 <= self.parameter_spread < 1:
            raise ConfigError(f"parameter_spread must be in [0, 1), got {self.parameter_spread}")
        if not (np.isfinite(self.pem_learning_rate) and self.pem_learning_rate > 0):
            raise ConfigError(f"pem_learning_rate must be a positive number, got {self.pem_learning_rate}")


@dataclass(frozen=True)
class ShardReport:
    """Up, each hour t, as exact fixed-point sums (``fixed_sum``): the shard's no-storage net demand summed over
    its buildings for the hours t-T .. t+2T-1 (3T values; the future ones are its forecast), and, when the
    shard holds shares and the run apportions by flexibility, (S, 2) the sums over its buildings of
    Phi_i x the electricity each can still add / shed this hour."""

    idle_net_fixed: NDArray[np.int64]
    flexibility_fixed: NDArray[np.int64] | None
    seconds: float


@dataclass(frozen=True)
class ShardCommand:
    """Down, each hour: either (S, T) the district's shift DeltaP (the shard applies its shares, Eq. (1c)) with,
    for apportioning by flexibility, (S, 2) the district's sums of Phi x flexibility (up, down); or (S, n, T)
    the requests of the shard's buildings, planned one by one by the aggregator."""

    shift_kwh: FloatArray | None = None
    flexibility_total: FloatArray | None = None
    requests_kwh: FloatArray | None = None


@dataclass(frozen=True)
class ShardOutcome:
    """Up, after the hour: (S,) the shard's net electricity per scenario and (1,) its RBC net electricity, as
    exact fixed-point sums; counts of tank-hours clipped by the physics and of QPs not solved to optimality;
    seconds spent per part."""

    net_fixed: NDArray[np.int64]
    rbc_net_fixed: NDArray[np.int64]
    clipped_tank_hours: int
    qp_not_optimal: int
    seconds: dict[str, float]


#: Sums across buildings are of multiples of 2^-SUM_BITS, added as int64.
SUM_BITS = 24
_SUM_LIMIT = 2.0**62


def fixed_sum(values: FloatArray, axis: int = -1) -> NDArray[np.int64]:
    """Sum over ``axis`` of the values rounded to multiples of 2^-SUM_BITS, as an exact int64 multiple."""
    scaled = np.rint(np.asarray(values, dtype=np.float64) * 2.0**SUM_BITS)
    if not np.isfinite(scaled).all() or np.abs(scaled).sum() >= _SUM_LIMIT:
        raise ConfigError("a sum across buildings is not finite or too large for the exact fixed-point sums")
    return np.asarray(scaled.astype(np.int64).sum(axis=axis), dtype=np.int64)


def from_fixed(total: NDArray[np.int64]) -> FloatArray:
    """The float value of a fixed-point sum."""
    return np.asarray(total, dtype=np.float64) / 2.0**SUM_BITS


def true_parameters(part: SyntheticDistrict) -> ModelParameters:
    """kappa of the synthetic buildings as the simulator knows it (control/parameters.py's order)."""
    a = part.attributes
    return ModelParameters(
        np.column_stack([a[:, 0], a[:, 1], part.capacity_kwh[:, 0], a[:, 3], a[:, 2], part.capacity_kwh[:, 1], a[:, 4]])
    )


class Shard:
    """Some buildings of a synthetic district (see the module docstring); pure computation, no I/O."""

    def __init__(self, part: SyntheticDistrict, config: ScaleConfig, n_classes: int) -> None:
        self.part = part
        self.config = config
        self.classes = np.asarray(part.base_index, dtype=np.int64)
        if self.classes.size and self.classes.max() >= n_classes:
            raise ConfigError(f"a building's class {self.classes.max()} is out of the {n_classes} classes")
        self.n_classes = n_classes
        self._keep = 1 - part.loss_per_h
        self._n_scenarios = 0
        self._start = 0
        self._soc = np.zeros((0, part.n_buildings, 2))
        self._rbc_soc = np.zeros((1, part.n_buildings, 2))
        self._controllers: BuildingControllers | None = None
        self._hour: int | None = None
        self._physics_now: HourPhysics | None = None
        self._forecast: tuple[FloatArray, FloatArray] | None = None
        self._flex: FloatArray | None = None
        self._share: FloatArray | None = None  # (S, n) the buildings' Phi, as last sent
        self._hourly: dict[int, HourlyPhysics] = {}  # one hour's arrays, (N, ...)
        self._idle_sums: dict[int, int] = {}  # one hour's summed no-storage net demand, fixed point
        self._idle: dict[int, FloatArray] = {}  # one hour's no-storage net demand per building

    def layout(self) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]:
        """(n,) the shard's buildings' classes, (n,) their training shares s_i, and (H,) the data's hour of the
        day of each hour (1..24)."""
        return self.classes, np.asarray(self.part.share_weight, dtype=np.float64), np.asarray(self.part.base.hour)

    def true_parameters(self) -> FloatArray:
        """(n, 7) the buildings' true kappa."""
        return true_parameters(self.part).values

    def begin(self, start_hour: int, n_scenarios: int, initial_kappa: FloatArray | None = None) -> int:
        """Empty tanks at ``start_hour`` for S scenarios (each with the RBC's twin), the controllers started at
        ``initial_kappa`` (S x n, 7) or the truth; returns the buildings."""
        if n_scenarios < 1:
            raise ConfigError(f"a shard needs at least one scenario, got {n_scenarios}")
        p = self.part
        s = n_scenarios
        self._n_scenarios, self._start = s, start_hour
        self._soc = np.zeros((s, p.n_buildings, 2))
        self._rbc_soc = np.zeros((1, p.n_buildings, 2))
        kappa = np.tile(true_parameters(p).values, (s, 1)) if initial_kappa is None else np.asarray(initial_kappa)
        if kappa.shape != (s * p.n_buildings, 7):
            raise ConfigError(f"initial kappa of shape {kappa.shape}, expected {(s * p.n_buildings, 7)}")
        cfg = self.config
        self._controllers = BuildingControllers(
            rated_power_kw=np.tile(p.nominal_power_kw, (s, 1)),
            has_tank=np.tile(p.has_tank, (s, 1)),
            initial_parameters=ModelParameters(kappa),
            config=ControllerConfig(
                horizon_h=cfg.horizon_h, eps=cfg.qp_eps, solver=cfg.qp_solver, learn=cfg.learn_parameters,
                adagrad=AdagradConfig(learning_rate=cfg.pem_learning_rate), estimator=cfg.parameter_estimator,
                early_fits=cfg.early_parameter_fits,
            ),
        )  # fmt: skip
        self._hour = None
        self._share = None
        self._hourly.clear()
        self._idle_sums.clear()
        self._idle.clear()
        return p.n_buildings

    def report(self, hour: int) -> ShardReport:
        """The hour's message up (see :class:`ShardReport`)."""
        c0 = time.perf_counter()
        t_h = self.config.horizon_h
        p = self.part
        self._expand_window(hour)
        hourly = [self._hourly[h] for h in range(hour, hour + t_h)]
        now = hourly[0]
        self._physics_now = HourPhysics(
            thermal_load_kwh=now.thermal_load_kwh,
            max_supply_kwh=now.max_supply_kwh,
            efficiency=now.efficiency,
            capacity_kwh=p.capacity_kwh,
            loss_per_h=p.loss_per_h,
            non_shiftable_kwh=now.non_shiftable_kwh,
            pv_kwh=now.pv_kwh,
            has_tank=p.has_tank,
        )
        self._forecast = (
            np.stack([x.thermal_load_kwh for x in hourly], axis=1),  # (N, T, 2)
            np.stack([x.outdoor_temperature_c for x in hourly], axis=1),  # (N, T)
        )
        self._flex = self._flexibility() if self.config.apportion == "flexibility" else None
        self._hour = hour
        idle = np.array([self._idle_sums[h] for h in range(hour - t_h, hour + 2 * t_h)], dtype=np.int64)
        return ShardReport(idle, self._flexibility_sums(), time.perf_counter() - c0)

    def _flexibility_sums(self) -> NDArray[np.int64] | None:
        """(S, 2) fixed-point sums over the shard's buildings of Phi_i x clip(flexibility_i, 0) (up, down)."""
        if self._flex is None or self._share is None:
            return None
        weighted = self._share[:, :, None] * np.clip(self._flex, 0.0, None)  # (S, n, 2)
        return fixed_sum(weighted, axis=1)

    def set_share(self, share: FloatArray) -> NDArray[np.int64] | None:
        """Keep (S, n) the buildings' shares Phi; returns the flexibility sums under them (as the report's)."""
        share = np.asarray(share, dtype=np.float64)
        if share.shape != (self._n_scenarios, self.part.n_buildings):
            raise ConfigError(f"shares of shape {share.shape}, expected {(self._n_scenarios, self.part.n_buildings)}")
        self._share = share
        return self._flexibility_sums()

    def _expand_window(self, hour: int) -> None:
        """Expand the hours of the window t-T .. t+2T-1 not expanded yet (one a step in a run): each hour's
        physics is kept while it is in t .. t+2T-1 (the QPs' horizon comes from it), its no-storage net
        demand (per building, and summed) while it is in the window."""
        t_h = self.config.horizon_h
        for h in [h for h in self._hourly if h < hour]:
            del self._hourly[h]
        for h in [h for h in self._idle_sums if h < hour - t_h]:
            del self._idle_sums[h]
            self._idle.pop(h, None)
        missing = [h for h in range(hour - t_h, hour + 2 * t_h) if h not in self._idle_sums or (
            h >= hour and h not in self._hourly)]  # fmt: skip
        if not missing:
            return
        physics = self.part.physics(np.array(missing, dtype=np.int64))
        sums = fixed_sum(physics.idle_net_kwh, axis=1)
        for m, h in enumerate(missing):
            self._idle_sums[h] = int(sums[m])
            self._idle[h] = physics.idle_net_kwh[m]
            if h >= hour:
                self._hourly[h] = HourlyPhysics(*(getattr(physics, f.name)[m] for f in fields(HourlyPhysics)))

    def _flexibility(self) -> FloatArray:
        """(S, N, 2): the electricity each building can add now by charging, shed now by discharging (as
        ``LocalBuildings``' flexibility)."""
        now = self._physics_now
        assert now is not None
        cap = self.part.capacity_kwh
        stored = self._soc * self._keep[None]
        headroom = np.maximum(now.max_supply_kwh - now.thermal_load_kwh, 0.0)
        room = np.minimum(cap[None] - stored, headroom[None])
        shed = np.minimum(stored, now.thermal_load_kwh[None])
        both = np.stack([room, shed], -1) / now.efficiency[None, :, :, None]  # (S, N, 2 tanks, 2 directions)
        return np.asarray(np.where(self.part.has_tank[None, :, :, None], both, 0.0).sum(axis=2))

    # What an aggregator that plans building by building reads; the coordinator gathers it on demand.

    def window(self, start_known: int) -> tuple[FloatArray, FloatArray]:
        """(n, T) the buildings' no-storage net demand of t-T .. t-1 (NaN before ``start_known``) and (n, 2T)
        their forecasts for t .. t+2T-1, t the hour reported last."""
        assert self._hour is not None
        t, t_h = self._hour, self.config.horizon_h
        past = np.stack([self._idle[h] if h >= start_known else np.full(self.part.n_buildings, np.nan)
                         for h in range(t - t_h, t)], axis=1)  # fmt: skip
        future = np.stack([self._idle[h] for h in range(t, t + 2 * t_h)], axis=1)
        return past, future

    def soc_fraction(self) -> FloatArray:
        """(S, n, 2) the tanks' state of charge now."""
        return np.asarray(self._soc / self.part.capacity_kwh[None])

    def flexibility(self) -> FloatArray:
        """(S, n, 2) what each building can add / shed now."""
        return self._flexibility() if self._flex is None else self._flex

    def net_forecast(self, hours: int) -> FloatArray:
        """(n, h) the buildings' no-storage net demand over the next h hours (the oracle, clamped at the end)."""
        assert self._hour is not None
        index = np.minimum(np.arange(self._hour, self._hour + hours), self.part.n_hours - 1)
        return np.asarray(self.part.physics(index).idle_net_kwh.T)

    def problem(self, hours: int) -> TrackingProblem:
        """The buildings' virtual batteries over the next h hours (``BuildingControllers.problem``), S x n rows."""
        assert self._hour is not None and self._controllers is not None
        index = np.minimum(np.arange(self._hour, self._hour + hours), self.part.n_hours - 1)
        physics = self.part.physics(index)
        s = self._n_scenarios
        loads = np.tile(np.swapaxes(physics.thermal_load_kwh, 0, 1), (s, 1, 1))  # (S x n, h, 2)
        t_out = np.tile(physics.outdoor_temperature_c.T, (s, 1))
        n = self._controllers.n_buildings
        return self._controllers.problem(self.soc_fraction().reshape(n, 2), np.zeros((n, hours)), loads, t_out)

    def rbc_training_net(self, chunk_h: int = 168) -> NDArray[np.int64]:
        """The RBC's net electricity over the odd (training) months, concatenated, from empty tanks: (M,) fixed-point
        sums over the shard's buildings (the ``mpc`` aggregator's cost reference, as ``training_district``'s RBC
        for a zone). Independent of the run; expanded ``chunk_h`` hours at a time."""
        p = self.part
        hours = np.flatnonzero(np.asarray(p.base.month) % 2 == 1).astype(np.int64)
        soc = np.zeros((1, p.n_buildings, 2))
        out = np.zeros(hours.size, dtype=np.int64)
        for first in range(0, hours.size, chunk_h):
            index = hours[first : first + chunk_h]
            physics = p.physics(index)
            actions = rbc_actions(np.asarray(p.base.hour)[index], p.n_buildings)
            for m in range(index.size):
                now = HourPhysics(
                    thermal_load_kwh=physics.thermal_load_kwh[m], max_supply_kwh=physics.max_supply_kwh[m],
                    efficiency=physics.efficiency[m], capacity_kwh=p.capacity_kwh, loss_per_h=p.loss_per_h,
                    non_shiftable_kwh=physics.non_shiftable_kwh[m], pv_kwh=physics.pv_kwh[m], has_tank=p.has_tank,
                )  # fmt: skip
                result = step_physics(now, soc, actions[m : m + 1])
                soc = result.soc_kwh
                out[first + m] = fixed_sum(result.building_net_kwh, axis=1)[0]
        return out

    def parameters(self) -> FloatArray:
        """(S x n, 7) the controllers' current kappa."""
        assert self._controllers is not None
        return self._controllers.parameters.values

    def requests(self, command: ShardCommand) -> FloatArray:
        """(S, n, T) each building's request DeltaP^(i) (Eq. (1c), or the flexibility-weighted shares)."""
        if command.requests_kwh is not None:
            return np.asarray(command.requests_kwh)
        if command.shift_kwh is None or self._share is None:
            raise ConfigError("a command needs the shift and shares sent before it, or the requests")
        phi = self._share
        delta = command.shift_kwh[:, None, :]  # (S, 1, T)
        if command.flexibility_total is None:
            return np.asarray(phi[:, :, None] * delta)  # (1c)
        assert self._flex is not None
        shares = []
        for k in range(2):
            total = command.flexibility_total[:, k : k + 1]  # (S, 1)
            weighted = phi * np.clip(self._flex[:, :, k], 0.0, None)
            shares.append(np.where(total > 0, weighted / np.where(total > 0, total, 1.0), phi))
        share = np.where(delta >= 0, shares[0][:, :, None], shares[1][:, :, None])
        return np.asarray(share * delta)

    def act(self, hour: int, command: ShardCommand) -> ShardOutcome:
        """Follow the command for the hour reported last: QPs, actions, one simulated hour (and the RBC's), and
        the buildings' metering."""
        if self._hour != hour or self._controllers is None or self._physics_now is None or self._forecast is None:
            raise ConfigError(f"act({hour}) must follow report({hour}) after begin()")
        s, n = self._n_scenarios, self.part.n_buildings
        c0 = time.perf_counter()
        request = self.requests(command).reshape(s * n, -1)
        loads, t_out = self._forecast
        cap = self.part.capacity_kwh
        c1 = time.perf_counter()
        soc_before = (self._soc / cap[None]).reshape(s * n, 2)
        plan = self._controllers.plan(soc_before, request, np.tile(loads, (s, 1, 1)), np.tile(t_out, (s, 1)))
        c2 = time.perf_counter()
        now = self._physics_now
        result = step_physics(now, self._soc, plan.actions.reshape(s, n, 2))
        self._soc = result.soc_kwh
        rbc = step_physics(now, self._rbc_soc, rbc_actions(self.part.base.hour[[hour]], n))
        self._rbc_soc = rbc.soc_kwh
        c3 = time.perf_counter()
        if self.config.learn_parameters:
            self._controllers.record(
                hour,
                result.device_electricity_kwh.reshape(s * n, 2),
                np.tile(now.thermal_load_kwh, (s, 1)),
                np.tile(t_out[:, 0], s),
                soc_before,
                (self._soc / cap[None]).reshape(s * n, 2),
            )
        c4 = time.perf_counter()
        self._hour = None
        return ShardOutcome(
            net_fixed=fixed_sum(result.building_net_kwh, axis=1),
            rbc_net_fixed=fixed_sum(rbc.building_net_kwh, axis=1),
            clipped_tank_hours=int(result.clipped.sum()),
            qp_not_optimal=int((plan.status != Status.OPTIMAL).sum()),
            seconds={"requests": c1 - c0, "qp": c2 - c1, "simulator": c3 - c2, "learning": c4 - c3},
        )

    def peak_memory_bytes(self) -> int:
        return peak_memory_bytes()


def peak_memory_bytes() -> int:
    """This process's peak resident memory (VmHWM), or 0 where /proc is not there."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0
