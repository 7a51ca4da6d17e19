"""Reliability at the boundary: a run's identity on resume, signals and workers, output paths checked first."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import edit_cell, extract_zone
from tclflex.app.cli import main

FIXED = "es_enabled = false\n[buildings]\nlearn_parameters = false\nparameter_spread = 0.0\n"


def _scores(capsys: pytest.CaptureFixture[str]) -> list[float]:
    return [r["score"] for r in json.loads(capsys.readouterr().out)]


@pytest.fixture
def fixed(tmp_path: Path) -> Path:
    path = tmp_path / "fixed.toml"
    path.write_text(FIXED)
    return path


def test_resume_never_takes_a_pass_of_other_hours(
    tmp_path: Path, fixed: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A finished 48-hour pass is not reused by a 72-hour --resume: refused with what differs, nothing changed; with
    --rerun-stale it is moved aside and rerun, scoring what a fresh 72-hour run scores."""
    out = tmp_path / "out"
    base = ["run", "--zone", "1", "--seeds", "1", "--config", str(fixed), "--jobs", "1", "--json"]
    assert main([*base, "--hours", "0:48", "--out", str(out)]) == 0
    capsys.readouterr()
    before = (out / "config.json").read_text()
    assert main([*base, "--hours", "0:72", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds a pass of another run: hours (0:48 on disk, 0:72 now) differ" in err
    assert err.count("\n") == 1 and (out / "config.json").read_text() == before
    assert main([*base, "--hours", "0:72", "--out", str(out), "--resume", "--rerun-stale"]) == 0
    resumed = _scores(capsys)
    assert (out / "zone1_full-year" / "seed0.stale" / "result.json").is_file()
    assert main([*base, "--hours", "0:72", "--out", str(tmp_path / "fresh")]) == 0
    assert resumed == _scores(capsys)
    other_seed = ["run", "--zone", "1", "--seeds", "1", "--config", str(fixed), "--hours", "0:72"]
    assert main([*other_seed, "--out", str(out), "--resume", "--json"]) == 0  # the same run: nothing to do
    assert _scores(capsys) == resumed


def test_resume_never_takes_another_folder_of_the_same_name(
    tmp_path: Path, fixed: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two district folders called ``district`` with different content are two runs."""
    first = extract_zone(1, tmp_path / "a" / "district")
    second = extract_zone(1, tmp_path / "b" / "district")
    edit_cell(second / "Building_1.csv", 10, "Equipment Electric Power [kWh]", "50.0")
    out = tmp_path / "out"
    base = ["run", "--seeds", "1", "--hours", "0:48", "--config", str(fixed), "--out", str(out)]
    assert main([*base, "--data", str(first)]) == 0
    capsys.readouterr()
    assert main([*base, "--data", str(second), "--resume"]) == 2
    assert "data (other content) differ" in capsys.readouterr().err


def test_resume_reruns_a_truncated_pass_and_a_failed_runs_leftovers_do_not_block(
    tmp_path: Path, fixed: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A result.json cut in half (a pass killed while writing, or a disk full) is not a result: --resume reruns that
    pass and gives the uninterrupted numbers; a config.json left by a run that failed before any pass finished does
    not refuse the corrected run."""
    out = tmp_path / "out"
    base = ["run", "--zone", "2", "--seeds", "2", "--hours", "0:48", "--config", str(fixed), "--jobs", "1", "--json"]
    assert main([*base, "--out", str(out)]) == 0
    reference = _scores(capsys)
    result = out / "zone2_full-year" / "seed1" / "result.json"
    result.write_text(result.read_text()[:40])
    assert main([*base, "--out", str(out), "--resume"]) == 0
    captured = capsys.readouterr()
    assert "incomplete (result.json changed); moved to" in captured.err
    assert [r["score"] for r in json.loads(captured.out)] == reference
    failed = tmp_path / "failed"
    failed.mkdir()
    (failed / "config.json").write_text(json.dumps({"config": {"horizon_h": 3}, "options": {}}))
    assert main([*base, "--out", str(failed), "--resume"]) == 0
    assert _scores(capsys) == reference


def test_output_paths_are_checked_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for argv in (
        ["run", "--zone", "1", "--seeds", "1", "--hours", "0:48", "--out", str(blocker)],
        ["run", "--zone", "1", "--seeds", "1", "--hours", "0:48", "--out", str(blocker / "below")],
        ["evaluate", "--zone", "1", "--policy", "rbc", "--trace-out", str(tmp_path)],
        ["evaluate", "--zone", "1", "--policy", "rbc", "--trace-out", str(blocker / "t.csv")],
        ["oracle", "--zone", "1", "--hours", "0:48", "--out", str(blocker / "below")],
        ["forecast", "train", "--out", str(Path(__import__("tclflex").__file__).parent / "forecast" / "weights")],
    ):
        t0 = time.perf_counter()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("tclflex: error: ") and err.count("\n") == 1, err
        assert time.perf_counter() - t0 < 5.0 or "oracle" not in argv  # refused before the LP, not after it
    assert blocker.read_text() == "x"


def _state(pid: int) -> str:
    """A process's state letter ('Z' for a zombie: dead, not yet reaped), or '' once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        text = (task / "children").read_text() if (task / "children").is_file() else ""
        out += [int(x) for x in text.split()]
    return out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_parallel_run_leaves_no_worker_and_resumes_to_the_same_results(
    tmp_path: Path, fixed: Path, sig: signal.Signals
) -> None:
    """Kill a two-worker run at a random moment (seeded): with SIGTERM it exits 143 with one line; with either
    signal its workers are dead within 5 s and write nothing more; --resume then gives the uninterrupted results."""
    rng = np.random.default_rng(int(sig))
    out = tmp_path / "out"
    base = [sys.executable, "-m", "tclflex", "run", "--zone", "1", "--seeds", "3", "--hours", "0:4000",
            "--config", str(fixed), "--jobs", "2", "--json"]  # fmt: skip
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([*base, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    workers: list[int] = []
    deadline = time.monotonic() + 60
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        time.sleep(0.05)
    assert len(workers) >= 2, "the run did not start its workers"
    time.sleep(float(rng.uniform(0.2, 2.0)))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143, err
        assert err.decode().strip().splitlines()[-1].startswith("tclflex: interrupted (SIGTERM)")
    else:
        assert proc.returncode == -signal.SIGKILL
    t0 = time.monotonic()
    while any(_state(w) not in ("", "Z") for w in workers) and time.monotonic() - t0 < 5:
        time.sleep(0.05)
    assert all(_state(w) in ("", "Z") for w in workers), [(w, _state(w)) for w in workers]
    snapshot = sorted(str(p) for p in out.rglob("*"))
    time.sleep(0.5)
    assert sorted(str(p) for p in out.rglob("*")) == snapshot  # nobody writes after the parent is gone
    resumed = subprocess.run([*base, "--out", str(out), "--resume"], capture_output=True, env=env, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    fresh = subprocess.run([*base, "--out", str(tmp_path / "fresh")], capture_output=True, env=env, timeout=300)
    assert json.loads(resumed.stdout) == json.loads(fresh.stdout)
