"""The perfect-foresight bound: the district-cost LP over the whole period with the true loads
(``tclflex.aggregator.oracle``), its plan replayed through the simulator and scored against the RBC."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tclflex.aggregator.oracle import OracleError, plan_perfect_foresight
from tclflex.core.types import FloatArray
from tclflex.sim import District, simulate
from tclflex.sim.evaluate import Evaluation, rbc_raw_costs, score_district_net

__all__ = ["OracleError", "OraclePlan", "perfect_foresight"]


@dataclass(frozen=True)
class OraclePlan:
    """The perfect-foresight plan and its true score.

    Attributes:
        evaluation: the replayed actions' score (``tclflex evaluate``'s code).
        actions: (N, B, 2) the plan as actions (fractions of capacity; 0 where a tank does not exist).
        planned_net_kwh: (N,) the district load the LP planned.
        replayed_net_kwh: (N,) the district load the simulator computed for the actions.
        iteration_scores: the true score after each solve of the linearised LP.
        lp_objectives: each solve's LP objective (x 100, the linearised score).
        seconds: wall-clock seconds, all solves.
    """

    evaluation: Evaluation
    actions: FloatArray
    planned_net_kwh: FloatArray
    replayed_net_kwh: FloatArray
    iteration_scores: list[float]
    lp_objectives: list[float]
    seconds: float

    @property
    def replay_gap_kwh(self) -> float:
        """The largest hourly difference between the planned and the replayed district load."""
        return float(np.abs(self.planned_net_kwh - self.replayed_net_kwh).max())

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
    return OraclePlan(
        evaluation=evaluation,
        actions=solution.actions,
        planned_net_kwh=solution.planned_net_kwh,
        replayed_net_kwh=solution.replayed_net_kwh,
        iteration_scores=solution.iteration_scores,
        lp_objectives=solution.lp_objectives,
        seconds=solution.seconds,
    )
