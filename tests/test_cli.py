"""``tclflex evaluate`` run as a user would, in a subprocess, good inputs and bad."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers import extract_zone
from tclflex.app.files import write_actions_csv
from tclflex.data import load_zone
from tclflex.sim.evaluate import protocol_district


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_json_all_zones_both_protocols(reference: dict[str, Any]) -> None:
    for protocol, ref in (("full-year", reference["zones"]), ("test-split", reference["test_split"]["zones"])):
        out = run("evaluate", "--zone", "all", "--policy", "none", "--protocol", protocol, "--json")
        assert out.returncode == 0, out.stderr
        results = json.loads(out.stdout)
        assert [r["zone"] for r in results] == [1, 2, 3, 4]
        for r in results:
            assert set(r) == {"zone", "protocol", "hours", "score", "metrics", "raw"}
            assert r["protocol"] == protocol
            assert r["hours"] == (8759 if protocol == "full-year" else 4319)
            assert r["score"] == pytest.approx(ref[str(r["zone"])]["no_storage_relative_to_rbc"]["total"], rel=1e-9)
            assert set(r["raw"]) >= {"quadratic", "ramping"}


def test_table_output() -> None:
    out = run("evaluate", "--zone", "3", "--policy", "rbc")
    assert out.returncode == 0, out.stderr
    assert "100.00" in out.stdout and "full-year" in out.stdout and "8759" in out.stdout


def test_trace_files_per_zone(tmp_path: Path) -> None:
    out = run("evaluate", "--zone", "all", "--hours", "0:48", "--trace-out", str(tmp_path / "trace.csv"))
    assert out.returncode == 0, out.stderr
    for zone in (1, 2, 3, 4):
        with (tmp_path / f"trace_zone{zone}.csv").open() as handle:
            rows = list(csv.DictReader(handle))
        assert len(rows) == 48
        header = list(rows[0])
        assert header[:3] == ["hour", "district_net_kwh", "building_1_net_kwh"]
        assert "building_3_cooling_soc" in header and "building_3_dhw_soc" not in header
        assert "building_1_dhw_soc" in header
        assert all(float(r["building_1_cooling_soc"]) == 0.0 for r in rows)  # no storage
        total = sum(float(rows[5][f"building_{i}_net_kwh"]) for i in range(1, 10))
        assert total == pytest.approx(float(rows[5]["district_net_kwh"]), abs=1e-6)


def test_actions_csv_round_trip_and_hours(tmp_path: Path) -> None:
    district, _ = protocol_district(load_zone(1), "full-year")
    hours = slice(1000, 1100)
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, size=(110, 9, 2))  # 10 rows too many
    path = tmp_path / "actions.csv"
    write_actions_csv(path, district, actions)
    trace = tmp_path / "t.csv"
    out = run(
        "evaluate", "--zone", "1", "--actions", str(path), "--hours", "1000:1100", "--json", "--trace-out", str(trace)
    )
    assert out.returncode == 0, out.stderr
    assert "10 rows beyond the 100 simulated hours are ignored" in out.stderr
    from tclflex.sim.evaluate import evaluate_actions

    expected, _ = evaluate_actions(district, actions[:100], hours, protocol="full-year")
    assert json.loads(out.stdout)[0]["score"] == pytest.approx(expected.score, rel=1e-12)
    with trace.open() as handle:
        rows = list(csv.DictReader(handle))
    assert rows[0]["hour"] == "1000" and len(rows) == 100


def test_user_data_folder(tmp_path: Path) -> None:
    folder = extract_zone(4, tmp_path / "mine")
    out = run("evaluate", "--data", str(folder), "--protocol", "test-split", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)[0]
    assert result["zone"] == "mine" and result["score"] == pytest.approx(103.19, abs=0.01)


def _actions_file(tmp_path: Path, header: list[str], rows: list[list[str]]) -> Path:
    path = tmp_path / "a.csv"
    path.write_text("\n".join(",".join(r) for r in [header, *rows]) + "\n")
    return path


def _columns() -> list[str]:
    cols = ["hour"]
    for i in range(1, 10):
        cols.append(f"building_{i}_cooling_storage")
        if i not in (3, 4):
            cols.append(f"building_{i}_dhw_storage")
    return cols


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda h, r: (h, r[:5]), "5 rows of actions, the period simulates 10 hours"),
        (lambda h, r: ([*h[:-1], "building_10_cooling_storage"], r), "unknown column 'building_10_cooling_storage'"),
        (
            lambda h, r: (h, [[*r[0][:3], "abc", *r[0][4:]], *r[1:]]),
            "row 1, column 'building_2_cooling_storage': 'abc' is not a number",
        ),
        (lambda h, r: (h, [*r[:2], [*r[2][:2], "nan", *r[2][3:]], *r[3:]]), "row 3, column 'building_1_dhw_storage'"),
        (lambda h, r: (h, [*r[:4], [*r[4][:5], "inf", *r[4][6:]], *r[5:]]), "is not finite"),
        (lambda h, r: ([c for c in h if c != "building_2_dhw_storage"], [x[:-1] for x in r]), "missing column"),
    ],
)
def test_bad_actions(tmp_path: Path, mutate: Any, message: str) -> None:
    header = _columns()
    rows = [[str(t)] + ["0.01"] * (len(header) - 1) for t in range(10)]
    header, rows = mutate(header, rows)
    path = _actions_file(tmp_path, header, rows)
    trace = tmp_path / "trace.csv"
    out = run("evaluate", "--zone", "1", "--actions", str(path), "--hours", "0:10", "--trace-out", str(trace))
    assert out.returncode == 2
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not trace.exists()


def test_bad_data_folder_exit_2(tmp_path: Path) -> None:
    folder = extract_zone(1, tmp_path / "broken")
    (folder / "weather.csv").unlink()
    out = run("evaluate", "--data", str(folder))
    assert out.returncode == 2
    assert "weather.csv: file not found" in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [["--hours", "9000:9010"], ["--hours", "a:b"], ["--zone", "7"]])
def test_bad_options_exit_2(args: list[str]) -> None:
    out = run("evaluate", *args)
    assert out.returncode == 2
    assert out.stderr.strip()


def test_all_8760_hours() -> None:
    out = run("evaluate", "--zone", "1", "--hours", "0:8760", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)[0]["hours"] == 8760


def test_traces_in_parquet_and_csv_read_back_the_same(tmp_path: Path) -> None:
    """``--trace-out`` writes Parquet for a ``.parquet`` name and CSV otherwise; ``read_trace`` reads both to the
    same columns (the CSV to its 10 significant digits), and a run writes seed 0's trace in the format asked for."""
    from tclflex.app.cli import main
    from tclflex.app.files import read_trace

    for name in ("t.parquet", "t.csv"):
        assert (
            main(["evaluate", "--zone", "1", "--policy", "rbc", "--hours", "0:48", "--trace-out", str(tmp_path / name)])
            == 0
        )
    parquet, text = read_trace(tmp_path / "t.parquet"), read_trace(tmp_path / "t.csv")
    assert list(parquet) == list(text) and parquet["hour"][0] == 0 and len(parquet["hour"]) == 48
    for column in parquet:
        np.testing.assert_allclose(parquet[column], text[column], rtol=1e-9, atol=1e-9)
    out = tmp_path / "run"
    argv = ["run", "--zone", "1", "--seeds", "1", "--hours", "0:48", "--trace-format", "csv", "--out", str(out),
            "--config", "paper", "--forecaster", "oracle"]  # fmt: skip
    assert main(argv) == 0
    np.testing.assert_allclose(read_trace(out / "zone1_full-year/seed0/trace.csv")["hour"], np.arange(48))
