"""Score actions or a baseline policy on a district over a period, normalised by the RBC over the same hours."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from tclflex.core import cost
from tclflex.core.errors import ConfigError
from tclflex.data import DistrictData
from tclflex.data.protocol import default_hours, parse_hours, protocol_data
from tclflex.sim import District, Trajectory, build_district, simulate
from tclflex.sim.policies import no_storage_actions, rbc_actions

PolicyName = Literal["none", "rbc"]
POLICIES: tuple[str, ...] = get_args(PolicyName)


@dataclass(frozen=True)
class Evaluation:
    """The score of one run (the keys of ``tclflex evaluate --json``).

    Attributes:
        zone: the zone number as text, or the data folder's name.
        protocol: ``full-year`` or ``test-split``.
        hours: the number of hours simulated.
        score: the mean of the five ratios to the RBC, times 100 (below 100 beats the RBC).
        metrics: each of the five ratios to the RBC, times 100.
        raw: the un-normalised metrics, the quadratic one included.
    """

    zone: str
    protocol: str
    hours: int
    score: float
    metrics: dict[str, float]
    raw: dict[str, float]

    def to_json(self) -> dict[str, Any]:
        zone: int | str = int(self.zone) if self.zone.isdigit() else self.zone
        return {
            "zone": zone,
            "protocol": self.protocol,
            "hours": self.hours,
            "score": self.score,
            "metrics": dict(self.metrics),
            "raw": dict(self.raw),
        }


def rbc_raw_costs(district: District, hours: slice) -> dict[str, float]:
    """The RBC's un-normalised metrics over ``hours`` of the district (the normalisation of every score)."""
    trajectory = simulate(district, rbc_actions(district.data.hour[hours], district.n_buildings), start=hours.start)
    return {m: float(v[0]) for m, v in cost.raw_costs(trajectory.district_net_kwh).items()}


def score_district_net(
    district_net_kwh: NDArray[np.float64], reference_raw: dict[str, float], *, zone: str, protocol: str
) -> Evaluation:
    """An Evaluation of a (N,) district net load against the reference's (the RBC's) raw metrics."""
    raw = {m: float(v) for m, v in cost.raw_costs(district_net_kwh).items()}
    relative = cost.relative_costs(raw, reference_raw)
    return Evaluation(
        zone=zone,
        protocol=protocol,
        hours=int(np.shape(district_net_kwh)[-1]),
        score=100.0 * float(cost.score(relative)),
        metrics={m: 100.0 * float(relative[m]) for m in cost.SCORE_METRICS},
        raw=raw,
    )


def policy_actions(district: District, policy: str, hours: slice) -> NDArray[np.float64]:
    """(N, B, 2) the actions of a baseline policy over ``hours``."""
    if policy == "none":
        return no_storage_actions(hours.stop - hours.start, district.n_buildings)
    if policy == "rbc":
        return rbc_actions(district.data.hour[hours], district.n_buildings)
    raise ConfigError(f"policy must be one of {POLICIES}, got {policy!r}")


def evaluate_actions(
    district: District, actions: NDArray[np.float64], hours: slice, *, protocol: str, record: bool = False
) -> tuple[Evaluation, Trajectory]:
    """Simulate (N, B, 2) actions over ``hours`` of the district and score them against the RBC."""
    trajectory = simulate(district, actions, start=hours.start, record=record)
    evaluation = score_district_net(
        trajectory.district_net_kwh[0], rbc_raw_costs(district, hours), zone=district.name, protocol=protocol
    )
    return evaluation, trajectory


def protocol_district(data: DistrictData, protocol: str) -> tuple[District, slice]:
    """The district a protocol simulates, autosized on its hours, and the protocol's default period."""
    district = build_district(protocol_data(data, protocol))
    return district, default_hours(district.n_hours)


def protocol_period(data: DistrictData, protocol: str, hours: str | None) -> tuple[District, slice]:
    """``protocol_district``, its period narrowed to ``hours`` (``START:END``, see ``parse_hours``) when given."""
    district, period = protocol_district(data, protocol)
    return district, period if hours is None else parse_hours(hours, district.n_hours)
