"""The closed loop of the paper's distributed control scheme (Algorithm 1) and its configuration.

``online.run_scheme`` runs one online pass; ``tracking`` ties building controllers to the simulator under a
given request source; ``offline_es`` evaluates the evolution strategy's perturbations on the same day;
``config`` holds the typed configuration of a run and its one loader.
"""

from __future__ import annotations

from tclflex.scheme.config import BuildingsConfig, RunConfig, config_from_dict, load_config
from tclflex.scheme.online import SchemeRun, TimeSplit, run_scheme, training_net_demand

__all__ = [
    "BuildingsConfig",
    "RunConfig",
    "SchemeRun",
    "TimeSplit",
    "config_from_dict",
    "load_config",
    "run_scheme",
    "training_net_demand",
]
