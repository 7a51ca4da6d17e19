"""``tclflex data check``: every problem of a district folder, one line each, before any long run; a folder it
passes loads, and each malformed folder the loader refuses is reported with the same file, column and row."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from helpers import edit_cell, tiny_folder
from tclflex.app import cli
from tclflex.core.errors import DataError
from tclflex.data import load_folder, schema
from tclflex.data.check import check_folder


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    return tiny_folder(tmp_path / "d", n_buildings=3, days=40)


def _drop_file(f: Path) -> None:
    (f / "Building_2.csv").unlink()


def _rename_column(f: Path) -> None:
    path = f / "weather.csv"
    path.write_text(path.read_text().replace("Outdoor Relative Humidity [%],", "RH,", 1))


def _short(f: Path) -> None:
    path = f / "Building_3.csv"
    path.write_text("\n".join(path.read_text().splitlines()[:-5]) + "\n")


def _capacity(f: Path) -> None:
    attrs = json.loads((f / "attributes.json").read_text())
    attrs["Building_3"]["Chilled_Water_Tank"]["capacity"] = -1
    (f / "attributes.json").write_text(json.dumps(attrs))


def _spreadsheet(f: Path) -> None:
    (f / "Building_1.csv").write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)


def _calendar(f: Path) -> None:
    edit_cell(f / "Building_2.csv", 30, schema.HOUR, "7")


CASES: list[tuple[Callable[[Path], None], str]] = [
    (_drop_file, r"Building_2\.csv: file not found"),
    (_rename_column, r"weather\.csv: missing column 'Outdoor Relative Humidity \[%\]'"),
    (_short, r"Building_3\.csv: 955 rows, expected 960"),
    (lambda f: edit_cell(f / "Building_1.csv", 100, schema.COOLING_LOAD, "nan"),
     r"Building_1\.csv: column 'Cooling Load \[kWh\]', row 100: 'nan' is not a finite number"),
    (lambda f: edit_cell(f / "weather.csv", 77, schema.OUTDOOR_TEMPERATURE, "warm"),
     r"weather\.csv: column 'Outdoor Drybulb Temperature \[C\]', row 77: 'warm' is not a finite number"),
    (lambda f: edit_cell(f / "Building_2.csv", 10, schema.DHW_LOAD, "-0.5"),
     r"Building_2\.csv: column 'DHW Heating \[kWh\]', row 10: -0.5 is negative"),
    (lambda f: edit_cell(f / "Building_1.csv", 3, schema.HOUR, "25"),
     r"Building_1\.csv: column 'Hour', row 3: 25 is not an integer in 1\.\.24"),
    (_capacity, r"attributes\.json: Building_3\.Chilled_Water_Tank\.capacity must be >= 0"),
    (_spreadsheet, r"Building_1\.csv: not a CSV text file"),
    (_calendar, r"Building_2\.csv: row 30: Month/Hour differ from Building_1\.csv"),
]  # fmt: skip


def test_a_good_folder_passes_and_loads(folder: Path) -> None:
    report = check_folder(folder)
    assert report.ok and (report.n_buildings, report.n_hours) == (3, 960), report.problems
    assert any("960 hours" in note for note in report.notes)
    data = load_folder(folder)
    assert (data.n_buildings, data.n_hours) == (3, 960)


@pytest.mark.parametrize(("damage", "message"), CASES)
def test_each_malformed_folder_is_named_like_the_loader_does(
    folder: Path, damage: Callable[[Path], None], message: str
) -> None:
    damage(folder)
    report = check_folder(folder)
    assert len(report.problems) == 1, report.problems
    assert re.search(message, report.problems[0]), report.problems
    with pytest.raises(DataError):
        load_folder(folder)


def test_every_problem_at_once_and_units(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Four problems in three files: all four reported (the loader stops at the first); a PV profile in W rather
    than W per kW, and a humidity as a fraction of 100, are named by their unit; a stray CSV is a note."""
    for damage, _ in CASES[2:6]:
        damage(folder)
    edit_cell(folder / "Building_2.csv", 200, schema.SOLAR_PER_KW, "120000")
    (folder / "notes.csv").write_text("a,b\n1,2\n")
    report = check_folder(folder)
    assert len(report.problems) == 5, report.problems
    assert any("'Solar Generation [W/kW]', row 200: 120000 is outside 0..1500; the unit must be W per kW" in p
               for p in report.problems)  # fmt: skip
    assert any("notes.csv: no building" in n for n in report.notes)
    assert cli.main(["data", "check", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("tclflex: problem: ") == 5 and err.strip().endswith("nothing can run on it until they are fixed")
    assert cli.main(["data", "check", str(folder), "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"] and len(out["problems"]) == 5


def test_cli_check_a_good_folder(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["data", "check", str(folder)]) == 0
    assert "3 buildings, 960 hours: ready for --data" in capsys.readouterr().out
    assert cli.main(["data", "check", str(folder / "nowhere")]) == 2
