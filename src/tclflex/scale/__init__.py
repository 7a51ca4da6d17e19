"""Scale: synthetic districts of thousands of buildings, the building layer in shards, parallel backends."""

from __future__ import annotations
