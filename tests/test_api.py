"""The public API and the package's layout: what ``import tclflex`` offers, ``python -m tclflex``, the layers."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import tclflex

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_name_resolves_with_a_docstring() -> None:
    for name in tclflex.__all__:
        value = getattr(tclflex, name)
        if callable(value) and not isinstance(value, type(tclflex.FloatArray)):
            assert (value.__doc__ or "").strip(), f"tclflex.{name} has no docstring"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = tclflex.nope  # type: ignore[attr-defined]


def test_the_public_api_runs_a_policy_end_to_end() -> None:
    """Load, build, score: the names a user reaches first, through ``tclflex`` alone."""
    district, hours = tclflex.protocol_period(tclflex.load_zone(1), "full-year", "0:48")
    evaluation, _ = tclflex.evaluate_actions(
        district, tclflex.rbc_actions(district.data.hour[hours], district.n_buildings), hours, protocol="full-year"
    )
    assert evaluation.score == pytest.approx(100.0)  # the RBC against itself
    with pytest.raises(tclflex.TclflexError):
        tclflex.protocol_period(tclflex.load_zone(1), "full-year", "5:6")


def test_python_dash_m_tclflex_is_the_command() -> None:
    out = subprocess.run([sys.executable, "-m", "tclflex", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage: tclflex" in out.stdout


def test_the_import_contracts_hold_and_catch_an_upward_import(tmp_path: Path) -> None:
    """``lint-imports`` keeps the layers of pyproject.toml; an import from the simulator up into the closed loop,
    even inside a function, breaks them (checked on a copy of the package)."""
    lint = Path(sys.executable).with_name("lint-imports")
    ok = subprocess.run([lint, "--no-logo", "--no-cache"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "tclflex", copy / "tclflex")
    core = copy / "tclflex" / "sim" / "core.py"
    core.write_text(
        core.read_text() + "\n\ndef _upward() -> None:\n    from tclflex.scheme import online  # noqa: F401\n"
    )
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    env = {"PYTHONPATH": str(copy), "PATH": str(Path(sys.executable).parent)}
    broken = subprocess.run(
        [lint, "--no-logo", "--no-cache"], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300
    )
    assert broken.returncode != 0
    assert "tclflex.sim.core -> tclflex.scheme.online" in broken.stdout


def test_messages_go_through_logging_and_quiet_silences_them(capsys: pytest.CaptureFixture[str]) -> None:
    """Progress lines go to standard error through ``logging``; ``-q`` leaves warnings and errors only, and the
    results on standard output are the same either way."""
    from tclflex.app import cli

    argv = ["run", "--zone", "1", "--hours", "0:48", "--seeds", "1", "--config", "paper", "--forecaster", "oracle"]
    assert cli.main(argv) == 0
    loud = capsys.readouterr()
    assert "zone1_full-year/seed0: score" in loud.err
    assert cli.main([*argv, "-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and quiet.out == loud.out
    assert cli.main([*argv, "-v"]) == 0
    assert "score" in capsys.readouterr().err
    assert cli.main([*argv, "--hours", "5:6", "-q"]) == 2
    assert capsys.readouterr().err.startswith("tclflex: error: --hours")


def test_every_option_default_is_in_the_help() -> None:
    """Every subcommand's ``--help`` shows each option's default (options without one say nothing)."""
    import argparse

    from tclflex.app import cli

    def leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        return [leaf for sub in subs for child in sub.choices.values() for leaf in leaves(child)] if subs else [parser]

    parsers = leaves(cli.build_parser())
    assert len(parsers) >= 10
    for parser in parsers:
        text = " ".join(parser.format_help().split())
        for action in parser._actions:
            nothing = any(action.default is x for x in (None, False, argparse.SUPPRESS))
            if action.option_strings and not nothing:
                assert action.help, f"{parser.prog} {action.option_strings[-1]}: no help"
                flag = action.option_strings[-1]
                after = text.split(flag, 2)[-1][:400]  # the option's line in the options list
                assert "default" in after, f"{parser.prog} {flag}: no default in its help"


def test_the_environments_are_registered_with_gymnasium_and_the_cli_has_a_version(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """After ``import tclflex``, ``gymnasium.make`` builds both environments (zone, protocol, hours as keywords),
    they pass Gymnasium's checker, and an episode is as long as the hours asked for; ``tclflex --version``."""
    import warnings

    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import tclflex
    from tclflex.app.cli import main

    for env_id, cls in (("tclflex/CityLearn2020-v0", tclflex.DecentralisedEnv),
                        ("tclflex/CityLearn2020Central-v0", tclflex.CentralEnv)):  # fmt: skip
        env = gymnasium.make(env_id, zone=2, protocol="test-split", hours="0:30")
        assert isinstance(env.unwrapped, cls) and env.unwrapped.district.name == "2"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the checker's note on constant observation bounds
            check_env(env.unwrapped)
        env.reset(seed=0)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps, done = steps + 1, terminated or truncated
        assert steps == 30
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.strip() == f"tclflex {tclflex.__version__}"
