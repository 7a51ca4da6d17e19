"""tclflex: demand flexibility from thermostatically controlled loads (Chen et al., 2020)."""

from __future__ import annotations

__version__ = "0.1.0"
