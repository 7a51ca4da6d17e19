"""Import the four 2020 zones as CityLearn 2.1.2 ships them (``tclflex data import-citylearn --drop-unmodelled``)
and compare each with the bundled zone: the series and weather, and the district's costs under no storage and
the RBC, with the tanks as the 2.x schema sizes them and with the 2020 sizes. Prints one table (the docs'
"Bring data in" section quotes it).

    python scripts/check_citylearn_import.py [--wheel CityLearn-2.1.2-py3-none-any.whl]

The wheel is fetched with ``pip download --no-deps`` unless ``--wheel`` names a copy.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from tclflex.data import load_folder, load_zone, schema
from tclflex.data.citylearn import import_citylearn
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_period


def _raw(data: object, policy: str) -> dict[str, float]:
    district, hours = protocol_period(data, "full-year", None)  # type: ignore[arg-type]
    evaluation, _ = evaluate_actions(district, policy_actions(district, policy, hours), hours, protocol="full-year")
    return dict(evaluation.raw)


def _max_relative(a: dict[str, float], b: dict[str, float]) -> float:
    return max(abs(a[k] - b[k]) / max(abs(b[k]), 1e-12) for k in b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--wheel", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel
        if wheel is None:
            subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "CityLearn==2.1.2", "-d", tmp],
                           check=True, capture_output=True)  # fmt: skip
            wheel = next(Path(tmp).glob("CityLearn-2.1.2-*.whl"))
        with zipfile.ZipFile(wheel) as archive:
            archive.extractall(tmp, [n for n in archive.namelist() if "citylearn_challenge_2020" in n])
        print(
            "zone | series equal | weather equal | left out | attributes unlike 2020's | no storage, RBC: "
            "max relative difference of the raw costs (2.x attributes) | the same with the 2020 attributes"
        )
        for zone in (1, 2, 3, 4):
            source = Path(tmp) / "citylearn" / "data" / f"citylearn_challenge_2020_climate_zone_{zone}" / "schema.json"
            out = Path(tmp) / f"zone{zone}"
            report = import_citylearn(source, out, drop_unmodelled=True)
            imported, bundled = load_folder(out), load_zone(zone)
            solar = schema.BUILDING_SERIES.index(schema.SOLAR_PER_KW)
            # a building without PV has no use for a PV profile (the 2.x files give some another one than the zone's)
            pv = np.array([b.pv_installed_kw > 0 for b in imported.buildings]) & np.array(
                [b.pv_installed_kw > 0 for b in bundled.buildings]
            )
            others = [k for k in range(len(schema.BUILDING_SERIES)) if k != solar]
            same_series = bool(np.array_equal(imported.series[others], bundled.series[others])) and bool(
                np.array_equal(imported.series[solar][:, pv], bundled.series[solar][:, pv])
            )
            pairs = zip(imported.buildings, bundled.buildings, strict=True)
            fields = [k for x, y in pairs for k in x.__dataclass_fields__ if k != "building_type" and
                      getattr(x, k) != getattr(y, k)]  # fmt: skip
            costs_2x = [_max_relative(_raw(imported, p), _raw(bundled, p)) for p in ("none", "rbc")]
            attributes = json.loads((out / "attributes.json").read_text())
            (out / "attributes.json").write_text(json.dumps(_attributes_2020(zone, attributes)))
            costs_2020 = [_max_relative(_raw(load_folder(out), p), _raw(bundled, p)) for p in ("none", "rbc")]
            print(f"{zone} | {same_series} | {np.array_equal(imported.weather, bundled.weather)} | "
                  f"{len(report.dropped)} batteries | {len(fields)} fields ({', '.join(sorted(set(fields)))}) | "
                  f"{costs_2x[0]:.3f}, {costs_2x[1]:.3f} | {costs_2020[0]:.1e}, {costs_2020[1]:.1e}")  # fmt: skip


def _attributes_2020(zone: int, imported: dict[str, dict[str, object]]) -> dict[str, dict[str, object]]:
    """The bundled zone's attributes.json (the 2020 release's), with the imported file names."""
    import io
    import tarfile
    from importlib import resources

    payload = resources.files("tclflex.data").joinpath("zones", f"zone_{zone}.tar.xz").read_bytes()
    with tarfile.open(fileobj=io.BytesIO(payload), mode="r:xz") as tar:
        handle = tar.extractfile("attributes.json")
        assert handle is not None
        bundled = json.loads(handle.read())
    return {name: bundled[name] | {"File_Name": entry["File_Name"]} for name, entry in imported.items()}


if __name__ == "__main__":
    main()
