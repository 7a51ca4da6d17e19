"""The perfect-foresight bound: the district-cost LP over the whole period with the true loads
(``tclflex.aggregator.oracle``), its plan replayed through the simulator and scored against the RBC."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from tclflex.aggregator.oracle import OracleError, OracleSolution, plan_perfect_foresight
from tclflex.core.types import FloatArray
from tclflex.sim import District, simulate
from tclflex.sim.evaluate import Evaluation, rbc_raw_costs, score_district_net

__all__ = ["OracleError", "OraclePlan", "OracleSolution", "perfect_foresight"]


@dataclass(frozen=True)
class OraclePlan(OracleSolution):
    """The perfect-foresight plan (``OracleSolution``: actions, planned and replayed loads, the solves' scores)
    with its evaluation, the replayed actions' score as ``tclflex evaluate`` computes it."""

    evaluation: Evaluation

    def to_json(self) -> dict[str, Any]:
        """The evaluation (``tclflex evaluate --json`` keys) with the solve's seconds, scores and replay gap."""
        return self.evaluation.to_json() | {
            "seconds": self.seconds,
            "iteration_scores": self.iteration_scores,
            "max_replay_gap_kwh": self.replay_gap_kwh,
        }


def perfect_foresight(
    district: District, hours: slice, *, protocol: str = "full-year", iterations: int = 4
) -> OraclePlan:
    """The perfect-foresight plan over ``hours`` of the district, scored as ``tclflex evaluate`` scores actions."""
    reference = rbc_raw_costs(district, hours)

    def replay(actions: FloatArray) -> FloatArray:
        return np.asarray(simulate(district, actions, start=hours.start).district_net_kwh[0])

    solution = plan_perfect_foresight(district, hours, reference, replay, iterations=iterations)
    evaluation = score_district_net(solution.replayed_net_kwh, reference, zone=district.name, protocol=protocol)
    return OraclePlan(**{f.name: getattr(solution, f.name) for f in fields(solution)}, evaluation=evaluation)
