"""The model-free baselines for a few hundred steps: they run, act in bounds, repeat under a seed, and are scored
by the code of ``tclflex evaluate``."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tclflex.baselines.rl import PPOConfig, RLConfig, TD3Config, rl_config_from_dict, run_ppo, run_td3
from tclflex.core.errors import ConfigError
from tclflex.sim import District
from tclflex.sim.evaluate import evaluate_actions

pytest.importorskip("stable_baselines3")  # a dev install has it; a skip fails the run (conftest)

HOURS = slice(4000, 4000 + 240)
SMALL = RLConfig(td3=TD3Config(learning_starts=48, batch_size=32, net_arch=(16, 16)),
                 ppo=PPOConfig(n_steps=64, batch_size=32, n_epochs=2, net_arch=(16, 16)))  # fmt: skip


@pytest.mark.parametrize("runner", [run_td3, run_ppo])
def test_runs_in_bounds_and_scored_like_evaluate(zone1: District, runner, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    run = runner(zone1, HOURS, SMALL, 0)
    assert not list(tmp_path.glob("SB3-*"))  # stable-baselines3's default logger left no folder
    assert run.actions.shape == (240, 9, 2)
    bound = zone1.action_bound.astype(np.float64)
    assert (np.abs(run.actions) <= bound[None] + 1e-6).all()
    assert (run.actions[:, ~zone1.has_tank] == 0).all()
    again, _ = evaluate_actions(zone1, run.actions, HOURS, protocol="custom")
    assert again.score == pytest.approx(run.evaluation.score, rel=1e-12)
    assert len(run.pass_scores) == 1


@pytest.mark.parametrize("runner", [run_td3, run_ppo])
def test_same_seed_same_result(zone1: District, runner) -> None:  # type: ignore[no-untyped-def]
    hours = slice(100, 220)
    a, b = runner(zone1, hours, SMALL, 1), runner(zone1, hours, SMALL, 1)
    np.testing.assert_array_equal(a.actions, b.actions)
    c = runner(zone1, hours, SMALL, 2)
    assert not np.array_equal(a.actions, c.actions)


def test_two_passes(zone1: District) -> None:
    run = run_ppo(zone1, slice(0, 96), rl_config_from_dict(SMALL.to_dict() | {"passes": 2}), 0)
    assert len(run.pass_scores) == 2 and run.evaluation.score == run.pass_scores[-1]


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"unknown configuration key 'td3\.lr'"):
        rl_config_from_dict({"td3": {"lr": 1}})
    with pytest.raises(ConfigError, match="passes"):
        rl_config_from_dict({"passes": 0})


def test_cli_baseline(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "baseline", "ppo", "--zone", "3", "--seeds", "1", "--hours", "0:96",
         "--json", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)[0]
    assert result["seed"] == 0 and result["hours"] == 96 and result["zone"] == 3
    assert (tmp_path / "o" / "zone3_full-year" / "seed0" / "result.json").is_file()
    assert "PPO" in (tmp_path / "o" / "table.txt").read_text()
    again = subprocess.run(
        [sys.executable, "-m", "tclflex.app.cli", "baseline", "ppo", "--zone", "3", "--seeds", "1", "--hours", "0:96",
         "--resume", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr  # the stored configuration (tuples read back as lists) matches
    assert "1 of 1 passes already done" in again.stderr
