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

from tclflex.control.parameters import ModelParameters
from tclflex.control.problem import TrackingProblem
from tclflex.core.types import FloatArray


@dataclass(frozen=True)
class AggregatorContext:
    """What an aggregator knows before a run.

    Attributes:
        n_buildings: B.
        horizon_h: T, the buildings' QP horizon (the requests' length).
        n_hours: N, the hours of the run.
        n_scenarios: S, the scenarios run at once.
        training_net_kwh: (H_train, B) the buildings' no-storage net demand over the training months.
    """

    n_buildings: int
    horizon_h: int
    n_hours: int
    n_scenarios: int
    training_net_kwh: FloatArray


class HourObservation(NamedTuple):
    """What the aggregator is told at the start of a run hour.

    Attributes:
        run_hour: i, the hour's index in the run (0..N-1).
        hour: t, the data's hour.
        clock_hour: the hour of the day of t on the data's clock (0..23).
        past_net_kwh: (B, T) each building's no-storage net demand of hours t-T .. t-1 (NaN before the run).
        forecast_net_kwh: (B, 2T) their forecasts for hours t .. t+2T-1 (NaN past a forecaster's horizon).
        soc_fraction: (S, B, 2) the tanks' state of charge now (0..1).
        flexibility_kwh: (S, B, 2) for an aggregator that asks for it (``needs_flexibility``): the electricity each
            building can add now by charging (column 0) and shed now by discharging (column 1); else None.
        virtual_batteries: h -> the buildings' virtual batteries over the next h hours from their own models and
            forecasts (``BuildingControllers.problem``; its ``request_kwh`` is zero), one scenario.
        net_forecast_kwh: h -> (B, h) the buildings' no-storage net demand forecasts over the next h hours.
    """

    run_hour: int
    hour: int
    clock_hour: int
    past_net_kwh: FloatArray
    forecast_net_kwh: FloatArray
    soc_fraction: FloatArray
    flexibility_kwh: FloatArray | None
    virtual_batteries: Callable[[int], TrackingProblem]
    net_forecast_kwh: Callable[[int], FloatArray]


@dataclass(frozen=True)
class DayOutcome:
    """The end of a day of the run.

    Attributes:
        day: the day's index in the run.
        relative_cost: (S,) the day's cost relative to the RBC on that day (the return is its negative).
        parameters: the buildings' current kappa (the controllers' learned models).
    """

    day: int
    relative_cost: FloatArray
    parameters: ModelParameters


@runtime_checkable
class Aggregator(Protocol):
    """Plans the buildings' requests hour by hour and learns from what happened (see the module docstring)."""

    #: Whether ``HourObservation.flexibility_kwh`` should be computed for it.
    needs_flexibility: bool

    def plan(self, observation: HourObservation) -> FloatArray:
        """(S, B, T) the requests DeltaP^(i) over the horizon [kWh per hour; + = consume more]."""
        ...

    def record(self, district_net_kwh: FloatArray) -> None:
        """(S,) the metered district net load of the hour just simulated."""
        ...

    def end_of_day(self, outcome: DayOutcome) -> None:
        """The day just ended (learning happens here)."""
        ...


AggregatorFactory = Callable[[AggregatorContext], Aggregator]
"""A user's aggregator: built from the run's context (a class whose ``__init__`` takes it is one)."""
