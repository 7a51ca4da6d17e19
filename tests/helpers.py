"""Helpers for tests that need a district folder of the ``--data DIR`` layout."""

from __future__ import annotations

import tarfile
from importlib import resources
from pathlib import Path

import numpy as np

from tclflex.data import DistrictData
from tclflex.data.district_data import make_district_data


def extract_zone(zone: int, folder: Path) -> Path:
    """Unpack a bundled zone into ``folder`` (the same files a user's district folder holds)."""
    folder.mkdir(parents=True, exist_ok=True)
    archive = resources.files("tclflex.data").joinpath("zones", f"zone_{zone}.tar.xz")
    with resources.as_file(archive) as path, tarfile.open(path, "r:xz") as tar:
        tar.extractall(folder, filter="data")
    return folder


def edit_cell(path: Path, row: int, column: str, value: str) -> None:
    """Set the cell at 1-based data ``row`` of ``column`` in a CSV written without quoting."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def changed_after(data: DistrictData, t: int, rng: np.random.Generator) -> DistrictData:
    """The same district with every row after t replaced by noise (weather forecasts included)."""
    weather = data.weather.copy()
    weather[t + 1 :] = rng.uniform(-50, 50, weather[t + 1 :].shape)
    series = data.series.copy()
    series[:, t + 1 :] = rng.uniform(0, 100, series[:, t + 1 :].shape)
    return make_district_data(
        name=data.name, buildings=data.buildings, month=data.month, hour=data.hour, day_type=data.day_type,
        daylight_savings=data.daylight_savings, weather=weather, series=series,
    )  # fmt: skip
