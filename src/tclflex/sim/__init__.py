"""The CityLearn 2020 district simulator: device physics, the vectorised core, Gymnasium environments."""

from __future__ import annotations

from tclflex.sim.core import HourPhysics, HourResult, Trajectory, simulate, step, step_physics
from tclflex.sim.district import COOLING, DHW, District, build_district

__all__ = [
    "COOLING",
    "DHW",
    "District",
    "HourPhysics",
    "HourResult",
    "Trajectory",
    "build_district",
    "simulate",
    "step",
    "step_physics",
]
