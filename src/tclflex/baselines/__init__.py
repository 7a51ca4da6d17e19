"""Baseline controllers: no storage, the 2020 rule-based controller (RL baselines come later)."""

from __future__ import annotations

from tclflex.baselines.no_storage import no_storage_actions
from tclflex.baselines.rbc import rbc_actions

__all__ = ["no_storage_actions", "rbc_actions"]
