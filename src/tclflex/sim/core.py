"""The pure numerical core of the 2020 dynamics: S independent copies of a district stepped together.

One hour of one building, for each tank (the 2020 CityLearn release; cooling shown, hot water the same with the heater):

1. headroom = P_nom * eff(t) - Load(t)
2. requested E = action * capacity, clipped to [-Load(t), headroom]
3. soc0 = soc * (1 - loss); soc = soc0 + E if E >= 0 else max(0, soc0 + E); soc = min(soc, capacity)
4. balance = soc - soc0; supply = max(0, Load(t) + balance); electricity = supply / eff(t)

Building net electricity = cooling + DHW electricity + non-shiftable load - PV; the district's is the sum.
Every array is indexed by the absolute hour of the district's data (no COP misalignment for periods that
do not start at hour 0, unlike the release). The loop is compiled with numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ActionsError
from tclflex.core.types import FloatArray
from tclflex.sim.district import District

#: A tank action counts as clipped when the energy delivered differs from action * capacity by more than this.
CLIP_TOLERANCE_KWH = 1e-9


@numba.njit(cache=True, nogil=True)
def _advance(
    thermal_load: FloatArray,  # (H, B, K)
    max_supply: FloatArray,  # (H, B, K)
    efficiency: FloatArray,  # (H, B, K)
    capacity: FloatArray,  # (B, K)
    loss: FloatArray,  # (B, K)
    non_shiftable: FloatArray,  # (H, B)
    pv: FloatArray,  # (H, B)
    actions: FloatArray,  # (S, N, B, K)
    start: int,
    soc: FloatArray,  # (S, B, K), updated in place
    district_net: FloatArray,  # (S, N) out
    clipped_hours: NDArray[np.int64],  # (S, B, K) accumulated
    soc_trace: FloatArray,  # (S, N, B, K) out, or size 0
    electricity_trace: FloatArray,  # (S, N, B, K) out, or size 0
    building_net_trace: FloatArray,  # (S, N, B) out, or size 0
) -> None:
    n_scen, n_steps, n_build, n_tank = actions.shape
    record = soc_trace.size > 0
    for s in range(n_scen):
        for n in range(n_steps):
            t = start + n
            total = 0.0
            for b in range(n_build):
                device_electricity = 0.0
                for k in range(n_tank):
                    load = thermal_load[t, b, k]
                    cap = capacity[b, k]
                    requested = actions[s, n, b, k] * cap
                    energy = max(-load, min(max_supply[t, b, k] - load, requested))
                    soc_init = soc[s, b, k] * (1.0 - loss[b, k])
                    # CityLearn 2020 floors the charge at 0 only when discharging; soc_init >= 0, so flooring
                    # always is the same number
                    new_soc = min(max(0.0, soc_init + energy), cap)
                    balance = new_soc - soc_init
                    electricity = max(0.0, balance + load) / efficiency[t, b, k]
                    if abs(balance - requested) > CLIP_TOLERANCE_KWH:
                        clipped_hours[s, b, k] += 1
                    soc[s, b, k] = new_soc
                    device_electricity += electricity
                    if record:
                        soc_trace[s, n, b, k] = new_soc
                        electricity_trace[s, n, b, k] = electricity
                net = device_electricity + non_shiftable[t, b] - pv[t, b]
                if record:
                    building_net_trace[s, n, b] = net
                total += net
            district_net[s, n] = total


def _physics(
    district: District,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The district arrays the compiled loop reads, in its argument order."""
    return (
        district.thermal_load_kwh,
        district.max_supply_kwh,
        district.efficiency,
        district.capacity_kwh,
        district.loss_per_h,
        district.non_shiftable_kwh,
        district.pv_kwh,
    )


@dataclass(frozen=True)
class Trajectory:
    """What S scenarios did over N simulated hours, from hour ``start`` of the district's data.

    Attributes:
        start: absolute hour of the first simulated hour.
        district_net_kwh: (S, N) district net electricity e(t), on which every cost is computed.
        final_soc_kwh: (S, B, 2) tank energy after the last hour.
        clipped_hours: (S, B, 2) hours in which the physics delivered other than action * capacity (0 for a
            tank that does not exist).
        soc_kwh: (S, N, B, 2) tank energy after each hour (``record=True`` only).
        device_electricity_kwh: (S, N, B, 2) heat-pump and heater electricity (``record=True`` only).
        building_net_kwh: (S, N, B) each building's net electricity (``record=True`` only).
    """

    start: int
    district_net_kwh: FloatArray
    final_soc_kwh: FloatArray
    clipped_hours: NDArray[np.int64]
    soc_kwh: FloatArray | None = None
    device_electricity_kwh: FloatArray | None = None
    building_net_kwh: FloatArray | None = None


def simulate(
    district: District,
    actions: FloatArray,
    start: int = 0,
    initial_soc_kwh: FloatArray | None = None,
    *,
    record: bool = False,
) -> Trajectory:
    """Run S scenarios for N hours from absolute hour ``start``.

    Args:
        district: the district (its devices sized on all of its hours).
        actions: (N, B, 2) or (S, N, B, 2) tank actions, the fraction of each tank's capacity to charge
            (> 0) or discharge (< 0); only the physical clipping applies (the 2020 release). The action of a tank that
            does not exist is ignored (its load is zero, so nothing can flow).
        start: absolute hour of the first step; start + N must not pass the data's last hour.
        initial_soc_kwh: (B, 2) or (S, B, 2) tank energy before the first hour (default empty tanks).
        record: also return the per-hour states of charge, device electricity and building net loads.
    """
    acts = np.asarray(actions, dtype=np.float64)
    if acts.ndim == 3:
        acts = acts[None]
    n_build = district.n_buildings
    if acts.shape[2:] != (n_build, 2):  # so acts.ndim == 4
        raise ActionsError(
            f"actions must have shape (N, {n_build}, 2) or (S, N, {n_build}, 2), got {np.shape(actions)}"
        )
    n_scen, n_steps = acts.shape[:2]
    if not start >= 0 or start + n_steps > district.n_hours:
        raise ActionsError(f"hours {start}..{start + n_steps - 1} are outside the district's {district.n_hours} hours")
    if not np.isfinite(acts).all():
        raise ActionsError("actions contain NaN or infinity")
    acts = np.ascontiguousarray(acts)
    soc = np.zeros((n_scen, n_build, 2))
    if initial_soc_kwh is not None:
        soc[...] = initial_soc_kwh
        if not np.isfinite(soc).all() or (soc < 0).any() or (soc > district.capacity_kwh).any():
            raise ActionsError("initial state of charge must lie in [0, capacity] for every tank")
    shape4 = (n_scen, n_steps, n_build, 2) if record else (0, 0, 0, 0)
    soc_trace = np.zeros(shape4)
    elec_trace = np.zeros(shape4)
    net_trace = np.zeros((n_scen, n_steps, n_build) if record else (0, 0, 0))
    district_net = np.zeros((n_scen, n_steps))
    clipped = np.zeros((n_scen, n_build, 2), dtype=np.int64)
    _advance(
        *_physics(district),
        acts,
        start,
        soc,
        district_net,
        clipped,
        soc_trace,
        elec_trace,
        net_trace,
    )
    return Trajectory(
        start=start,
        district_net_kwh=district_net,
        final_soc_kwh=soc,
        clipped_hours=clipped * district.has_tank,
        soc_kwh=soc_trace if record else None,
        device_electricity_kwh=elec_trace if record else None,
        building_net_kwh=net_trace if record else None,
    )


@dataclass(frozen=True)
class HourResult:
    """One simulated hour of S scenarios (see :func:`step`)."""

    soc_kwh: FloatArray  # (S, B, 2) tank energy after the hour
    device_electricity_kwh: FloatArray  # (S, B, 2)
    building_net_kwh: FloatArray  # (S, B)
    district_net_kwh: FloatArray  # (S,)
    clipped: NDArray[np.bool_]  # (S, B, 2) the physics delivered other than action * capacity (existing tanks)


@dataclass(frozen=True)
class HourPhysics:
    """Everything the dynamics read for one hour of B buildings (the hour's rows of a :class:`District`, or a
    synthetic district's expanded hour), float64.

    Attributes:
        thermal_load_kwh, max_supply_kwh, efficiency: (B, 2) the hour's loads, device limits and efficiencies.
        capacity_kwh, loss_per_h: (B, 2) tank capacities and hourly losses.
        non_shiftable_kwh, pv_kwh: (B,) the hour's equipment electricity and PV generation.
        has_tank: (B, 2) which tanks exist.
    """

    thermal_load_kwh: FloatArray
    max_supply_kwh: FloatArray
    efficiency: FloatArray
    capacity_kwh: FloatArray
    loss_per_h: FloatArray
    non_shiftable_kwh: FloatArray
    pv_kwh: FloatArray
    has_tank: NDArray[np.bool_]


def step_physics(physics: HourPhysics, soc_kwh: FloatArray, actions: FloatArray) -> HourResult:
    """Advance S scenarios by one hour of ``physics``: (S, B, 2) tank energy and actions -> the result.

    The same compiled loop as :func:`simulate`; inputs are trusted (shapes and finiteness are the caller's).
    """
    soc = np.array(soc_kwh, dtype=np.float64, order="C")
    acts = np.ascontiguousarray(np.asarray(actions, dtype=np.float64)[:, None])
    n_scen, _, n_build, n_tank = acts.shape
    district_net = np.zeros((n_scen, 1))
    clipped = np.zeros((n_scen, n_build, n_tank), dtype=np.int64)
    soc_trace = np.zeros((n_scen, 1, n_build, n_tank))
    elec = np.zeros((n_scen, 1, n_build, n_tank))
    net = np.zeros((n_scen, 1, n_build))
    p = physics
    _advance(
        np.ascontiguousarray(p.thermal_load_kwh[None]),
        np.ascontiguousarray(p.max_supply_kwh[None]),
        np.ascontiguousarray(p.efficiency[None]),
        np.ascontiguousarray(p.capacity_kwh),
        np.ascontiguousarray(p.loss_per_h),
        np.ascontiguousarray(p.non_shiftable_kwh[None]),
        np.ascontiguousarray(p.pv_kwh[None]),
        acts,
        0,
        soc,
        district_net,
        clipped,
        soc_trace,
        elec,
        net,
    )
    return HourResult(soc, elec[:, 0], net[:, 0], district_net[:, 0], (clipped > 0) & p.has_tank)


def step(district: District, soc_kwh: FloatArray, actions: FloatArray, hour: int) -> HourResult:
    """Advance S scenarios by one hour: (S, B, 2) tank energy and actions at absolute ``hour`` -> the result.

    The same compiled loop as :func:`simulate`; inputs are trusted (shapes and finiteness are the caller's),
    which is what the Gymnasium environments and controllers stepping hour by hour need.
    """
    d = district
    physics = HourPhysics(
        d.thermal_load_kwh[hour], d.max_supply_kwh[hour], d.efficiency[hour], d.capacity_kwh, d.loss_per_h,
        d.non_shiftable_kwh[hour], d.pv_kwh[hour], d.has_tank,
    )  # fmt: skip
    return step_physics(physics, soc_kwh, actions)
