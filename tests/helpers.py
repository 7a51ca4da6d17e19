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


def tiny_folder(folder: Path, zone: int = 1, n_buildings: int = 3, days: int = 40, start_day: int = 0) -> Path:
    """A small district folder cut from a bundled zone: its first ``n_buildings`` buildings and ``days`` days
    from ``start_day`` (the same files and columns, fewer rows)."""
    import json

    extract_zone(zone, folder)
    attributes = json.loads((folder / "attributes.json").read_text())
    kept = dict(list(attributes.items())[:n_buildings])
    for name, attrs in attributes.items():
        if name not in kept:
            (folder / attrs["File_Name"]).unlink()
    (folder / "attributes.json").write_text(json.dumps(kept, indent=1))
    rows = slice(1 + 24 * start_day, 1 + 24 * (start_day + days))
    for path in [folder / "weather.csv", *(folder / a["File_Name"] for a in kept.values())]:
        lines = path.read_text().splitlines()
        path.write_text("\n".join([lines[0], *lines[rows]]) + "\n")
    return folder
