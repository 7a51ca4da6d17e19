"""Structural types the layers meet at, so that a layer can take an object of a layer above it without importing
that layer (the aggregator plans over a district's arrays and never imports the simulator)."""

from __future__ import annotations

from typing import Protocol

from tclflex.core.types import BoolArray, FloatArray


class DistrictArrays(Protocol):
    """A district's hourly physics as arrays over H hours and B buildings (``tclflex.sim.District`` is one).

    Tanks are on a last axis of size 2 (cooling, hot water).
    """

    @property
    def name(self) -> str:
        """The zone number as text, or the data folder's name."""
        ...

    @property
    def n_buildings(self) -> int: ...

    @property
    def thermal_load_kwh(self) -> FloatArray:
        """(H, B, 2) cooling and hot-water demand."""
        ...

    @property
    def efficiency(self) -> FloatArray:
        """(H, B, 2) the devices' efficiency [kWh_th / kWh_el]."""
        ...

    @property
    def headroom_kwh(self) -> FloatArray:
        """(H, B, 2) what each device can deliver beyond the hour's load."""
        ...

    @property
    def capacity_kwh(self) -> FloatArray:
        """(B, 2) tank capacities."""
        ...

    @property
    def loss_per_h(self) -> FloatArray:
        """(B, 2) fraction of the stored energy lost each hour."""
        ...

    @property
    def has_tank(self) -> BoolArray:
        """(B, 2) whether each tank exists."""
        ...

    @property
    def non_shiftable_kwh(self) -> FloatArray:
        """(H, B) equipment electricity."""
        ...

    @property
    def pv_kwh(self) -> FloatArray:
        """(H, B) PV generation."""
        ...
