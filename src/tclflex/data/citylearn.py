"""Import a CityLearn 2.x dataset (a ``schema.json`` and the building and weather CSV files it names) into the
``--data DIR`` layout, for the devices tclflex models.

What maps (CityLearn 2.x reads its CSV files by column position, and so does this import):

* ``energy_simulation`` (per building): month, hour, day type, daylight savings, indoor temperature, unmet
  cooling setpoint difference, indoor humidity, non-shiftable (equipment) load, hot-water demand, cooling demand,
  heating demand, solar generation per kW [W/kW], then optional columns; the heating demand must be zero;
* ``weather``: the four actual values and their 6 / 12 / 24 h predictions, the 2020 order;
* ``cooling_device`` a ``HeatPump`` (``efficiency`` is the technical efficiency, ``target_cooling_temperature``),
  ``dhw_device`` an ``ElectricHeater``; ``nominal_power`` or ``autosize`` (sized by the 2020 rule);
* ``cooling_storage`` / ``dhw_storage`` ``StorageTank``: the capacity in hours of the building's peak demand
  (the 2020 attributes' ratio): an autosized tank's ``safety_factor`` (CityLearn 2.x: capacity = peak demand x
  safety factor), else ``capacity`` [kWh] / the peak demand; ``loss_coefficient`` per hour;
* ``pv``: ``nominal_power`` [kW].

What tclflex does not model stops the import with an error naming it: an electrical storage (battery), a
heating device or heating demand, indoor-temperature dynamics (``LSTMDynamicsBuilding``), electric vehicles and
chargers, power outages, a time step other than an hour, a cooling or hot-water device of another type. With
``drop_unmodelled`` those are left out instead, and ``import.json`` in the output lists every one of them. The
carbon intensity, prices, observations, actions, agent and reward of the schema are not part of the 2020 score
and are not read.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tclflex.core.errors import DataError
from tclflex.core.types import FloatArray
from tclflex.data import schema

#: The building columns of CityLearn 2.x by position, as this layout names them (None: read, then dropped).
ENERGY_SIMULATION_COLUMNS: tuple[str | None, ...] = (
    schema.MONTH, schema.HOUR, schema.DAY_TYPE, schema.DAYLIGHT_SAVINGS, schema.INDOOR_TEMPERATURE,
    schema.UNMET_SETPOINT, schema.INDOOR_HUMIDITY, schema.NON_SHIFTABLE, schema.DHW_LOAD, schema.COOLING_LOAD,
    None, schema.SOLAR_PER_KW,
)  # fmt: skip
HEATING_COLUMN = 10
POWER_OUTAGE_COLUMN = 14  # CityLearn 2.x's optional columns: occupant count, set point, power outage
#: Building keys of the schema whose devices tclflex does not model.
UNMODELLED_KEYS: dict[str, str] = {
    "electrical_storage": "an electrical storage (battery)",
    "heating_device": "a heating device",
    "heating_storage": "a heating storage",
    "chargers": "electric-vehicle chargers",
    "electric_vehicles": "electric vehicles",
    "electric_vehicle_storage": "electric vehicles",
    "washing_machines": "washing machines",
    "dynamics": "indoor-temperature dynamics",
}
IMPORT_FILE = "import.json"


@dataclass
class ImportReport:
    """What an import wrote and left out: ``dropped`` (unmodelled parts, only with ``drop_unmodelled``) and
    ``notes`` (what was mapped in a way worth knowing)."""

    schema: Path
    out: Path
    buildings: list[str] = field(default_factory=list)
    n_hours: int = 0
    dropped: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _read_positional(path: Path, n_min: int) -> FloatArray:
    """(rows, columns) float64 of a CSV read by position (empty cells NaN); a DataError naming the file."""
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot be read as CSV text ({exc})") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r][1:]
    if not rows:
        raise DataError(f"{path}: no rows")
    width = min(len(r) for r in rows)
    if width < n_min:
        raise DataError(f"{path}: {width} columns, CityLearn 2.x has at least {n_min} here")
    table = np.full((len(rows), max(len(r) for r in rows)), np.nan)
    for k, row in enumerate(rows):
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    table[k, j] = float(cell)
                except ValueError:
                    raise DataError(f"{path}: row {k + 1}, column {j + 1}: {cell!r} is not a number") from None
    return table


def _check_filled(path: Path, table: FloatArray, columns: tuple[str, ...]) -> None:
    bad = ~np.isfinite(table)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise DataError(f"{path}: column {col + 1} ({columns[col]!r} here), row {row + 1}: empty or not a number "
                        f"({int(bad[:, col].sum())} such cells); tclflex needs every hour")  # fmt: skip


def _device(section: Any, key: str, name: str) -> tuple[str, dict[str, Any], bool, dict[str, Any]]:
    """A device entry's (type's last name, attributes, autosize, autosize attributes)."""
    if not isinstance(section, dict):
        raise DataError(f"{name}.{key}: not an object")
    kind = str(section.get("type", "")).rsplit(".", 1)[-1]
    attributes = section.get("attributes") or {}
    extra = section.get("autosize_attributes") or {}
    if not isinstance(attributes, dict) or not isinstance(extra, dict):
        raise DataError(f"{name}.{key}: attributes must be objects")
    return kind, attributes, bool(section.get("autosize", False)), extra


def _unmodelled(what: str, report: ImportReport, drop: bool) -> None:
    if not drop:
        raise DataError(f"{report.schema}: {what}: tclflex does not model it; pass --drop-unmodelled to leave it out "
                        "(import.json records what was left out)")  # fmt: skip
    report.dropped.append(what)


def _number(value: Any, where: str, low: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value < low:
        raise DataError(f"{where} must be a number >= {low:g}, got {value!r}")
    return float(value)


def _tank(section: Any, key: str, name: str, peak_kwh: float, report: ImportReport, drop: bool) -> dict[str, Any]:
    if section is None:
        return {"capacity": 0, "loss_coefficient": 0.0}
    kind, attributes, autosize, extra = _device(section, key, name)
    if kind != "StorageTank":
        _unmodelled(f"{name}.{key} of type {kind or '?'} (a StorageTank is modelled)", report, drop)
        return {"capacity": 0, "loss_coefficient": 0.0}
    loss = _number(attributes.get("loss_coefficient", 0.006), f"{name}.{key}.loss_coefficient")
    if autosize:
        ratio = _number(extra.get("safety_factor", 1.0), f"{name}.{key}.autosize_attributes.safety_factor")
    else:
        capacity = _number(attributes.get("capacity", 0.0), f"{name}.{key}.capacity")
        ratio = capacity / peak_kwh if peak_kwh > 0 else 0.0
        if capacity > 0 and peak_kwh <= 0:
            report.notes.append(f"{name}.{key}: {capacity:g} kWh with no demand to store: no tank")
    return {"capacity": ratio, "loss_coefficient": loss}


def _building(name: str, entry: dict[str, Any], table: FloatArray, report: ImportReport, drop: bool) -> dict[str, Any]:
    btype = str(entry.get("type", "")).rsplit(".", 1)[-1]
    if btype and btype != "Building":
        _unmodelled(f"{name}: a building of type {btype} (indoor-temperature dynamics)", report, drop)
    for key, what in UNMODELLED_KEYS.items():
        value = entry.get(key)
        if value in (None, [], {}):
            continue
        capacity = value.get("attributes", {}).get("capacity") if isinstance(value, dict) else None
        if key == "electrical_storage" and capacity is not None and capacity == 0:
            continue
        _unmodelled(f"{name}: {what}", report, drop)
    if np.nansum(np.abs(table[:, HEATING_COLUMN])) > 0:
        _unmodelled(f"{name}: a heating demand ({np.nansum(table[:, HEATING_COLUMN]):.0f} kWh)", report, drop)
    if table.shape[1] > POWER_OUTAGE_COLUMN and np.nansum(table[:, POWER_OUTAGE_COLUMN]) > 0:
        _unmodelled(f"{name}: power outages", report, drop)
    cooling_peak = float(np.nanmax(table[:, ENERGY_SIMULATION_COLUMNS.index(schema.COOLING_LOAD)]))
    dhw_peak = float(np.nanmax(table[:, ENERGY_SIMULATION_COLUMNS.index(schema.DHW_LOAD)]))
    heat_pump: dict[str, Any] = {"nominal_power": "autosize", "technical_efficiency": 0.2, "t_target_heating": 45,
                                 "t_target_cooling": 8}  # fmt: skip
    if entry.get("cooling_device") is not None:
        kind, attributes, autosize, extra = _device(entry["cooling_device"], "cooling_device", name)
        if kind != "HeatPump":
            _unmodelled(f"{name}.cooling_device of type {kind or '?'} (a HeatPump is modelled)", report, drop)
        else:
            where = f"{name}.cooling_device.attributes"
            heat_pump["technical_efficiency"] = _number(attributes.get("efficiency", 0.2), f"{where}.efficiency")
            heat_pump["t_target_cooling"] = _number(
                attributes.get("target_cooling_temperature", 8.0), f"{where}.target_cooling_temperature", -273.0
            )
            heat_pump["t_target_heating"] = _number(
                attributes.get("target_heating_temperature", 45.0), f"{where}.target_heating_temperature", -273.0
            )
            nominal = attributes.get("nominal_power")
            heat_pump["nominal_power"] = (
                "autosize" if autosize or nominal is None else _number(nominal, f"{where}.nominal_power")
            )
            if autosize and extra.get("safety_factor", 1.0) != 1.0:
                report.notes.append(f"{name}.cooling_device: autosized by the 2020 rule (its safety factor "
                                    f"{extra['safety_factor']} is not applied)")  # fmt: skip
    elif cooling_peak > 0:
        report.notes.append(f"{name}: a cooling demand and no cooling_device: a heat pump of the 2020 defaults")
    heater: dict[str, Any] = {"nominal_power": "autosize", "efficiency": 0.9}
    if entry.get("dhw_device") is not None:
        kind, attributes, autosize, extra = _device(entry["dhw_device"], "dhw_device", name)
        if kind != "ElectricHeater":
            _unmodelled(f"{name}.dhw_device of type {kind or '?'} (an ElectricHeater is modelled)", report, drop)
        else:
            heater["efficiency"] = _number(attributes.get("efficiency", 0.9), f"{name}.dhw_device.efficiency")
            heater["nominal_power"] = "autosize" if autosize or attributes.get("nominal_power") is None else (
                _number(attributes["nominal_power"], f"{name}.dhw_device.nominal_power"))  # fmt: skip
    pv = entry.get("pv")
    pv_kw = 0.0
    if pv is not None:
        kind, attributes, _, _ = _device(pv, "pv", name)
        pv_kw = _number(attributes.get("nominal_power", 0.0), f"{name}.pv.nominal_power")
    return {
        "File_Name": f"{name}.csv",
        "Solar_Power_Installed(kW)": pv_kw,
        "Heat_Pump": heat_pump,
        "Electric_Water_Heater": heater,
        "Chilled_Water_Tank": _tank(entry.get("cooling_storage"), "cooling_storage", name, cooling_peak, report, drop),
        "DHW_Tank": _tank(entry.get("dhw_storage"), "dhw_storage", name, dhw_peak, report, drop),
    }


def _write_csv(path: Path, header: tuple[str, ...], table: FloatArray, integer_columns: int) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in table:
            writer.writerow([f"{int(v)}" if j < integer_columns else repr(float(v)) for j, v in enumerate(row)])


def import_citylearn(schema_path: str | Path, out: str | Path, *, drop_unmodelled: bool = False) -> ImportReport:
    """Convert a CityLearn 2.x dataset into a ``--data DIR`` folder at ``out`` (new or empty), written whole or
    not at all; a DataError names the first problem (an unmodelled device, unless ``drop_unmodelled``)."""
    path = Path(schema_path)
    if path.is_dir():
        path = path / "schema.json"
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        spec = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(spec, dict) or not isinstance(spec.get("buildings"), dict) or not spec["buildings"]:
        raise DataError(f"{path}: not a CityLearn schema (no 'buildings' object)")
    report = ImportReport(path, Path(out))
    root = Path(spec["root_directory"]) if spec.get("root_directory") else path.parent
    if not root.is_absolute():
        root = path.parent / root
    step = spec.get("seconds_per_time_step", 3600)
    if step not in (3600, 3600.0):
        raise DataError(f"{path}: seconds_per_time_step {step}: tclflex simulates hourly steps only")
    entries = {n: e for n, e in spec["buildings"].items() if isinstance(e, dict) and e.get("include", True)}
    if not entries:
        raise DataError(f"{path}: no building is included")
    left_out = sorted(set(spec["buildings"]) - set(entries))
    if left_out:
        report.notes.append(f"buildings not included by the schema, not imported: {', '.join(left_out)}")
    weather_files = {str(e.get("weather", "")) for e in entries.values()}
    if len(weather_files) != 1:
        raise DataError(f"{path}: the buildings read {len(weather_files)} weather files; a district has one")
    weather = _read_positional(root / weather_files.pop(), len(schema.WEATHER_COLUMNS))[
        :, : len(schema.WEATHER_COLUMNS)
    ]
    _check_filled(root / str(next(iter(entries.values())).get("weather")), weather, schema.WEATHER_COLUMNS)
    attributes: dict[str, Any] = {}
    tables: dict[str, FloatArray] = {}
    for name, entry in entries.items():
        table = _read_positional(root / str(entry.get("energy_simulation", "")), len(ENERGY_SIMULATION_COLUMNS))
        if len(table) != len(weather):
            raise DataError(f"{root / str(entry.get('energy_simulation'))}: {len(table)} rows, the weather "
                            f"{len(weather)}")  # fmt: skip
        attributes[name] = _building(name, entry, table, report, drop_unmodelled)
        tables[name] = table[:, [ENERGY_SIMULATION_COLUMNS.index(c) for c in schema.BUILDING_COLUMNS]]
        _check_filled(root / str(entry.get("energy_simulation")), tables[name], schema.BUILDING_COLUMNS)
        report.buildings.append(name)
    report.n_hours = len(weather)
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        (staging / schema.ATTRIBUTES_FILE).write_text(json.dumps(attributes, indent=2))
        _write_csv(staging / schema.WEATHER_FILE, schema.WEATHER_COLUMNS, weather, 0)
        for name, table in tables.items():
            _write_csv(staging / f"{name}.csv", schema.BUILDING_COLUMNS, table, len(schema.TIME_COLUMNS))
        record = {"schema": str(path.resolve()), "schema_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                  "buildings": report.buildings, "hours": report.n_hours, "dropped": report.dropped,
                  "notes": report.notes}  # fmt: skip
        (staging / IMPORT_FILE).write_text(json.dumps(record, indent=2) + "\n")
        if target.exists():
            target.rmdir()  # an empty folder (the command line checks --out is new or empty)
        staging.rename(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return report
