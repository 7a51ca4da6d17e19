"""Baseline controllers: no storage and the 2020 rule-based controller (defined beside the simulator, which
scores against the RBC), TD3 and PPO (``baselines.rl``), and the perfect-foresight bound (``baselines.oracle``)."""

from __future__ import annotations

from tclflex.sim.policies import no_storage_actions, rbc_actions

__all__ = ["no_storage_actions", "rbc_actions"]
