"""``tclflex data import-citylearn``: a CityLearn 2.x dataset of the 2020 zone 1 (its real schema and headers, the
bundled values) comes back as the bundled zone: the same series and weather, the same no-storage district load,
and with the 2020 tank sizes the same RBC costs; what tclflex does not model stops the import unless dropped."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tclflex.app import cli
from tclflex.core.errors import DataError
from tclflex.data import load_folder, load_zone
from tclflex.data.citylearn import import_citylearn
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_period

REFERENCE = Path(__file__).parent / "reference" / "citylearn2"
HOURS = 24 * 60


def _write(path: Path, header: str, rows: np.ndarray) -> None:
    with path.open("w", newline="") as handle:
        handle.write(header.strip() + "\n")
        csv.writer(handle).writerows([[repr(float(v)) for v in row] for row in rows])


@pytest.fixture()
def dataset(tmp_path: Path) -> Path:
    """A CityLearn 2.x folder: the wheel's schema of zone 1, its CSV headers, the bundled values (60 days), a
    heating-demand column of zeros where CityLearn 2.x has it."""
    folder = tmp_path / "citylearn_challenge_2020_climate_zone_1"
    folder.mkdir()
    shutil.copy(REFERENCE / "schema_2020_zone_1.json", folder / "schema.json")
    zone = load_zone(1)
    calendar = np.column_stack([zone.month, zone.hour, zone.day_type, zone.daylight_savings])[:HOURS]
    for b, building in enumerate(zone.buildings):
        s = zone.series[:, :HOURS, b].T  # (H, 7) in BUILDING_SERIES order
        rows = np.column_stack([calendar, s[:, :6], np.zeros(HOURS), s[:, 6]])
        _write(folder / building.file_name, (REFERENCE / "building_header.csv").read_text(), rows)
    _write(folder / "weather.csv", (REFERENCE / "weather_header.csv").read_text(), zone.weather[:HOURS])
    (folder / "carbon_intensity.csv").write_text("kg_CO2/kWh\n" + "0.4\n" * HOURS)
    return folder


def _costs(data: object, policy: str) -> dict[str, float]:
    district, hours = protocol_period(data, "full-year", None)  # type: ignore[arg-type]
    evaluation, _ = evaluate_actions(district, policy_actions(district, policy, hours), hours, protocol="full-year")
    return dict(evaluation.raw)


def test_the_2020_zone_comes_back(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "zone1"
    assert cli.main(["data", "import-citylearn", str(dataset / "schema.json"), "--out", str(out)]) == 2
    assert "Building_1: an electrical storage (battery): tclflex does not model it" in capsys.readouterr().err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == [dataset.name]  # nothing half-written
    assert cli.main(["data", "import-citylearn", str(dataset), "--out", str(out), "--drop-unmodelled"]) == 0
    record = json.loads((out / "import.json").read_text())
    assert len(record["dropped"]) == 9 and all("battery" in d for d in record["dropped"])
    imported = load_folder(out)
    bundled = load_zone(1).take_hours(np.arange(HOURS))
    np.testing.assert_array_equal(imported.series, bundled.series)
    np.testing.assert_array_equal(imported.weather, bundled.weather)
    np.testing.assert_array_equal(imported.day_type, bundled.day_type)
    # the tanks as CityLearn 2.x sizes them: the schema's safety factor hours of peak demand (2020: 3 hours)
    ratios = [b.cooling_tank_capacity_ratio for b in imported.buildings]
    assert ratios == [2.0, 3.0, 2.0, 1.5, 3.5, 1.5, 2.0, 3.0, 3.0]
    assert [b.pv_installed_kw for b in imported.buildings] == [b.pv_installed_kw for b in bundled.buildings]
    assert _costs(imported, "none") == _costs(bundled, "none")
    # with the 2020 tank sizes, every cost of the RBC is the bundled zone's
    attributes = json.loads((out / "attributes.json").read_text())
    for name, b in zip(attributes, bundled.buildings, strict=True):
        attributes[name]["Chilled_Water_Tank"]["capacity"] = b.cooling_tank_capacity_ratio
        attributes[name]["DHW_Tank"]["capacity"] = b.dhw_tank_capacity_ratio
    (out / "attributes.json").write_text(json.dumps(attributes))
    assert _costs(load_folder(out), "rbc") == _costs(bundled, "rbc")


def test_what_is_not_modelled_or_malformed_stops_the_import(dataset: Path, tmp_path: Path) -> None:
    spec = json.loads((dataset / "schema.json").read_text())
    for entry in spec["buildings"].values():
        entry.pop("electrical_storage")
    (dataset / "schema.json").write_text(json.dumps(spec))
    report = import_citylearn(dataset, tmp_path / "ok")  # no battery: nothing to drop
    assert report.dropped == [] and len(report.buildings) == 9
    lines = (dataset / "Building_3.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[10] = "2.5"  # a heating demand
    lines[5] = ",".join(cells)
    (dataset / "Building_3.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"Building_3: a heating demand \(2 kWh\): tclflex does not model it"):
        import_citylearn(dataset, tmp_path / "heating")
    cells[10], cells[4] = "0.0", ""  # an empty indoor temperature
    lines[5] = ",".join(cells)
    (dataset / "Building_3.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"Building_3\.csv: column 5 \('Indoor Temperature \[C\]' here\), row 5"):
        import_citylearn(dataset, tmp_path / "empty")
    spec["seconds_per_time_step"] = 900
    (dataset / "schema.json").write_text(json.dumps(spec))
    with pytest.raises(DataError, match="seconds_per_time_step 900: tclflex simulates hourly steps only"):
        import_citylearn(dataset, tmp_path / "quarter")
    assert sorted(p.name for p in tmp_path.iterdir()) == [dataset.name, "ok"]
