"""The one configuration loader (``tclflex.core.config``): types, choices, nesting, and the messages."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from tclflex.baselines.rl import RLConfig, rl_config_from_dict
from tclflex.core.config import from_dict
from tclflex.core.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    rate: float = 0.5
    sizes: tuple[int, ...] = (1, 2)


@dataclass(frozen=True)
class Outer:
    name: str = "a"
    count: int = 3
    on: bool = True
    mode: Literal["fast", "slow"] = "fast"
    limit_h: float | None = None
    inner: Inner = field(default_factory=Inner)


def test_values_are_checked_and_converted_by_the_fields_types() -> None:
    got = from_dict(Outer, {"count": 4.0, "inner": {"rate": 1, "sizes": [3, 4]}, "limit_h": None, "mode": "slow"})
    assert got == Outer(count=4, mode="slow", inner=Inner(rate=1.0, sizes=(3, 4)))
    assert isinstance(got.count, int) and isinstance(got.inner.rate, float)
    assert from_dict(Outer, {}) == Outer()
    cases = {
        "count must be an integer, got 2.5": {"count": 2.5},
        "count must be a number, got True": {"count": True},
        "on must be true or false, got 1": {"on": 1},
        "name must be text, got 3": {"name": 3},
        "mode must be one of 'fast', 'slow'; got 'medium'": {"mode": "medium"},
        r"inner.sizes\[1\] must be a number, got 'x'": {"inner": {"sizes": [1, "x"]}},
        r"unknown configuration key 'inner.size' \(the keys of \[inner\]: rate, sizes\)": {"inner": {"size": 1}},
        "inner must be a table of keys": {"inner": 3},
    }
    for message, values in cases.items():
        with pytest.raises(ConfigError, match=message):
            from_dict(Outer, values)


def test_the_rl_configuration_reads_back_through_the_same_loader() -> None:
    values = RLConfig().to_dict()
    values["td3"]["net_arch"] = list(values["td3"]["net_arch"])  # as JSON gives it back
    assert rl_config_from_dict(values) == RLConfig()
    with pytest.raises(ConfigError, match=r"td3.learning_rate must be a number"):
        rl_config_from_dict({"td3": {"learning_rate": "fast"}})
