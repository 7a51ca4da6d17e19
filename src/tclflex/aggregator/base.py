"""What an aggregator is to the closed loop: the small protocol every aggregator implements, and what it is told.

Each hour t of a run the loop hands the aggregator an :class:`HourObservation` (the buildings' past no-storage
net demand and their forecasts, as in the paper; beyond the paper, what their tanks can still absorb or shed and
their virtual batteries over a longer window) and takes back the requests DeltaP^(i) of every building over the
QP's horizon; after the hour it tells the aggregator the metered district load (``record``), and after each day
the day's cost relative to the RBC (``end_of_day``), from which a learning aggregator learns. An aggregator sees
the buildings only through these reports: it never imports the simulator.

Runs may carry S scenarios of the same district at once (the evolution strategy's rollouts): arrays then have a
leading scenario axis.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import TrackingProblem
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray


@dataclass(frozen=True)
class AggregatorContext:
    """What an aggregator knows before a run.

    Attributes:
        n_buildings: B.
        horizon_h: T, the buildings' QP horizon (the requests' length).
        n_hours: N, the hours of the run.
        n_scenarios: S, the scenarios run at once.
        training_net_kwh: (H_train, B) the buildings' no-storage net demand over the training months, or None
            where the buildings are too many to hold it (a sharded district).
        training_share_kwh: (B,) each building's positive no-storage net demand summed over the training months
            (the paper's initial Phi is proportional to it); from ``training_net_kwh`` when not given.
    """

    n_buildings: int
    horizon_h: int
    n_hours: int
    n_scenarios: int
    training_net_kwh: FloatArray | None = None
    training_share_kwh: FloatArray | None = None

    def __post_init__(self) -> None:
        if self.training_share_kwh is None:
            if self.training_net_kwh is None:
                raise ConfigError("an aggregator's context needs training_net_kwh or training_share_kwh")
            share = np.clip(np.asarray(self.training_net_kwh), 0, None).sum(axis=0)
            object.__setattr__(self, "training_share_kwh", share)


Lazy = FloatArray | Callable[[], FloatArray]
"""An array, or a function that computes it when first asked for (what a sharded district gathers on demand)."""


class HourObservation:
    """What the aggregator is told at the start of a run hour.

    Every field is an attribute; those a sharded district has to gather from its shards (the per-building ones)
    are computed when first read, so an aggregator that needs only the district's sums never pays for them.

    Attributes:
        run_hour: i, the hour's index in the run (0..N-1).
        hour: t, the data's hour.
        clock_hour: the hour of the day of t on the data's clock (0..23).
        district_past_net_kwh: (T,) the district's no-storage net demand of hours t-T .. t-1, summed over the
            buildings' reports (NaN before the run).
        district_forecast_net_kwh: (2T,) the sum of their forecasts for hours t .. t+2T-1 (NaN past a
            forecaster's horizon).
        past_net_kwh: (B, T) each building's no-storage net demand of hours t-T .. t-1 (NaN before the run).
        forecast_net_kwh: (B, 2T) their forecasts for hours t .. t+2T-1 (NaN past a forecaster's horizon).
        soc_fraction: (S, B, 2) the tanks' state of charge now (0..1).
        flexibility_kwh: (S, B, 2) for an aggregator that asks for it (``needs_flexibility``): the electricity each
            building can add now by charging (column 0) and shed now by discharging (column 1); else None.
        virtual_batteries: h -> the buildings' virtual batteries over the next h hours from their own models and
            forecasts (``BuildingControllers.problem``; its ``request_kwh`` is zero), one scenario.
        net_forecast_kwh: h -> (B, h) the buildings' no-storage net demand forecasts over the next h hours.
    """

    def __init__(
        self,
        run_hour: int,
        hour: int,
        clock_hour: int,
        *,
        past_net_kwh: Lazy,
        forecast_net_kwh: Lazy,
        soc_fraction: Lazy,
        flexibility_kwh: Lazy | None,
        virtual_batteries: Callable[[int], TrackingProblem],
        net_forecast_kwh: Callable[[int], FloatArray],
        district_past_net_kwh: FloatArray | None = None,
        district_forecast_net_kwh: FloatArray | None = None,
    ) -> None:
        self.run_hour = run_hour
        self.hour = hour
        self.clock_hour = clock_hour
        self._lazy: dict[str, Lazy | None] = {
            "past_net_kwh": past_net_kwh,
            "forecast_net_kwh": forecast_net_kwh,
            "soc_fraction": soc_fraction,
            "flexibility_kwh": flexibility_kwh,
        }
        self.virtual_batteries = virtual_batteries
        self.net_forecast_kwh = net_forecast_kwh
        self._district_past = district_past_net_kwh
        self._district_forecast = district_forecast_net_kwh

    def _get(self, name: str) -> FloatArray | None:
        value = self._lazy[name]
        if callable(value):
            value = value()
            self._lazy[name] = value
        return value

    def _required(self, name: str) -> FloatArray:
        value = self._get(name)
        assert value is not None
        return value

    @property
    def past_net_kwh(self) -> FloatArray:
        return self._required("past_net_kwh")

    @property
    def forecast_net_kwh(self) -> FloatArray:
        return self._required("forecast_net_kwh")

    @property
    def soc_fraction(self) -> FloatArray:
        return self._required("soc_fraction")

    @property
    def flexibility_kwh(self) -> FloatArray | None:
        return self._get("flexibility_kwh")

    @property
    def district_past_net_kwh(self) -> FloatArray:
        if self._district_past is None:
            self._district_past = np.asarray(self.past_net_kwh.sum(axis=0))
        return self._district_past

    @property
    def district_forecast_net_kwh(self) -> FloatArray:
        if self._district_forecast is None:
            self._district_forecast = np.asarray(self.forecast_net_kwh.sum(axis=0))
        return self._district_forecast


class Apportioned(NamedTuple):
    """Requests in the factored form of Eq. (1c): DeltaP^(i)_k = share_i DeltaP_k.

    The building layer multiplies them out (a sharded district sends each shard only the shift and its
    buildings' shares, and only when the shares changed).

    Attributes:
        shift_kwh: (S, T) the district's shift DeltaP over the horizon.
        share: (S, B) each building's share Phi_i (summing to 1 over the buildings).
        by_flexibility: beyond the paper: weight the shares by what each building can still add (a shift up) or
            shed (a shift down) now, ``policy.apportion``'s rule.
    """

    shift_kwh: FloatArray
    share: FloatArray
    by_flexibility: bool = False


Requests = FloatArray | Apportioned
"""What ``Aggregator.plan`` returns: (S, B, T) requests, or the factored form of Eq. (1c)."""


@dataclass(frozen=True)
class DayOutcome:
    """The end of a day of the run.

    Attributes:
        day: the day's index in the run.
        relative_cost: (S,) the day's cost relative to the RBC on that day (the return is its negative).
        parameters: the buildings' current kappa (the controllers' learned models); read on demand (a sharded
            district gathers it from its shards).
    """

    day: int
    relative_cost: FloatArray
    read_parameters: Callable[[], ModelParameters]

    @property
    def parameters(self) -> ModelParameters:
        return self.read_parameters()


@runtime_checkable
class Aggregator(Protocol):
    """Plans the buildings' requests hour by hour and learns from what happened (see the module docstring)."""

    #: Whether ``HourObservation.flexibility_kwh`` should be computed for it.
    needs_flexibility: bool

    def plan(self, observation: HourObservation) -> Requests:
        """(S, B, T) the requests DeltaP^(i) over the horizon [kWh per hour; + = consume more], or the same in the
        factored form of Eq. (1c) (:class:`Apportioned`)."""
        ...

    def record(self, district_net_kwh: FloatArray) -> None:
        """(S,) the metered district net load of the hour just simulated."""
        ...

    def end_of_day(self, outcome: DayOutcome) -> None:
        """The day just ended (learning happens here)."""
        ...


AggregatorFactory = Callable[[AggregatorContext], Aggregator]
"""A user's aggregator: built from the run's context (a class whose ``__init__`` takes it is one)."""
