"""Load and validate a district: a folder of the ``--data DIR`` layout, or one of the bundled zones.

A district folder holds

* ``attributes.json``: a JSON object keyed by building name, each value in the form of one building of the
  2020 ``attributes.json`` (``File_Name``, ``Solar_Power_Installed(kW)``, ``Heat_Pump``,
  ``Electric_Water_Heater``, ``Chilled_Water_Tank``, ``DHW_Tank``);
* ``weather.csv`` with the 16 columns of ``schema.WEATHER_COLUMNS``;
* one CSV per building, named by its ``File_Name``, with the columns of ``schema.BUILDING_COLUMNS``
  (other columns are ignored).

Every file must have the same number of hourly rows. Any problem raises :class:`~tclflex.core.errors.DataError`
naming the file, and where it applies the column and the row; nothing is returned half-built.
The bundled zones are such folders packed as ``tar.xz`` archives and go through the same code.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import tarfile
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np

from tclflex.core.errors import DataError
from tclflex.core.types import FloatArray
from tclflex.data import schema
from tclflex.data.district_data import BuildingAttributes, DistrictData, make_district_data

ZONES: tuple[int, ...] = (1, 2, 3, 4)


class _Source(Protocol):
    def read_text(self, name: str) -> str: ...

    def label(self, name: str) -> str: ...


class _FolderSource:
    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def read_text(self, name: str) -> str:
        path = self.folder / name
        if not path.is_file():
            raise DataError(f"{path}: file not found")
        try:
            return path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise DataError(f"{path}: cannot be read ({exc})") from exc

    def label(self, name: str) -> str:
        return str(self.folder / name)


class _ArchiveSource:
    def __init__(self, label: str, payload: bytes) -> None:
        self._label = label
        with tarfile.open(fileobj=io.BytesIO(payload), mode="r:xz") as tar:
            self._files: dict[str, bytes] = {}
            for member in tar.getmembers():
                handle = tar.extractfile(member)
                if handle is not None:
                    self._files[member.name] = handle.read()

    def read_text(self, name: str) -> str:
        if name not in self._files:
            raise DataError(f"{self.label(name)}: file not found")
        return self._files[name].decode("utf-8-sig")

    def label(self, name: str) -> str:
        return f"{self._label}:{name}"


def _parse_table(source: _Source, name: str, columns: tuple[str, ...]) -> FloatArray:
    """(rows, len(columns)) float64 of a CSV's named columns; every cell a finite number."""
    text = source.read_text(name)
    label = source.label(name)
    first_line, _, _ = text.partition("\n")
    header = next(csv.reader([first_line]), [])
    header = [h.strip() for h in header]
    missing = [c for c in columns if c not in header]
    if missing:
        raise DataError(f"{label}: missing column {missing[0]!r}")
    idx = [header.index(c) for c in columns]
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, usecols=idx, ndmin=2, dtype=np.float64)
    except ValueError:
        table = _parse_table_slowly(text, label, header, columns, idx)
    bad = ~np.isfinite(table)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise DataError(f"{label}: column {columns[col]!r}, row {row + 1}: {table[row, col]} is not a finite number")
    return table


def _parse_table_slowly(
    text: str, label: str, header: list[str], columns: tuple[str, ...], idx: list[int]
) -> FloatArray:
    """The exact reason the fast parser refused a table, as a DataError (or the table, if none)."""
    rows = list(csv.reader(io.StringIO(text)))[1:]
    out = np.empty((len(rows), len(columns)))
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise DataError(f"{label}: row {r + 1} has {len(row)} cells, the header has {len(header)}")
        for c, i in enumerate(idx):
            cell = row[i].strip()
            try:
                out[r, c] = float(cell)
            except ValueError:
                raise DataError(f"{label}: column {columns[c]!r}, row {r + 1}: {cell!r} is not a number") from None
    return out


def _number(
    label: str,
    path: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DataError(f"{label}: {path} must be a finite number, got {value!r}")
    v = float(value)
    if low is not None and (v < low or (low_open and v == low)):
        raise DataError(f"{label}: {path} must be {'>' if low_open else '>='} {low:g}, got {v:g}")
    if high is not None and (v > high or (high_open and v == high)):
        raise DataError(f"{label}: {path} must be {'<' if high_open else '<='} {high:g}, got {v:g}")
    return v


def _section(label: str, building: str, attrs: Mapping[str, object], key: str) -> Mapping[str, object]:
    value = attrs.get(key)
    if not isinstance(value, dict):
        raise DataError(f"{label}: {building}.{key} is missing or not an object")
    return value


def _nominal(label: str, path: str, value: object) -> float | None:
    if value == "autosize":
        return None
    return _number(label, path, value, low=0.0)


def _field(label: str, path: str, section: Mapping[str, object], key: str) -> object:
    if key not in section:
        raise DataError(f"{label}: {path}.{key} is missing")
    return section[key]


def _parse_attributes(source: _Source) -> tuple[BuildingAttributes, ...]:
    label = source.label(schema.ATTRIBUTES_FILE)
    try:
        raw = json.loads(source.read_text(schema.ATTRIBUTES_FILE))
    except json.JSONDecodeError as exc:
        raise DataError(f"{label}: not valid JSON ({exc})") from exc
    if not isinstance(raw, dict) or not raw:
        raise DataError(f"{label}: must be a non-empty JSON object keyed by building name")
    buildings = []
    for name, attrs in raw.items():
        if not isinstance(attrs, dict):
            raise DataError(f"{label}: {name} must be an object")
        file_name = attrs.get("File_Name")
        if not isinstance(file_name, str) or not file_name.endswith(".csv") or "/" in file_name or "\\" in file_name:
            raise DataError(f"{label}: {name}.File_Name must be a CSV file name in the folder, got {file_name!r}")
        hp = _section(label, name, attrs, "Heat_Pump")
        heater = _section(label, name, attrs, "Electric_Water_Heater")
        cool = _section(label, name, attrs, "Chilled_Water_Tank")
        dhw = _section(label, name, attrs, "DHW_Tank")

        def get(section: Mapping[str, object], sec: str, key: str) -> object:
            return _field(label, f"{name}.{sec}", section, key)  # noqa: B023 - used at once

        buildings.append(
            BuildingAttributes(
                name=name,
                file_name=file_name,
                building_type=int(_number(label, f"{name}.Building_Type", attrs.get("Building_Type", 0))),
                pv_installed_kw=_number(
                    label, f"{name}.Solar_Power_Installed(kW)", attrs.get("Solar_Power_Installed(kW)"), low=0.0
                ),
                heat_pump_nominal_kw=_nominal(
                    label, f"{name}.Heat_Pump.nominal_power", get(hp, "Heat_Pump", "nominal_power")
                ),
                heat_pump_technical_efficiency=_number(
                    label,
                    f"{name}.Heat_Pump.technical_efficiency",
                    get(hp, "Heat_Pump", "technical_efficiency"),
                    low=0.0,
                    low_open=True,
                ),
                heat_pump_t_target_cooling_c=_number(
                    label,
                    f"{name}.Heat_Pump.t_target_cooling",
                    get(hp, "Heat_Pump", "t_target_cooling"),
                    low=-273.15,
                    low_open=True,
                ),
                heater_nominal_kw=_nominal(
                    label,
                    f"{name}.Electric_Water_Heater.nominal_power",
                    get(heater, "Electric_Water_Heater", "nominal_power"),
                ),
                heater_efficiency=_number(
                    label,
                    f"{name}.Electric_Water_Heater.efficiency",
                    get(heater, "Electric_Water_Heater", "efficiency"),
                    low=0.0,
                    low_open=True,
                ),
                cooling_tank_capacity_ratio=_number(
                    label,
                    f"{name}.Chilled_Water_Tank.capacity",
                    get(cool, "Chilled_Water_Tank", "capacity"),
                    low=0.0,
                ),
                cooling_tank_loss_per_h=_number(
                    label,
                    f"{name}.Chilled_Water_Tank.loss_coefficient",
                    get(cool, "Chilled_Water_Tank", "loss_coefficient"),
                    low=0.0,
                    high=1.0,
                    high_open=True,
                ),
                dhw_tank_capacity_ratio=_number(
                    label, f"{name}.DHW_Tank.capacity", get(dhw, "DHW_Tank", "capacity"), low=0.0
                ),
                dhw_tank_loss_per_h=_number(
                    label,
                    f"{name}.DHW_Tank.loss_coefficient",
                    get(dhw, "DHW_Tank", "loss_coefficient"),
                    low=0.0,
                    high=1.0,
                    high_open=True,
                ),
            )
        )
    return tuple(buildings)


def _check_range(label: str, column: str, values: FloatArray, low: int, high: int) -> None:
    bad = (values < low) | (values > high) | (values != np.round(values))
    if bad.any():
        row = int(np.argmax(bad))
        raise DataError(
            f"{label}: column {column!r}, row {row + 1}: {values[row]:g} is not an integer in {low}..{high}"
        )


def _load(source: _Source, name: str) -> DistrictData:
    buildings = _parse_attributes(source)
    weather = _parse_table(source, schema.WEATHER_FILE, schema.WEATHER_COLUMNS)
    n_hours = weather.shape[0]
    if n_hours < 2:
        raise DataError(f"{source.label(schema.WEATHER_FILE)}: {n_hours} rows, at least 2 hours are needed")
    tables: list[FloatArray] = []
    for b in buildings:
        label = source.label(b.file_name)
        table = _parse_table(source, b.file_name, schema.BUILDING_COLUMNS)
        if table.shape[0] != n_hours:
            raise DataError(f"{label}: {table.shape[0]} rows, expected {n_hours} (the rows of {schema.WEATHER_FILE})")
        for c, column in enumerate(schema.BUILDING_COLUMNS):
            if column in schema.NON_NEGATIVE and (table[:, c] < 0).any():
                row = int(np.argmax(table[:, c] < 0))
                raise DataError(f"{label}: column {column!r}, row {row + 1}: {table[row, c]:g} is negative")
        _check_range(label, schema.MONTH, table[:, 0], 1, 12)
        _check_range(label, schema.HOUR, table[:, 1], 1, 24)
        if tables and not np.array_equal(table[:, :2], tables[0][:, :2]):
            row = int(np.argmax((table[:, :2] != tables[0][:, :2]).any(axis=1)))
            raise DataError(
                f"{label}: row {row + 1}: Month/Hour differ from {buildings[0].file_name} (the calendar must agree)"
            )
        tables.append(table)
    first = tables[0]
    n_time = len(schema.TIME_COLUMNS)
    series = np.stack([t[:, n_time:] for t in tables], axis=-1)  # (H, 7, B)
    return make_district_data(
        name=name,
        buildings=buildings,
        month=first[:, 0].astype(np.int64),
        hour=first[:, 1].astype(np.int64),
        day_type=first[:, 2].astype(np.int64),
        daylight_savings=first[:, 3].astype(np.int64),
        weather=weather,
        series=np.moveaxis(series, 1, 0),
    )


def load_folder(folder: str | Path) -> DistrictData:
    """Load a district folder of the ``--data DIR`` layout (see the module docstring)."""
    path = Path(folder)
    if not path.is_dir():
        raise DataError(f"{path}: not a folder")
    return _load(_FolderSource(path), path.resolve().name)


@functools.lru_cache(maxsize=len(ZONES))
def load_zone(zone: int) -> DistrictData:
    """One of the four bundled CityLearn 2020 climate zones (9 buildings, 8,760 hours each)."""
    if zone not in ZONES:
        raise DataError(f"zone must be one of {ZONES}, got {zone!r}")
    name = f"zone_{zone}.tar.xz"
    payload = resources.files("tclflex.data").joinpath("zones", name).read_bytes()
    return _load(_ArchiveSource(name, payload), str(zone))
