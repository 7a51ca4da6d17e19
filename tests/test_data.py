"""Bundled data and the loader of a user's district folder, with every bad input named precisely."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from helpers import edit_cell, extract_zone
from tclflex.core.errors import DataError
from tclflex.data import load_folder, load_zone, schema


def test_bundled_zones_are_small_and_licensed() -> None:
    zones = resources.files("tclflex.data").joinpath("zones")
    total = sum(zones.joinpath(f"zone_{z}.tar.xz").read_bytes().__len__() for z in (1, 2, 3, 4))
    assert total <= 8_000_000
    assert "MIT License" in zones.joinpath("LICENSE-CityLearn-data.txt").read_text()


@pytest.mark.parametrize("zone", [1, 2, 3, 4])
def test_bundled_zone_shape(zone: int) -> None:
    data = load_zone(zone)
    assert (data.n_hours, data.n_buildings) == (8760, 9)
    assert data.weather.shape == (8760, 16)
    assert data.series.shape == (len(schema.BUILDING_SERIES), 8760, 9)
    # one PV profile per zone: every building carries the same per-kW series
    solar = data.building_series(schema.SOLAR_PER_KW)
    assert (solar == solar[:, :1]).all() and solar.max() > 0
    assert data.month[0] == 1 and data.month[-1] == 12 and set(data.hour) == set(range(1, 25))
    assert not data.series.flags.writeable


def test_folder_loads_like_bundled(tmp_path: Path) -> None:
    folder = extract_zone(2, tmp_path / "my_district")
    data = load_folder(folder)
    bundled = load_zone(2)
    assert data.name == "my_district"
    assert data.buildings == bundled.buildings
    np.testing.assert_array_equal(data.series, bundled.series)
    np.testing.assert_array_equal(data.weather, bundled.weather)


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    return extract_zone(1, tmp_path / "d")


def test_missing_file(folder: Path) -> None:
    (folder / "Building_4.csv").unlink()
    with pytest.raises(DataError, match=r"Building_4\.csv: file not found"):
        load_folder(folder)


def test_missing_column(folder: Path) -> None:
    path = folder / "weather.csv"
    path.write_text(path.read_text().replace("Outdoor Relative Humidity [%],", "RH,", 1))
    with pytest.raises(DataError, match=r"weather\.csv: missing column 'Outdoor Relative Humidity \[%\]'"):
        load_folder(folder)


def test_wrong_row_count(folder: Path) -> None:
    path = folder / "Building_2.csv"
    path.write_text("\n".join(path.read_text().splitlines()[:-5]) + "\n")
    with pytest.raises(DataError, match=r"Building_2\.csv: 8755 rows, expected 8760"):
        load_folder(folder)


@pytest.mark.parametrize("value", ["nan", "", "inf"])
def test_nan_or_empty(folder: Path, value: str) -> None:
    edit_cell(folder / "Building_5.csv", 1234, schema.COOLING_LOAD, value)
    with pytest.raises(DataError, match=r"Building_5\.csv: column 'Cooling Load \[kWh\]', row 1234"):
        load_folder(folder)


def test_not_a_number(folder: Path) -> None:
    edit_cell(folder / "weather.csv", 77, schema.OUTDOOR_TEMPERATURE, "warm")
    with pytest.raises(DataError, match=r"weather\.csv: column 'Outdoor Drybulb Temperature \[C\]', row 77: 'warm'"):
        load_folder(folder)


def test_negative_load(folder: Path) -> None:
    edit_cell(folder / "Building_9.csv", 10, schema.DHW_LOAD, "-0.5")
    with pytest.raises(DataError, match=r"Building_9\.csv: column 'DHW Heating \[kWh\]', row 10: -0.5 is negative"):
        load_folder(folder)


def test_negative_capacity(folder: Path) -> None:
    path = folder / "attributes.json"
    attrs = json.loads(path.read_text())
    attrs["Building_3"]["Chilled_Water_Tank"]["capacity"] = -1
    path.write_text(json.dumps(attrs))
    with pytest.raises(DataError, match=r"attributes\.json: Building_3\.Chilled_Water_Tank\.capacity must be >= 0"):
        load_folder(folder)


def test_bad_hour(folder: Path) -> None:
    edit_cell(folder / "Building_1.csv", 3, schema.HOUR, "25")
    with pytest.raises(DataError, match=r"Building_1\.csv: column 'Hour', row 3"):
        load_folder(folder)


def test_not_a_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a folder"):
        load_folder(tmp_path / "nowhere")


def test_bad_zone() -> None:
    with pytest.raises(DataError, match="zone must be one of"):
        load_zone(5)
