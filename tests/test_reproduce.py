"""``tclflex reproduce --quick``: the whole pipeline end to end, the report's files, and its numbers against its CSV."""

from __future__ import annotations

import csv
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tclflex.app.experiment import stored_config_matches
from tclflex.app.reproduce import _prepare_method_folder
from tclflex.baselines.rl import RLConfig
from tclflex.scheme.config import RunConfig

pytest.importorskip("matplotlib")  # a dev install has it; a skip fails the run (conftest)


def _reproduce(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "reproduce", "--quick", "--out", str(out), "--jobs", "1"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = tmp_path_factory.mktemp("reproduce") / "quick"
    return out, _reproduce(out)


def test_quick_report_files(quick: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    import matplotlib.image

    out, done = quick
    assert done.returncode == 0, done.stderr
    for name in ("report.md", "report.html", "results.json", "passes.csv", "table_iii.csv", "table_ii.csv"):
        assert (out / name).is_file(), name
    md = (out / "report.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(images) >= 5  # Figure 4, net-load weeks, tank charge, two learning figures
    for rel in images:
        path = out / rel
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pixels = matplotlib.image.imread(path)
        assert pixels.shape[0] > 200 and pixels.shape[1] > 300
        assert pixels[..., :3].std() > 0.05  # not a blank canvas
    page = (out / "report.html").read_text()
    assert page.count('src="data:image/png;base64,') == len(images)
    for unit in ("[kWh/h]", "x 100", "[fraction of capacity]", "full-year"):
        assert unit in md or unit in page
    assert "seq2seq-mape+lin+gbm" in (out / "table_ii.csv").read_text()  # the shipped trees' row (Table II)


def test_quick_report_numbers_match_csv(quick: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    out, _ = quick
    md = (out / "report.md").read_text()
    with (out / "table_iii.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert {r["method"] for r in rows} == {
        "perfect_foresight",
        "no_storage",
        "rbc",
        "ours_oracle",
        "ours_seq2seq",
        "ours_flex_oracle",
        "ours_flex_seq2seq",
        "flex_no_es_oracle",
        "flex_no_es_seq2seq",
        "flex_no_es_seq2seq_yday",
        "mpc_oracle",
        "mpc_seq2seq_weekly",
        "mpc_seq2seq_district",
        "ppo",
    }
    for r in rows:
        line = next(x for x in md.splitlines() if x.startswith(f"| {r['label']} |"))
        assert line.split("|")[2].strip() == f"{float(r['score_mean']):.2f}"
    results = json.loads((out / "results.json").read_text())
    by = {p["method"]: p for p in results["passes"]}
    assert by["rbc"]["score"] == pytest.approx(100.0, abs=1e-9)
    # ours beats the RBC on these two summer weeks, and every pass covers the quick period
    assert by["ours_oracle"]["score"] < 90 and all(p["hours"] == 336 for p in results["passes"])
    assert by["perfect_foresight"]["score"] < by["ours_oracle"]["score"]  # the bound is below every controller
    assert by["perfect_foresight"]["score"] < by["mpc_oracle"]["score"] < by["ours_oracle"]["score"]
    assert max(by["mpc_seq2seq_weekly"]["score"], by["mpc_seq2seq_district"]["score"]) < by["ours_seq2seq"]["score"]
    # seed 0's trace is the replay of its actions: its district load scores what the pass scored
    from tclflex.app.files import read_trace

    trace = read_trace(out / "runs/ours_seq2seq/zone1_full-year/seed0/trace.parquet")
    assert trace["hour"].shape == (336,) and trace["hour"][0] == 4344


def test_rerun_reuses_passes(quick: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    out, _ = quick
    before = (out / "runs/ours_oracle/zone1_full-year/seed0/result.json").stat().st_mtime_ns
    (out / "figures" / "learning_of_a_method_no_longer_run.png").write_bytes(b"stale")
    again = _reproduce(out)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("1 of 1 passes already done") == 11  # every learning method of the quick plan
    assert "1 of 1 LPs already solved" in again.stderr
    md = (out / "report.md").read_text()
    drawn = {Path(x).name for x in re.findall(r"\(figures/([^)]+)\)", md)}
    assert {p.name for p in (out / "figures").glob("*.png")} == drawn  # no figure left from an earlier report
    assert (out / "runs/ours_oracle/zone1_full-year/seed0/result.json").stat().st_mtime_ns == before


def test_stored_configuration_of_an_older_version_matches() -> None:
    stored = json.loads(json.dumps(RunConfig().to_dict()))
    del stored["apportion"]  # a folder written before this key existed: its default is what ran
    assert stored_config_matches(stored, RunConfig())
    assert not stored_config_matches(stored, RunConfig(apportion="flexibility"))
    assert not stored_config_matches(stored | {"no_such_key": 1}, RunConfig())
    rl = json.loads(json.dumps(RLConfig().to_dict()))  # tuples come back as lists
    assert stored_config_matches(rl, RLConfig()) and not stored_config_matches(rl, RLConfig(passes=2))


def test_changed_configuration_moves_the_folder_aside(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    folder = tmp_path / "ours"
    (folder / "zone1_full-year" / "seed0").mkdir(parents=True)
    meta = {"config": RunConfig().to_dict(), "options": {"hours": None}}
    (folder / "config.json").write_text(json.dumps(meta))
    _prepare_method_folder(folder, RunConfig(), None)
    assert folder.is_dir()  # same configuration and period: kept
    with caplog.at_level(logging.INFO, logger="tclflex"):
        _prepare_method_folder(folder, RunConfig(horizon_h=6), None)
    assert not folder.exists() and (tmp_path / "ours.stale" / "zone1_full-year").is_dir()
    assert "moved to" in caplog.text
