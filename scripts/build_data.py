"""Build the bundled CityLearn 2020 climate zones shipped inside tclflex.

Rerun it to reproduce ``src/tclflex/data/zones/zone_{1..4}.tar.xz`` byte for byte (up to the
compressor's version)::

    python scripts/build_data.py --attributes PATH/TO/citylearn2020/attributes.json

What it does (SPEC.md of the 2020 environment, "Data"):

* the hourly time series come from the ``CityLearn==2.1.2`` wheel, numerically identical to the 2020
  files; the wheel is fetched with ``pip download --no-deps`` unless ``--wheel`` names a copy; the
  package is never installed or imported;
* every building CSV keeps the columns the simulator reads, copied as text (no float re-formatting),
  plus ``Solar Generation [W/kW]``: the zone's PV profile, taken from that zone's ``Building_1.csv``
  (the other buildings' copies of that column are zeroed by the 2.1.2 schema and never read);
* the 2020 building attributes (not the 2021 ones of the wheel's ``schema.json``) are written as the
  zone's ``attributes.json``;
* each zone becomes one folder of the ``--data DIR`` layout, packed as ``zone_N.tar.xz``.

The data is MIT-licensed by its authors; the notice is copied next to the archives.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import subprocess
import sys
import tarfile
import tempfile
import zipfile
from pathlib import Path

BUILDING_COLUMNS = (
    "Month",
    "Hour",
    "Day Type",
    "Daylight Savings Status",
    "Indoor Temperature [C]",
    "Average Unmet Cooling Setpoint Difference [C]",
    "Indoor Relative Humidity [%]",
    "Equipment Electric Power [kWh]",
    "DHW Heating [kWh]",
    "Cooling Load [kWh]",
)
SOLAR_COLUMN = "Solar Generation [W/kW]"
WHEEL_PREFIX = "citylearn/data/citylearn_challenge_2020_climate_zone_{zone}/"
OUT_DIR = Path(__file__).resolve().parents[1] / "src" / "tclflex" / "data" / "zones"


def _read_csv(text: str) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], rows[1:]


def _write_csv(header: list[str], rows: list[list[str]]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue().encode()


def _add(tar: tarfile.TarFile, name: str, payload: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(payload)
    info.mtime = 0
    info.mode = 0o644
    tar.addfile(info, io.BytesIO(payload))


def build_zone(wheel: zipfile.ZipFile, zone: int, attributes: dict[str, dict[str, object]]) -> bytes:
    prefix = WHEEL_PREFIX.format(zone=zone)
    weather = wheel.read(prefix + "weather.csv")
    header1, rows1 = _read_csv(wheel.read(prefix + "Building_1.csv").decode())
    solar = [row[header1.index(SOLAR_COLUMN)] for row in rows1]
    files: dict[str, bytes] = {"attributes.json": (json.dumps(attributes, indent=1) + "\n").encode()}
    files["weather.csv"] = weather
    for attrs in attributes.values():
        file_name = str(attrs["File_Name"])
        header, rows = _read_csv(wheel.read(prefix + file_name).decode())
        idx = [header.index(c) for c in BUILDING_COLUMNS]
        if len(rows) != len(solar):
            raise SystemExit(f"{file_name}: {len(rows)} rows, Building_1.csv has {len(solar)}")
        out_rows = [[row[i] for i in idx] + [s] for row, s in zip(rows, solar, strict=True)]
        files[file_name] = _write_csv([*BUILDING_COLUMNS, SOLAR_COLUMN], out_rows)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz", preset=9) as tar:
        for name in sorted(files):
            _add(tar, name, files[name])
    return buf.getvalue()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--attributes", type=Path, required=True, help="the 2020 attributes.json (per zone)")
    parser.add_argument("--wheel", type=Path, help="CityLearn-2.1.2-py3-none-any.whl (downloaded if omitted)")
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        wheel_path = args.wheel
        if wheel_path is None:
            subprocess.run(
                [sys.executable, "-m", "pip", "download", "--no-deps", "CityLearn==2.1.2", "-d", tmp],
                check=True,
            )
            wheel_path = next(Path(tmp).glob("CityLearn-2.1.2-*.whl"))
        all_attributes = json.loads(args.attributes.read_text())
        args.out.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(wheel_path) as wheel:
            for zone in (1, 2, 3, 4):
                payload = build_zone(wheel, zone, all_attributes[f"climate_zone_{zone}"])
                (args.out / f"zone_{zone}.tar.xz").write_bytes(payload)
                print(f"zone {zone}: {len(payload) / 1e6:.2f} MB")
            licence = wheel.read("CityLearn-2.1.2.dist-info/LICENSE").decode()
    (args.out / "LICENSE-CityLearn-data.txt").write_text(
        "The bundled climate-zone data (zone_*.tar.xz) is the CityLearn Challenge 2020 data, as shipped in\n"
        "the CityLearn 2.1.2 wheel, with the 2020 building attributes. Its licence:\n\n" + licence
    )


if __name__ == "__main__":
    main()
