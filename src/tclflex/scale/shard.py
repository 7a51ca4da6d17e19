"""A shard of the building layer: some buildings' controllers and their simulated physics, behind messages.

The aggregator never sees a building. Each hour t it gets from every shard a :class:`ShardReport` (the shard's
summed no-storage net demand over t-T .. t+2T-1, its forecast part included, and, for the flexibility
apportioning, per-class sums of what its buildings can still absorb or shed) and sends back a
:class:`Command` (the district's shift DeltaP over the horizon and the class weights of Phi); the shard turns
that into each building's request (Eq. (1c)), solves its buildings' QPs in one batch (Eq. (9)), applies the
first hour and steps its part of the simulator, and answers a :class:`ShardOutcome` (its net electricity).
Messages are O(T + classes) floats whatever the shard's size.

Phi is parametrised per class (the base building a synthetic one is made from), so the ES searches 2T+1 taps
and C class weights, not one weight per building:

    Phi_i = w_c(i) s_i / sum_j w_c(j) s_j,   w_c = exp(phi_c)

with s_i the building's positive no-storage net demand over the training months (the paper's initial Phi,
which phi = 0 gives back). A shard may carry S scenarios (copies of its buildings with their own tanks and
commands): the evolution strategy's perturbations are evaluated that way, all in the same QP batch.

Sums across buildings (the reports, the district's net electricity) are exact: each building's value is
rounded to a multiple of 2^-24 (about 6e-8 of its unit) and the multiples are added as integers, so that the
results do not depend on how the buildings are split into shards or in what order the shards answer: every
backend and every shard count gives bit-identical results.

Forecasts are the oracle (the expanded future hours, clamped at the data's end, as ``OracleForecaster``),
and the buildings know their true parameters (no parameter learning at this scale).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from tclflex.control.building import BuildingControllers, ControllerConfig
from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import DEFAULT_EPS, Status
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
    """

    horizon_h: int = 12
    apportion: str = "fixed"
    qp_eps: float = DEFAULT_EPS
    qp_solver: str = "active-set"

    def __post_init__(self) -> None:
        if self.horizon_h < 1:
            raise ConfigError(f"horizon_h must be at least 1, got {self.horizon_h}")
        if self.apportion not in ("fixed", "flexibility"):
            raise ConfigError(f"apportion must be 'fixed' or 'flexibility', got {self.apportion!r}")


@dataclass(frozen=True)
class ShardReport:
    """Up, each hour t, as exact fixed-point sums (``fixed_sum``): the shard's no-storage net demand summed over
    its buildings for the hours t-T .. t+2T-1 (3T values; the future ones are its forecast), and for
    ``flexibility`` the (S, C, 2) sums over its buildings of each class of s_i x the electricity it can still add
    / shed this hour."""

    idle_net_fixed: NDArray[np.int64]
    flexibility_fixed: NDArray[np.int64] | None
    seconds: float


@dataclass(frozen=True)
class Command:
    """Down, each hour: (S, T) the district's shift DeltaP; (S, C) the class weights w; (S,) the normaliser
    sum_j w_c(j) s_j; for ``flexibility`` (S, 2) the normalisers sum_j w_c(j) s_j flex_j (up, down)."""

    shift_kwh: FloatArray
    class_weight: FloatArray
    normaliser: FloatArray
    flexibility_normaliser: FloatArray | None = None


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
        self._hourly: dict[int, HourlyPhysics] = {}  # one hour's arrays, (N, ...)
        self._idle_sums: dict[int, int] = {}  # one hour's summed no-storage net demand, fixed point

    def _class_sums(self, values: FloatArray) -> NDArray[np.int64]:
        """(C,) exact fixed-point sums of (N,) values over the shard's buildings of each class."""
        out = np.zeros(self.n_classes, dtype=np.int64)
        np.add.at(out, self.classes, fixed_sum(values[:, None], axis=1))
        return out

    def class_shares(self) -> NDArray[np.int64]:
        """(C,) sum of s_i over the shard's buildings of each class (fixed point)."""
        return self._class_sums(self.part.share_weight)

    def begin(self, start_hour: int, n_scenarios: int) -> int:
        """Empty tanks at ``start_hour`` for S scenarios (each with the RBC's twin); returns the buildings."""
        if n_scenarios < 1:
            raise ConfigError(f"a shard needs at least one scenario, got {n_scenarios}")
        p = self.part
        s = n_scenarios
        self._n_scenarios, self._start = s, start_hour
        self._soc = np.zeros((s, p.n_buildings, 2))
        self._rbc_soc = np.zeros((1, p.n_buildings, 2))
        kappa = true_parameters(p)
        self._controllers = BuildingControllers(
            rated_power_kw=np.tile(p.nominal_power_kw, (s, 1)),
            has_tank=np.tile(p.has_tank, (s, 1)),
            initial_parameters=ModelParameters(np.tile(kappa.values, (s, 1))),
            config=ControllerConfig(
                horizon_h=self.config.horizon_h, eps=self.config.qp_eps, solver=self.config.qp_solver, learn=False
            ),
        )
        self._hour = None
        self._hourly.clear()
        self._idle_sums.clear()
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
        flex_sums = None
        if self.config.apportion == "flexibility":
            self._flex = self._flexibility()
            weighted = np.clip(self._flex, 0.0, None) * p.share_weight[None, :, None]  # (S, N, 2)
            flex_sums = np.zeros((self._n_scenarios, self.n_classes, 2), dtype=np.int64)
            for k in range(2):
                for s in range(self._n_scenarios):
                    flex_sums[s, :, k] = self._class_sums(weighted[s, :, k])
        self._hour = hour
        idle = np.array([self._idle_sums[h] for h in range(hour - t_h, hour + 2 * t_h)], dtype=np.int64)
        return ShardReport(idle, flex_sums, time.perf_counter() - c0)

    def _expand_window(self, hour: int) -> None:
        """Expand the hours of the window t-T .. t+2T-1 not expanded yet (one a step in a run): each hour's
        physics is kept while it is in t .. t+2T-1 (the QPs' horizon comes from it), its summed no-storage net
        demand while it is in the window."""
        t_h = self.config.horizon_h
        for h in [h for h in self._hourly if h < hour]:
            del self._hourly[h]
        for h in [h for h in self._idle_sums if h < hour - t_h]:
            del self._idle_sums[h]
        missing = [h for h in range(hour - t_h, hour + 2 * t_h) if h not in self._idle_sums or (
            h >= hour and h not in self._hourly)]  # fmt: skip
        if not missing:
            return
        physics = self.part.physics(np.array(missing, dtype=np.int64))
        sums = fixed_sum(physics.idle_net_kwh, axis=1)
        for m, h in enumerate(missing):
            self._idle_sums[h] = int(sums[m])
            if h >= hour:
                self._hourly[h] = HourlyPhysics(*(getattr(physics, f.name)[m] for f in fields(HourlyPhysics)))

    def _flexibility(self) -> FloatArray:
        """(S, N, 2): the electricity each building can add now by charging, shed now by discharging (as
        ``run_scheme``'s flexibility apportioning)."""
        now = self._physics_now
        assert now is not None
        cap = self.part.capacity_kwh
        stored = self._soc * self._keep[None]
        headroom = np.maximum(now.max_supply_kwh - now.thermal_load_kwh, 0.0)
        room = np.minimum(cap[None] - stored, headroom[None])
        shed = np.minimum(stored, now.thermal_load_kwh[None])
        both = np.stack([room, shed], -1) / now.efficiency[None, :, :, None]  # (S, N, 2 tanks, 2 directions)
        return np.asarray(np.where(self.part.has_tank[None, :, :, None], both, 0.0).sum(axis=2))

    def requests(self, command: Command) -> FloatArray:
        """(S, N, T) each building's request DeltaP^(i) (Eq. (1c), or the flexibility-weighted shares)."""
        s_i = self.part.share_weight
        w = command.class_weight[:, self.classes]  # (S, N)
        phi = w * s_i[None, :] / command.normaliser[:, None]
        delta = command.shift_kwh[:, None, :]  # (S, 1, T)
        if self.config.apportion == "fixed":
            return np.asarray(phi[:, :, None] * delta)  # (1c)
        assert self._flex is not None and command.flexibility_normaliser is not None
        shares = []
        for k in range(2):
            total = command.flexibility_normaliser[:, k : k + 1]  # (S, 1)
            weighted = w * s_i[None, :] * np.clip(self._flex[:, :, k], 0.0, None)
            shares.append(np.where(total > 0, weighted / np.where(total > 0, total, 1.0), phi))
        share = np.where(delta >= 0, shares[0][:, :, None], shares[1][:, :, None])
        return np.asarray(share * delta)

    def act(self, hour: int, command: Command) -> ShardOutcome:
        """Follow the command for the hour reported last: QPs, actions, one simulated hour (and the RBC's)."""
        if self._hour != hour or self._controllers is None or self._physics_now is None or self._forecast is None:
            raise ConfigError(f"act({hour}) must follow report({hour}) after begin()")
        s, n = self._n_scenarios, self.part.n_buildings
        c0 = time.perf_counter()
        request = self.requests(command).reshape(s * n, -1)
        loads, t_out = self._forecast
        cap = self.part.capacity_kwh
        c1 = time.perf_counter()
        plan = self._controllers.plan(
            (self._soc / cap[None]).reshape(s * n, 2),
            request,
            np.tile(loads, (s, 1, 1)),
            np.tile(t_out, (s, 1)),
        )
        c2 = time.perf_counter()
        result = step_physics(self._physics_now, self._soc, plan.actions.reshape(s, n, 2))
        self._soc = result.soc_kwh
        rbc = step_physics(self._physics_now, self._rbc_soc, rbc_actions(self.part.base.hour[[hour]], n))
        self._rbc_soc = rbc.soc_kwh
        c3 = time.perf_counter()
        self._hour = None
        return ShardOutcome(
            net_fixed=fixed_sum(result.building_net_kwh, axis=1),
            rbc_net_fixed=fixed_sum(rbc.building_net_kwh, axis=1),
            clipped_tank_hours=int(result.clipped.sum()),
            qp_not_optimal=int((plan.status != Status.OPTIMAL).sum()),
            seconds={"requests": c1 - c0, "qp": c2 - c1, "simulator": c3 - c2},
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
