"""Shared fixtures; and a run with a skipped test fails (a skip is a missing install step until proven otherwise)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tclflex.data import load_zone
from tclflex.sim import District
from tclflex.sim.evaluate import protocol_district

REFERENCE_DIR = Path(__file__).parent / "reference"
_skipped: list[str] = []


@pytest.fixture(scope="session")
def reference() -> dict[str, Any]:
    return json.loads((REFERENCE_DIR / "reference.json").read_text())


@pytest.fixture(scope="session")
def zone1() -> District:
    return protocol_district(load_zone(1), "full-year")[0]


pytest_plugins = ["pytester"]


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.skipped:
        _skipped.append(report.nodeid)


def pytest_collectreport(report: pytest.CollectReport) -> None:
    """A module skipped while collected (a module-level ``pytest.importorskip`` of a missing package) is a skip."""
    if report.skipped:
        _skipped.append(report.nodeid)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _skipped and exitstatus == 0:
        print(f"\nunexpected skips: {_skipped}")
        session.exitstatus = 1
