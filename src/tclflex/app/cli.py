"""The command line: ``tclflex evaluate``, ``run``, ``baseline``, ``forecast``, ``oracle``, ``reproduce``, ``data``,
``scale``.

Every error on bad input is one line on stderr and exit code 2; nothing is written when one occurs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tclflex.app.files import read_actions_csv, write_trace_csv
from tclflex.core import cost
from tclflex.core.errors import ConfigError, TclflexError
from tclflex.data import ZONES, DistrictData, load_folder, load_zone
from tclflex.data.protocol import PROTOCOLS
from tclflex.forecast.boosted import BoostConfig
from tclflex.forecast.registry import FORECASTER_NAMES
from tclflex.forecast.targets import LOSSES
from tclflex.scheme.config import AGGREGATORS, named_configs
from tclflex.sim import District, Trajectory
from tclflex.sim.evaluate import POLICIES, Evaluation, evaluate_actions, policy_actions, protocol_period

log = logging.getLogger("tclflex.app.cli")  # also when run as python -m tclflex.app.cli

_SHORT = {
    "ramping": "ramping",
    "1-load_factor": "1-load_f",
    "average_daily_peak": "daily_pk",
    "peak_demand": "peak",
    "net_electricity_consumption": "net_cons",
}


def _districts(args: argparse.Namespace) -> list[DistrictData]:
    if args.data is not None:
        return [load_folder(args.data)]
    zones = ZONES if args.zone == "all" else (int(args.zone),)
    return [load_zone(z) for z in zones]


def _trace_path(base: Path, zone: str, several: bool) -> Path:
    return base.with_name(f"{base.stem}_zone{zone}{base.suffix}") if several else base


def format_table(evaluations: Sequence[Evaluation], label: str) -> str:
    """A readable table: score and the five metrics relative to the RBC (x 100), one row per zone/protocol."""
    head = f"{'zone':<10} {'protocol':<11} {'hours':>5} {'policy':<14} {'score':>7}" + "".join(
        f" {_SHORT[m]:>9}" for m in cost.SCORE_METRICS
    )
    lines = [head, "-" * len(head)]
    for e in evaluations:
        lines.append(
            f"{e.zone:<10} {e.protocol:<11} {e.hours:>5} {label:<14} {e.score:>7.2f}"
            + "".join(f" {e.metrics[m]:>9.2f}" for m in cost.SCORE_METRICS)
        )
    lines.append("(relative to the RBC over the same hours, x 100: below 100 beats it)")
    return "\n".join(lines)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    runs: list[tuple[Evaluation, District, Trajectory]] = []
    warnings: list[str] = []
    for data in _districts(args):
        district, hours = protocol_period(data, args.protocol, args.hours)
        if args.actions is not None:
            actions, notes = read_actions_csv(args.actions, district, hours.stop - hours.start)
            warnings += notes
        else:
            actions = policy_actions(district, args.policy, hours)
        evaluation, trajectory = evaluate_actions(
            district, actions, hours, protocol=args.protocol, record=args.trace_out is not None
        )
        runs.append((evaluation, district, trajectory))
    for note in dict.fromkeys(warnings):
        log.warning(note)
    if args.trace_out is not None:
        for evaluation, district, trajectory in runs:
            write_trace_csv(_trace_path(Path(args.trace_out), evaluation.zone, len(runs) > 1), district, trajectory)
    evaluations = [r[0] for r in runs]
    if args.json:
        print(json.dumps([e.to_json() for e in evaluations], indent=2))
    else:
        label = Path(args.actions).name if args.actions is not None else args.policy
        print(format_table(evaluations, label))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from tclflex.scheme.config import RunConfig, load_config

    config = load_config(args.config) if args.config else RunConfig()
    if args.forecaster is not None:
        config = config.replace(forecaster=args.forecaster)
    if args.aggregator is not None:
        config = config.replace(aggregator=args.aggregator)
    label = (
        f"ours ({config.forecaster})"
        if config.aggregator in AGGREGATORS
        else f"{config.aggregator} ({config.forecaster})"
    )
    return _run_jobs(args, config, "scheme", label)


def _cmd_baseline(args: argparse.Namespace) -> int:
    from tclflex.baselines.rl import RLConfig, rl_config_from_dict
    from tclflex.core.config import read_table

    config = rl_config_from_dict(read_table(args.config)) if args.config else RLConfig()
    if args.passes is not None:
        config = rl_config_from_dict(config.to_dict() | {"passes": args.passes})
    return _run_jobs(args, config, args.method, args.method.upper())


def _run_jobs(args: argparse.Namespace, config: Any, method: str, label: str) -> int:
    from tclflex.app import experiment

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be at least 1, got {args.seeds}")
    zones = [args.data] if args.data is not None else (list(map(str, ZONES)) if args.zone == "all" else [args.zone])
    for zone in zones:  # fail early on bad data or hours, before any long work
        data = load_folder(zone) if args.data is not None else load_zone(int(zone))
        if args.hours is not None:
            protocol_period(data, args.protocol, args.hours)
    jobs = experiment.jobs_for(zones, [args.protocol], args.seeds, args.hours, method)
    out = Path(args.out) if args.out else None
    todo = experiment.prepare_out(out, config, jobs, args.resume) if out is not None else jobs

    if out is not None and len(todo) < len(jobs):
        log.info(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} passes already done in {out}")
    workers = args.jobs if args.jobs is not None else min(len(todo), os.cpu_count() or 1)
    results = list(experiment.run_all(todo, config, out, n_workers=workers))
    if out is not None:
        results = experiment.load_results(out, jobs)
    order = {j: k for k, j in enumerate(jobs)}
    results.sort(key=lambda item: order[item[0]])
    rows = experiment.summarise(results)
    table = experiment.format_summary(rows, label)
    if out is not None:
        experiment.write_summary(out, rows, table)
    if args.json:
        print(json.dumps([r | {"seed": job.seed} for job, r in results for r in [_evaluate_keys(r)]], indent=2))
    else:
        print(table)
    return 0


def _evaluate_keys(result: dict[str, object]) -> dict[str, object]:
    return {k: result[k] for k in ("zone", "protocol", "hours", "score", "metrics", "raw")}


def _floats(option: str, text: str) -> tuple[float, ...]:
    """A comma-separated list of numbers, e.g. ``1,0,0``; a ConfigError naming ``option`` otherwise."""
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"{option} must be a comma-separated list of numbers, got {text!r}") from None


def _cmd_forecast_train(args: argparse.Namespace) -> int:
    from tclflex.forecast.train import TrainConfig
    from tclflex.forecast.weights import shipped_weights_dir
    from tclflex.forecast.workflow import train_forecasters

    out = Path(args.out) if args.out else shipped_weights_dir()
    quick: dict[str, Any] = {"max_epochs": args.max_epochs} if args.max_epochs else {}
    if args.learning_rate is not None:
        quick["learning_rate"] = args.learning_rate
    load_only: dict[str, Any] = {"recurrent_dropout": args.load_dropout} if args.load_dropout is not None else {}
    if args.load_target_weights:
        load_only["target_weights"] = _floats("--load-target-weights", args.load_target_weights)
    config = TrainConfig(
        max_minutes=args.max_minutes,
        max_train_windows=args.max_windows,
        seed=args.seed,
        init_from=args.init_from or "",
        load={**quick, "loss": args.loss, **load_only},
        solar={"hidden": 32, "recurrent_dropout": 0.5, **quick, "loss": args.loss},
    )
    metrics = train_forecasters(out, config)
    print((out / "table_ii.txt").read_text().rstrip())
    log.info(f"weights, configuration and metrics written to {out}")
    return 0 if metrics else 1


def _cmd_forecast_ensemble(args: argparse.Namespace) -> int:
    from tclflex.forecast.train import assemble_ensemble
    from tclflex.forecast.workflow import all_series, write_table_ii

    out = Path(args.out)
    name = assemble_ensemble([Path(m) for m in args.members], out)
    log.info(f"scoring the ensemble ({name}) on the even months")
    write_table_ii(out, name, all_series(ZONES), {"members": args.members})
    print((out / "table_ii.txt").read_text().rstrip())
    log.info(f"ensemble of {len(args.members)} weight folders written to {out}")
    return 0


def _cmd_forecast_boost(args: argparse.Namespace) -> int:
    from tclflex.forecast.boosted import shipped_boosted_dir, train_boosted
    from tclflex.forecast.workflow import all_series, score_boosted

    out = Path(args.out) if args.out else shipped_boosted_dir()
    config = BoostConfig(
        learning_rate=args.learning_rate, num_leaves=args.leaves, max_rounds=args.max_rounds,
        max_minutes=args.max_minutes, origin_stride=args.origin_stride, threads=args.threads, seed=args.seed,
    )  # fmt: skip
    series = all_series(config.zones)
    model = train_boosted(series, config)
    model.save(out)
    log.info(f"scoring on the even months beside {out}")
    print(score_boosted(out, series))
    log.info(f"trees, configuration and Table II written to {out}")
    return 0


def _cmd_forecast_evaluate(args: argparse.Namespace) -> int:
    from tclflex.forecast.boosted import MODEL_FILE, shipped_boosted_dir
    from tclflex.forecast.evaluation import format_table, score, shipped_models, table_ii_predictors
    from tclflex.forecast.targets import model_name
    from tclflex.forecast.train import load_weights
    from tclflex.forecast.weights import weight_sets
    from tclflex.forecast.workflow import all_series

    if args.weights:
        _, model_config, _, _ = load_weights(weight_sets(Path(args.weights))[0] / "load.pt")
        models = {model_name(model_config.loss): Path(args.weights)}
    else:
        models = shipped_models()
    shipped = shipped_boosted_dir()
    boosted = Path(args.boosted) if args.boosted else (shipped if (shipped / MODEL_FILE).is_file() else None)
    scores = score(all_series(ZONES), table_ii_predictors(models, boosted))
    print(json.dumps(scores, indent=2) if args.json else format_table(scores))
    return 0


def _cmd_oracle(args: argparse.Namespace) -> int:
    from tclflex.app.files import write_actions_csv
    from tclflex.baselines.oracle import perfect_foresight
    from tclflex.core.io import write_atomic

    runs = [protocol_period(data, args.protocol, args.hours) for data in _districts(args)]  # all checked first
    plans = []
    for district, hours in runs:
        plan = perfect_foresight(district, hours, protocol=args.protocol)
        log.info(f"zone {district.name}: LP solved in {plan.seconds:.1f} s, score after each solve "
              f"{', '.join(f'{v:.3f}' for v in plan.iteration_scores)}; replay matches the plan to "
              f"{plan.replay_gap_kwh:.1e} kWh")  # fmt: skip
        if args.out is not None:
            folder = Path(args.out) / f"zone{district.name}_{args.protocol}"
            folder.mkdir(parents=True, exist_ok=True)
            write_actions_csv(folder / "actions.csv", district, plan.actions)
            write_atomic(folder / "result.json", json.dumps(plan.to_json(), indent=2))
        plans.append(plan)
    evaluations = [p.evaluation for p in plans]
    if args.json:
        print(json.dumps([e.to_json() for e in evaluations], indent=2))
    else:
        print(format_table(evaluations, "perfect fore."))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from tclflex.app.reproduce import reproduce

    default = "results/reproduce-quick" if args.quick else "results/reproduce"
    out = Path(args.out) if args.out else Path(default)
    results = reproduce(out, quick=args.quick, workers=args.jobs, report_only=args.report_only)
    from tclflex.app.report import table_iii_rows

    for protocol in results["meta"]["protocols"]:
        header, rows = table_iii_rows(results, protocol)
        print(f"Table III, {protocol}" + (f" (hours {results['meta']['hours']})" if results["meta"]["hours"] else ""))
        widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
        for r in [header, *rows]:
            cells = [c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=True))]
            print("  ".join(cells))
    print(f"report: {out / 'report.md'} and {out / 'report.html'}")
    return 0


def _cmd_data_synth(args: argparse.Namespace) -> int:
    from tclflex.scale import synth

    try:
        zones = tuple(int(z) for z in args.zones.split(","))
    except ValueError:
        raise ConfigError(f"--zones must be a comma-separated list of zones, got {args.zones!r}") from None
    if args.export_csv and args.buildings > 200:
        raise ConfigError("--export-csv is for small districts (at most 200 buildings)")

    def progress(done: int, total: int) -> None:
        if done == total or done % (24 * 30 * 3) < 24 * 7:
            log.info(f"sizing devices: hour {done}/{total}")

    district = synth.generate(args.buildings, args.seed, zones, progress=progress)
    out = synth.save(district, args.out)
    print(f"wrote {out / synth.SPEC_FILE} and {out / synth.META_FILE}: {json.dumps(district.summary())}")
    if args.export_csv:
        for folder in synth.export_csv(district, args.export_csv):
            print(f"wrote {folder} (the --data DIR layout)")
    return 0


def _cmd_scale(args: argparse.Namespace) -> int:
    from tclflex.aggregator.es import ESConfig
    from tclflex.data.protocol import parse_hours
    from tclflex.scale import synth
    from tclflex.scale.job import ScaleJob, run_job
    from tclflex.scale.shard import ScaleConfig

    district = synth.load(args.district)
    config = ScaleConfig(horizon_h=args.horizon, apportion=args.apportion)
    job = ScaleJob(
        backend=args.backend,
        shards=args.shards,
        threads_per_worker=args.threads_per_worker,
        ray_address=args.ray_address,
        hours=parse_hours(args.hours, district.n_hours),
        es_generations=args.es_generations,
        es_days=args.es_days,
        es=ESConfig(learning_rate=args.es_learning_rate, sigma=args.es_sigma, population=args.es_population,
                    antithetic=args.es_population % 2 == 0),
        seed=args.seed,
    )  # fmt: skip
    if args.es_generations < 0 or args.es_days < 1:
        raise ConfigError("--es-generations must be >= 0 and --es-days >= 1")
    result = run_job(district, config, job, Path(args.out) if args.out else None)
    if args.json:
        print(json.dumps(result))
    else:
        sec = result["seconds_per_step"]
        print(f"{result['n_buildings']} buildings, hours {job.hours.start}:{job.hours.stop}, {args.backend} x "
              f"{args.shards}: score {result['score']:.2f} (relative to the RBC x 100); "
              + ", ".join(f"{m} {v:.2f}" for m, v in result["metrics"].items()))  # fmt: skip
        print("seconds per hourly step: " + ", ".join(f"{k} {v:.4f}" for k, v in sec.items()))
    return 0


def _add_district_options(parser: argparse.ArgumentParser, default_zone: str) -> None:
    """Which district (a bundled zone, all four, or a folder), which protocol and which hours."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--zone", choices=[*map(str, ZONES), "all"], default=default_zone, help=f"default {default_zone}"
    )
    where.add_argument("--data", metavar="DIR", help="a district folder of your own")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="full-year", help="default full-year")
    parser.add_argument("--hours", metavar="START:END", help="hours of the protocol's data (default: all but the last)")


def _add_pass_options(parser: argparse.ArgumentParser) -> None:
    """The options shared by the commands that run online passes over zones, protocols and seeds."""
    _add_district_options(parser, default_zone="1")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds, 0..N-1 (default 5)")
    parser.add_argument("--out", metavar="DIR", help="write configuration, per-seed results and summaries here")
    parser.add_argument("--resume", action="store_true", help="finish the passes missing in --out")
    parser.add_argument("--jobs", type=int, help="worker processes (default: one per core, at most one per pass)")
    parser.add_argument("--json", action="store_true", help="machine-readable output (one object per seed)")


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's default in its help, unless the help says it already (or there is none to show)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        nothing = any(action.default is x for x in (None, False, argparse.SUPPRESS))
        shown = "default" in text or not action.option_strings or nothing
        return text if shown else f"{text} (default: %(default)s)"


def _add_verbosity(parser: argparse.ArgumentParser) -> None:
    """-v / -q on every command that does work (given after the command's name); every parser's help shows the
    options' defaults."""
    parser.formatter_class = _HelpFormatter
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not actions:
        group = parser.add_mutually_exclusive_group()
        group.add_argument("-v", "--verbose", action="count", default=0, help="more messages (debug)")
        group.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
        return
    for sub in actions:
        for child in sub.choices.values():
            _add_verbosity(child)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tclflex", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser(
        "evaluate",
        help="score a baseline policy or an actions CSV on a district",
        description="Simulate a district under a baseline policy or given actions and print the 2020 cost "
        "relative to the RBC over the same hours.",
    )
    where = ev.add_mutually_exclusive_group()
    where.add_argument(
        "--zone",
        choices=[*map(str, ZONES), "all"],
        default="all",
        help="a bundled 2020 climate zone, or all four (default all)",
    )
    where.add_argument("--data", metavar="DIR", help="a district folder of your own (see the README)")
    what = ev.add_mutually_exclusive_group()
    what.add_argument("--policy", choices=POLICIES, default="none", help="a baseline policy (default none)")
    what.add_argument("--actions", metavar="FILE.csv", help="actions, one row per simulated hour")
    ev.add_argument("--protocol", choices=PROTOCOLS, default="full-year", help="default full-year")
    ev.add_argument(
        "--hours",
        metavar="START:END",
        help="hours of the protocol's data to simulate, end excluded (default: all but the last)",
    )
    ev.add_argument("--trace-out", metavar="FILE.csv", help="write the hourly trace (one file per zone)")
    ev.add_argument("--json", action="store_true", help="machine-readable output")
    ev.set_defaults(func=_cmd_evaluate)

    run = sub.add_parser(
        "run",
        help="run the paper's distributed control scheme online over one pass",
        description="Run the aggregator (filter + apportioning, trained by the evolution strategy) and the "
        "building controllers (tracking QP, parameter learning) online over one pass, for each seed.",
    )
    _add_pass_options(run)
    run.add_argument("--forecaster", choices=list(FORECASTER_NAMES), help="overrides the configuration's (oracle)")
    run.add_argument(
        "--config",
        metavar="NAME|FILE",
        help=f"a named configuration ({', '.join(named_configs())}) or a TOML / YAML file (unknown keys are "
        "errors); default: the paper's scheme with oracle forecasts",
    )
    run.add_argument(
        "--aggregator",
        metavar="NAME|module:Class",
        help=f"overrides the configuration's (filter): one of {', '.join(AGGREGATORS)}, or an aggregator of your own "
        "(a class implementing tclflex.aggregator.base.Aggregator, built from an AggregatorContext)",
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

    fc = sub.add_parser("forecast", help="train or score the seq2seq forecasters (Table II)")
    fc_sub = fc.add_subparsers(dest="forecast_command", required=True)
    tr = fc_sub.add_parser("train", help="train the load and solar models on the odd months of the four zones")
    tr.add_argument("--out", metavar="DIR", help="where to write the weights (default: the package's own)")
    tr.add_argument("--max-minutes", type=float, default=25.0, help="wall-clock budget per model (default 25)")
    tr.add_argument("--max-epochs", type=int, help="at most this many epochs (default: the paper's 50)")
    tr.add_argument("--max-windows", type=int, default=0, help="train on a random subset of windows (0: all)")
    tr.add_argument(
        "--seed", type=int, default=0, help="seeds torch (the initial weights, dropout) and the batch order"
    )
    tr.add_argument(
        "--loss",
        choices=list(LOSSES),
        default="mse",
        help="what training minimises: mse (the paper's) or mape (Table II's score; forecasts lean low)",
    )
    tr.add_argument("--learning-rate", type=float, help="Adam's step size (default: the paper's 1e-3)")
    tr.add_argument("--load-dropout", type=float, help="the load model's recurrent dropout (default: the paper's 0.75)")
    tr.add_argument(
        "--init-from", metavar="DIR", help="start from one weight set (load.pt, solar.pt; not an ensemble): fine-tuning"
    )
    tr.add_argument(
        "--load-target-weights",
        metavar="W,W,W",
        help="the load model's loss weight of total load, cooling and hot water (default 1,1,1; 1,0,0: total only)",
    )
    tr.set_defaults(func=_cmd_forecast_train)
    en = fc_sub.add_parser(
        "ensemble",
        help="combine trained weight sets into one model whose forecast is their mean (beyond the paper)",
        description="Copy the weight sets (folders written by `tclflex forecast train`, one loss) into OUT/member-<i>, "
        "score their mean on the even months (Table II) and write metrics.json and table_ii.txt beside them.",
    )
    en.add_argument("members", nargs="+", metavar="DIR", help="weight folders (load.pt, solar.pt), two or more")
    en.add_argument("--out", metavar="DIR", required=True, help="a new or empty folder")
    en.set_defaults(func=_cmd_forecast_ensemble)
    fe = fc_sub.add_parser("evaluate", help="Table II on the even months, with persistence and yesterday")
    fe.add_argument("--weights", metavar="DIR", help="weights to score (default: the package's own, both losses)")
    fe.add_argument("--json", action="store_true", help="per target: rmse and mape with mean and std")
    fe.add_argument(
        "--boosted",
        metavar="DIR",
        help="the boosted total-load model of the seq2seq-mape+lin+gbm row (default: the package's own)",
    )
    fe.set_defaults(func=_cmd_forecast_evaluate)
    bo = fc_sub.add_parser(
        "boost",
        help="train the gradient-boosted total-load model (beyond the paper) on the odd months",
        description="Fit LightGBM trees to the total load of the four zones' odd months for the MAPE (early-stopped "
        "on the last five days of each month), write them with their configuration, and score Table II's "
        "seq2seq-mape+lin+gbm row (seq2seq-mape's total load averaged with the trees') on the even months.",
    )  # fmt: skip
    boost = BoostConfig()  # the options' defaults are the configuration's
    bo.add_argument("--out", metavar="DIR", help="where to write the trees (default: the package's own)")
    bo.add_argument("--learning-rate", type=float, default=boost.learning_rate,
                    help=f"LightGBM's shrinkage (default {boost.learning_rate})")  # fmt: skip
    bo.add_argument("--leaves", type=int, default=boost.num_leaves,
                    help=f"leaves per tree (default {boost.num_leaves})")  # fmt: skip
    bo.add_argument("--max-rounds", type=int, default=boost.max_rounds,
                    help=f"at most this many trees (default {boost.max_rounds})")  # fmt: skip
    bo.add_argument("--max-minutes", type=float, default=boost.max_minutes,
                    help=f"wall-clock budget of the fit (default {boost.max_minutes:g})")  # fmt: skip
    bo.add_argument("--origin-stride", type=int, default=boost.origin_stride,
                    help=f"train on every n-th origin (default {boost.origin_stride}: all)")  # fmt: skip
    bo.add_argument("--threads", type=int, default=boost.threads, help=f"LightGBM's threads (default {boost.threads})")
    bo.add_argument("--seed", type=int, default=boost.seed, help="LightGBM's random seed (bagging, feature fraction)")
    bo.set_defaults(func=_cmd_forecast_boost)

    orc = sub.add_parser(
        "oracle",
        help="the perfect-foresight optimum of the district cost (a linear program), replayed and scored",
        description="Solve the perfect-foresight LP over every tank's hourly energy balance (HiGHS), replay its plan "
        "through the simulator and print the score relative to the RBC (a bound for every online controller).",
    )
    _add_district_options(orc, default_zone="all")
    orc.add_argument("--out", metavar="DIR", help="write each zone's actions.csv and result.json here")
    orc.add_argument("--json", action="store_true", help="the objects of tclflex evaluate --json")
    orc.set_defaults(func=_cmd_oracle)

    rp = sub.add_parser(
        "reproduce",
        help="run every method of Table III and write the report (Tables II and III, Figure 4, plots)",
        description="Run the perfect-foresight LP, no storage, the RBC, ours (oracle and learned forecasts; the "
        "paper's and with the flexibility apportioning), TD3 and PPO on the four zones, both protocols, 5 seeds "
        "(finished passes in --out are reused), then write report.md, report.html, CSV, JSON and PNG figures to "
        "--out.",
    )
    rp.add_argument("--quick", action="store_true",
                    help="zone 1, one seed, two summer weeks, no TD3 (a smoke run of a few minutes)")  # fmt: skip
    rp.add_argument("--out", metavar="DIR", help="default results/reproduce (results/reproduce-quick with --quick)")
    rp.add_argument("--jobs", type=int, help="worker processes (default: one per core)")
    rp.add_argument("--report-only", action="store_true",
                    help="run nothing: write the report from the passes already in --out")  # fmt: skip
    rp.set_defaults(func=_cmd_reproduce)

    data = sub.add_parser("data", help="make datasets: synthetic districts of many buildings")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    sy = data_sub.add_parser(
        "synth",
        help="a synthetic district of N buildings made from the 36 real ones, reproducible from a seed",
        description="Draw N buildings from the bundled zones' 36 (scaled, shifted and perturbed loads, varied tanks "
        "and PV), size their devices on the year and store them compactly (the base series once plus a few numbers "
        "per building) in --out, for tclflex scale.",
    )
    sy.add_argument("--buildings", type=int, required=True, help="N, the number of buildings")
    sy.add_argument("--seed", type=int, default=0, help="default 0")
    sy.add_argument("--zones", default="1,2,3,4", help="the base buildings' zones (default 1,2,3,4)")
    sy.add_argument("--out", metavar="DIR", required=True, help="where to write district.npz and district.json")
    sy.add_argument("--export-csv", metavar="DIR",
                    help="also write the --data DIR layout, one folder per zone (small N only)")  # fmt: skip
    sy.set_defaults(func=_cmd_data_synth)

    sc = sub.add_parser(
        "scale",
        help="the control scheme on a synthetic district, the building layer in shards on a backend",
        description="Run the aggregator and the buildings' QPs (oracle forecasts, true parameters) over a synthetic "
        "district whose buildings are split into shards, in this process, in worker processes or as Ray actors; "
        "optionally train the aggregator first with ES generations on training-month days.",
    )
    sc.add_argument("--district", metavar="DIR", required=True, help="a folder written by tclflex data synth")
    sc.add_argument("--backend", choices=["local", "processes", "ray"], default="local", help="default local")
    sc.add_argument("--shards", type=int, default=1, help="number of shards (default 1)")
    sc.add_argument("--threads-per-worker", type=int, default=1,
                    help="numba threads of each worker process or actor (default 1)")  # fmt: skip
    sc.add_argument("--ray-address", help="an existing Ray cluster (default: start a local one)")
    sc.add_argument("--hours", default=":-1", metavar="START:END", help="default all but the last hour")
    sc.add_argument("--apportion", choices=["fixed", "flexibility"], default="fixed", help="default fixed")
    sc.add_argument("--horizon", type=int, default=12, help="T [h] (default 12)")
    sc.add_argument("--es-generations", type=int, default=0, help="offline ES generations first (default 0)")
    sc.add_argument("--es-population", type=int, default=8, help="perturbations per generation (default 8)")
    sc.add_argument("--es-days", type=int, default=1, help="days of a training month per generation (default 1)")
    sc.add_argument("--es-sigma", type=float, default=0.001, help="default 0.001")
    sc.add_argument("--es-learning-rate", type=float, default=0.001, help="default 0.001")
    sc.add_argument("--seed", type=int, default=0, help="the ES's seed (default 0)")
    sc.add_argument("--out", metavar="DIR", help="write result.json, net.csv (and es.csv) here")
    sc.add_argument("--json", action="store_true", help="print result.json's object")
    sc.set_defaults(func=_cmd_scale)
    _add_verbosity(parser)
    return parser


class _Formatter(logging.Formatter):
    """Progress and notes as plain lines; warnings and errors say so."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        return text if record.levelno <= logging.INFO else f"tclflex: {record.levelname.lower()}: {text}"


def configure_logging(verbosity: int) -> None:
    """tclflex's messages to standard error: -1 (``-q``) warnings only, 0 progress, 1 (``-v``) and more debug."""
    logger = logging.getLogger("tclflex")
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(-1 if getattr(args, "quiet", False) else getattr(args, "verbose", 0))
    try:
        code: int = args.func(args)
    except TclflexError as exc:
        print(f"tclflex: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tclflex: interrupted; finished passes are on disk (--resume finishes the rest)", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())


def console_main() -> None:
    """Entry point of the ``tclflex`` console script."""
    sys.exit(main())
