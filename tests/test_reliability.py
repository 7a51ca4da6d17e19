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


def _leaf_fields(cls: type, prefix: str = "") -> list[tuple[str, object]]:
    """Every leaf key of a configuration dataclass with its type hint, nested tables as ``es.sigma``."""
    import dataclasses
    from typing import get_type_hints

    hints = get_type_hints(cls)
    out: list[tuple[str, object]] = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += _leaf_fields(hint, f"{prefix}{f.name}.")  # type: ignore[arg-type]
        else:
            out.append((prefix + f.name, hint))
    return out


def _nested(key: str, value: object) -> dict[str, object]:
    head, _, rest = key.partition(".")
    return {head: _nested(rest, value) if rest else value}


def test_every_configuration_field_takes_a_good_value_or_fails_with_one_clear_error() -> None:
    """Property-based, over every key of RunConfig: any value of any type (numbers with NaN, infinities, negatives
    and huge ones, text, booleans, lists, tables) gives a configuration whose numbers are finite, or a
    ConfigError naming the key; never another exception."""
    import math

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from tclflex.core.errors import ConfigError
    from tclflex.scheme.config import RunConfig, config_from_dict

    fields = _leaf_fields(RunConfig)
    values = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(min_value=-(10**20), max_value=10**20),
        st.booleans(),
        st.text(max_size=12),
        st.lists(st.integers(-3, 3), max_size=3),
        st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
        st.none(),
    )

    @settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.sampled_from(fields), values)
    def check(field: tuple[str, object], value: object) -> None:
        key, _ = field
        try:
            config = config_from_dict(_nested(key, value))
        except ConfigError as exc:
            assert key.split(".")[-1] in str(exc) or "forecaster" in str(exc), (key, value, str(exc))
            return
        got: object = config
        for part in key.split("."):
            got = getattr(got, part)
        if isinstance(got, float):
            assert math.isfinite(got), (key, value)

    check()
    for key, bad in (("es.learning_rate", math.inf), ("es.sigma", -0.1), ("horizon_h", math.nan), ("horizon_h", 0),
                     ("buildings.pem_learning_rate", -1.0), ("buildings.parameter_spread", 1.0),
                     ("buildings.qp_eps", math.inf), ("mpc_horizon_h", 3), ("es.population", 1)):  # fmt: skip
        with pytest.raises(ConfigError, match=key.split(".")[-1]):
            config_from_dict(_nested(key, bad))


def test_numbers_that_go_bad_in_a_pass_stop_it_with_the_hour(tmp_path: Path) -> None:
    """An aggregator answering NaN stops the pass with one line naming the hour and the quantity."""
    from tclflex.aggregator.base import AggregatorContext
    from tclflex.core.errors import NumericalError
    from tclflex.data import load_zone
    from tclflex.forecast.base import OracleForecaster
    from tclflex.scheme.loop import LocalBuildings, run_closed_loop
    from tclflex.scheme.tracking import controllers_for
    from tclflex.sim.evaluate import protocol_period

    class NanAt5:
        needs_flexibility = False

        def __init__(self, context: AggregatorContext) -> None:
            self.shape = (1, context.n_buildings, context.horizon_h)

        def plan(self, observation: object) -> np.ndarray:
            out = np.zeros(self.shape)
            if observation.run_hour == 5:
                out[0, 3, 2] = np.nan
            return out

        def record(self, district_net_kwh: np.ndarray) -> None:
            pass

        def end_of_day(self, outcome: object) -> None:
            pass

    class Zeros(NanAt5):
        def plan(self, observation: object) -> np.ndarray:
            return np.zeros(self.shape)

    district, hours = protocol_period(load_zone(1), "full-year", "100:130")
    context = AggregatorContext(district.n_buildings, 12, 30, 1, np.ones((10, district.n_buildings)))
    buildings = LocalBuildings(district, controllers_for(district), OracleForecaster(district.data), hours)
    with pytest.raises(NumericalError, match=r"^hour 105: the aggregator's requests are not finite \(building 4, "
                       r"first of them\); the pass is stopped$"):  # fmt: skip
        run_closed_loop(buildings, hours, NanAt5(context))

    # a QP solver answering NaN for building 7 in the sixth hour: the actions stop the pass, with the hour
    from dataclasses import replace

    from tclflex.control.qp import get_solver
    from tclflex.scheme.tracking import ControllerConfig

    solve, calls = get_solver(ControllerConfig().solver), []

    def nan_in_the_sixth_hour(problem: object) -> object:
        calls.append(1)
        solution = solve(problem)
        if len(calls) == 6:
            u = solution.u_kwh.copy()
            u[6] = np.nan
            solution = replace(solution, u_kwh=u)
        return solution

    buildings = LocalBuildings(district, controllers_for(district, solve=nan_in_the_sixth_hour),
                               OracleForecaster(district.data), hours)  # fmt: skip
    with pytest.raises(NumericalError, match=r"^hour 105: the buildings' actions \(their QPs\) are not finite "
                       r"\(building 7, first of them\); the pass is stopped$"):  # fmt: skip
        run_closed_loop(buildings, hours, Zeros(context))


def test_bad_caches_weights_and_actions_end_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A damaged forecast cache is deleted and rebuilt; a weights file that is not one, and a boosted model of bad
    gzip or JSON, end in one line; out-of-range actions are counted and reported."""
    from tclflex.core.cache import load_array
    from tclflex.core.errors import ConfigError
    from tclflex.forecast.boosted import ABOUT_FILE, MODEL_FILE, BoostedTotalLoad, shipped_boosted_dir
    from tclflex.forecast.train import load_weights

    monkeypatch.setenv("TCLFLEX_CACHE_DIR", str(tmp_path))
    cache = tmp_path / "forecasts" / "c.npy"
    cache.parent.mkdir()
    for content in (np.zeros((4, 2, 12, 4)), np.full((4, 2, 12, 4), np.nan), np.ones((3, 2, 12, 4))):
        np.save(cache, content)
        assert load_array("forecasts", "c", (4, 2, 12, 4)) is None and not cache.exists()
    cache.write_bytes(b"\x93NUMPY garbage")
    assert load_array("forecasts", "c", (4, 2, 12, 4)) is None and not cache.exists()
    np.save(cache, np.ones((4, 2, 12, 4)))
    assert load_array("forecasts", "c", (4, 2, 12, 4)) is not None
    import pickle

    weights = tmp_path / "load.pt"
    weights.write_bytes(pickle.dumps({"format": object()}))
    with pytest.raises(ConfigError) as info:
        load_weights(weights)
    assert "\n" not in str(info.value) and "weights_only" not in str(info.value)
    boosted = tmp_path / "boosted"
    boosted.mkdir()
    (boosted / MODEL_FILE).write_bytes((shipped_boosted_dir() / MODEL_FILE).read_bytes())
    (boosted / ABOUT_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match="not readable JSON"):
        BoostedTotalLoad.load(boosted)
    (boosted / ABOUT_FILE).write_text((shipped_boosted_dir() / ABOUT_FILE).read_text())
    (boosted / MODEL_FILE).write_bytes(b"not gzip")
    with pytest.raises(ConfigError, match="not a readable boosted model"):
        BoostedTotalLoad.load(boosted)
    # actions of 5.0 and -3 on two tanks: scored with the simulator's clipping, counted, a warning
    from tclflex.app.files import write_actions_csv
    from tclflex.data import load_zone
    from tclflex.sim.evaluate import protocol_period

    district, _ = protocol_period(load_zone(1), "full-year", "0:48")
    actions = np.zeros((48, district.n_buildings, 2))
    actions[3, 0, 0], actions[7, 1, 1] = 5.0, -3.0
    write_actions_csv(tmp_path / "a.csv", district, actions)
    assert main(["evaluate", "--zone", "1", "--hours", "0:48", "--actions", str(tmp_path / "a.csv"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)[0]["actions_out_of_range"] == 2
    assert "2 actions outside the release's action bounds" in captured.err


def test_a_district_without_tanks_ends_in_one_line_or_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = extract_zone(1, tmp_path / "cap0")
    attributes = json.loads((folder / "attributes.json").read_text())
    for building in attributes.values():
        building["Chilled_Water_Tank"]["capacity"] = 0
        building["DHW_Tank"]["capacity"] = 0
    (folder / "attributes.json").write_text(json.dumps(attributes))
    assert main(["run", "--data", str(folder), "--seeds", "1", "--hours", "0:48", "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    assert main(["oracle", "--data", str(folder), "--hours", "0:48"]) == 2
    err = capsys.readouterr().err
    assert "no tank has a capacity above 0" in err and err.count("\n") == 1
