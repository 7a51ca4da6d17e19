"""``tclflex run`` and ``tclflex baseline``: online passes of the scheme or the model-free baselines."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tclflex.app.cli.common import (
    _add_pass_options,
    _run_jobs,
)
from tclflex.core.errors import ConfigError
from tclflex.forecast.registry import ForecasterSpec, forecaster_grammar
from tclflex.scheme.config import AGGREGATORS, named_configs

#: What ``tclflex run`` runs without ``--config``: the best online configuration measured (docs/results.md), the
#: receding-horizon LP aggregator with the learned forecasters (a user has no oracle).
DEFAULT_CONFIG = "mpc_district"


def _cmd_run(args: argparse.Namespace) -> int:
    from tclflex.scheme.config import load_config

    config = load_config(args.config or DEFAULT_CONFIG)
    if args.forecaster is not None:
        config = config.replace(forecaster=args.forecaster)
    if args.aggregator is not None:
        config = config.replace(aggregator=args.aggregator)
    if args.weights is not None:
        config = config.replace(forecast_weights=str(Path(args.weights).resolve()))
    label = f"{config.aggregator} ({config.forecaster})"
    return _run_jobs(args, config, "scheme", label)


def _cmd_baseline(args: argparse.Namespace) -> int:
    from tclflex.baselines.rl import RLConfig, rl_config_from_dict
    from tclflex.core.config import read_table

    config = RLConfig()
    if args.config:
        values = read_table(args.config)  # its errors name the file
        try:
            config = rl_config_from_dict(values)
        except ConfigError as exc:
            raise ConfigError(f"{args.config}: {exc}") from None
    if args.passes is not None:
        config = rl_config_from_dict(config.to_dict() | {"passes": args.passes})
    return _run_jobs(args, config, args.method, args.method.upper())


def _forecaster_name(name: str) -> str:
    """A forecaster's name as ``--forecaster`` takes it: one the registry knows (its one-line error otherwise)."""
    try:
        return ForecasterSpec.parse(name).name
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parsers(sub: Any) -> None:
    """The parsers of this module\'s subcommands."""
    run = sub.add_parser(
        "run",
        help="run a district's aggregator and building controllers online over one pass (default: the best "
        f"configuration measured, {DEFAULT_CONFIG}; --config paper: the paper's scheme)",
        description="Run an aggregator and the building controllers (tracking QP, parameter learning) online over "
        f"one pass, for each seed. Without --config: {DEFAULT_CONFIG}, the best online configuration measured (the "
        "receding-horizon LP aggregator over 36 h with the learned seq2seq+district+schedule+cooling+weekly "
        "forecasts). --config paper: the paper's scheme as published (the filter and apportioning trained by the "
        "evolution strategy, seq2seq forecasts).",
    )
    _add_pass_options(run)
    run.add_argument("--forecaster", type=_forecaster_name, metavar="NAME",
                     help=f"overrides the configuration's: {forecaster_grammar()}; oracle: perfect foresight, for "
                     "experiments")  # fmt: skip
    run.add_argument(
        "--config",
        metavar="NAME|FILE",
        help=f"a named configuration ({', '.join(named_configs())}) or a TOML / YAML file (unknown keys are "
        f"errors; a file's missing keys take RunConfig's defaults); default: {DEFAULT_CONFIG}; paper: the paper's "
        "scheme as published",
    )
    run.add_argument(
        "--aggregator",
        metavar="NAME|module:Class",
        help=f"overrides the configuration's: one of {', '.join(AGGREGATORS)}, or an aggregator of your own "
        "(a class implementing tclflex.aggregator.base.Aggregator, built from an AggregatorContext)",
    )
    run.add_argument(
        "--weights",
        metavar="DIR",
        help="the learned forecasters' weights (a folder of tclflex forecast train, e.g. trained on --data DIR) "
        "instead of the shipped ones; sets the configuration's forecast_weights",
    )
    run.set_defaults(func=_cmd_run)

    bl = sub.add_parser(
        "baseline",
        help="the model-free baselines: TD3 (one agent per building) or central PPO, learning online",
        description="Train TD3 (nine agents in lockstep) or PPO (one central agent) online over the evaluated "
        "pass(es) with the 2020 reward, and score the (last) pass.",
    )
    bl.add_argument("method", choices=["td3", "ppo"])
    _add_pass_options(bl)
    bl.add_argument("--passes", type=int, help="passes over the period (default 1, the paper's); the last is scored")
    bl.add_argument("--config", metavar="FILE", help="hyper-parameters, TOML or YAML ([td3], [ppo], passes)")
    bl.set_defaults(func=_cmd_baseline)
