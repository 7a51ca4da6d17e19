"""Check a district folder of the ``--data DIR`` layout before a long run: every problem found, one line each.

``load_folder`` stops at the first problem; :func:`check_folder` goes through every file and reports all of
them: a missing or unreadable file, a file that is not CSV text, a missing column, a cell that is not a finite
number (the first row and how many), a negative energy, a calendar outside its range or differing between
buildings, files of different lengths, a negative or missing capacity in ``attributes.json``, and values whose
size says the unit is wrong (a PV profile above 1,500 W/kW, a humidity above 100 %, temperatures outside
-60..70 degC). Notes (not problems): CSV files no building names, and what a short folder cannot run (the
test-split protocol needs even months).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tclflex.core.errors import DataError
from tclflex.core.types import FloatArray
from tclflex.data import schema
from tclflex.data.loader import _parse_attributes

#: Plausible ranges of columns whose unit is often confused: (low, high, what the unit must be).
PLAUSIBLE: dict[str, tuple[float, float, str]] = {
    schema.SOLAR_PER_KW: (0.0, 1500.0, "W per kW installed (a clear-sky peak is about 1,000)"),
    schema.INDOOR_HUMIDITY: (0.0, 100.0, "%"),
    schema.OUTDOOR_HUMIDITY: (0.0, 100.0, "%"),
    schema.INDOOR_TEMPERATURE: (-60.0, 70.0, "degC"),
    schema.OUTDOOR_TEMPERATURE: (-60.0, 70.0, "degC"),
    schema.DIFFUSE_SOLAR: (0.0, 1500.0, "W/m2"),
    schema.DIRECT_SOLAR: (0.0, 1500.0, "W/m2"),
}
_RANGES = {schema.MONTH: (1, 12), schema.HOUR: (1, 24)}


@dataclass
class CheckReport:
    """What :func:`check_folder` found: ``problems`` (each stops a run) and ``notes``."""

    folder: Path
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    n_buildings: int = 0
    n_hours: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


def _read_table(path: Path, columns: tuple[str, ...], report: CheckReport) -> tuple[FloatArray, list[str]] | None:
    """The named columns present in a CSV (NaN where a cell is not a number) and their names; problems added."""
    label = str(path)
    if not path.is_file():
        report.problems.append(f"{label}: file not found")
        return None
    raw = path.read_bytes()
    if b"\0" in raw[:4096] or raw[:2] == b"PK":
        report.problems.append(f"{label}: not a CSV text file (binary content; a spreadsheet must be saved as CSV)")
        return None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        report.problems.append(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})")
        return None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        report.problems.append(f"{label}: empty")
        return None
    header = [h.strip() for h in rows[0]]
    present = [c for c in columns if c in header]
    for c in columns:
        if c not in header:
            report.problems.append(f"{label}: missing column {c!r}")
    body = [r for r in rows[1:] if r]
    short = [k for k, r in enumerate(body) if len(r) != len(header)]
    if short:
        k = short[0]
        report.problems.append(f"{label}: row {k + 1} has {len(body[k])} cells, the header has {len(header)}"
                               + (f" ({len(short)} such rows)" if len(short) > 1 else ""))  # fmt: skip
    table = np.full((len(body), len(present)), np.nan)
    for j, c in enumerate(present):
        i = header.index(c)
        for k, r in enumerate(body):
            if i < len(r):
                with contextlib.suppress(ValueError):
                    table[k, j] = float(r[i])
        bad = ~np.isfinite(table[:, j])
        if bad.any():
            k = int(np.argmax(bad))
            cell = body[k][i] if i < len(body[k]) else ""
            report.problems.append(f"{label}: column {c!r}, row {k + 1}: {cell.strip()!r} is not a finite number"
                                   + (f" ({int(bad.sum())} such cells)" if bad.sum() > 1 else ""))  # fmt: skip
    return table, present


def _check_values(label: str, table: FloatArray, present: list[str], report: CheckReport) -> bool:
    """Add the problems of a table's values; whether its calendar columns (where present) are valid."""
    calendar_ok = True
    for j, c in enumerate(present):
        values = table[:, j]
        finite = np.isfinite(values)
        if c in schema.NON_NEGATIVE and (values[finite] < 0).any():
            k = int(np.argmax(finite & (values < 0)))
            n = int((values[finite] < 0).sum())
            report.problems.append(f"{label}: column {c!r}, row {k + 1}: {values[k]:g} is negative"
                                   + (f" ({n} negative cells)" if n > 1 else ""))  # fmt: skip
        if c in _RANGES:
            first, last = _RANGES[c]
            bad = finite & ((values < first) | (values > last) | (values != np.round(values)))
            if bad.any() or not finite.all():
                calendar_ok = False
            if bad.any():
                k = int(np.argmax(bad))
                report.problems.append(f"{label}: column {c!r}, row {k + 1}: {values[k]:g} is not an integer in "
                                       f"{first}..{last}")  # fmt: skip
        if c in PLAUSIBLE:
            low, high, unit = PLAUSIBLE[c]
            bad = finite & ((values < low) | (values > high))
            if bad.any():
                k = int(np.argmax(bad))
                report.problems.append(f"{label}: column {c!r}, row {k + 1}: {values[k]:g} is outside "
                                       f"{low:g}..{high:g}; the unit must be {unit}")  # fmt: skip
    return calendar_ok


def check_folder(folder: str | Path) -> CheckReport:
    """Every problem of a district folder (an empty ``problems`` list: ``load_folder`` will load it)."""
    path = Path(folder)
    report = CheckReport(path)
    if not path.is_dir():
        report.problems.append(f"{path}: not a folder")
        return report
    attributes_path = path / schema.ATTRIBUTES_FILE
    buildings: list[tuple[str, str]] = []  # (name, file)
    if not attributes_path.is_file():
        report.problems.append(f"{attributes_path}: file not found")
    else:
        try:
            raw = json.loads(attributes_path.read_text(encoding="utf-8-sig"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            report.problems.append(f"{attributes_path}: not valid JSON ({exc})")
            raw = None
        if raw is not None and (not isinstance(raw, dict) or not raw):
            report.problems.append(f"{attributes_path}: must be a non-empty JSON object keyed by building name")
        elif isinstance(raw, dict):
            for name, attrs in raw.items():
                one = _OneBuilding(attributes_path, {name: attrs})
                try:
                    (parsed,) = _parse_attributes(one)
                except DataError as exc:
                    report.problems.append(str(exc))
                    file_name = attrs.get("File_Name") if isinstance(attrs, dict) else None
                    if isinstance(file_name, str) and file_name.endswith(".csv") and "/" not in file_name:
                        buildings.append((name, file_name))
                    continue
                buildings.append((name, parsed.file_name))
    report.n_buildings = len(buildings)
    weather = _read_table(path / schema.WEATHER_FILE, schema.WEATHER_COLUMNS, report)
    if weather is not None:
        _check_values(str(path / schema.WEATHER_FILE), *weather, report)
        report.n_hours = len(weather[0])
        if report.n_hours < 2:
            report.problems.append(f"{path / schema.WEATHER_FILE}: {report.n_hours} rows, at least 2 hours are needed")
    calendar: tuple[str, FloatArray] | None = None
    for _, file_name in buildings:
        file = path / file_name
        found = _read_table(file, schema.BUILDING_COLUMNS, report)
        if found is None:
            continue
        table, present = found
        calendar_ok = _check_values(str(file), table, present, report)
        if weather is not None and len(table) != report.n_hours:
            report.problems.append(f"{file}: {len(table)} rows, expected {report.n_hours} (the rows of "
                                   f"{schema.WEATHER_FILE})")  # fmt: skip
        if calendar_ok and schema.MONTH in present and schema.HOUR in present:
            months = table[:, [present.index(schema.MONTH), present.index(schema.HOUR)]]
            if calendar is None:
                calendar = (file_name, months)
            elif months.shape == calendar[1].shape and not np.array_equal(months, calendar[1], equal_nan=True):
                k = int(np.argmax((months != calendar[1]).any(axis=1)))
                report.problems.append(f"{file}: row {k + 1}: Month/Hour differ from {calendar[0]} (the calendar "
                                       "must agree)")  # fmt: skip
    named = {f for _, f in buildings}
    for extra in sorted(p.name for p in path.glob("*.csv") if p.name not in named and p.name != schema.WEATHER_FILE):
        report.notes.append(f"{path / extra}: no building in {schema.ATTRIBUTES_FILE} names it; it is not read")
    if calendar is not None and not report.problems:
        even = int((calendar[1][:, 0] % 2 == 0).sum())
        if even < 2:
            report.notes.append("no even months: only --protocol full-year can run on this folder")
        if len(calendar[1]) < 8760:
            report.notes.append(f"{len(calendar[1])} hours (a 2020 zone has 8,760): the odd months train the "
                                "learned forecasters, the even ones test them")  # fmt: skip
    return report


class _OneBuilding:
    """``attributes.json`` with one building, for checking each building's entry apart."""

    def __init__(self, path: Path, entry: dict[str, object]) -> None:
        self._path, self._text = path, json.dumps(entry)

    def read_text(self, name: str) -> str:
        return self._text

    def label(self, name: str) -> str:
        return str(self._path)


__all__ = ["CheckReport", "check_folder"]
